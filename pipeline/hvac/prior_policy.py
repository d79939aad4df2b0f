"""A rule-based policy over the agent's observation vector: the prior SAC starts from.

The rules a controls engineer would write for an AHU-VAV zone, in the agent's own interface
(observation in, normalised action out), so they run wherever a policy runs (the training
environment, the closed loop, inside the learned model) and the agent can be regularised
towards them (`control/sac.py`):

- occupied: a proportional cooling loop that holds the zone just under the upper bound (not
  mid-band), a heating loop just over the lower one; a differential dry-bulb economizer first
  (100 % outdoor air, coil off) and the coil only once the airflow is at its maximum;
- unoccupied: fan off, except night flushing (outdoor air, coil off) while the outdoor air is
  well below the zone and the zone is above the pre-cool target, and the setback/setup loops;
- the last hours before occupancy: cool towards the coming occupied bound (optimal start).

Pure numpy, batched over the first axis.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.hvac import agent_io
from pipeline.hvac.ahu import mixed_temp_c
from pipeline.hvac.comfort import bounds_array, occupied_array
from pipeline.site.config import Actuators, Comfort


@dataclass(frozen=True)
class PriorSettings:
    cool_below_high_k: float = 0.6
    """the cooling loop starts this far below the upper bound ..."""
    cool_band_k: float = 0.5
    """... and reaches full output this much higher"""
    heat_above_low_k: float = 0.5
    economizer_margin_k: float = 2.0
    """outdoor air this much below the zone counts as free cooling"""
    flush_margin_k: float = 2.0
    """night flushing needs the outdoor air this much below the zone"""
    flush_above_low_k: float = 0.8
    """pre-cool target of the flush: the occupied lower bound plus this"""
    prestart_hours: float = 1.0
    """cool towards the coming occupied bound this long before occupancy"""
    econ_airflow_fraction: float = 0.6
    """the most airflow the occupied economizer and cooling use, as a share of the maximum"""
    cool_stage: float = 0.7
    """the cooling output at which the airflow reaches that share (above it: to the maximum)"""
    flush_airflow_fraction: float = 0.5
    """night-flush airflow as a share of the maximum.

    Fan power goes with the cube of airflow, so free cooling at full airflow can cost more
    electricity than the coil it spares. The airflow shares, the economizer margin and the
    pre-start were chosen on the virtual office's train and validation days (2025-07-17 ..
    08-06, never the test days), against Guideline 36 with its economizer: electric saving
    -10.0 % with the earlier full-airflow rules, 8.5 % with these, at 0.039 degC*h/day."""


def _hour(obs: np.ndarray) -> np.ndarray:
    """The local hour the observation's time of day encodes, to the nearest second: its sine
    and cosine (float32 in the agent) give it back within milliseconds, and unsnapped an hour
    on a schedule's edge (06:00) would fall on either side of it by that rounding."""
    i = agent_io.OBS_NAMES.index("tod_sin")
    angle = np.arctan2(obs[:, i], obs[:, i + 1])
    return np.mod(np.round(angle * 24.0 * 3600.0 / (2.0 * np.pi)) / 3600.0, 24.0)


