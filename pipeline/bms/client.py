"""A small BACnet/IP client on bacpypes3: read many properties in one request, write a value
or NULL into a priority array, read a priority array back. Every call is bounded by a
timeout; a failure comes back as a value (`ReadFailure`), never a hang.

Addresses are IPv4 `host:port`. The application binds `host/32`, so nothing is broadcast:
the device is addressed directly (no Who-Is), as a supervisory controller configured with
its device's address does.
"""

from __future__ import annotations

import argparse
import asyncio
import datetime as dt
from dataclasses import dataclass
from typing import Any

BACNET_PORT = 47808
# the site-file unit -> BACnet's EngineeringUnits (what a device's `units` property says)
ENGINEERING_UNITS = {
    "degF": "degreesFahrenheit",
    "degC": "degreesCelsius",
    "K": "degreesKelvin",
    "cfm": "cubicFeetPerMinute",
    "m3/s": "cubicMetersPerSecond",
    "L/s": "litersPerSecond",
    "W": "watts",
    "kW": "kilowatts",
    "Btu/h": "btusPerHour",
    "W/m2": "wattsPerSquareMeter",
    "count": "noUnits",
}


class BacnetError(RuntimeError):
    """A request that failed: no answer in time, an error from the device, a bad reply."""


@dataclass(frozen=True)
class ReadFailure:
    """One property that could not be read, and why."""

    reason: str


def split_address(address: str, default_port: int = BACNET_PORT) -> tuple[str, int]:
    host, _, port = address.partition(":")
    return host, int(port) if port else default_port


def device_time(date: Any, time: Any) -> dt.datetime:
    """A naive local time from BACnet's local-date and local-time (year - 1900, ...)."""
    y, m, d, _dow = tuple(date)
    hh, mm, ss, hundredths = tuple(time)
    return dt.datetime(1900 + y, m, d, hh, mm, ss, min(hundredths, 99) * 10_000)


class BacnetClient:
    """One bacpypes3 application on `local_address`; use inside a running event loop."""

    def __init__(self, local_address: str, timeout_s: float, instance: int = 4_194_000) -> None:
        self.local_address, self.timeout_s, self.instance = local_address, timeout_s, instance
        self.app: Any = None
        # ReadPropertyMultiple until a device rejects it; then one ReadProperty per value
        self.multiple = True

    async def start(self) -> None:
        from bacpypes3.app import Application

        host, port = split_address(self.local_address)
        ns = argparse.Namespace(
            vendoridentifier=999,
            instance=self.instance,
            name="thermopilot-serve",
            address=f"{host}/32:{port}",
            network=0,
            foreign=None,
            bbmd=None,
            ttl=30,
        )
        self.app = Application.from_args(ns)

    def close(self) -> None:
        if self.app is not None:
            self.app.close()
            self.app = None

    async def _bounded(self, what: str, coro: Any) -> Any:
        try:
            return await asyncio.wait_for(coro, self.timeout_s)
        except TimeoutError as e:
            raise BacnetError(f"{what}: no answer in {self.timeout_s:g} s") from e
        except (asyncio.CancelledError, KeyboardInterrupt, SystemExit):
            raise
        except BaseException as e:  # noqa: BLE001 - a device's Error/Reject/Abort PDU is a
            # BaseException in bacpypes3 (ErrorRejectAbortNack); its own errors are Exceptions
            raise BacnetError(f"{what}: {type(e).__name__}: {e}") from e

    async def read_many(
        self, address: str, specs: list[tuple[str, str]]
    ) -> list[Any | ReadFailure]:
        """(object, property) pairs, each value or its failure: one ReadPropertyMultiple where
        the device allows it, else one ReadProperty each. A failure of the whole request (no
        answer, an error for the request) raises BacnetError."""
        from bacpypes3.apdu import ErrorType, RejectPDU
        from bacpypes3.pdu import Address

        if not self.multiple:
            return await self._read_each(address, specs)
        params: list[Any] = []
        for obj, prop in specs:
            params += [obj, [prop]]
        try:
            got = await self._bounded(
                f"read of {len(specs)} properties from {address}",
                self.app.read_property_multiple(Address(address), params),
            )
        except BacnetError as e:
            if not isinstance(e.__cause__, RejectPDU):
                raise
            self.multiple = False  # the device does not serve ReadPropertyMultiple
            return await self._read_each(address, specs)
        found: dict[tuple[str, str], Any] = {}
        for objid, propid, _index, value in got:
            key = (f"{objid[0]},{objid[1]}", str(propid))
            found[key] = (
                ReadFailure(f"{value.errorClass}: {value.errorCode}")
                if isinstance(value, ErrorType)
                else value
            )
        return [found.get(s, ReadFailure("not in the device's answer")) for s in specs]

    async def _read_each(
        self, address: str, specs: list[tuple[str, str]]
    ) -> list[Any | ReadFailure]:
        from bacpypes3.apdu import ErrorRejectAbortNack
        from bacpypes3.pdu import Address

        out: list[Any | ReadFailure] = []
        for obj, prop in specs:
            try:
                out.append(
                    await self._bounded(
                        f"read of {obj} {prop} from {address}",
                        self.app.read_property(Address(address), obj, prop),
                    )
                )
            except BacnetError as e:
                if not isinstance(e.__cause__, ErrorRejectAbortNack):
                    raise  # no answer: the whole read failed
                out.append(ReadFailure(str(e.__cause__)))
        return out

    async def write(self, address: str, obj: str, value: float | None, priority: int) -> None:
        """Write `value` (None: NULL, a relinquish) to the object's present-value at
        `priority`."""
        from bacpypes3.pdu import Address
        from bacpypes3.primitivedata import Null, Real

        data = Null(()) if value is None else Real(value)
        await self._bounded(
            f"write of {obj} at priority {priority} on {address}",
            self.app.write_property(
                Address(address), obj, "present-value", data, priority=priority
            ),
        )

    async def write_plain(self, address: str, obj: str, value: float) -> None:
        """Write the present-value of an object without a priority array (the heartbeat)."""
        from bacpypes3.pdu import Address
        from bacpypes3.primitivedata import Real

        await self._bounded(
            f"write of {obj} on {address}",
            self.app.write_property(Address(address), obj, "present-value", Real(value)),
        )

    async def priority_array(self, address: str, obj: str) -> list[float | None]:
        """The 16 slots of the object's priority array (None: NULL)."""
        from bacpypes3.pdu import Address

        got = await self._bounded(
            f"read of {obj}'s priority array on {address}",
            self.app.read_property(Address(address), obj, "priority-array"),
        )
        return [None if pv.null is not None else float(pv.real) for pv in got]
