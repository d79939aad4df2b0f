"""Run a controller bundle: `load_controller(path).act(observation, now=None) -> dict`.

What a site controller imports: numpy, onnxruntime and ThermoPilot's pure-Python controller
vocabulary (`hvac/`, the site-file units), never torch, stable-baselines3, Dagster or MLflow.

The shield, in order, on every call (`act` never raises):
1. the observation: every role present, a number, finite, inside the site's plausible range,
   and a timestamp no older than one step (and not from the future) -> otherwise the
   Guideline-36 fallback decides, and `reasons` says which input failed;
2. the policy (ONNX): an error or a non-finite output -> the fallback, with the reason;
3. whoever decided, the setpoints are clipped to Table 2 by local time, Q_out <= Q_sup and
   the minimum outdoor air while occupied; `clipped` says whether the clip changed anything.
The controller keeps its previous action (part of the policy's observation), as in training.
"""

from __future__ import annotations

import datetime as dt
import hashlib
import json
import math
from pathlib import Path
from typing import Any
from zoneinfo import ZoneInfo

import numpy as np

from pipeline.constants import STEP_MINUTES
from pipeline.hvac import agent_io
from pipeline.hvac.ahu import AhuAction, SiteObservation
from pipeline.hvac.baseline import BaselineSettings, Guideline36Baseline
from pipeline.hvac.comfort import local_hour, occupied_array
from pipeline.hvac.policy_controller import setpoints
from pipeline.site.config import Actuators, Comfort
from pipeline.site.units import to_si

INPUT_ROLES = ("zone_temp", "outdoor_temp", "solar", "occupancy")
OUTPUTS = {  # SI key -> (role, SI unit)
    "supply_airflow_m3s": ("supply_airflow", "m3/s"),
    "outdoor_airflow_m3s": ("outdoor_airflow", "m3/s"),
    "supply_temp_c": ("supply_temp", "degC"),
}
CHECKSUMS = "SHA256SUMS"


class BundleError(ValueError):
    """A bundle that cannot be trusted: a file missing or changed, a bad bundle.json."""


def sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def verify(folder: Path) -> None:
    """Every file listed in SHA256SUMS is there and unchanged (and nothing else is unlisted)."""
    sums = folder / CHECKSUMS
    if not sums.exists():
        raise BundleError(f"{folder}: no {CHECKSUMS}")
    listed = {}
    for line in sums.read_text().splitlines():
        digest, _, name = line.partition("  ")
        listed[name] = digest
    for name, digest in listed.items():
        f = folder / name
        if not f.exists():
            raise BundleError(f"{f}: listed in {CHECKSUMS} but missing")
        if sha256(f) != digest:
            raise BundleError(
                f"{f}: checksum mismatch (the file changed since the bundle was made)"
            )
    extra = sorted(
        p.name
        for p in folder.iterdir()
        if p.is_file() and p.name not in listed and p.name != CHECKSUMS
    )
    if extra:
        raise BundleError(f"{folder}: files not in {CHECKSUMS}: {', '.join(extra)}")


def from_si(value: float, unit: str) -> float:
    """The inverse of `to_si` (every unit is affine)."""
    zero, one = float(to_si(np.array(0.0), unit)), float(to_si(np.array(1.0), unit))
    return (value - zero) / (one - zero)


