"""`thermopilot serve`: a controller bundle supervising a BMS over BACnet/IP.

Each poll reads, in one ReadPropertyMultiple, the device's clock (local-date, local-time),
every point the bundle reads and every command's present-value. When the device's clock has
entered a new 15-minute step, that step is decided: the readings (in the bundle's units,
stamped with the device's time) go to the bundle's `act`, and its three commands are written
at their priorities, with the heartbeat, all at once. The step's latency is the read, the
decision and the writes.

The rules (every one logged, with its reason):
- relinquish (write NULL at our own priority, so the BMS's sequence takes over): on shutdown
  (SIGTERM, Ctrl-C, the last of --steps), after `failed_reads` failed polls in a row, when
  the shield has fallen back for `fallback_minutes`, and when the bundle cannot load;
- never write a command outside the bundle's bounds; with dry_run, write nothing at all;
- one decision per step: a restart inside a step that the log shows decided and written
  (or being written: the intent is logged before the writes, for a crash between them)
  waits for the next one, so no write is made twice;
- one supervisor per device: a second serve on the same device is refused (a lock file).
"""

from __future__ import annotations

import asyncio
import contextlib
import datetime as dt
import fcntl
import math
import os
import time
import uuid
from collections import Counter
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from pipeline.bms.client import (
    ENGINEERING_UNITS,
    BacnetClient,
    BacnetError,
    ReadFailure,
    device_time,
    split_address,
)
from pipeline.bms.decision_log import DecisionLog
from pipeline.constants import STEP_MINUTES
from pipeline.deploy.runtime import from_si
from pipeline.site.config import BacnetSettings, SiteConfig
from pipeline.site.units import to_si

COMMAND_KEYS = {  # command role -> the bundle's SI output key
    "supply_airflow": "supply_airflow_m3s",
    "outdoor_airflow": "outdoor_airflow_m3s",
    "supply_temp": "supply_temp_c",
}
READ_KEYS = {  # read role -> the log's SI column
    "zone_temp": "zone_temp_c",
    "outdoor_temp": "outdoor_temp_c",
    "solar": "solar_w_m2",
    "occupancy": "occupancy",
}


class ServeError(ValueError):
    """Something the operator must fix before serving (one line): a second serve on the same
    device, a point whose unit the device contradicts, a site without [bacnet]."""


def _si(value: float, unit: str) -> float:
    return float(to_si(np.array(value), unit))


STEP = dt.timedelta(minutes=STEP_MINUTES)


def slot_of(t: dt.datetime) -> dt.datetime:
    """The start of the 15-minute step `t` falls in."""
    return t.replace(minute=t.minute - t.minute % STEP_MINUTES, second=0, microsecond=0)


