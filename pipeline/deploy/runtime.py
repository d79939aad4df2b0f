"""Run a controller bundle: `load_controller(path).act(observation, now=None) -> dict`.

What a site controller imports: numpy, onnxruntime and ThermoPilot's pure-Python controller
vocabulary (`hvac/`, the site-file units), never torch, stable-baselines3, Dagster or MLflow.

The shield, in order, on every call (`act` never raises):
1. the observation: every role present, a number, finite, inside the site's plausible range,
   and a timestamp no older than one step (and not from the future) -> otherwise the
   Guideline-36 fallback decides, and `reasons` says which input failed;
2. the policy (ONNX): an error or a non-finite output -> the fallback, with the reason; a
   residual policy (the bundle's `residual_scale` > 0) is added to the rules' action
   (`hvac/residual.py`; the bundle's `rules` settings, its teacher's, else the hand rules) as
   in training; then the comfort guard (`hvac/comfort_guard.py`, the bundle's
   `comfort_guard_k`): within that band of a comfort bound the same rules' conditioning when
   it is the stronger (`decided_by` "comfort_guard", with the reason);
3. whoever decided, the setpoints are clipped to Table 2 by local time, Q_out <= Q_sup and
   the minimum outdoor air while occupied; `clipped` says whether the clip changed anything.
The controller keeps its previous action (part of the policy's observation), as in training.
"""

from __future__ import annotations

import datetime as dt
import hashlib
import json
import math
import numbers
import re
import stat
from pathlib import Path
from typing import Any
from zoneinfo import ZoneInfo, ZoneInfoNotFoundError

import numpy as np
from pydantic import ValidationError

from pipeline.constants import STEP_MINUTES
from pipeline.hvac import agent_io
from pipeline.hvac.agent_io import setpoints
from pipeline.hvac.ahu import AhuAction, SiteObservation
from pipeline.hvac.baseline import BaselineSettings, Guideline36Baseline
from pipeline.hvac.comfort import local_hour, occupied_array
from pipeline.hvac.comfort_guard import guard
from pipeline.hvac.prior_policy import SETTING_RANGES, PriorSettings
from pipeline.hvac.residual import on_rules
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


MAX_FILE_BYTES = 64 << 20  # the largest file a bundle holds (policy.onnx is ~100 KB)
_SUMS_LINE = re.compile(r"^([0-9a-fA-F]{64}) [ *](.+)$")  # sha256sum's text and binary forms


def read_file(path: Path, limit: int = MAX_FILE_BYTES) -> bytes:
    """A bundle's file, read only if it is a regular file under `limit` bytes: a FIFO would
    hang the loader and a link to /dev/zero would fill its memory."""
    try:
        st = path.stat()
    except FileNotFoundError as e:
        raise BundleError(f"{path}: missing") from e
    except OSError as e:
        raise BundleError(f"{path}: cannot be read ({e.strerror})") from e
    if not stat.S_ISREG(st.st_mode):
        raise BundleError(f"{path}: not a regular file (a device, FIFO or socket?)")
    if st.st_size > limit:
        raise BundleError(f"{path}: {st.st_size} bytes, more than a bundle file may hold ({limit})")
    with path.open("rb") as f:
        data = f.read(limit + 1)
    if len(data) > limit:
        raise BundleError(f"{path}: grew past {limit} bytes while it was read")
    return data


def sha256(path: Path) -> str:
    return hashlib.sha256(read_file(path)).hexdigest()


def _checksums(folder: Path) -> dict[str, str]:
    """SHA256SUMS as sha256sum writes it (text `  ` or binary ` *` form, blank lines allowed):
    plain file names of this folder only."""
    sums = folder / CHECKSUMS
    if not sums.exists():
        raise BundleError(f"{folder}: no {CHECKSUMS}")
    try:
        text = read_file(sums).decode("utf-8")
    except UnicodeDecodeError as e:
        raise BundleError(f"{sums}: not UTF-8 text") from e
    listed: dict[str, str] = {}
    for i, line in enumerate(text.splitlines(), 1):
        if not line.strip():
            continue
        m = _SUMS_LINE.match(line.rstrip("\r"))
        if m is None:
            raise BundleError(
                f"{sums}, line {i}: expected '<sha256>  <file name>', got {line[:80]!r}"
            )
        digest, name = m.group(1).lower(), m.group(2)
        if name in ("", ".", "..") or "/" in name or "\\" in name:
            raise BundleError(f"{sums}, line {i}: {name!r} is not a file name of the bundle")
        listed[name] = digest
    if not listed:
        raise BundleError(f"{sums}: lists no file")
    return listed


