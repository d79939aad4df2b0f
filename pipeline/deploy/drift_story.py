"""The drift story's pieces that need no Dagster: its site file (the virtual office with the
change undeclared), the simulated exports cut into daily batches as a BMS would send them, and
the timeline as Markdown with its plot. `pipeline/cli/story.py` runs the story on a Dagster
instance with its daemon and hands the records it read back to these functions."""

from __future__ import annotations

import datetime as dt
import re
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd

from pipeline import plots

# the drift settings of the story's site (a site file chooses its own; these are stated here
# and printed): on this site the old model's daily error rises 1.5-2x its validation error in
# the first heat-lamp days, so 1.4 (the default 2 would not fire); 21 days of the new regime
# leave the retrain 12 train, 4 validation and 4 test days (with the default 14 it had 8 days
# to train on, and its model failed the 0.5 degC bar at 0.74)
STORY_DRIFT = {"threshold_ratio": 1.4, "days": 3, "min_regime_days": 21, "retrain": "model"}


def story_site_text(base: str) -> str:
    """The virtual office's site file without its [[regimes]] (the change is undeclared),
    without tuning (the drift, not the tuning, is the story) and with the story's [drift]."""
    text = re.sub(r"\[\[regimes\]\][^\[]*", "", base)
    text = re.sub(r"\[model\.tune\][^\[]*", "", text)

    def toml(v: Any) -> str:
        return f'"{v}"' if isinstance(v, str) else str(v)

    drift = "\n".join(f"{k} = {toml(v)}" for k, v in STORY_DRIFT.items())
    return (
        text.rstrip()
        + "\n\n# the drift story (thermopilot story drift): the change above is not declared\n"
        + f"[drift]\n{drift}\n\n[model.tune]\ntrials = 0\n"
    )


@dataclass(frozen=True)
class Batch:
    """One export as it lands: its file and the local days it holds."""

    path: Path
    first_day: dt.date
    last_day: dt.date

    @property
    def label(self) -> str:
        if self.first_day == self.last_day:
            return self.first_day.isoformat()
        return f"{self.first_day.isoformat()} .. {self.last_day.isoformat()}"


def daily_batches(
    files: list[Path], first_batch_until: dt.date, out: Path, time_column: str = "timestamp"
) -> list[Batch]:
    """The long exports cut by their (local, naive) timestamp's date: one file for the days
    before `first_batch_until` (the history a site starts from), then one file per day. Every
    row lands in exactly one batch (checked)."""
    frame = pd.concat([pd.read_csv(f, dtype=str) for f in files], ignore_index=True)
    day = pd.to_datetime(frame[time_column].str.slice(0, 10)).dt.date
    out.mkdir(parents=True, exist_ok=True)
    batches: list[Batch] = []
    first = day < first_batch_until
    groups: list[tuple[pd.Series, str]] = [(first, "history")]
    groups += [(day == d, d.isoformat()) for d in sorted(set(day[~first]))]
    written = 0
    for mask, name in groups:
        part = frame[mask]
        if part.empty:
            continue
        path = out / f"bms_export_{name}.csv"
        part.to_csv(path, index=False)
        written += len(part)
        days = day[mask]
        batches.append(Batch(path, min(days), max(days)))
    if written != len(frame):
        raise AssertionError(f"batches hold {written} of {len(frame)} rows")
    return batches


@dataclass
class StoryResult:
    """What the story measured (`thermopilot story drift --json`)."""

    change: str | None  # the true change of internal gains (None: the no-change story)
    settings: dict[str, Any]
    events: list[dict[str, Any]] = field(default_factory=list)  # the timeline, in order
    runs: list[dict[str, Any]] = field(default_factory=list)
    residuals: list[dict[str, Any]] = field(default_factory=list)  # the old model's days
    boundary: str | None = None  # the streak rule's, as the sensor requested it
    changepoint: str | None = None  # ruptures' one break of the same series
    retrain_runs: int = 0
    ingest_runs_per_batch: dict[str, int] = field(default_factory=dict)
    old_mae_c: float | None = None  # on the new regime's test days
    new_mae_c: float | None = None
    old_version: str | None = None
    new_version: str | None = None
    production: str | None = None
    restart: dict[str, Any] | None = None
    wall_seconds: float = 0.0
    retrain_requested_after_s: float | None = None

    @property
    def boundary_error_days(self) -> int | None:
        if self.change is None or self.boundary is None:
            return None
        return (dt.date.fromisoformat(self.boundary) - dt.date.fromisoformat(self.change)).days

    @property
    def mae_ratio(self) -> float | None:
        if self.old_mae_c is None or self.new_mae_c is None or self.old_mae_c <= 0:
            return None
        return self.new_mae_c / self.old_mae_c

    def verdicts(self) -> list[tuple[str, bool, str]]:
        """Each promise of the story with whether it held and the figure behind it."""
        twice = {b: n for b, n in self.ingest_runs_per_batch.items() if n != 1}
        out = [
            (
                "every batch ingested exactly once",
                not twice and bool(self.ingest_runs_per_batch),
                f"{len(self.ingest_runs_per_batch)} batches"
                + (f"; not once: {twice}" if twice else ""),
            )
        ]
        if self.change is None:
            out.append(("no retrain requested", self.retrain_runs == 0, f"{self.retrain_runs}"))
            return out
        err = self.boundary_error_days
        ratio = self.mae_ratio
        out += [
            (
                "one retrain requested, by the sensor",
                self.retrain_runs == 1,
                f"{self.retrain_runs}",
            ),
            (
                "boundary within 2 days of the change",
                err is not None and abs(err) <= 2,
                f"{self.boundary} vs {self.change} ({err:+d} d)" if err is not None else "none",
            ),
            (
                "new model MAE <= 0.6 x old on the new regime's test days",
                ratio is not None and ratio <= 0.6,
                f"{self.new_mae_c:.3f} vs {self.old_mae_c:.3f} °C ({ratio:.2f}x)"
                if ratio is not None
                else "n/a",
            ),
        ]
        return out

    def to_dict(self) -> dict[str, Any]:
        return asdict(self) | {
            "boundary_error_days": self.boundary_error_days,
            "mae_ratio": self.mae_ratio,
            "verdicts": [{"promise": p, "held": h, "figure": f} for p, h, f in self.verdicts()],
        }


