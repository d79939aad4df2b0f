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

from pipeline.site.config import Actuators
from pipeline.trends.units import CP_AIR, RHO_AIR

RHO_CP = RHO_AIR * CP_AIR  # J/(m3 K)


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


def outdoor_fraction(supply_airflow_m3s: float, outdoor_airflow_m3s: float) -> float:
    if supply_airflow_m3s <= 0.0:
        return 0.0
    return min(max(outdoor_airflow_m3s / supply_airflow_m3s, 0.0), 1.0)


def mixed_air_temp(action: AhuAction, zone_temp_c: float, outdoor_temp_c: float) -> float:
    f = outdoor_fraction(action.supply_airflow_m3s, action.outdoor_airflow_m3s)
    return f * outdoor_temp_c + (1.0 - f) * zone_temp_c


def coil_load_w(action: AhuAction, mixed_temp_c: float) -> float:
    return RHO_CP * action.supply_airflow_m3s * (action.supply_temp_c - mixed_temp_c)


def zone_load_w(action: AhuAction, zone_temp_c: float) -> float:
    return RHO_CP * action.supply_airflow_m3s * (action.supply_temp_c - zone_temp_c)


def air_side(action: AhuAction, zone_temp_c: float, outdoor_temp_c: float) -> AhuState:
    t_mix = mixed_air_temp(action, zone_temp_c, outdoor_temp_c)
    return AhuState(
        mixed_temp_c=t_mix,
        coil_load_w=coil_load_w(action, t_mix),
        zone_load_w=zone_load_w(action, zone_temp_c),
    )


def clip_action(action: AhuAction, limits: Actuators, occupied: bool) -> AhuAction:
    """Hold an action inside the equipment bounds (paper Table 2) and Q_out <= Q_sup."""
    q_min = limits.supply_airflow_min_occupied_m3s if occupied else 0.0
    q_sup = min(max(action.supply_airflow_m3s, q_min), limits.supply_airflow_max_m3s)
    q_out = min(max(action.outdoor_airflow_m3s, 0.0), q_sup)
    t_sup = min(max(action.supply_temp_c, limits.supply_temp_min_c), limits.supply_temp_max_c)
    return AhuAction(q_sup, q_out, t_sup)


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
