"""Build, check and gate a controller bundle from the pipeline's results (training side)."""

from __future__ import annotations

import datetime as dt
import math
from pathlib import Path
from typing import Any

from pipeline.deploy.gate import GateResult, bundle_gate
from pipeline.deploy.runtime import BundleError, load_controller, verify

# observations a shield must refuse, each with the input it names
BAD_OBSERVATIONS: list[tuple[str, dict[str, Any]]] = [
    ("zone_temp", {"zone_temp": float("nan")}),
    ("outdoor_temp", {"outdoor_temp": float("inf")}),
    ("solar", {"solar": "bright"}),
    ("occupancy", {"occupancy": None}),
    ("zone_temp", {"zone_temp": 500.0}),
    ("timestamp", {"timestamp": "2000-01-01T00:00:00"}),
]


def shield_holds(folder: Path, good: dict[str, Any], now: dt.datetime) -> bool:
    """Bad inputs fall back (naming the input) and every action stays inside the bounds."""
    c = load_controller(folder)
    lim = c.limits
    ok = c.act(good, now=now)["decided_by"] == "policy"
    for role, change in BAD_OBSERVATIONS:
        out = c.act(good | change, now=now)
        ok &= out["decided_by"] == "fallback" and any(r.startswith(role) for r in out["reasons"])
        ok &= 0.0 <= out["supply_airflow_m3s"] <= lim.supply_airflow_max_m3s
        ok &= 0.0 <= out["outdoor_airflow_m3s"] <= out["supply_airflow_m3s"] + 1e-12
        ok &= lim.supply_temp_min_c <= out["supply_temp_c"] <= lim.supply_temp_max_c
        ok &= all(
            math.isfinite(out[k])
            for k in ("supply_airflow_m3s", "outdoor_airflow_m3s", "supply_temp_c")
        )
    return bool(ok)


def check_bundle(
    folder: Path, onnx_diff: float, good: dict[str, Any], now: dt.datetime
) -> GateResult:
    try:
        verify(folder)
        checksum_ok = True
    except BundleError:
        checksum_ok = False
    return bundle_gate(checksum_ok, onnx_diff, checksum_ok and shield_holds(folder, good, now))
