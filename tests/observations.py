"""One good observation of the synthetic zone in its site's units, and the controller clock at
which it is fresh (12:00 in New York, occupied): the bundle tests' and bench_act's input. A
module of its own, so a benchmark reads it without the training stack."""

from __future__ import annotations

import datetime as dt

OBS_NOW = dt.datetime(2025, 7, 15, 16, 0, tzinfo=dt.UTC)
GOOD_OBS = {
    "zone_temp": 74.0,
    "outdoor_temp": 88.0,
    "solar": 420.0,
    "occupancy": 3,
    "timestamp": "2025-07-15T11:55:00",
}
