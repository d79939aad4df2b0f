"""Units of BMS points and their conversion to SI; roles and what they measure."""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:  # numpy is imported where used: `thermopilot ingest` never needs it
    import numpy as np

# unit name -> physical quantity
UNIT_QUANTITY: dict[str, str] = {
    "degC": "temperature",
    "degF": "temperature",
    "K": "temperature",
    "m3/s": "airflow",
    "cfm": "airflow",
    "L/s": "airflow",
    "W": "power",
    "kW": "power",
    "Btu/h": "power",
    "W/m2": "irradiance",
    "count": "count",
}

# unit -> (add, mul): SI value = (value + add) * mul, to the SI unit of its quantity (degC,
# m3/s, W, W/m2, count). Every unit here is affine, so the same pair converts in numpy and in
# the SQL that reads the raw exports (`si_sql`).
SI_AFFINE: dict[str, tuple[float, float]] = {
    "degC": (0.0, 1.0),
    "degF": (-32.0, 5.0 / 9.0),
    "K": (-273.15, 1.0),
    "m3/s": (0.0, 1.0),
    "cfm": (0.0, 0.00047194745),
    "L/s": (0.0, 1.0 / 1000.0),
    "W": (0.0, 1.0),
    "kW": (0.0, 1000.0),
    "Btu/h": (0.0, 0.29307107),
    "W/m2": (0.0, 1.0),
    "count": (0.0, 1.0),
}

# role -> (quantity, column in the clean table, default plausible range in SI, sample kind)
ROLES: dict[str, tuple[str, str, tuple[float, float], str]] = {
    "zone_temp": ("temperature", "zone_temp_c", (0.0, 50.0), "analog"),
    "outdoor_temp": ("temperature", "outdoor_temp_c", (-50.0, 60.0), "analog"),
    "solar": ("irradiance", "solar_w_m2", (-5.0, 1500.0), "analog"),
    "occupancy": ("count", "occupancy", (0.0, 10000.0), "cov"),
    "hvac_load": ("power", "hvac_load_w", (-1e7, 1e7), "analog"),
    "supply_airflow": ("airflow", "supply_airflow_m3s", (0.0, 1000.0), "analog"),
    "outdoor_airflow": ("airflow", "outdoor_airflow_m3s", (0.0, 1000.0), "analog"),
    "supply_temp": ("temperature", "supply_temp_c", (-10.0, 70.0), "analog"),
    "mixed_temp": ("temperature", "mixed_temp_c", (-50.0, 70.0), "analog"),
}
ROLE_QUANTITY = {role: q for role, (q, *_rest) in ROLES.items()}


def to_si(values: np.ndarray, unit: str) -> np.ndarray:
    """Convert an array from `unit` to the SI unit of its quantity."""
    try:
        add, mul = SI_AFFINE[unit]
    except KeyError as e:
        raise ValueError(f"unknown unit {unit!r}") from e
    import numpy as np

    return (np.asarray(values, dtype=float) + add) * mul


def si_sql(expr: str, unit: str) -> str:
    """SQL for `expr` (a DOUBLE in `unit`) converted to SI, with the same constants as to_si."""
    add, mul = SI_AFFINE[unit]
    return f"(({expr}) + {add!r}) * {mul!r}"


def clean_column(role: str) -> str:
    return ROLES[role][1]


def default_range(role: str) -> tuple[float, float]:
    return ROLES[role][2]


def default_kind(role: str) -> str:
    return ROLES[role][3]
