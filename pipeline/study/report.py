"""Figures and the report page of the prior-value study (like the paper's Figures 5, 6, 8, 9, 14).

The text is written from the numbers: each of the paper's three claims is checked against
this data and the report says plainly where it agrees and where it does not.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from pipeline import plots
from pipeline.modnn.config import CONSTRAINED_VARIANTS
from pipeline.study.rule_importance import RULES
from pipeline.study.runner import CURVE_VARIANTS

COLORS = {
    "lstm": "tab:gray",
    "modnn_lc": "tab:orange",
    "modnn_l": "tab:green",
    "modnn_c": "tab:purple",
    "pimodnn": "tab:blue",
}
CONSTRAINED = list(CONSTRAINED_VARIANTS)


def runs_frame(runs: list[dict[str, Any]]) -> pd.DataFrame:
    cols = [
        "variant",
        "train_days",
        "seed",
        "mae_c",
        "rmse_c",
        "trv_ch",
        "trv_plus_ch",
        "trv_minus_ch",
        "wrong_sign_fraction",
        "epochs",
        "train_seconds",
    ]
    return pd.DataFrame(runs)[cols]


def _by_size(df: pd.DataFrame, metric: str, ax: Any, title: str, log: bool) -> None:
    for v, g in df.groupby("variant", sort=False):
        med = g.groupby("train_days")[metric].median()
        q = g.groupby("train_days")[metric].quantile(np.array([0.25, 0.75])).unstack()
        ax.plot(med.index, med.to_numpy(), "-o", color=COLORS.get(str(v)), label=str(v), ms=4)
        ax.fill_between(q.index, q[0.25], q[0.75], color=COLORS.get(str(v)), alpha=0.15)
        ax.scatter(g["train_days"], g[metric], color=COLORS.get(str(v)), s=8, alpha=0.5)
    if log:
        ax.set_yscale("symlog", linthresh=1e-3)
    ax.set_xscale("log")
    from matplotlib.ticker import NullFormatter

    ax.xaxis.set_minor_formatter(NullFormatter())
    ax.set_xticks(
        sorted(df["train_days"].unique()), [str(d) for d in sorted(df["train_days"].unique())]
    )
    ax.set_xlabel("training days")
    ax.set_title(title)
    ax.legend(fontsize=8)


def accuracy_png(df: pd.DataFrame) -> bytes:
    fig, ax = plots.figure(7, 4)
    _by_size(df, "mae_c", ax[0, 0], "Accuracy: rolling 24 h MAE on the fixed test span", log=False)
    ax[0, 0].set_ylabel("MAE °C")
    return plots.png_bytes(fig)


def trv_png(df: pd.DataFrame) -> bytes:
    fig, ax = plots.figure(7, 4)
    _by_size(df, "trv_ch", ax[0, 0], "Consistency: temperature response violation", log=True)
    ax[0, 0].set_ylabel("TRV °C·h (symlog)")
    return plots.png_bytes(fig)


def ri_png(ri: list[dict[str, Any]], metric: str, label: str) -> bytes:
    rows = [r for r in ri if r["metric"] == metric]
    sizes = sorted({r["train_days"] for r in rows})
    fig, axes = plots.figure(3.6 * max(len(sizes), 1), 4.2)
    fig.clf()
    axes = fig.subplots(1, max(len(sizes), 1), squeeze=False, sharey=True)
    for ax, days in zip(axes[0], sizes, strict=False):
        sel = [r for r in rows if r["train_days"] == days]
        labels = [f"+{r['rule']}\n({r['base']})" for r in sel]
        data = [r["values"] for r in sel]
        ax.boxplot(data, widths=0.5)
        for i, vals in enumerate(data, 1):
            ax.scatter(
                np.full(len(vals), i) + np.linspace(-0.08, 0.08, len(vals)), vals, s=10, alpha=0.7
            )
        ax.axhline(0, color="k", lw=0.8)
        ax.set_xticks(range(1, len(labels) + 1), labels, fontsize=7, rotation=30, ha="right")
        ax.set_title(f"{days} training days", fontsize=9)
    axes[0, 0].set_ylabel(f"RI on {label} (> 0: the rule helps)")
    return plots.png_bytes(fig)


def curves_png(runs: list[dict[str, Any]]) -> bytes | None:
    """Validation MAE and TRV per epoch for pimodnn vs lstm at the largest size, first seed."""
    with_curves = [r for r in runs if r.get("trv_curve")]
    if not with_curves:
        return None
    days = max(r["train_days"] for r in with_curves)
    fig, ax = plots.figure(7, 2.8, rows=2)
    for v in CURVE_VARIANTS:
        sel = [r for r in with_curves if r["variant"] == v and r["train_days"] == days]
        if not sel:
            continue
        r = min(sel, key=lambda x: x["seed"])
        h = pd.DataFrame(r["history"])
        c = pd.DataFrame(r["trv_curve"])
        ax[0, 0].plot(
            h["epoch"], h["val_mae_c"], "-", color=COLORS[v], label=f"{v} (seed {r['seed']})"
        )
        ax[1, 0].plot(c["epoch"], c["trv_ch"], "-o", ms=3, color=COLORS[v], label=v)
    ax[0, 0].set_ylabel("validation MAE °C")
    ax[0, 0].legend(fontsize=8)
    ax[0, 0].set_title(f"Training curves, {days} training days")
    ax[1, 0].set_yscale("symlog", linthresh=1e-3)
    ax[1, 0].set_ylabel("TRV °C·h")
    ax[1, 0].set_xlabel("epoch")
    return plots.png_bytes(fig)


def _median_ri(ri: list[dict[str, Any]], metric: str, rule: str) -> list[tuple[int, str, float]]:
    return [
        (r["train_days"], f"{r['base']}→{r['added']}", r["median"])
        for r in ri
        if r["metric"] == metric and r["rule"] == rule
    ]


def _seed_pairs(ri: list[dict[str, Any]], rule: str, base: str) -> str:
    """How many seed pairs the rule made worse / better, on TRV and on the wrong-sign share."""
    parts = []
    for metric, name in (("trv_ch", "TRV"), ("wrong_sign_fraction", "wrong-sign share")):
        vals = [
            v
            for r in ri
            if r["metric"] == metric and r["rule"] == rule and r["base"] == base
            for v in r["values"]
        ]
        if vals:
            worse, better = sum(v < 0 for v in vals), sum(v > 0 for v in vals)
            parts.append(
                f"{name}: worse in {worse}, better in {better}, equal in {len(vals) - worse - better} "
                f"of {len(vals)} seed pairs"
            )
    return "; ".join(parts)


def findings(df: pd.DataFrame, ri: list[dict[str, Any]]) -> list[dict[str, str]]:
    """The paper's three claims, checked against these runs."""
    out = []
    # 1. priors do not always help accuracy
    acc = [(d, p, m, rule) for rule in RULES for d, p, m in _median_ri(ri, "mae_c", rule)]
    hurt = [f"{rule} ({p}, {d} d: RI {m:+.2f})" for d, p, m, rule in acc if m < 0]
    helped = [a for a in acc if a[2] > 0]
    verdict = (
        "is silent (no pair of variants differing by one rule)"
        if not acc
        else "agrees"
        if hurt
        else "does not agree"
    )
    out.append(
        {
            "claim": "Priors do not always help accuracy.",
            "verdict": verdict,
            "evidence": (
                f"{len(helped)} of {len(acc)} (rule, baseline, size) cells have a positive median "
                f"RI on MAE; the rule lowered accuracy in: " + (", ".join(hurt) if hurt else "none")
            ),
        }
    )
    # 2. the physics loss can hurt consistency
    loss = _median_ri(ri, "trv_ch", "loss")
    unconstrained = [x for x in loss if x[1].startswith("modnn_lc")]
    worse = [f"{d} d (RI {m:+.2f})" for d, _, m in unconstrained if m < 0]
    sign = [x for x in _median_ri(ri, "wrong_sign_fraction", "loss") if x[1].startswith("modnn_lc")]
    worse += [f"{d} d on the wrong-sign share (RI {m:+.2f})" for d, _, m in sign if m < 0]
    out.append(
        {
            "claim": "The physics-informed (fluctuation) loss can hurt consistency.",
            "verdict": (
                "is silent (modnn_lc and modnn_c were not both run)"
                if not unconstrained
                else "agrees"
                if worse
                else "does not agree"
            ),
            "evidence": (
                "adding the loss to the unconstrained ModNN (modnn_lc→modnn_c) made the median "
                "consistency worse at: "
                + (", ".join(worse) if worse else "no training size")
                + "; median RI on TRV by size: "
                + ", ".join(f"{d} d {m:+.2f}" for d, _, m in unconstrained)
                + "; on the wrong-sign share: "
                + ", ".join(f"{d} d {m:+.2f}" for d, _, m in sign)
                + "; "
                + _seed_pairs(ri, "loss", "modnn_lc")
            ),
        }
    )
    # 3. hard constraints fix consistency
    cons = df[df["variant"].isin(CONSTRAINED)]
    uncons = df[~df["variant"].isin(CONSTRAINED)]
    zero = bool((cons["trv_ch"] == 0).all() and (cons["wrong_sign_fraction"] == 0).all())
    out.append(
        {
            "claim": "Hard constraints fix consistency.",
            "verdict": "agrees" if zero else "does not agree",
            "evidence": (
                f"{len(cons)} constrained runs: TRV max {cons['trv_ch'].max():.3g} °C·h, wrong-sign "
                f"max {cons['wrong_sign_fraction'].max():.3%}; {len(uncons)} unconstrained runs: "
                f"TRV > 0 in {(uncons['trv_ch'] > 0).mean():.0%} of them, a wrong sign of dT/du in "
                f"{(uncons['wrong_sign_fraction'] > 0).mean():.0%} (median share "
                f"{uncons['wrong_sign_fraction'].median():.2%})"
            ),
        }
    )
    return out


