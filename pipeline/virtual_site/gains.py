"""Internal gains of the virtual office: who is in, their plug loads, and the heat lamps.

Before the regime change up to `max_people` occupants come on weekdays (each with a laptop
and monitors); from the regime-change date on, the office is empty and heat lamps at a fixed
power run on the occupants' hours -- as in the paper's case study, where the lamps
under-represent the occupants' heat, so a model trained before the change runs warm.
"""

from __future__ import annotations

import datetime as dt
from dataclasses import dataclass
from functools import lru_cache

import numpy as np


@dataclass(frozen=True)
class GainsConfig:
    max_people: int = 5
    attendance: float = 0.85  # chance that each occupant comes on a weekday
    plug_w_per_person: float = 100.0
    heat_lamp_w: float = 400.0  # fixed power of the lamps after the regime change
    lamp_hours: tuple[float, float] = (7.0, 18.0)  # local clock, weekdays
    regime_change: dt.date | None = None


@dataclass(frozen=True)
class Gains:
    people: int
    occupant_plug_w: float
    heat_lamp_w: float


@dataclass(frozen=True)
class _Stay:
    arrive_h: float
    leave_h: float
    lunch_out: bool


class OfficeGains:
    """Seeded, reproducible gains as a function of local wall-clock time."""

    def __init__(self, config: GainsConfig, seed: int = 0) -> None:
        self.config = config
        self.seed = seed

    def heat_lamps_on(self, day: dt.date) -> bool:
        change = self.config.regime_change
        return change is not None and day >= change

    @lru_cache(maxsize=64)  # noqa: B019 - one small cache per instance is the point
    def _stays(self, day: dt.date) -> tuple[_Stay, ...]:
        # one generator per day: a day's occupants do not depend on where the run starts
        rng = np.random.default_rng([self.seed, day.toordinal()])
        c = self.config
        if day.weekday() >= 5:  # weekends: now and then one person drops by
            if rng.random() < 0.1:
                start = float(rng.uniform(9.0, 13.0))
                return (_Stay(start, start + float(rng.uniform(1.0, 4.0)), False),)
            return ()
        stays = []
        for _ in range(c.max_people):
            if rng.random() < c.attendance:
                stays.append(
                    _Stay(
                        arrive_h=float(rng.uniform(7.0, 9.5)),
                        leave_h=float(rng.uniform(16.0, 18.5)),
                        lunch_out=bool(rng.random() < 0.5),
                    )
                )
        return tuple(stays)

    def at(self, local: dt.datetime) -> Gains:
        day = local.date()
        hour = local.hour + local.minute / 60.0
        if self.heat_lamps_on(day):
            on = day.weekday() < 5 and self.config.lamp_hours[0] <= hour < self.config.lamp_hours[1]
            return Gains(0, 0.0, self.config.heat_lamp_w if on else 0.0)
        people = sum(
            1
            for s in self._stays(day)
            if s.arrive_h <= hour < s.leave_h and not (s.lunch_out and 12.0 <= hour < 13.0)
        )
        return Gains(people, people * self.config.plug_w_per_person, 0.0)
