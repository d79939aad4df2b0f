"""Electricity, cost and emissions of the air side: the KPIs of record and the reward's energy.

    electric power = heating load / COP_h + cooling load / COP_c + fan power
    fan power      = P_design (Q_sup / Q_design)^3            (fan affinity law)

The coil load is thermal (+ heating, - cooling); the meter bills electricity, and the fan's
power grows with the cube of airflow, so halving the airflow costs an eighth of the power.
The plant's figures come from the site file's `[plant]` and the prices from `[tariff]`, with
the defaults stated there. Pure numpy.
"""

from __future__ import annotations

import datetime as dt
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from pipeline.site.config import Actuators, PlantSettings, TariffSettings

# The reference office's fan: 250 W at 0.28 m3/s (~500 Pa at 60 % efficiency); a site whose
# [plant] gives no fan figures gets a fan of the same pressure and efficiency sized for its
# own maximum supply airflow.
REFERENCE_FAN_W = 250.0
REFERENCE_FAN_M3S = 0.28


@dataclass(frozen=True)
class Plant:
    """The resolved plant of a site: COPs and the fan's design point."""

    cop_heating: float = 3.0
    cop_cooling: float = 3.0
    fan_design_w: float = REFERENCE_FAN_W
    fan_design_m3s: float = REFERENCE_FAN_M3S

    @classmethod
    def of(cls, plant: PlantSettings, actuators: Actuators) -> Plant:
        q = plant.fan_design_m3s or actuators.supply_airflow_max_m3s
        w = plant.fan_design_w or REFERENCE_FAN_W * (q / REFERENCE_FAN_M3S)
        return cls(plant.cop_heating, plant.cop_cooling, w, q)


def fan_power_w(supply_airflow_m3s: ArrayLike, plant: Plant) -> np.ndarray:
    q = np.asarray(supply_airflow_m3s, dtype=float)
    return plant.fan_design_w * (np.maximum(q, 0.0) / plant.fan_design_m3s) ** 3


def coil_electric_w(coil_load_w: ArrayLike, plant: Plant) -> np.ndarray:
    """The coil's electricity: heating over its COP, cooling over its own."""
    c = np.asarray(coil_load_w, dtype=float)
    return np.clip(c, 0.0, None) / plant.cop_heating + np.clip(-c, 0.0, None) / plant.cop_cooling


def electric_power_w(
    coil_load_w: ArrayLike, supply_airflow_m3s: ArrayLike, plant: Plant
) -> np.ndarray:
    return coil_electric_w(coil_load_w, plant) + fan_power_w(supply_airflow_m3s, plant)


def price_per_kwh(local_times: Sequence[dt.datetime], tariff: TariffSettings) -> np.ndarray:
    """The energy price of each step by its local hour, weekday and month."""
    out = np.empty(len(local_times))
    for i, t in enumerate(local_times):
        hour = t.hour + t.minute / 60.0
        peak = (
            t.month in tariff.peak_months
            and tariff.peak_start_hour <= hour < tariff.peak_end_hour
            and (t.weekday() < 5 or not tariff.peak_weekdays_only)
        )
        out[i] = tariff.peak_price_per_kwh if peak else tariff.energy_price_per_kwh
    return out
