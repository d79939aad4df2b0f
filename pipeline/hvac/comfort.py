"""The comfort schedule of a site file's [comfort]: occupied hours and the bounds in force.

Scalar and array forms share one rule (occupied while start <= hour < end), so the simulator,
the environment and the shield cannot disagree about which bounds hold at a given time.
"""

from __future__ import annotations

import datetime as dt

import numpy as np

from pipeline.site.config import Comfort


def local_hour(t: dt.datetime) -> float:
    """Hour of the day on the site's wall clock, with minutes as a fraction."""
    return t.hour + t.minute / 60.0


def is_occupied(hour: float, comfort: Comfort) -> bool:
    return comfort.occupied_start_hour <= hour < comfort.occupied_end_hour


def comfort_bounds(hour: float, comfort: Comfort) -> tuple[float, float]:
    if is_occupied(hour, comfort):
        return comfort.occupied_low_c, comfort.occupied_high_c
    return comfort.unoccupied_low_c, comfort.unoccupied_high_c


def occupied_array(hours: np.ndarray, comfort: Comfort) -> np.ndarray:
    """`is_occupied` over an array of local hours."""
    h = np.asarray(hours, dtype=float)
    return (h >= comfort.occupied_start_hour) & (h < comfort.occupied_end_hour)


def bounds_array(hours: np.ndarray, comfort: Comfort) -> tuple[np.ndarray, np.ndarray]:
    """`comfort_bounds` over an array of local hours: (low, high) in degC."""
    occ = occupied_array(hours, comfort)
    low = np.where(occ, comfort.occupied_low_c, comfort.unoccupied_low_c)
    high = np.where(occ, comfort.occupied_high_c, comfort.unoccupied_high_c)
    return low, high