def verify(folder: Path) -> None:
    """Every file listed in SHA256SUMS is there and unchanged (and nothing else is unlisted)."""
    listed = _checksums(folder)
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
        # a bundle of an earlier format carries no guard: 0 is off
        self.guard_band_k = float(spec.get("comfort_guard_k", 0.0))
        # nor a residual policy: 0 is the policy's own action
        self.residual_scale = float(spec.get("residual_scale", 0.0))
        # and the rules it is on: the hand rules unless the bundle names its teacher's settings
        self.rules = PriorSettings(**spec["rules"]) if "rules" in spec else None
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
        # a real number only: "74", true and "8_8" are not readings, whatever float() says
        if isinstance(raw, bool | np.bool_) or not isinstance(raw, numbers.Real):
            reasons.append(f"{role}: not a number ({raw!r})")
            return None
        v = float(raw)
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
    def _policy(self, o: SiteObservation, reasons: list[str]) -> tuple[np.ndarray, str] | None:
        """(the action, who decided it: "policy" or "comfort_guard"), or None to fall back."""
        hour = local_hour(o.local_time)
        vec = agent_io.observation(
            o.zone_temp_c,
            o.outdoor_temp_c,
            o.solar_w_m2,
            o.occupancy,
            hour,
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
        a = np.clip(a, -1.0, 1.0)
        if self.residual_scale > 0.0:
            a = on_rules(vec, a, self.comfort, self.limits, self.residual_scale, self.rules)[0]
        a, why = guard(
            a,
            vec,
            hour,
            o.zone_temp_c,
            o.outdoor_temp_c,
            self.comfort,
            self.limits,
            self.guard_band_k,
            self.rules,
        )
        if why is not None:
            reasons.append(f"comfort guard: {why}")
        return a, "policy" if why is None else "comfort_guard"

    def act(self, observation: Any, now: dt.datetime | None = None) -> dict[str, Any]:
        now = now or dt.datetime.now(dt.UTC)
        now = now if now.tzinfo else now.replace(tzinfo=self.tz)
        try:
            site_obs, reasons = self._read(observation, now)
            decision = None if reasons else self._policy(site_obs, reasons)
            hour = local_hour(site_obs.local_time)
            temps = (site_obs.zone_temp_c, site_obs.outdoor_temp_c)
            occupied = occupied_array(np.array([hour]), self.comfort)
            if decision is not None:
                a, decided = decision
                wanted = agent_io.to_setpoints(a, self.limits, *temps, occupied)
                action = setpoints(a, hour, self.comfort, self.limits, *temps)
                self.prev = a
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
    """Load a bundle folder: its checksums verified first, then every value of bundle.json
    and the ONNX model checked (BundleError, one line, when anything fails). SHA256SUMS is a
    checksum, not a signature, so what it vouches for is validated too."""
    import onnxruntime as ort

    folder = Path(path)
    if not folder.is_dir():
        raise BundleError(f"{folder}: not a bundle folder")
    verify(folder)
    spec = _spec(folder)
    policy = folder / spec["policy"]
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = opts.inter_op_num_threads = 1  # one small MLP: threads cost more
    opts.log_severity_level = 4  # its own errors come back as the one line below
    try:
        session = ort.InferenceSession(read_file(policy), opts, providers=["CPUExecutionProvider"])
    except Exception as e:  # onnxruntime raises its own types for a corrupt model
        first = (str(e).splitlines() or [type(e).__name__])[0][:200]
        raise BundleError(f"{policy}: not a loadable ONNX model ({first})") from e
    inputs, outputs = session.get_inputs(), session.get_outputs()
    if len(inputs) != 1 or inputs[0].shape[-1] != agent_io.N_OBS or not outputs:
        raise BundleError(
            f"{policy}: expected one input of {agent_io.N_OBS} observations, got "
            f"{[(i.name, i.shape) for i in inputs]}"
        )
    return DeployedController(folder, spec, session)


def _number_in(value: Any, lo: float, hi: float) -> bool:
    """A real number (not a bool, not text), finite, in [lo, hi]."""
    return (
        not isinstance(value, bool)
        and isinstance(value, int | float)
        and math.isfinite(value)
        and lo <= value <= hi
    )


def _rules_spec(rules: Any, where: Path) -> None:
    """bundle.json's `rules`: an object of the rules' settings, each a finite number in its
    range (`prior_policy.SETTING_RANGES`)."""
    if not isinstance(rules, dict):
        raise BundleError(f"{where}: rules: expected an object of settings, got {rules!r}")
    for key, value in rules.items():
        if key not in SETTING_RANGES:
            known = ", ".join(SETTING_RANGES)
            raise BundleError(f"{where}: rules.{key}: not a setting of the rules ({known})")
        lo, hi = SETTING_RANGES[key]
        if not _number_in(value, lo, hi):
            raise BundleError(
                f"{where}: rules.{key}: expected a number in [{lo:g}, {hi:g}], got {value!r}"
            )


def _spec(folder: Path) -> dict[str, Any]:
    """bundle.json, every key the runtime reads checked: bounds finite and ordered (the site
    file's own rules), a real time zone, known units, finite ordered plausible ranges."""
    where = folder / "bundle.json"
    try:
        spec = json.loads(read_file(where).decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise BundleError(f"{where}: not JSON ({e})") from e
    if not isinstance(spec, dict):
        raise BundleError(f"{where}: expected an object of keys, got {type(spec).__name__}")
    missing = [
        k
        for k in ("policy", "timezone", "comfort", "actuators", "units", "plausible_ranges")
        if k not in spec
    ]
    if missing:
        raise BundleError(f"{where}: missing key(s) {', '.join(missing)}")
    try:
        Comfort.model_validate(spec["comfort"], strict=True)
        Actuators.model_validate(spec["actuators"], strict=True)
    except ValidationError as e:
        err = e.errors()[0]
        key = ".".join(str(x) for x in err["loc"]) or "value"
        section = "comfort" if "comfort" in str(e.title).lower() else "actuators"
        raise BundleError(f"{where}: {section}.{key}: {err['msg']}") from e
    tz = spec["timezone"]
    try:
        if not isinstance(tz, str) or not tz:
            raise ValueError(tz)
        ZoneInfo(tz)
    except (ValueError, KeyError, OSError, ZoneInfoNotFoundError) as e:
        raise BundleError(f"{where}: timezone: {tz!r} is not an IANA time zone") from e
    for key, what in (("comfort_guard_k", "a number of K"), ("residual_scale", "a number")):
        value = spec.get(key, 0.0)
        if not _number_in(value, 0.0, 2.0):
            raise BundleError(f"{where}: {key}: expected {what} in [0, 2], got {value!r}")
    _rules_spec(spec.get("rules", {}), where)
    policy = spec["policy"]
    if not isinstance(policy, str) or "/" in policy or policy in ("", ".", ".."):
        raise BundleError(f"{where}: policy: {policy!r} is not a file name of the bundle")
    units, ranges = spec["units"], spec["plausible_ranges"]
    if not isinstance(units, dict) or not isinstance(ranges, dict):
        raise BundleError(f"{where}: units and plausible_ranges must be objects")
    for role in INPUT_ROLES:
        unit, rng = units.get(role), ranges.get(role)
        try:
            to_si(np.array(0.0), str(unit))
        except ValueError as e:
            raise BundleError(f"{where}: units.{role}: {e}") from e
        ok = (
            isinstance(rng, list)
            and len(rng) == 2
            and all(isinstance(v, int | float) and not isinstance(v, bool) for v in rng)
            and all(math.isfinite(v) for v in rng)
            and rng[0] < rng[1]
        )
        if not ok:
            raise BundleError(
                f"{where}: plausible_ranges.{role}: expected [low, high], finite, low < high, got {rng!r}"
            )
    for role, si_unit in OUTPUTS.values():
        try:
            to_si(np.array(0.0), str(units.get(role, si_unit)))
        except ValueError as e:
            raise BundleError(f"{where}: units.{role}: {e}") from e
    return spec