def _fmt_s(v: float | None) -> str:
    return "" if v is None else f"{v:.0f}"


def timeline_markdown(r: StoryResult, png_name: str | None = None, header: str = "") -> str:
    """The story as a page: the promises, the timeline, the runs with their trigger, the old
    model's residual days."""
    kind = f"undeclared change of internal gains on {r.change}" if r.change else "no change"
    lines = [header, ""] if header else []
    lines += [
        f"The virtual office, {kind}; daily batches through the landing folder; a Dagster "
        f"instance with its daemon. Wall time {r.wall_seconds / 60:.1f} min.",
        "",
        "| promise | held | figure |",
        "| --- | --- | --- |",
        *(f"| {p} | {'yes' if h else '**no**'} | {f} |" for p, h, f in r.verdicts()),
        "",
        "Settings: "
        + ", ".join(f"`{k} = {v}`" for k, v in r.settings.items())
        + (
            f". Change-point library (ruptures, one break of the old model's daily MAE): "
            f"{r.changepoint or 'none'}; the streak rule: {r.boundary or 'none'}."
            if r.change
            else "."
        ),
        "",
    ]
    if r.restart:
        lines += [
            f"The daemon was stopped (SIGTERM) and started again {r.restart['after']}; "
            f"it was down {r.restart['down_s']:.0f} s.",
            "",
        ]
    if png_name:
        lines += [f"![residual ratio per day]({png_name})", ""]
    lines += [
        "#### Timeline",
        "",
        "| at [s] | event | detail |",
        "| --- | --- | --- |",
        *(f"| {_fmt_s(e['at_s'])} | {e['event']} | {e['detail']} |" for e in r.events),
        "",
        "#### Runs",
        "",
        "| run | job | triggered by | status | seconds | what |",
        "| --- | --- | --- | --- | --- | --- |",
        *(
            f"| `{x['run_id'][:8]}` | {x['job']} | {x['trigger']} | {x['status']} | "
            f"{_fmt_s(x['seconds'])} | {x['what']} |"
            for x in r.runs
        ),
    ]
    return "\n".join(lines) + "\n"


def timeline_png(r: StoryResult) -> bytes:
    """The old model's residual ratio per day against the threshold, with the true change,
    the boundary the sensor used and ruptures' change point."""
    fig, ax = plots.figure(9, 3.2)
    a = ax[0, 0]
    if r.residuals:
        days = pd.DataFrame(r.residuals)
        x = pd.to_datetime(days["date"])
        thr = float(r.settings.get("threshold_ratio", 0.0))
        colours = ["tab:red" if v > thr else "tab:gray" for v in days["ratio"]]
        a.bar(x, days["ratio"], color=colours, width=0.8, label="old model: daily MAE / val MAE")
        a.axhline(thr, color="tab:red", ls="--", lw=0.8, label=f"threshold {thr:g}x")
    for when, colour, style, name in (
        (r.change, "k", "-", "true change"),
        (r.boundary, "tab:purple", "--", "boundary (streak rule)"),
        (r.changepoint, "tab:green", ":", "change point (ruptures)"),
    ):
        if when:
            a.axvline(pd.Timestamp(when), color=colour, ls=style, lw=1.2, label=f"{name} {when}")
    a.set_ylabel("residual ratio")
    a.set_title(
        "retrain requested by the sensor"
        if r.retrain_runs
        else "no retrain requested (ratio per day of the production model)",
        fontsize=9,
    )
    a.legend(fontsize=7, loc="upper left")
    return plots.png_bytes(fig)
