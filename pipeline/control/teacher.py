"""The teacher: the hand rules with settings searched in the learned model.

SAC alone does not get ahead of the rules it starts from (the control notes): the gains left
near them are worth about 1 % of an episode's return, below what its critic resolves in the
demo's budget, and on the site the learned policy only ties them. A search does resolve them:
every setting of a small grid is rolled out deterministically, in closed loop inside the
ensemble, on every held-out (validation-span) episode, with the reward the agent trains on,
and the best return wins. What the grid moves is what the model can value and the hand rules
fix by hand: how close under the upper bound the zone is held, how long before occupancy
the zone is cooled, and how long before the occupied period ends the coil may rest.

The agent then runs on the teacher: a residual agent's output 0 is the teacher's action, the
actor's pull is towards it, and SAC fine-tunes from there. The bundle carries the teacher's
settings (bundle.json `rules`), so it runs with numpy and onnxruntime alone; the comfort guard
gives at least the teacher's conditioning near a bound. The rules the agent is compared with
(`prior_rules_*`) stay the hand rules.
"""

from __future__ import annotations

import itertools
from dataclasses import asdict, dataclass, replace
from typing import Any

import numpy as np

from pipeline.control.envs import EnvSource
from pipeline.control.held_out import held_out_returns
from pipeline.hvac import agent_io
from pipeline.hvac.prior_policy import PriorSettings, prior_action, stacked
from pipeline.hvac.residual import reaching


@dataclass(frozen=True)
class TeacherGrid:
    cool_margin_k: tuple[float, ...] = (0.05, 0.1, 0.15, 0.25)
    prestart_hours: tuple[float, ...] = (0.5, 1.0, 1.5)
    coast_minutes: tuple[float, ...] = (0.0, 15.0, 30.0)

    def settings(self) -> list[PriorSettings]:
        return [
            PriorSettings(cool_margin_k=m, prestart_hours=p, coast_minutes=c)
            for m, p, c in itertools.product(
                self.cool_margin_k, self.prestart_hours, self.coast_minutes
            )
        ]


def teacher_action(source: EnvSource, s: PriorSettings) -> Any:
    """The teacher with settings `s` as what the agent outputs: its action, or for a residual
    agent the residual that reaches it from the hand rules (within the residual's reach)."""
    return teacher_actions(source, [s])


def teacher_actions(source: EnvSource, settings: list[PriorSettings]) -> Any:
    """`teacher_action` of each setting on its own block of rows: for observations of
    len(settings) equal blocks, block i gets settings[i]'s (in one call of the rules)."""
    site = source.data.site

    def policy(obs: np.ndarray) -> np.ndarray:
        o = np.asarray(obs, dtype=float).reshape(-1, agent_io.N_OBS)
        s = settings[0] if len(settings) == 1 else stacked(settings, len(o) // len(settings))
        a = prior_action(o, site.comfort, site.actuators, s)
        if source.residual_scale <= 0.0:
            return a
        rules = prior_action(o, site.comfort, site.actuators)
        return reaching(a, rules, source.residual_scale)

    return policy


@dataclass(frozen=True)
class Teacher:
    settings: PriorSettings
    held_out_return: float
    rules_held_out_return: float  # the hand rules on the same episodes
    table: list[dict[str, Any]]  # every setting tried, best first
    trial: dict[str, Any] | None = None  # the site trial's verdict (control/site_trial.py)

    def to_dict(self) -> dict[str, Any]:
        return {
            "settings": asdict(self.settings),
            "held_out_return": self.held_out_return,
            "rules_held_out_return": self.rules_held_out_return,
            "table": self.table,
            "trial": self.trial,
        }


def choose_teacher(
    source: EnvSource, grid: TeacherGrid | None = None, trial: Any = None
) -> Teacher:
    """The grid's setting with the best mean return on the held-out episodes (the hand rules
    are in the grid, so the teacher is never worse than them there). Needs held-out episodes.

    With a `trial` (control/site_trial.py SiteTrial: settings -> the site's violation on the
    validation days, and its `limit_ch_per_day`) the model ranks and the site vetoes: the
    settings are tried in the model's order and the first within the limit wins. The hand
    rules end the walk, whatever their trial shows: below them the model sees no gain."""
    if len(source.data.val_starts) == 0:
        raise ValueError("the teacher is chosen on held-out episodes; the validation span has none")
    settings = (grid or TeacherGrid()).settings()
    k = len(settings) + 1  # the grid, then the hand rules
    # the hand rules last, in the same batch: their return is comparable to the grid's exactly
    values = held_out_returns(teacher_actions(source, [*settings, PriorSettings()]), k, source)
    rows = [
        {**moved(s), "held_out_return": round(v, 4)}
        for s, v in zip(settings, values[:-1], strict=True)
    ]
    rows.sort(key=lambda r: -r["held_out_return"])
    hand = moved(PriorSettings())
    rules = round(values[-1], 4)
    best, verdict = rows[0], None
    if trial is not None:
        best, verdict = _walk(rows, trial, {**hand, "held_out_return": rules})
    chosen = replace(PriorSettings(), **{k: best[k] for k in hand})
    return Teacher(chosen, best["held_out_return"], rules, rows, verdict)


def _walk(
    rows: list[dict[str, Any]], trial: Any, hand: dict[str, float]
) -> tuple[dict[str, Any], dict[str, Any]]:
    """The first row, in the model's order, whose site trial is within the limit (each row
    tried gains its trial figures). The walk ends at the hand rules (`hand`: their settings
    and held-out return), which are the teacher when nothing above them passes."""
    limit = trial.limit_ch_per_day
    keys = [k for k in hand if k != "held_out_return"]
    tried = 0
    for row in rows:
        is_hand = all(row[k] == hand[k] for k in keys)
        if row["held_out_return"] < hand["held_out_return"] and not is_hand:
            break  # below the hand rules in the model: not worth a trial
        got = trial(replace(PriorSettings(), **{k: row[k] for k in keys}))
        tried += 1
        row["trial_violation_ch_per_day"] = round(got["violation_ch_per_day"], 4)
        row["trial_electric_kwh"] = round(got["electric_kwh"], 3)
        passed = got["violation_ch_per_day"] <= limit
        if passed or is_hand:
            return row, _verdict(trial, tried, passed, row["trial_violation_ch_per_day"])
    # a grid without the hand rules, and nothing above them passed: the hand rules, untried
    return hand, _verdict(trial, tried, False, None)


def _verdict(trial: Any, tried: int, passed: bool, violation: float | None) -> dict[str, Any]:
    return {
        "limit_ch_per_day": trial.limit_ch_per_day,
        "days": trial.plan.dates,
        "tried": tried,
        "passed": passed,
        "violation_ch_per_day": violation,
    }


def moved(s: PriorSettings) -> dict[str, float]:
    """The settings the grid moves, by name."""
    return {f: getattr(s, f) for f in TeacherGrid.__dataclass_fields__}