def prior_setpoints(
    zone_temp_c: np.ndarray,
    outdoor_temp_c: np.ndarray,
    hour: np.ndarray,
    comfort: Comfort,
    limits: Actuators,
    s: PriorSettings = PriorSettings(),
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(Q_sup, Q_out, T_sup) of the rules for arrays of zone/outdoor temperature and hour."""
    t, t_out = np.asarray(zone_temp_c, float), np.asarray(outdoor_temp_c, float)
    occupied = occupied_array(hour, comfort)
    soon = ~occupied & occupied_array((hour + s.prestart_hours) % 24.0, comfort)
    low, high = bounds_array(hour, comfort)
    low = np.where(soon, comfort.occupied_low_c, low)
    high = np.where(soon, comfort.occupied_high_c, high)
    q_min = np.where(occupied, limits.supply_airflow_min_occupied_m3s, 0.0)
    q_max = limits.supply_airflow_max_m3s
    q_cool = np.maximum(s.econ_airflow_fraction * q_max, q_min)
    t_lo, t_hi = limits.supply_temp_min_c, limits.supply_temp_max_c
    oa_min = np.where(occupied, limits.min_outdoor_airflow_m3s, 0.0)

    cool = np.clip((t - (high - s.cool_below_high_k)) / s.cool_band_k, 0.0, 1.0)
    heat = np.clip((low + s.heat_above_low_k - t) / s.heat_above_low_k, 0.0, 1.0)
    free = t_out < t - s.economizer_margin_k

    # cooling, economizer: airflow first (coil off), then the coil at full airflow
    # airflow in two stages: up to the economical share of the maximum, then (only when that
    # cannot hold the zone) on to the maximum: fan power goes with the cube of airflow
    def staged(x: np.ndarray) -> np.ndarray:
        first = np.minimum(x / s.cool_stage, 1.0) * (q_cool - q_min)
        return (
            q_min
            + first
            + np.maximum(x - s.cool_stage, 0.0) / (1 - s.cool_stage) * (q_max - q_cool)
        )

    q_econ = staged(np.minimum(2.0 * cool, 1.0))
    t_econ = t_out - np.maximum(2.0 * cool - 1.0, 0.0) * np.maximum(t_out - t_lo, 0.0)
    # cooling, minimum outdoor air: airflow with the coil at its lowest supply temperature
    q_mech = staged(cool)
    q_sup = np.where(free, q_econ, q_mech)
    q_out = np.where(free, q_econ, oa_min)
    t_sup = np.where(free, t_econ, t_lo)
    # neither: minimum airflow (none unoccupied) and outdoor air, coil off (supply = mixed air)
    idle = cool <= 0.0
    q_sup = np.where(idle, q_min, q_sup)
    q_out = np.where(idle, oa_min, q_out)
    t_sup = np.where(idle, mixed_temp_c(q_sup, q_out, t, t_out), t_sup)
    # heating: minimum airflow (a fifth of the maximum unoccupied), discharge up to 11 K above
    heating = heat > 0.0
    q_heat = np.where(occupied, q_min, 0.2 * q_max)
    q_sup = np.where(heating, q_heat, q_sup)
    q_out = np.where(heating, oa_min, q_out)
    t_sup = np.where(heating, np.minimum(t + 11.0 * heat, t_hi), t_sup)
    # night flush: unoccupied, outdoor air well below the zone, zone above the pre-cool target
    flush = (
        ~occupied
        & ~heating
        & (t_out < t - s.flush_margin_k)
        & (t > comfort.occupied_low_c + s.flush_above_low_k)
    )
    q_flush = s.flush_airflow_fraction * q_max
    q_sup = np.where(flush, q_flush, q_sup)
    q_out = np.where(flush, q_flush, q_out)
    t_sup = np.where(flush, np.maximum(t_out, t_lo), t_sup)
    return q_sup, q_out, np.clip(t_sup, t_lo, t_hi)


def prior_action(
    obs: np.ndarray, comfort: Comfort, limits: Actuators, s: PriorSettings = PriorSettings()
) -> np.ndarray:
    """(N, 3) normalised actions of the rules for (N, N_OBS) observations."""
    o = np.asarray(obs, dtype=float).reshape(-1, agent_io.N_OBS)
    t = o[:, 0] * agent_io.TEMP_SCALE_C + agent_io.TEMP_CENTER_C
    t_out = o[:, 1] * agent_io.TEMP_SCALE_C + agent_io.TEMP_CENTER_C
    hour = _hour(o)
    sp = np.stack(prior_setpoints(t, t_out, hour, comfort, limits, s), axis=-1)
    occupied = occupied_array(hour, comfort)
    return np.clip(agent_io.from_setpoints(sp, limits, t, t_out, occupied), -1.0, 1.0)
