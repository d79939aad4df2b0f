"""The consistency report of an `Evaluation`: JSON, Markdown and PNG plots (matplotlib Agg)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from pipeline.consistency.evaluate import DEFAULT_LEVELS_KW, Evaluation, evaluate, evaluate_full
from pipeline.consistency.guideline import guideline, guideline_markdown
from pipeline.constants import STEP_MINUTES, STEPS_PER_HOUR

STEP = pd.Timedelta(minutes=STEP_MINUTES)

__all__ = [
    "DEFAULT_LEVELS_KW",
    "Evaluation",
    "build_report",
    "evaluate",
    "evaluate_full",
]


def _prediction_plot(plt: Any, ev: Evaluation) -> Any:
    """Measured vs the rolling 1 h- and 24 h-ahead predictions over the test span."""
    d = ev.pred_c.shape[1]
    ts = pd.to_datetime(ev.ts_start)
    fig, ax = plt.subplots(figsize=(11, 3.6))
    # measured: first horizon step of every window, then the whole horizon of the last one
    tail = ts[-1] + pd.to_timedelta(np.arange(1, d) * STEP_MINUTES, unit="min")
    meas_t = np.concatenate([ts.to_numpy(), tail.to_numpy()])
    meas_v = np.concatenate([ev.meas_c[:, 0], ev.meas_c[-1, 1:]])
    ax.plot(meas_t, meas_v, color="green", lw=1.2, label="measured")
    for lead, style in ((STEPS_PER_HOUR, ":"), (d, "--")):
        label = f"predicted {lead / STEPS_PER_HOUR:g} h ahead"
        ax.plot(
            ts + STEP * (lead - 1), ev.pred_c[:, lead - 1], style, color="red", lw=1, label=label
        )
    ax.set_ylabel("zone temperature [°C]")
    ax.legend(loc="upper left", fontsize=8)
    fig.autofmt_xdate()
    ax.set_title(
        f"{ev.metrics['variant']}: rolling MAE {ev.metrics['mae_c']:.3f} °C over {d}-step horizons"
    )
    return fig


def _response_plot(plt: Any, ev: Evaluation) -> Any:
    """Response to the fixed load levels (paper Fig 7) for one window: the hottest test day."""
    ts = pd.to_datetime(ev.ts_start)
    fig, ax = plt.subplots(figsize=(7, 3.6))
    n = int(np.argmax(ev.meas_c.max(axis=1)))
    hours = _hours_ahead(ev)
    cmap = plt.get_cmap("coolwarm")
    for k, lv in enumerate(ev.levels_kw):
        color = cmap(k / max(len(ev.levels_kw) - 1, 1))
        ax.plot(hours, ev.sweep_c[k, n], color=color, label=f"{lv:+g} kW")
    ax.plot(hours, ev.meas_c[n], color="green", lw=1.5, label="measured")
    ax.set_xlabel("hours ahead")
    ax.set_ylabel("zone temperature [°C]")
    ax.set_title(
        f"response to HVAC levels, window from {ts[n]:%Y-%m-%d %H:%M} UTC "
        f"(TRV {ev.metrics['trv_ch']:.3g} °C·h)"
    )
    ax.legend(fontsize=8)
    return fig


def _error_by_lead_plot(plt: Any, ev: Evaluation) -> Any:
    fig, ax = plt.subplots(figsize=(7, 3.2))
    ax.plot(_hours_ahead(ev), ev.mae_by_step_c)
    ax.set_xlabel("lead time [h]")
    ax.set_ylabel("MAE [°C]")
    ax.set_title("error by lead time")
    return fig


def _jacobian_sign_plot(plt: Any, ev: Evaluation) -> Any:
    """Share of windows with dT[i]/du[j] < 0, per (output, input) step."""
    fig, ax = plt.subplots(figsize=(4.8, 4.2))
    vmax = max(1e-9, float(ev.wrong_sign_map.max()))
    im = ax.imshow(ev.wrong_sign_map, origin="lower", vmin=0, vmax=vmax, cmap="Reds")
    ax.set_xlabel("input step j (HVAC load)")
    ax.set_ylabel("output step i (temperature)")
    ax.set_title(
        f"share of windows with dT/du < 0\n(overall {ev.metrics['wrong_sign_fraction']:.2%})"
    )
    fig.colorbar(im, ax=ax)
    return fig


def _hours_ahead(ev: Evaluation) -> np.ndarray:
    return np.arange(1, ev.pred_c.shape[1] + 1) / STEPS_PER_HOUR


PLOTS = {
    "prediction": _prediction_plot,
    "response": _response_plot,
    "error_by_lead": _error_by_lead_plot,
    "jacobian_sign": _jacobian_sign_plot,
}


def _plots(ev: Evaluation, out: Path) -> dict[str, Path]:
    from pipeline.plots import pyplot

    plt = pyplot()
    paths: dict[str, Path] = {}
    for name, draw in PLOTS.items():
        fig = draw(plt, ev)
        paths[name] = out / f"{name}.png"
        fig.tight_layout()
        fig.savefig(paths[name], dpi=110)
        plt.close(fig)
    return paths


def tuning_lines(tuning: dict[str, Any] | None) -> list[str]:
    """The report's line on where the settings came from (`thermopilot tune`), if tuned."""
    if not tuning:
        return ["- settings: the model's defaults and the site file's [model.fit] (not tuned)"]
    params = ", ".join(
        f"{k} {v:.4g}" if isinstance(v, float) else f"{k} {v}"
        for k, v in sorted(tuning["params"].items())
    )
    return [
        f"- settings chosen on validation by study `{tuning['study']}` ({tuning['n_trials']} "
        f"trials, validation MAE {tuning['best_value_c']:.3f} °C): {params}"
    ]


