"""The virtual BMS: the EnergyPlus virtual site as a BACnet/IP device on loopback, in
accelerated time (`thermopilot site serve-bacnet`).

It builds the objects the site file's `[bacnet]` table names: an analog input (or value) per
point read, a commandable analog value (or output) per command, with its priority array, a
heartbeat, and a device object whose local-date and local-time are the simulated clock.
Each 15-minute step:
1. the zone's readings at the step's start are published, and the clock moves on;
2. the BMS's own Guideline-36 sequence (with its economizer) writes its commands at
   priority 16, as a BMS programme does;
3. it waits one step of wall time (900 s / speed): a supervisory controller reads and writes;
4. its watchdog: when the heartbeat has not moved for `watchdog_steps` steps, the
   supervisory priorities are released, so a dead controller cannot hold the building;
5. each command's present-value (the highest priority written) drives the AHU, clipped to
   the equipment's limits as the real AHU's would be, and EnergyPlus steps.
Faults can be injected by step (`Fault`): silent (no answers), garbage (a point reads NaN),
range (a point reads out of range), flag (a point's reliability is no-sensor, so its
status-flags say fault, its value plausible) and slow (each answer delayed).
"""

from __future__ import annotations

import asyncio
import contextlib
import datetime as dt
import json
import signal
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from pipeline.bms.client import ENGINEERING_UNITS, split_address
from pipeline.constants import STEP_SECONDS
from pipeline.deploy.runtime import from_si
from pipeline.hvac.ahu import AhuAction, SiteObservation, clip_action
from pipeline.hvac.baseline import BaselineSettings, Guideline36Baseline
from pipeline.hvac.comfort import is_occupied, local_hour
from pipeline.site.config import BacnetSettings, SiteConfig
from pipeline.site.units import to_si
from pipeline.virtual_site.engine import ZoneEngine
from pipeline.virtual_site.gains import GainsConfig, OfficeGains
from pipeline.virtual_site.report import site_report
from pipeline.virtual_site.simulate import (
    TRUTH_COLUMNS,
    observe,
    step_times,
    truth_row,
    zone_inputs,
)
from pipeline.virtual_site.weather import resolve

FAULT_KINDS = ("silent", "garbage", "range", "flag", "slow")
OUT_OF_RANGE_SI = {"zone_temp": -40.0, "outdoor_temp": 80.0, "solar": 5000.0, "occupancy": 999}
BMS_PRIORITY = 16  # a BMS programme's own slot


class VirtualBmsError(ValueError):
    """Bad settings for the virtual BMS (one line, naming the option)."""


@dataclass(frozen=True)
class Fault:
    """`KIND:START:COUNT[:ARG]`: steps START .. START+COUNT-1 (0 = the first step).
    garbage, range and flag take the role (ARG), slow the delay of each answer in ms."""

    kind: str
    start: int
    count: int
    arg: str = ""

    @classmethod
    def parse(cls, text: str) -> Fault:
        parts = text.split(":")
        if len(parts) < 3 or parts[0] not in FAULT_KINDS:
            raise VirtualBmsError(
                f"--fault {text!r}: expected KIND:START:COUNT[:ARG], KIND one of "
                f"{', '.join(FAULT_KINDS)}"
            )
        try:
            start, count = int(parts[1]), int(parts[2])
        except ValueError as e:
            raise VirtualBmsError(f"--fault {text!r}: START and COUNT are whole numbers") from e
        if start < 0 or count < 1:
            raise VirtualBmsError(f"--fault {text!r}: START >= 0 and COUNT >= 1")
        arg = ":".join(parts[3:])
        if parts[0] in ("garbage", "range", "flag") and arg not in OUT_OF_RANGE_SI:
            raise VirtualBmsError(
                f"--fault {text!r}: name the point's role ({', '.join(OUT_OF_RANGE_SI)})"
            )
        if parts[0] == "slow":
            try:
                if not 0 < float(arg) <= 60_000:
                    raise ValueError(arg)
            except ValueError as e:
                raise VirtualBmsError(f"--fault {text!r}: the delay in ms, 0 < MS <= 60000") from e
        return cls(parts[0], start, count, arg)

    def active(self, step: int) -> bool:
        return self.start <= step < self.start + self.count