def write_report(result: dict[str, Any], out_dir: Path, title: str) -> dict[str, Any]:
    """Write study.md, study.json and the PNGs; return {paths, markdown (with embedded images)}."""
    out_dir.mkdir(parents=True, exist_ok=True)
    df = runs_frame(result["runs"])
    figs = {
        "accuracy_vs_days.png": accuracy_png(df),
        "trv_vs_days.png": trv_png(df),
        "ri_accuracy.png": ri_png(result["ri"], "mae_c", "MAE"),
        "ri_consistency.png": ri_png(result["ri"], "trv_ch", "TRV"),
        "ri_sign.png": ri_png(result["ri"], "wrong_sign_fraction", "wrong-sign share"),
    }
    curves = curves_png(result["runs"])
    if curves:
        figs["training_curves.png"] = curves
    for name, png in figs.items():
        plots.save_png(png, out_dir / name)
    found = findings(df, result["ri"])
    summary = (
        df.groupby(["variant", "train_days"])
        .agg(  # seed means and their spread (population std over seeds)
            mae_c=("mae_c", "mean"),
            mae_c_std=("mae_c", lambda v: float(np.std(v))),
            trv_ch=("trv_ch", "mean"),
            trv_ch_std=("trv_ch", lambda v: float(np.std(v))),
            wrong_sign=("wrong_sign_fraction", "mean"),
            runs=("seed", "count"),
        )
        .reset_index()
    )
    lines = [
        f"# {title}",
        "",
        f"{len(df)} runs: variants {', '.join(df['variant'].unique())}; training days "
        f"{', '.join(map(str, sorted(df['train_days'].unique())))}; "
        f"{df['seed'].nunique()} seed(s); one fixed test span. Means over seeds, with the "
        "standard deviation over seeds (`_std`):",
        "",
        summary.to_markdown(index=False, floatfmt=".4g"),
        "",
        "## What the numbers show, against the paper's claims",
        "",
    ]
    for f in found:
        lines += [f"- **{f['claim']}** This data {f['verdict']}: {f['evidence']}."]
    lines += [
        "",
        "RI = log10(f(s)+1e-6) − log10(f(s∪{i})+1e-6); positive means adding rule i "
        "lowered the index (helped). With eps = 1e-6, taking TRV from 0.1 °C·h to 0 scores +5.",
        "",
    ]
    captions = {
        "accuracy_vs_days.png": "Accuracy vs training days (paper Fig. 5)",
        "trv_vs_days.png": "TRV vs training days (paper Fig. 6)",
        "ri_accuracy.png": "Rule importance on accuracy (paper Fig. 8)",
        "ri_consistency.png": "Rule importance on consistency (paper Fig. 9)",
        "ri_sign.png": "Rule importance on the wrong-sign share of dT/du (beyond the paper)",
        "training_curves.png": "Accuracy loss and TRV per epoch, pimodnn vs lstm (paper Fig. 14)",
    }
    file_md, embed_md = list(lines), list(lines)
    for name, png in figs.items():
        file_md += [f"### {captions[name]}", "", f"![{captions[name]}]({name})", ""]
        embed_md += [f"### {captions[name]}", "", plots.markdown_image(png, captions[name]), ""]
    (out_dir / "study.md").write_text("\n".join(file_md))
    (out_dir / "study.json").write_text(
        json.dumps({**result, "findings": found}, indent=1, default=str)
    )
    return {
        "dir": str(out_dir),
        "markdown_path": str(out_dir / "study.md"),
        "json_path": str(out_dir / "study.json"),
        "figures": [str(out_dir / n) for n in figs],
        "markdown_embedded": "\n".join(embed_md),
        "findings": found,
        "summary": summary,
    }
