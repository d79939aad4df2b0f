"""The agent's interface to an AHU-VAV zone, shared by the training environment, the
closed-loop controller and the deployable bundle (so one policy runs on all three):

- actions in [-1, 1]^3 <-> supply airflow, outdoor airflow, supply temperature over the site's
  `[actuators]` ranges (`to_setpoints`); the supply temperature relative to the mixed air, so
  "coil off" is one fixed action (0) whatever the weather;
- the observation vector (`observation`): zone and outdoor temperature, solar, occupancy, local
  time of day, the `[comfort]` bounds now and 1, 2, 4 h ahead, and the previous action. No
  forecasts: everything is known to a controller at the time it acts.

Pure numpy, batched over the first axis; scalars work as arrays of one.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from pipeline.hvac.ahu import AhuAction, clip_arrays, coil_deadband, mixed_temp_c
from pipeline.hvac.comfort import bounds_array, occupied_array
from pipeline.site.config import Actuators, Comfort

N_ACTIONS = 3  # supply airflow, outdoor airflow, supply temperature
BOUNDS_AHEAD_H = (0.0, 1.0, 2.0, 4.0)
OBS_NAMES: tuple[str, ...] = (
    "zone_temp",
    "outdoor_temp",
    "solar",
    "occupancy",
    "tod_sin",
    "tod_cos",
    *[f"{b}_{h:g}h" for h in BOUNDS_AHEAD_H for b in ("low", "high")],
    "prev_supply_airflow",
    "prev_outdoor_airflow",
    "prev_supply_temp",
)
N_OBS = len(OBS_NAMES)
# fixed, site-independent scaling so a policy's inputs are O(1)
TEMP_CENTER_C, TEMP_SCALE_C = 22.0, 5.0
SOLAR_SCALE = 1000.0
OCC_SCALE = 10.0


# The lowest tenth of each airflow action's range means "off" (fan stopped, damper shut), as
# a VAV fan does not run at a sliver of its speed: without it a policy could never reach the
# baseline's fan-off nights, since a tanh-squashed action never hits -1 exactly.
OFF_BELOW = -0.8


def _airflow(a: np.ndarray, q_max: float) -> np.ndarray:
    return np.maximum(a - OFF_BELOW, 0.0) / (1.0 - OFF_BELOW) * q_max


def _airflow_action(q: np.ndarray, q_max: float) -> np.ndarray:
    return np.where(q > 0.0, OFF_BELOW + q / q_max * (1.0 - OFF_BELOW), (OFF_BELOW - 1.0) / 2.0)


# The supply-temperature action is relative to the mixed air the AHU will see: inside
# +-COIL_OFF_BAND the supply is the mixed air (both coils off); below it the supply falls
# linearly to the coldest setpoint at -1, above it rises to the warmest at +1. With an absolute
# setpoint "coil off" would sit at an action that moves with the outdoor and zone temperatures
# (a 1 K deadband is 0.05 of the action range), and the economizer and night flushing need it
# every hour: a learned policy that misses it by a little heats the outdoor air it flushes with.
COIL_OFF_BAND = 0.1


def _mix_for(
    q_sup: np.ndarray,
    q_out: np.ndarray,
    limits: Actuators,
    zone_c: ArrayLike,
    out_c: ArrayLike,
    occupied: ArrayLike,
) -> np.ndarray:
    """The mixed air at the airflows the AHU runs after the site's clip, in the supply range."""
    t_lo, t_hi = limits.supply_temp_min_c, limits.supply_temp_max_c
    q_run, q_out_run, _ = clip_arrays(q_sup, q_out, t_lo, limits, occupied, min_outdoor_air=True)
    return np.clip(mixed_temp_c(q_run, q_out_run, zone_c, out_c), t_lo, t_hi)


