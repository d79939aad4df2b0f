"""The teacher's comfort trial: candidate rules run on the virtual site over the validation days.

The teacher is searched inside the learned model (`control/teacher.py`), and a model is only as
good at comfort as the operation it was fitted on. On the fleet's Tampa building the ensemble
predicted no violation at all for the hand rules on the validation days, where the site
violated 0.04 degC*h/day; for the setting the model liked best (0.05 K under the bound, the
coil resting the last 30 min) it predicted 0.02 and the site gave 0.33. Its errors on logged
operation are the fleet's smallest, so no accuracy figure warns of it: the morning pull-down
and the coasting drift are operation the logs never showed.

So the model ranks and the site vetoes: the settings are tried on the site's validation days
in the model's order, and the first whose violation stays within `share` of the site's comfort
bar becomes the teacher (the hand rules end the walk: they are what the agent would run on
without a teacher). The trial days are the validation span's, never the test span's, and the
trial runs rules only (numpy, one EnergyPlus run of a week each), so it costs seconds. On a
real building it is the commissioning trial an engineer would run before handing over.
"""

from __future__ import annotations

import datetime as dt
from dataclasses import dataclass, replace
from typing import Any

from pipeline.control.closed_loop import (
    EvaluationPlan,
    first_local_midnight,
    first_test_day,
    kpis,
    rules_controller,
    run_on_site,
)
from pipeline.hvac.prior_policy import PriorSettings
from pipeline.site.config import SiteConfig


@dataclass(frozen=True)
class SiteTrial:
    """Rules on the site's validation days, and the violation a teacher may show there."""

    site: SiteConfig
    plan: EvaluationPlan
    limit_ch_per_day: float

    def __call__(self, s: PriorSettings) -> dict[str, float]:
        k = kpis(run_on_site(rules_controller(self.site, s), self.site, self.plan), self.site)
        return {
            "violation_ch_per_day": float(k["comfort_violation_ch_per_day"]),
            "electric_kwh": float(k["electric_kwh"]),
        }

    def key(self) -> dict[str, Any]:
        """What the trial's verdicts depend on (part of the agent's cache key): the plan's
        dataclass repr holds its days, weather, building and gains, floats exactly."""
        return {"plan": repr(self.plan), "limit_ch_per_day": self.limit_ch_per_day}


def validation_days(plan: EvaluationPlan, spans: Any, tz: str) -> EvaluationPlan | None:
    """`plan` (the evaluation's, on the test days) moved to the validation span's local days,
    from its first local midnight to the test span's first; None when that holds no whole day."""
    start: dt.date = first_local_midnight(spans.val.start_ts, tz)
    days = (first_test_day(spans, tz) - start).days
    return replace(plan, start=start, days=days) if days > 0 else None


def site_trial(
    site: SiteConfig, plan: EvaluationPlan, spans: Any, share: float
) -> SiteTrial | None:
    """The trial for `site` (None: `[control] teacher_trial_share` 0, or no whole validation
    day). A teacher passes with at most `share` of the site's comfort bar on the trial days:
    the test days are others, and a week cannot show every weather."""
    days = validation_days(plan, spans, site.site.timezone)
    if share <= 0.0 or days is None:
        return None
    return SiteTrial(site, days, share * site.control.max_violation_ch_per_day)
