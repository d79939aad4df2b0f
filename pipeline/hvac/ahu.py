"""The AHU-VAV air side: mixed-air balance, coil load and the load the zone receives.

Sign convention: loads are + for heating, - for cooling (DESIGN.md's u).
    T_mix     = (Q_out/Q_sup) T_out + (1 - Q_out/Q_sup) T_zone
    coil load = rho c_p Q_sup (T_sup - T_mix)
    zone load = rho c_p Q_sup (T_sup - T_zone)
so  coil load = zone load - rho c_p Q_out (T_out - T_zone): the coil pays for the zone and
for conditioning the outdoor air.
"""

from __future__ import annotations

import datetime as dt
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike

from pipeline.constants import RHO_CP
from pipeline.site.config import Actuators


@dataclass(frozen=True)
class AhuAction:
    """One step's AHU setpoints: supply and outdoor airflow [m3/s], supply temperature [degC]."""

    supply_airflow_m3s: float
    outdoor_airflow_m3s: float
    supply_temp_c: float


@dataclass(frozen=True)
class AhuState:
    """The air side resulting from an action at given zone and outdoor temperatures."""

    mixed_temp_c: float
    coil_load_w: float
    zone_load_w: float


def outdoor_fraction(supply_airflow_m3s: ArrayLike, outdoor_airflow_m3s: ArrayLike) -> np.ndarray:
    """Q_out / Q_sup held to [0, 1]; 0 with the fan off. Scalars or arrays."""
    q_sup = np.asarray(supply_airflow_m3s, dtype=float)
    q_out = np.asarray(outdoor_airflow_m3s, dtype=float)
    safe = np.where(q_sup > 0.0, q_sup, 1.0)
    return np.where(q_sup > 0.0, np.clip(q_out / safe, 0.0, 1.0), 0.0)


def mixed_temp_c(
    supply_airflow_m3s: ArrayLike,
    outdoor_airflow_m3s: ArrayLike,
    zone_temp_c: ArrayLike,
    outdoor_temp_c: ArrayLike,
) -> np.ndarray:
    f = outdoor_fraction(supply_airflow_m3s, outdoor_airflow_m3s)
    return f * np.asarray(outdoor_temp_c, dtype=float) + (1.0 - f) * np.asarray(zone_temp_c)


def supply_load_w(
    supply_airflow_m3s: ArrayLike, supply_temp_c: ArrayLike, from_temp_c: ArrayLike
) -> np.ndarray:
    """rho c_p Q_sup (T_sup - T_from): the coil load with T_from = T_mix, the zone load with
    T_from = T_zone. Scalars or arrays."""
    q = np.asarray(supply_airflow_m3s, dtype=float)
    return RHO_CP * q * (np.asarray(supply_temp_c, dtype=float) - np.asarray(from_temp_c))


def mixed_air_temp(action: AhuAction, zone_temp_c: float, outdoor_temp_c: float) -> float:
    return float(
        mixed_temp_c(
            action.supply_airflow_m3s, action.outdoor_airflow_m3s, zone_temp_c, outdoor_temp_c
        )
    )


def coil_load_w(action: AhuAction, mixed_temp_c: float) -> float:
    return float(supply_load_w(action.supply_airflow_m3s, action.supply_temp_c, mixed_temp_c))


def zone_load_w(action: AhuAction, zone_temp_c: float) -> float:
    return float(supply_load_w(action.supply_airflow_m3s, action.supply_temp_c, zone_temp_c))


def air_side(action: AhuAction, zone_temp_c: float, outdoor_temp_c: float) -> AhuState:
    t_mix = mixed_air_temp(action, zone_temp_c, outdoor_temp_c)
    return AhuState(
        mixed_temp_c=t_mix,
        coil_load_w=coil_load_w(action, t_mix),
        zone_load_w=zone_load_w(action, zone_temp_c),
    )


def clip_arrays(
    supply_airflow_m3s: ArrayLike,
    outdoor_airflow_m3s: ArrayLike,
    supply_temp_c: ArrayLike,
    limits: Actuators,
    occupied: ArrayLike,
    min_outdoor_air: bool = False,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The equipment bounds (paper Table 2) and Q_out <= Q_sup, over arrays of actions.

    With `min_outdoor_air`, Q_out is also held at or above the site's minimum outdoor air while
    occupied (Table 2 leaves it free, but under-ventilating is no saving); Q_out <= Q_sup wins
    where the two meet, and Q_sup >= the occupied minimum makes that rare.
    """
    occ = np.asarray(occupied, dtype=bool)
    q_min = np.where(occ, limits.supply_airflow_min_occupied_m3s, 0.0)
    q_sup = np.clip(np.asarray(supply_airflow_m3s, float), q_min, limits.supply_airflow_max_m3s)
    q_out_min = np.where(occ, limits.min_outdoor_airflow_m3s, 0.0) if min_outdoor_air else 0.0
    q_out = np.minimum(np.maximum(np.asarray(outdoor_airflow_m3s, float), q_out_min), q_sup)
    t_sup = np.clip(
        np.asarray(supply_temp_c, float), limits.supply_temp_min_c, limits.supply_temp_max_c
    )
    return q_sup, q_out, t_sup


# Between its heating and cooling coils an AHU has a deadband: a supply-temperature setpoint
# within this much of the mixed air leaves both coils off and the supply air is the mixed air.
COIL_DEADBAND_K = 1.0


def coil_deadband(
    supply_temp_c: ArrayLike, mixed_temp_c: ArrayLike, band_k: float = COIL_DEADBAND_K
) -> np.ndarray:
    """The supply temperature the AHU delivers for a setpoint: the mixed air inside the band."""
    t_sup, t_mix = np.asarray(supply_temp_c, dtype=float), np.asarray(mixed_temp_c, dtype=float)
    return np.where(np.abs(t_sup - t_mix) < band_k, t_mix, t_sup)


def clip_action(
    action: AhuAction, limits: Actuators, occupied: bool, min_outdoor_air: bool = False
) -> AhuAction:
    """`clip_arrays` for one action."""
    q_sup, q_out, t_sup = clip_arrays(
        action.supply_airflow_m3s,
        action.outdoor_airflow_m3s,
        action.supply_temp_c,
        limits,
        occupied,
        min_outdoor_air,
    )
    return AhuAction(float(q_sup), float(q_out), float(t_sup))


@dataclass(frozen=True)
class SiteObservation:
    """What a controller of the virtual site sees at the start of a step (BMS-like points)."""

    local_time: dt.datetime  # wall clock of the site, tz-aware
    zone_temp_c: float
    outdoor_temp_c: float
    solar_w_m2: float
    occupancy: int


class Controller(Protocol):
    """Anything that maps an observation to the next step's AHU action."""

    def act(self, obs: SiteObservation) -> AhuAction: ...