@dataclass
class VirtualBmsOptions:
    start: dt.date
    days: int
    speed: float = 900.0  # simulated seconds per wall second: 900 is one step a second
    weather: str = "dulles"
    regime_change: dt.date | None = None
    gains_seed: int = 0
    address: str | None = None  # default: the site's [bacnet] device_address
    watchdog_steps: int = 2
    wait_for_supervisor_s: float = 0.0  # hold step 0 until the heartbeat moves (or this long)
    read_multiple: bool = True  # False: ReadPropertyMultiple is rejected, as old devices do
    faults: list[Fault] = field(default_factory=list)

    @property
    def step_s(self) -> float:
        return STEP_SECONDS / self.speed


def _si(value: float, unit: str) -> float:
    return float(to_si(np.array(value), unit))


class _Device:
    """The bacpypes3 application and its objects (built inside the running event loop)."""

    def __init__(
        self, bacnet: BacnetSettings, address: str, on_write: Any, multiple: bool = True
    ) -> None:
        from bacpypes3.app import Application
        from bacpypes3.local.analog import (
            AnalogInputObject,
            AnalogOutputObject,
            AnalogValueObject,
            AnalogValueObjectCmd,
        )
        from bacpypes3.local.device import DeviceObject
        from bacpypes3.local.networkport import NetworkPortObject
        from bacpypes3.primitivedata import Date, Time

        sim = self

        class SimClockDevice(DeviceObject):  # type: ignore[misc]
            """local-date and local-time are the simulated clock."""

            @property  # type: ignore[misc]
            def localDate(self) -> Any:  # noqa: N802 - BACnet's property name
                t = sim.clock
                return Date((t.year - 1900, t.month, t.day, t.isoweekday()))

            @localDate.setter
            def localDate(self, value: Any) -> None:  # noqa: N802
                pass

            @property  # type: ignore[misc]
            def localTime(self) -> Any:  # noqa: N802
                t = sim.clock
                return Time((t.hour, t.minute, t.second, t.microsecond // 10_000))

            @localTime.setter
            def localTime(self, value: Any) -> None:  # noqa: N802
                pass

        class FaultyApplication(Application):  # type: ignore[misc]
            async def indication(self, apdu: Any) -> None:
                if sim.silent:
                    return  # a device that has gone quiet: no answer at all
                if sim.delay_s:
                    await asyncio.sleep(sim.delay_s)
                await super().indication(apdu)

            async def do_ReadPropertyMultipleRequest(self, apdu: Any) -> None:  # noqa: N802
                if not sim.multiple:  # an older device: the service is rejected
                    from bacpypes3.errors import UnrecognizedService

                    raise UnrecognizedService()
                await super().do_ReadPropertyMultipleRequest(apdu)

        def logged(base: type) -> type:
            class Logged(base):  # type: ignore[misc, valid-type]
                async def write_property(  # type: ignore[override]
                    self, attr: Any, value: Any, index: Any = None, priority: Any = None
                ) -> None:
                    await super().write_property(attr, value, index, priority)
                    on_write(self, attr, value, priority)

            return Logged

        self.clock = dt.datetime(2000, 1, 1)
        self.silent, self.delay_s = False, 0.0
        self.multiple = multiple
        host, port = split_address(address)
        instance = bacnet.device_instance
        device = SimClockDevice(
            objectIdentifier=("device", instance),
            objectName="thermopilot-virtual-bms",
            vendorIdentifier=999,
        )
        netport = NetworkPortObject(
            f"{host}/32:{port}",
            objectIdentifier=("network-port", 1),
            objectName="NetworkPort-1",
            networkNumber=0,
            networkNumberQuality="unknown",
        )
        self.app = FaultyApplication.from_object_list([device, netport])
        self.points: dict[str, Any] = {}
        self.commands: dict[str, Any] = {}
        kinds = {"analog-input": AnalogInputObject, "analog-value": AnalogValueObject}
        for role, p in bacnet.points.items():
            kind, inst = p.object.split(",")
            if kind not in kinds or p.property != "present-value":
                raise VirtualBmsError(
                    f"[bacnet] points.{role}: the virtual BMS offers analog-input or "
                    f"analog-value objects read at present-value, not {p.object} {p.property}"
                )
            obj = kinds[kind](
                objectIdentifier=(kind, int(inst)),
                objectName=role,
                presentValue=0.0,
                units=ENGINEERING_UNITS[p.unit],
            )
            self.app.add_object(obj)
            self.points[role] = obj
        cmd_kinds = {"analog-value": AnalogValueObjectCmd, "analog-output": AnalogOutputObject}
        for role, c in bacnet.commands.items():
            kind, inst = c.object.split(",")
            if kind not in cmd_kinds:
                raise VirtualBmsError(
                    f"[bacnet] commands.{role}: the virtual BMS offers commandable "
                    f"analog-value or analog-output objects, not {c.object}"
                )
            obj = logged(cmd_kinds[kind])(
                objectIdentifier=(kind, int(inst)),
                objectName=role,
                presentValue=0.0,
                relinquishDefault=0.0,
                units=ENGINEERING_UNITS[c.unit],
            )
            self.app.add_object(obj)
            self.commands[role] = obj
        kind, inst = bacnet.heartbeat.split(",")
        if kind != "analog-value":
            raise VirtualBmsError(
                f"[bacnet] heartbeat: the virtual BMS offers an analog-value, not {kind}"
            )
        self.heartbeat = logged(AnalogValueObject)(
            objectIdentifier=(kind, int(inst)),
            objectName="supervisor-heartbeat",
            presentValue=0.0,
            units="noUnits",
        )
        self.app.add_object(self.heartbeat)

    def close(self) -> None:
        self.app.close()


def slot_priority(obj: Any) -> int | None:
    """The priority whose value is in force (1 = highest), or None (the relinquish default)."""
    for i, pv in enumerate(obj.priorityArray):
        if pv.null is None:
            return i + 1
    return None


class VirtualBms:
    """One run of the virtual site as a BACnet device; `run()` returns its summary."""

    def __init__(self, site: SiteConfig, options: VirtualBmsOptions, on_ready: Any = None) -> None:
        if site.bacnet is None:
            raise VirtualBmsError(
                f"{site.source_path}: no [bacnet] table (the objects the device offers)"
            )
        if not 0 < options.speed <= 900_000:
            raise VirtualBmsError(f"--speed: expected 0 < X <= 900000, got {options.speed:g}")
        self.site, self.opt = site, options
        self.bacnet = site.bacnet
        self.address = options.address or self.bacnet.device_address
        self.supervisor_priorities = sorted({c.priority for c in self.bacnet.commands.values()})
        self.rows: list[dict[str, Any]] = []
        self.writes: list[dict[str, Any]] = []
        self.events: list[dict[str, Any]] = []
        self.step = 0
        self.on_ready = on_ready
        self.on_hour: Any = None  # on_hour(bms, row) after each simulated hour
        self._stop = asyncio.Event()
        self._heartbeat_seen = False

    # ---- what the device records ----
    def _on_write(self, obj: Any, attr: Any, value: Any, priority: Any) -> None:
        role = obj.objectName
        v = getattr(value, "real", value) if hasattr(value, "null") else value
        is_null = getattr(value, "null", None) is not None or type(value).__name__ == "Null"
        self.writes.append(
            {
                "step": self.step,
                "wall_s": round(time.monotonic() - self._t0, 4),
                "object": str(role),
                "priority": priority,
                "value": None if is_null else float(v),
            }
        )
        if str(role) == "supervisor-heartbeat":
            self._heartbeat_seen = True

    def _event(self, what: str, **info: Any) -> None:
        self.events.append({"step": self.step, "wall_s": round(time.monotonic() - self._t0, 3)})
        self.events[-1].update(what=what, **info)

    # ---- the run ----
    def stop(self) -> None:
        self._stop.set()

    async def run(self) -> dict[str, Any]:
        self._t0 = time.monotonic()
        opt, site = self.opt, self.site
        w = resolve(opt.weather)
        gains = OfficeGains(GainsConfig(regime_change=opt.regime_change), seed=opt.gains_seed)
        g36 = Guideline36Baseline(
            BaselineSettings(comfort=site.comfort, limits=site.actuators, economizer=True)
        )
        device = _Device(self.bacnet, self.address, self._on_write, opt.read_multiple)
        try:
            with ZoneEngine(w, opt.start, opt.days) as engine:
                utc, local = step_times(opt.start, engine.n_steps, w)
                readings = engine.reset()
                if self.on_ready is not None:
                    self.on_ready(self, engine.n_steps)
                beat, still = float(device.heartbeat.presentValue), 0
                next_at = time.monotonic()
                for k in range(engine.n_steps):
                    if self._stop.is_set():
                        break
                    self.step = k
                    now = local[k].to_pydatetime()
                    g = gains.at(now)
                    obs = observe(readings, now, g.people)
                    self._publish(device, obs, k)
                    device.clock = now.replace(tzinfo=None)
                    own = g36.act(obs)
                    self._bms_write(device, own)
                    if k == 0 and opt.wait_for_supervisor_s > 0:
                        await self._wait_for_supervisor(opt.wait_for_supervisor_s)
                        next_at = time.monotonic()
                    next_at += opt.step_s
                    await self._sleep_until(next_at)
                    # the watchdog: a heartbeat that has stopped moving releases the supervisor
                    now_beat = float(device.heartbeat.presentValue)
                    still = 0 if now_beat != beat else still + 1
                    beat = now_beat
                    if still >= opt.watchdog_steps and self._release(device):
                        self._event("watchdog released the supervisory priorities", still=still)
                    rows = self._resolve(device)
                    action = clip_action(  # the AHU's own limits, as run_closed_loop's
                        AhuAction(
                            rows["supply_airflow"], rows["outdoor_airflow"], rows["supply_temp"]
                        ),
                        site.actuators,
                        is_occupied(local_hour(now), site.comfort),
                    )
                    after = engine.step(zone_inputs(action, g))
                    self.rows.append(
                        truth_row(utc[k], obs, g, action, after, site.comfort)
                        | {f"{r}_priority": rows[f"{r}_priority"] for r in self.bacnet.commands}
                        | {"silent": device.silent, "wall_s": round(time.monotonic() - self._t0, 4)}
                    )
                    readings = after
                    if self.on_hour is not None and (k + 1) % 4 == 0:
                        self.on_hour(self, self.rows[-1])
        finally:
            device.close()
        return self.summary()

    def _publish(self, device: _Device, obs: SiteObservation, k: int) -> None:
        si = {
            "zone_temp": obs.zone_temp_c,
            "outdoor_temp": obs.outdoor_temp_c,
            "solar": obs.solar_w_m2,
            "occupancy": float(obs.occupancy),
        }
        device.silent = any(f.kind == "silent" and f.active(k) for f in self.opt.faults)
        slow = [f for f in self.opt.faults if f.kind == "slow" and f.active(k)]
        device.delay_s = float(slow[0].arg) / 1000.0 if slow else 0.0
        for role, obj in device.points.items():
            value = si[role]
            if any(f.kind == "range" and f.arg == role and f.active(k) for f in self.opt.faults):
                value = OUT_OF_RANGE_SI[role]
            unit = self.bacnet.points[role].unit
            shown = from_si(value, unit)
            if any(f.kind == "garbage" and f.arg == role and f.active(k) for f in self.opt.faults):
                shown = float("nan")
            obj.presentValue = shown
            fault = any(f.kind == "flag" and f.arg == role and f.active(k) for f in self.opt.faults)
            # the BMS knows its sensor failed: its reliability, and so its fault flag
            obj.reliability = "noSensor" if fault else "noFaultDetected"
        for f in self.opt.faults:
            if f.start == k:
                self._event(f"fault {f.kind} begins", count=f.count, arg=f.arg)

    def _bms_write(self, device: _Device, own: AhuAction) -> None:
        from bacpypes3.basetypes import PriorityValue
        from bacpypes3.primitivedata import Real

        si = {
            "supply_airflow": own.supply_airflow_m3s,
            "outdoor_airflow": own.outdoor_airflow_m3s,
            "supply_temp": own.supply_temp_c,
        }
        for role, obj in device.commands.items():
            value = from_si(si[role], self.bacnet.commands[role].unit)
            obj.priorityArray[BMS_PRIORITY - 1] = PriorityValue(Real(value))

    def _release(self, device: _Device) -> bool:
        from bacpypes3.basetypes import PriorityValue
        from bacpypes3.primitivedata import Null

        released = False
        for obj in device.commands.values():
            for p in self.supervisor_priorities:
                if obj.priorityArray[p - 1].null is None:
                    obj.priorityArray[p - 1] = PriorityValue(Null(()))
                    released = True
        return released

    def _resolve(self, device: _Device) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for role, obj in device.commands.items():
            out[role] = _si(float(obj.presentValue), self.bacnet.commands[role].unit)
            out[f"{role}_priority"] = slot_priority(obj)
        return out

    async def _sleep_until(self, t: float) -> None:
        delay = t - time.monotonic()
        if delay > 0:
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self._stop.wait(), delay)

    async def _wait_for_supervisor(self, limit_s: float) -> None:
        end = time.monotonic() + limit_s
        while not self._heartbeat_seen and time.monotonic() < end and not self._stop.is_set():
            await asyncio.sleep(0.01)
        self._event(
            "supervisor heartbeat seen" if self._heartbeat_seen else "no supervisor came",
            waited_s=round(limit_s - max(end - time.monotonic(), 0.0), 2),
        )

    # ---- what it reports ----
    def truth(self) -> pd.DataFrame:
        extra = [f"{r}_priority" for r in self.bacnet.commands] + ["silent", "wall_s"]
        return pd.DataFrame(self.rows, columns=[*TRUTH_COLUMNS, *extra])

    def summary(self) -> dict[str, Any]:
        truth = self.truth()
        kpis = site_report(truth, tariff=self.site.tariff) if len(truth) else {}
        sup = {
            r: int(
                truth[f"{r}_priority"].isin(self.supervisor_priorities).sum() if len(truth) else 0
            )
            for r in self.bacnet.commands
        }
        return {
            "site": self.site.site.name,
            "address": self.address,
            "steps": len(truth),
            "speed": self.opt.speed,
            "start": self.opt.start.isoformat(),
            "supervised_steps": sup,
            "supervisor_writes": sum(
                1 for w in self.writes if w["object"] != "supervisor-heartbeat"
            ),
            "events": self.events,
            "kpis": {k: v for k, v in kpis.items() if k != "months"},
        }

    def save(self, out: Path) -> None:
        out.mkdir(parents=True, exist_ok=True)
        truth = self.truth()
        truth.drop(columns=["local_time"]).to_parquet(out / "truth.parquet", index=False)
        pd.DataFrame(
            self.writes, columns=["step", "wall_s", "object", "priority", "value"]
        ).to_parquet(out / "writes.parquet", index=False)
        (out / "summary.json").write_text(json.dumps(self.summary(), indent=2, default=str) + "\n")


def serve_virtual_bms(
    site: SiteConfig,
    options: VirtualBmsOptions,
    out: Path | None,
    on_ready: Any = None,
    on_hour: Any = None,
) -> dict[str, Any]:
    """Run the device until its last step (or SIGTERM / Ctrl-C); save what it saw in `out`.
    `on_ready(bms, n_steps)` is called once the device answers and EnergyPlus has warmed up."""
    from pipeline.services.ports import require_free_udp

    bms = VirtualBms(site, options, on_ready)
    bms.on_hour = on_hour
    host, port = split_address(bms.address)
    require_free_udp(port, "the virtual BMS", "--address or [bacnet] device_address", host)

    async def main() -> dict[str, Any]:
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGTERM, signal.SIGINT):
            loop.add_signal_handler(sig, bms.stop)
        return await bms.run()

    try:
        summary = asyncio.run(main())
    finally:
        if out is not None:
            bms.save(out)
    return summary