def to_setpoints(
    action: ArrayLike,
    limits: Actuators,
    zone_temp_c: ArrayLike,
    outdoor_temp_c: ArrayLike,
    occupied: ArrayLike,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """[-1, 1]^3 -> (Q_sup, Q_out in [0, Q_max] m3/s, T_sup in [T_min, T_max] degC): airflows
    0 below OFF_BELOW then linear; T_sup from the mixed air of the clipped airflows (at these
    zone and outdoor temperatures, occupied or not), see COIL_OFF_BAND. Values beyond +-1 map
    beyond the ranges (the clip and the action penalty see them)."""
    a = np.asarray(action, dtype=float).reshape(-1, N_ACTIONS)
    q_max = limits.supply_airflow_max_m3s
    t_lo, t_hi = limits.supply_temp_min_c, limits.supply_temp_max_c
    q_sup, q_out = _airflow(a[:, 0], q_max), _airflow(a[:, 1], q_max)
    mix = _mix_for(q_sup, q_out, limits, zone_temp_c, outdoor_temp_c, occupied)
    down = np.maximum(-a[:, 2] - COIL_OFF_BAND, 0.0) / (1.0 - COIL_OFF_BAND)
    up = np.maximum(a[:, 2] - COIL_OFF_BAND, 0.0) / (1.0 - COIL_OFF_BAND)
    return q_sup, q_out, mix - down * (mix - t_lo) + up * (t_hi - mix)


def setpoints(
    action: np.ndarray,
    hour: float,
    comfort: Comfort,
    limits: Actuators,
    zone_temp_c: float,
    outdoor_temp_c: float,
) -> AhuAction:
    """A normalised action as the AHU setpoints the site accepts at this local hour and these
    zone and outdoor temperatures (the supply action is relative to the mixed air); a supply
    setpoint inside the coil deadband around the mixed air becomes the mixed air (both coils
    off), as in the training environment."""
    occupied = occupied_array(np.array([hour]), comfort)
    wanted = to_setpoints(action, limits, zone_temp_c, outdoor_temp_c, occupied)
    q_sup, q_out, t_sup = clip_arrays(*wanted, limits, occupied, min_outdoor_air=True)
    t_sup = coil_deadband(t_sup, mixed_temp_c(q_sup, q_out, zone_temp_c, outdoor_temp_c))
    t_sup = np.clip(t_sup, limits.supply_temp_min_c, limits.supply_temp_max_c)
    return AhuAction(float(q_sup[0]), float(q_out[0]), float(t_sup[0]))


def from_setpoints(
    setpoints: ArrayLike,
    limits: Actuators,
    zone_temp_c: ArrayLike,
    outdoor_temp_c: ArrayLike,
    occupied: ArrayLike,
) -> np.ndarray:
    """The inverse of `to_setpoints`: (N, 3) logged Q_sup, Q_out [m3/s], T_sup [degC] at these
    zone and outdoor temperatures as normalised actions (N, 3); a zero airflow maps to the middle
    of the "off" band, a supply at the mixed air to 0."""
    sp = np.asarray(setpoints, dtype=float).reshape(-1, N_ACTIONS)
    q_max = limits.supply_airflow_max_m3s
    t_lo, t_hi = limits.supply_temp_min_c, limits.supply_temp_max_c
    mix = _mix_for(sp[:, 0], sp[:, 1], limits, zone_temp_c, outdoor_temp_c, occupied)
    t = sp[:, 2]
    band = 1.0 - COIL_OFF_BAND
    cold = -(COIL_OFF_BAND + band * (mix - t) / np.maximum(mix - t_lo, 1e-9))
    warm = COIL_OFF_BAND + band * (t - mix) / np.maximum(t_hi - mix, 1e-9)
    a_t = np.where(t < mix, cold, np.where(t > mix, warm, 0.0))
    return np.stack([_airflow_action(sp[:, 0], q_max), _airflow_action(sp[:, 1], q_max), a_t], -1)


def _temp(t: ArrayLike) -> np.ndarray:
    return (np.asarray(t, dtype=float) - TEMP_CENTER_C) / TEMP_SCALE_C


def observation(
    zone_temp_c: ArrayLike,
    outdoor_temp_c: ArrayLike,
    solar_w_m2: ArrayLike,
    occupancy: ArrayLike,
    local_hour: ArrayLike,
    prev_action: ArrayLike,
    comfort: Comfort,
) -> np.ndarray:
    """(N, N_OBS) float32 observation vectors, in the order of OBS_NAMES."""
    hour = np.atleast_1d(np.asarray(local_hour, dtype=float))
    angle = 2.0 * np.pi * hour / 24.0
    bounds = []
    for ahead in BOUNDS_AHEAD_H:
        low, high = bounds_array((hour + ahead) % 24.0, comfort)
        bounds += [_temp(low), _temp(high)]
    cols = [
        _temp(zone_temp_c),
        _temp(outdoor_temp_c),
        np.asarray(solar_w_m2, dtype=float) / SOLAR_SCALE,
        np.asarray(occupancy, dtype=float) / OCC_SCALE,
        np.sin(angle),
        np.cos(angle),
        *bounds,
    ]
    n = hour.shape[0]
    head = np.stack([np.broadcast_to(np.asarray(c, float), (n,)) for c in cols], axis=-1)
    prev = np.asarray(prev_action, dtype=float).reshape(n, N_ACTIONS)
    return np.concatenate([head, prev], axis=-1).astype(np.float32)