def number(value: Any) -> float | ReadFailure:
    """A reading as a float, or why it is none (a device may answer a string or a null)."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        return ReadFailure(f"not a number ({type(value).__name__}: {str(value)[:40]})")
    return float(value)


def flagged(status_flags: Any) -> str:
    """The status flags that make a reading untrustworthy ("fault", "out-of-service"), or ""
    (also when the device does not publish them)."""
    try:
        bits = list(status_flags)
    except TypeError:
        return ""
    names = [n for n, i in (("fault", 1), ("out-of-service", 3)) if len(bits) > i and bits[i]]
    return " and ".join(names)


def bacnet_of(site: SiteConfig) -> BacnetSettings:
    if site.bacnet is None:
        raise ServeError(
            f"{site.source_path}: no [bacnet] table: name the device, its points and its "
            "commands (docs/serve.md)"
        )
    return site.bacnet


class DeviceLock:
    """One serve per device on this machine: an flock on a file named after the device."""

    def __init__(self, folder: Path, bacnet: BacnetSettings) -> None:
        host, port = split_address(bacnet.device_address)
        folder.mkdir(parents=True, exist_ok=True)
        self.path = folder / f".device-{host}-{port}-{bacnet.device_instance}.lock"
        self.what = f"device {bacnet.device_instance} at {host}:{port}"
        self.fd: int | None = None

    def __enter__(self) -> DeviceLock:
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 64, 0).decode(errors="replace").strip() or "?"
            os.close(fd)
            raise ServeError(
                f"another thermopilot serve (pid {holder}) supervises {self.what} "
                f"(lock {self.path}); stop it first"
            ) from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        self.fd = fd
        return self

    def __exit__(self, *exc: object) -> None:
        if self.fd is not None:
            os.close(self.fd)
            self.fd = None


@dataclass
class ServeOptions:
    steps: int | None = None  # decided steps before a clean stop; None: until stopped
    dry_run: bool = False
    export_every: int = 96  # steps between trend exports into the landing folder (a day)
    landing: Path | None = None  # None: no export
    out: TextIO | None = None  # one line per step (None: quiet)


class Supervisor:
    """The serve loop for one device; `run(stop)` returns its summary."""

    def __init__(
        self,
        site: SiteConfig,
        controller: Any,
        client: BacnetClient,
        log: DecisionLog,
        options: ServeOptions,
    ) -> None:
        self.site, self.bacnet = site, bacnet_of(site)
        self.controller, self.client, self.log, self.opt = controller, client, log, options
        self.address = "{}:{}".format(*split_address(self.bacnet.device_address))
        self.run_id = uuid.uuid4().hex[:12]
        self.specs = [
            (f"device,{self.bacnet.device_instance}", "local-date"),
            (f"device,{self.bacnet.device_instance}", "local-time"),
        ]
        self.specs += [(p.object, p.property) for p in self.bacnet.points.values()]
        self.specs += [(c.object, "present-value") for c in self.bacnet.commands.values()]
        # a point the device itself flags (fault, out of service) is not a reading
        self.specs += [(p.object, "status-flags") for p in self.bacnet.points.values()]
        self.failures = 0
        self.relinquished = False  # every command released, the BMS's sequence in charge
        self.commanding = False  # a command of ours may be in a priority array
        self.fallback_since: dt.datetime | None = None
        self.units_checked = False
        self.steps = 0
        self.step_ms: list[float] = []
        self.decided: Counter[str] = Counter()
        self.events: Counter[str] = Counter()
        self.last_slot: dt.datetime | None = None
        self.heartbeat = 0.0
        last = log.last_written_step()
        if last is not None:
            self.last_slot, self.heartbeat = slot_of(last[0]), last[1]
        self.last_device_time: dt.datetime | None = None
        self.stopped: str | None = None  # why the loop ended (None while it runs)

    # ---- logging ----
    def _record(self, event: str, **row: Any) -> None:
        self.events[event] += 1
        self.log.append(
            {"run_id": self.run_id, "wall_utc": dt.datetime.now(dt.UTC), "event": event, **row}
        )

    def _say(self, text: str) -> None:
        if self.opt.out is not None:
            print(text, file=self.opt.out, flush=True)

    def status(self) -> dict[str, Any]:
        total = sum(self.decided.values())
        return {
            "site": self.site.site.name,
            "device": f"{self.bacnet.device_instance} at {self.address}",
            "run_id": self.run_id,
            "pid": os.getpid(),
            "dry_run": self.opt.dry_run,
            "steps": self.steps,
            "decided_by": dict(self.decided),
            "policy_share": round(self.decided["policy"] / total, 4) if total else None,
            "relinquished": self.relinquished,
            "heartbeat": self.heartbeat,
            "last_device_time": self.last_device_time,
            "last_step_wall_utc": dt.datetime.now(dt.UTC),
            "events": dict(self.events),
            "stopped": self.stopped,
        }

    # ---- the wire ----
    async def _write_all(self, values: Mapping[str, float | None]) -> list[dict[str, Any]]:
        """Write each command (None: NULL) at its priority, and the heartbeat, concurrently."""
        jobs, what = [], []
        for role, value in values.items():
            c = self.bacnet.commands[role]
            v = None if value is None else from_si(value, c.unit)
            jobs.append(self.client.write(self.address, c.object, v, c.priority))
            what.append({"object": c.object, "priority": c.priority, "value": v})
        if all(v is not None for v in values.values()):
            self.heartbeat = (self.heartbeat + 1) % 1_000_000
            jobs.append(
                self.client.write_plain(self.address, self.bacnet.heartbeat, self.heartbeat)
            )
            what.append(
                {"object": self.bacnet.heartbeat, "priority": None, "value": self.heartbeat}
            )
        results = await asyncio.gather(*jobs, return_exceptions=True)
        for w, r in zip(what, results, strict=True):
            w["ok"] = not isinstance(r, BaseException)
            if isinstance(r, BaseException):
                w["error"] = str(r)
        return what

    async def relinquish(self, why: str) -> bool:
        """NULL at our priority on every command (not in a dry run). True when all took."""
        if self.opt.dry_run:
            self._record("relinquish", reasons=[why, "dry run: nothing written"])
            return True
        writes = await self._write_all(dict.fromkeys(self.bacnet.commands))
        ok = all(w["ok"] for w in writes)
        self._record("relinquish", reasons=[why], writes=writes, wrote=ok)
        self.relinquished, self.commanding = True, self.commanding and not ok
        self._say(f"relinquished every command ({why}){'' if ok else ': a write failed'}")
        return ok

    async def _check_units(self) -> None:
        """The device's own `units` of every mapped object must be the site file's."""
        roles = [("points", r, p.object, p.unit) for r, p in self.bacnet.points.items()]
        roles += [("commands", r, c.object, c.unit) for r, c in self.bacnet.commands.items()]
        got = await self.client.read_many(self.address, [(o, "units") for _, _, o, _ in roles])
        for (table, role, obj, unit), value in zip(roles, got, strict=True):
            if isinstance(value, ReadFailure):
                continue  # a device that does not publish units cannot be checked
            want = ENGINEERING_UNITS[unit]
            if getattr(value, "attr", str(value)) != want:
                raise ServeError(
                    f"{self.site.source_path}: [bacnet] {table}.{role}.unit is {unit!r}, but "
                    f"{obj} on the device reports {value} (expected {want})"
                )
        self.units_checked = True

    # ---- the loop ----
    async def run(self, stop: asyncio.Event) -> dict[str, Any]:
        reason = "stopped by SIGTERM or Ctrl-C"
        try:
            while not stop.is_set():
                if self.opt.steps is not None and self.steps >= self.opt.steps:
                    reason = f"{self.steps} step(s) done"
                    break
                started = time.perf_counter()
                try:
                    if not self.units_checked:
                        await self._check_units()
                    values = await self.client.read_many(self.address, self.specs)
                except BacnetError as e:
                    await self._failed(str(e))
                    await self._sleep(stop)
                    continue
                if isinstance(values[0], ReadFailure) or isinstance(values[1], ReadFailure):
                    await self._failed(f"the device's clock: {values[0]} {values[1]}")
                    await self._sleep(stop)
                    continue
                now = device_time(values[0], values[1])
                self.last_device_time = now
                if self.failures:
                    self._record("resume", device_time=now, reasons=[f"{self.failures} failed"])
                    self._say(f"{now:%Y-%m-%d %H:%M} the device answers again")
                    self.failures = 0
                slot = slot_of(now)
                if self.last_slot is not None and slot < self.last_slot - STEP:
                    # the device's clock went back (daylight saving ends, or it was set): the
                    # step is new, or the commands in force would be held until it catches up
                    self._record(
                        "clock_back",
                        device_time=now,
                        reasons=[f"the device's clock went back from {self.last_slot}"],
                    )
                    self.last_slot = None
                if self.last_slot is not None and slot <= self.last_slot:
                    if self.steps == 0 and not self.events["skip"]:
                        self._record(
                            "skip",
                            device_time=now,
                            reasons=["this step was decided and written before the restart"],
                        )
                    await self._sleep(stop)
                    continue
                await self._step(now, values[2:], started)
        finally:
            if not self.opt.dry_run and (self.commanding or not self.relinquished):
                await self.relinquish(f"shutdown: {reason}")
            self._record("stop", reasons=[reason])
            self.stopped = reason
            self._export()
            self.log.write_status(self.status())
        return self.summary(reason)

    async def _sleep(self, stop: asyncio.Event) -> None:
        with contextlib.suppress(TimeoutError):
            await asyncio.wait_for(stop.wait(), self.bacnet.poll_s)

    async def _failed(self, why: str) -> None:
        self.failures += 1
        self._record("read_failed", reasons=[why, f"{self.failures} in a row"])
        if self.failures == 1 or self.failures % 100 == 0:  # a wrong address is seen at once
            self._say(f"read failed ({self.failures} in a row): {why}")
        if self.failures == self.bacnet.failed_reads and not self.relinquished:
            await self.relinquish(f"{self.failures} failed reads in a row: {why}")

    async def _step(self, now: dt.datetime, values: list[Any], started: float) -> None:
        n_points = len(self.bacnet.points)
        readings: dict[str, Any] = {}
        obs: dict[str, Any] = {"timestamp": now.isoformat()}
        notes: list[str] = []
        si_read: dict[str, float | None] = {}
        n_commands = len(self.bacnet.commands)
        flags = values[n_points + n_commands :]
        for (role, p), v, f in zip(
            self.bacnet.points.items(), values[:n_points], flags, strict=True
        ):
            v = number(v) if not isinstance(v, ReadFailure) else v
            if not isinstance(v, ReadFailure) and flagged(f):
                v = ReadFailure(f"the device flags it {flagged(f)}")
            if isinstance(v, ReadFailure):
                readings[role] = {"status": "failed", "reason": v.reason}
                notes.append(f"{role}: {v.reason}")
                si_read[role] = None
                continue
            si = _si(v, p.unit)
            si_read[role] = si if math.isfinite(si) else None
            want = self.controller.units.get(role, p.unit)
            obs[role] = from_si(si, want) if math.isfinite(si) else v
            readings[role] = {"value": v, "unit": p.unit, "status": "ok", "age_ms": 0.0}
        in_force = {
            COMMAND_KEYS[r]: _si(v, self.bacnet.commands[r].unit)
            for r, v in zip(
                self.bacnet.commands, values[n_points : n_points + n_commands], strict=True
            )
            if isinstance(v, int | float) and not isinstance(v, bool)
        }
        age = (time.perf_counter() - started) * 1000
        for r in readings.values():
            if r["status"] == "ok":
                r["age_ms"] = round(age, 2)
        out = self.controller.act(obs, now=now)
        decided = str(out["decided_by"])
        reasons = notes + list(out["reasons"])
        commands = {role: float(out[key]) for role, key in COMMAND_KEYS.items()}
        write: str | None = None  # why nothing is written this step, or None
        if decided == "fallback":
            self.fallback_since = self.fallback_since or slot_of(now)
            minutes = (slot_of(now) - self.fallback_since).total_seconds() / 60 + STEP_MINUTES
            if minutes > self.bacnet.fallback_minutes:
                write = f"the shield has fallen back for {minutes:.0f} min"
        else:
            self.fallback_since = None
        outside = self._outside_bounds(commands)
        if outside:
            write = f"outside the bundle's bounds: {outside}"
        writes: list[dict[str, Any]] = []
        if self.opt.dry_run:
            reasons.append("dry run: nothing written")
        elif write is not None:
            reasons.append(f"relinquished: {write}")
            if not self.relinquished:
                await self.relinquish(write)
        else:
            # logged first: after a crash here, a restart must not write this step again
            self._record("writing", device_time=now, heartbeat=(self.heartbeat + 1) % 1_000_000)
            writes = await self._write_all(commands)
            self.commanding, self.relinquished = True, False
            if all(w["ok"] for w in writes):
                in_force.update({COMMAND_KEYS[r]: v for r, v in commands.items()})
        step_ms = (time.perf_counter() - started) * 1000
        wrote = bool(writes) and all(w["ok"] for w in writes)
        self.step_ms.append(step_ms)
        self.decided[decided] += 1
        self.steps += 1
        self.last_slot = slot_of(now)
        self._record(
            "step",
            device_time=now,
            readings=readings,
            in_force=in_force,
            decided_by=decided,
            reasons=reasons,
            writes=writes,
            wrote=wrote,
            heartbeat=self.heartbeat,
            step_ms=round(step_ms, 3),
            **{READ_KEYS[r]: v for r, v in si_read.items()},
            **{COMMAND_KEYS[r]: v for r, v in commands.items()},
        )
        self.log.write_status(self.status())
        tag = "dry run" if self.opt.dry_run else ("written" if wrote else "not written")
        self._say(
            f"{now:%Y-%m-%d %H:%M} {decided:<13} supply {out['supply_airflow']:7.1f} "
            f"{out['supply_airflow_unit']}, outdoor {out['outdoor_airflow']:6.1f}, "
            f"{out['supply_temp']:5.1f} {out['supply_temp_unit']}  {step_ms:5.1f} ms  {tag}"
            + (f"  ({'; '.join(reasons)})" if reasons else "")
        )
        if self.opt.landing is not None and self.steps % self.opt.export_every == 0:
            self._export()

    def _outside_bounds(self, c: dict[str, float]) -> str:
        lim = self.controller.limits
        bad = []
        if not 0.0 <= c["supply_airflow"] <= lim.supply_airflow_max_m3s + 1e-9:
            bad.append(f"supply airflow {c['supply_airflow']:g} m3/s")
        if not 0.0 <= c["outdoor_airflow"] <= c["supply_airflow"] + 1e-9:
            bad.append(f"outdoor airflow {c['outdoor_airflow']:g} m3/s")
        if not lim.supply_temp_min_c - 1e-9 <= c["supply_temp"] <= lim.supply_temp_max_c + 1e-9:
            bad.append(f"supply temperature {c['supply_temp']:g} degC")
        return ", ".join(bad)

    def _export(self) -> None:
        if self.opt.landing is None:
            return
        made = self.log.export_trends(self.site, self.opt.landing)
        if made is not None:
            self._say(f"decision log exported as trends: {made[0]} ({made[1]} rows)")

    def summary(self, reason: str) -> dict[str, Any]:
        ms = np.array(self.step_ms)
        pct = (lambda q: round(float(np.percentile(ms, q)), 3)) if len(ms) else (lambda q: None)
        return {
            **self.status(),
            "stopped": reason,
            "step_p50_ms": pct(50),
            "step_p99_ms": pct(99),
            "step_max_ms": round(float(ms.max()), 3) if len(ms) else None,
            "log": str(self.log.path),
        }


def serve_bundle(
    bundle: Path, site: SiteConfig, log_path: Path, options: ServeOptions, lock_dir: Path
) -> dict[str, Any]:
    """Lock the device, load the bundle (relinquishing if it cannot load), and run the loop
    until --steps, SIGTERM or Ctrl-C. Returns the summary."""
    with DeviceLock(lock_dir, bacnet_of(site)):
        log = DecisionLog(log_path)
        try:
            return asyncio.run(_serve(bundle, site, log, options))
        finally:
            log.close()


def _local_address(bacnet: BacnetSettings) -> str:
    from pipeline.services.ports import free_udp_port, require_free_udp

    host, port = split_address(bacnet.local_address, 0)
    if port == 0:
        return f"{host}:{free_udp_port(host)}"
    require_free_udp(port, "thermopilot serve", "[bacnet] local_address", host)
    return f"{host}:{port}"


async def _serve(
    bundle: Path, site: SiteConfig, log: DecisionLog, options: ServeOptions
) -> dict[str, Any]:
    import signal

    from pipeline.deploy.runtime import BundleError, load_controller

    bacnet = bacnet_of(site)
    client = BacnetClient(_local_address(bacnet), bacnet.timeout_s)
    await client.start()
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGTERM, signal.SIGINT):
        loop.add_signal_handler(sig, stop.set)
    try:
        try:
            controller = load_controller(bundle)
        except BundleError as e:
            # a bundle that cannot load must not leave an earlier run's commands in force
            sup = Supervisor(site, None, client, log, options)
            if not options.dry_run:
                await sup.relinquish(f"the bundle cannot load: {e}")
            sup._record("stop", reasons=[f"the bundle cannot load: {e}"])
            raise
        return await Supervisor(site, controller, client, log, options).run(stop)
    finally:
        client.close()
