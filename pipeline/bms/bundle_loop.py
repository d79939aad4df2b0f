"""A bundle as an in-process `Controller` of the virtual site: the peer that the loop over
BACnet is compared with. The observation it passes is the one `serve` builds from the
device (the bundle's units, the step's local time as timestamp and as now), so the two loops
differ only by the wire: BACnet's REAL values (float32), priorities, timing.

With `wire_precision`, readings and commands are rounded to float32 as BACnet carries them:
the loops then differ by the network alone (a policy near a threshold, the comfort guard's
band, can turn a float32 rounding into a different decision, and the zone's path from there
on)."""

from __future__ import annotations

from typing import Any

import numpy as np

from pipeline.deploy.runtime import from_si
from pipeline.hvac.ahu import AhuAction, SiteObservation
from pipeline.site.units import ROLE_QUANTITY, to_si


class BundleController:
    """`act(SiteObservation) -> AhuAction` through a loaded bundle (`load_controller`)."""

    def __init__(self, controller: Any, wire_precision: bool = False) -> None:
        self.controller = controller
        self.wire_precision = wire_precision
        self.decided: list[str] = []

    def _wire(self, value: float) -> float:
        return float(np.float32(value)) if self.wire_precision else value

    def act(self, obs: SiteObservation) -> AhuAction:
        si = {
            "zone_temp": obs.zone_temp_c,
            "outdoor_temp": obs.outdoor_temp_c,
            "solar": obs.solar_w_m2,
            "occupancy": float(obs.occupancy),
        }
        units = self.controller.units
        payload: dict[str, Any] = {
            role: self._wire(from_si(v, units[role]))
            for role, v in si.items()
            if role in ROLE_QUANTITY
        }
        now = obs.local_time.replace(tzinfo=None)
        payload["timestamp"] = now.isoformat()
        out = self.controller.act(payload, now=now)
        self.decided.append(str(out["decided_by"]))
        # a command crosses the wire in its own unit: round it there, then back to SI
        back = []
        for key, role in (
            ("supply_airflow_m3s", "supply_airflow"),
            ("outdoor_airflow_m3s", "outdoor_airflow"),
            ("supply_temp_c", "supply_temp"),
        ):
            unit = out[f"{role}_unit"]
            shown = self._wire(from_si(float(out[key]), unit))
            back.append(float(to_si(np.array(shown), unit)) if self.wire_precision else out[key])
        return AhuAction(float(back[0]), float(back[1]), float(back[2]))