def build_report(
    evaluation: Evaluation,
    out_dir: str | Path,
    fit_summary: dict[str, Any] | None = None,
    mae_threshold_c: float = 0.5,
    study_ri: list[dict[str, Any]] | None = None,
    extra: dict[str, Any] | None = None,
) -> tuple[dict[str, Any], Path, list[Path]]:
    """Write report.json, report.md and the PNG plots into out_dir; return (dict, md path, pngs).

    The verdict is the paper's four-step guideline (`guideline.py`); `study_ri`, the rule
    importance of a prior-value study, lets step 3 name the prior to add.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    data = {**evaluation.metrics, **(fit_summary or {}), **(extra or {})}
    data["mae_threshold_c"] = mae_threshold_c
    pngs = _plots(evaluation, out)
    data["guideline"] = guideline(data, mae_threshold_c, study_ri)
    (out / "report.json").write_text(json.dumps(data, indent=2, default=str))
    lead = data["mae_by_lead_c"]
    lines = [
        f"# Consistency report — {data['variant']}",
        "",
        guideline_markdown(data["guideline"]),
        f"- test windows: {data['n_test_windows']} (every start step), horizon {data['horizon_steps']} steps",
        f"- MAE {data['mae_c']:.3f} °C, RMSE {data['rmse_c']:.3f} °C; by lead: "
        + ", ".join(f"{k} {v:.3f}" for k, v in lead.items()),
        f"- TRV {data['trv_ch']:.4g} °C·h (TRV+ {data['trv_plus_ch']:.4g}, TRV− {data['trv_minus_ch']:.4g}); "
        + "by level pair: "
        + ", ".join(f"{k} kW: {v:.3g}" for k, v in data["trv_by_pair_ch"].items()),
        f"- wrong-sign share of ∂T[t]/∂u[s], s ≤ t: {data['wrong_sign_fraction']:.4%}",
        *tuning_lines(data.get("tuning")),
        "",
        *[f"![{name}]({p.name})" for name, p in pngs.items()],
        "",
    ]
    md = out / "report.md"
    md.write_text("\n".join(lines))
    return data, md, list(pngs.values())
