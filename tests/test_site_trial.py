"""The teacher's site trial (control/site_trial.py): candidate rules run on the EnergyPlus
virtual site over the validation days; the model ranks, the site vetoes (control/teacher.py)."""

from __future__ import annotations

import datetime as dt
from dataclasses import replace

import pandas as pd
import pytest

from pipeline.control.closed_loop import EvaluationPlan
from pipeline.control.envs import EnvSource
from pipeline.control.reward import DEFAULT
from pipeline.control.site_trial import SiteTrial, site_trial, validation_days
from pipeline.control.teacher import TeacherGrid, choose_teacher
from pipeline.hvac.prior_policy import PriorSettings
from tests.control_fixtures import zone

COASTING = PriorSettings(cool_margin_k=0.05, prestart_hours=0.5, coast_minutes=30.0)


@pytest.fixture(scope="module")
def small():
    return zone(members=1)


def _test_plan() -> EvaluationPlan:
    return EvaluationPlan(start=dt.date(2025, 7, 15), days=3, regime_change=None)


def test_the_trial_runs_on_the_validation_days_only(small) -> None:
    site, clean, spans, _, _ = small
    tz = site.site.timezone
    val = validation_days(_test_plan(), spans, tz)
    assert val is not None
    # the spans cut the synthetic days at local midnight: validation is days 10..13 of 20
    first = clean["ts_utc"].iloc[spans.val.start].tz_convert(tz).date()
    test = clean["ts_utc"].iloc[spans.test.start].tz_convert(tz).date()
    assert (val.start, val.days) == (first, (test - first).days) == (dt.date(2025, 7, 11), 4)
    assert val.dates[-1] < test.isoformat()
    assert val.weather == _test_plan().weather  # the evaluation's building and weather
    t = site_trial(site, _test_plan(), spans, 0.5)
    assert t is not None and t.plan == val
    assert t.limit_ch_per_day == pytest.approx(0.5 * site.control.max_violation_ch_per_day)
    assert site_trial(site, _test_plan(), spans, 0.0) is None  # share 0: no trial
    half = spans.test.start_ts - pd.Timedelta(hours=12)  # validation: half a day
    short = replace(spans, val=replace(spans.val, start_ts=half))
    assert validation_days(_test_plan(), short, tz) is None  # no whole local day


def test_the_site_finds_coasting_warmer_than_the_hand_rules(small) -> None:
    site = small[0]
    trial = SiteTrial(site, replace(_test_plan(), start=dt.date(2025, 7, 11), days=2), 0.05)
    hand, coast = trial(PriorSettings()), trial(COASTING)
    # on hot July days the coil resting before the end of the occupied period, 0.05 K under
    # the bound, lets the zone over it; the hand rules hold it
    assert coast["violation_ch_per_day"] > hand["violation_ch_per_day"] + 0.02
    assert 0 < coast["electric_kwh"] < hand["electric_kwh"]
    assert trial.key() != replace(trial, limit_ch_per_day=0.1).key()
    assert trial.key() != replace(trial, plan=replace(trial.plan, days=3)).key()


class _Table:
    """A trial whose verdicts are given: violation 1 for the settings in `warm`, else 0
    (the walk's logic, without the site)."""

    def __init__(self, warm: set[tuple], limit: float = 0.5) -> None:
        self.warm, self.limit_ch_per_day, self.calls = warm, limit, []
        self.plan = replace(_test_plan(), start=dt.date(2025, 7, 11), days=4)

    def __call__(self, s: PriorSettings) -> dict[str, float]:
        self.calls.append(s)
        v = 1.0 if _key(s) in self.warm else 0.0
        return {"violation_ch_per_day": v, "electric_kwh": 10.0 - v}


KEYS = ("cool_margin_k", "prestart_hours", "coast_minutes")
HAND = (0.15, 1.5, 0.0)
GRID = TeacherGrid(
    cool_margin_k=(0.05, 0.15, 0.25), prestart_hours=(0.5, 1.5), coast_minutes=(0, 30)
)


def _key(s) -> tuple:
    return tuple(s[k] if isinstance(s, dict) else getattr(s, k) for k in KEYS)


def _source(small) -> EnvSource:
    _, _, _, data, bundles = small
    return EnvSource(data, bundles, DEFAULT, residual_scale=0.3)


def test_the_model_ranks_and_the_site_vetoes(small) -> None:
    source = _source(small)
    alone = choose_teacher(source, GRID)
    assert alone.trial is None
    order = [_key(r) for r in alone.table]
    assert order.index(HAND) >= 3  # the random model ranks three settings over the rules
    for n_warm in (0, 1, 3):
        trial = _Table(set(order[:n_warm]))  # the model's first n are too warm on the site
        t = choose_teacher(source, GRID, trial)
        assert [_key(r) for r in t.table] == order  # the model's order, kept
        assert _key(t.settings) == order[n_warm]  # the first the site passes
        assert t.held_out_return == alone.table[n_warm]["held_out_return"]
        assert t.trial["tried"] == n_warm + 1 == len(trial.calls)
        assert t.trial["passed"] and t.trial["days"] == trial.plan.dates
        # every setting tried carries its verdict; none after the chosen one was tried
        tried = [r.get("trial_violation_ch_per_day") for r in t.table]
        assert tried == [1.0] * n_warm + [0.0] + [None] * (len(order) - n_warm - 1)


def test_nothing_passes_the_hand_rules_stay(small) -> None:
    source = _source(small)
    order = [_key(r) for r in choose_teacher(source, GRID).table]
    trial = _Table(set(order))  # the site finds every setting too warm, the rules too
    t = choose_teacher(source, GRID, trial)
    assert _key(t.settings) == HAND and t.settings == PriorSettings()
    assert t.trial["passed"] is False and t.trial["violation_ch_per_day"] == 1.0
    # the walk ends at the hand rules: nothing the model ranks below them was tried
    assert len(trial.calls) == order.index(HAND) + 1
    assert t.held_out_return == t.rules_held_out_return
    # a grid without the hand rules: the hand rules, with no verdict of their own
    no_hand = TeacherGrid(cool_margin_k=(0.05,), prestart_hours=(0.5,), coast_minutes=(30,))
    t = choose_teacher(source, no_hand, _Table({(0.05, 0.5, 30.0)}))
    assert t.settings == PriorSettings() and t.trial["violation_ch_per_day"] is None
    assert t.held_out_return == t.rules_held_out_return and not t.trial["passed"]