class DeployedController:
    def __init__(self, folder: Path, spec: dict[str, Any], session: Any) -> None:
        self.folder, self.spec, self.session = folder, spec, session
        self.comfort = Comfort(**spec["comfort"])
        self.limits = Actuators(**spec["actuators"])
        self.tz = ZoneInfo(spec["timezone"])
        self.units: dict[str, str] = spec["units"]
        self.ranges: dict[str, tuple[float, float]] = {
            k: tuple(v) for k, v in spec["plausible_ranges"].items()
        }  # type: ignore[misc]
        self.input_name = session.get_inputs()[0].name
        self.prev = np.zeros(agent_io.N_ACTIONS)
        self.fallback = Guideline36Baseline(
            BaselineSettings(comfort=self.comfort, limits=self.limits)
        )
        self.last_good: dict[str, float] = {}

    # --- the observation ---------------------------------------------------------------
    def _timestamp(self, obs: dict[str, Any], now: dt.datetime, reasons: list[str]) -> dt.datetime:
        raw = obs.get("timestamp")
        try:
            ts = raw if isinstance(raw, dt.datetime) else dt.datetime.fromisoformat(str(raw))
            ts = ts if ts.tzinfo else ts.replace(tzinfo=self.tz)  # naive: the site's wall clock
        except (TypeError, ValueError):
            reasons.append(f"timestamp: expected an ISO 8601 time, got {raw!r}")
            return now
        age = (now - ts).total_seconds() / 60.0
        if age > STEP_MINUTES:
            reasons.append(
                f"timestamp: stale ({age:.0f} min old, more than one {STEP_MINUTES}-min step)"
            )
        elif age < -1.0:
            reasons.append(f"timestamp: {-age:.0f} min in the future")
        return ts

    def _value(self, obs: dict[str, Any], role: str, reasons: list[str]) -> float | None:
        if role not in obs:
            reasons.append(f"{role}: missing")
            return None
        raw = obs[role]
        try:
            v = float(raw)
        except (TypeError, ValueError):
            reasons.append(f"{role}: not a number ({raw!r})")
            return None
        if not math.isfinite(v):
            reasons.append(f"{role}: not finite ({raw!r})")
            return None
        si = float(to_si(np.array(v), self.units[role]))
        lo, hi = self.ranges[role]
        if not lo <= si <= hi:
            reasons.append(f"{role}: {v:g} {self.units[role]} outside the plausible range")
            return None
        return si

    def _read(self, obs: Any, now: dt.datetime) -> tuple[SiteObservation, list[str]]:
        reasons: list[str] = []
        if not isinstance(obs, dict):
            reasons.append(f"observation: expected a mapping of roles, got {type(obs).__name__}")
            obs = {}
        ts = self._timestamp(obs, now, reasons)
        values = {r: self._value(obs, r, reasons) for r in INPUT_ROLES}
        for r, v in values.items():
            if v is not None:
                self.last_good[r] = v
        mid = (self.comfort.occupied_low_c + self.comfort.occupied_high_c) / 2
        safe = {"zone_temp": mid, "outdoor_temp": mid, "solar": 0.0, "occupancy": 0.0}
        got: dict[str, float] = {}
        for r in INPUT_ROLES:  # a failed input: its last good value, else a safe one
            v = values[r]
            got[r] = v if v is not None else self.last_good.get(r, safe[r])
        site_obs = SiteObservation(
            local_time=ts.astimezone(self.tz),
            zone_temp_c=got["zone_temp"],
            outdoor_temp_c=got["outdoor_temp"],
            solar_w_m2=max(got["solar"], 0.0),
            occupancy=int(round(got["occupancy"])),
        )
        return site_obs, reasons

    # --- deciding ---------------------------------------------------------------------
    def _policy(self, o: SiteObservation, reasons: list[str]) -> np.ndarray | None:
        vec = agent_io.observation(
            o.zone_temp_c,
            o.outdoor_temp_c,
            o.solar_w_m2,
            o.occupancy,
            local_hour(o.local_time),
            self.prev,
            self.comfort,
        )
        try:
            a = np.asarray(self.session.run(None, {self.input_name: vec})[0], dtype=float).reshape(
                -1
            )
        except Exception as e:  # onnxruntime raises its own types; any failure means fall back
            reasons.append(
                f"policy: {type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}"
            )
            return None
        if a.shape != (agent_io.N_ACTIONS,) or not np.isfinite(a).all():
            reasons.append(f"policy: unusable output {a.tolist()}")
            return None
        return np.clip(a, -1.0, 1.0)

    def act(self, observation: Any, now: dt.datetime | None = None) -> dict[str, Any]:
        now = now or dt.datetime.now(dt.UTC)
        now = now if now.tzinfo else now.replace(tzinfo=self.tz)
        try:
            site_obs, reasons = self._read(observation, now)
            a = None if reasons else self._policy(site_obs, reasons)
            hour = local_hour(site_obs.local_time)
            temps = (site_obs.zone_temp_c, site_obs.outdoor_temp_c)
            occupied = occupied_array(np.array([hour]), self.comfort)
            if a is not None:
                wanted = agent_io.to_setpoints(a, self.limits, *temps, occupied)
                action = setpoints(a, hour, self.comfort, self.limits, *temps)
                self.prev, decided = a, "policy"
                raw = (float(wanted[0][0]), float(wanted[1][0]), float(wanted[2][0]))
            else:
                fb = self.fallback.act(site_obs)
                raw = (fb.supply_airflow_m3s, fb.outdoor_airflow_m3s, fb.supply_temp_c)
                fb_action = agent_io.from_setpoints([raw], self.limits, *temps, occupied)[0]
                action = setpoints(fb_action, hour, self.comfort, self.limits, *temps)
                self.prev = np.clip(fb_action, -1, 1)
                decided = "fallback"
            return self._result(action, raw, decided, reasons)
        except Exception as e:  # the last line of defence: a bounded, safe action, and why
            return self._result(
                self._safe_action(), None, "fallback", [f"internal error: {type(e).__name__}: {e}"]
            )

    def _safe_action(self) -> AhuAction:
        lim = self.limits
        return AhuAction(
            lim.supply_airflow_min_occupied_m3s,
            min(lim.min_outdoor_airflow_m3s, lim.supply_airflow_min_occupied_m3s),
            min(max(self.comfort.occupied_low_c, lim.supply_temp_min_c), lim.supply_temp_max_c),
        )

    def _result(
        self,
        action: AhuAction,
        raw: tuple[float, float, float] | None,
        decided: str,
        reasons: list[str],
    ) -> dict[str, Any]:
        out: dict[str, Any] = {
            "supply_airflow_m3s": action.supply_airflow_m3s,
            "outdoor_airflow_m3s": action.outdoor_airflow_m3s,
            "supply_temp_c": action.supply_temp_c,
        }
        for key, (role, _) in OUTPUTS.items():
            unit = self.units.get(role, OUTPUTS[key][1])
            out[role] = from_si(out[key], unit)
            out[f"{role}_unit"] = unit
        got = (action.supply_airflow_m3s, action.outdoor_airflow_m3s, action.supply_temp_c)
        out["clipped"] = raw is None or any(
            abs(a - b) > 1e-12 for a, b in zip(raw, got, strict=True)
        )
        out["decided_by"] = decided
        out["reasons"] = reasons
        return out


def load_controller(path: str | Path) -> DeployedController:
    """Load a bundle folder; its checksums are verified first (BundleError when they fail)."""
    import onnxruntime as ort

    folder = Path(path)
    verify(folder)
    try:
        spec = json.loads((folder / "bundle.json").read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise BundleError(f"{folder / 'bundle.json'}: {e}") from e
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = opts.inter_op_num_threads = 1  # one small MLP: threads cost more
    session = ort.InferenceSession(
        str(folder / spec["policy"]), opts, providers=["CPUExecutionProvider"]
    )
    return DeployedController(folder, spec, session)
