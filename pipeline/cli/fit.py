"""`thermopilot fit`: train one model variant on a site's trends and print its accuracy/consistency."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from pipeline.cli import UsageError, positive_float
from pipeline.modnn.config import VARIANTS


def add_parser(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "fit",
        help="train a zone model (PI-ModNN or a baseline) and report accuracy and consistency",
        description="Days count chronologically from the start of the clean data: "
        "train, then validation (early stopping), then test.",
    )
    p.add_argument("--site", required=True, type=Path, help="site file (TOML)")
    p.add_argument(
        "--data", required=True, nargs="+", type=Path, metavar="FILE", help="trend export(s)"
    )
    p.add_argument("--train-days", required=True, type=positive_float)
    p.add_argument("--val-days", required=True, type=positive_float)
    p.add_argument("--test-days", required=True, type=positive_float)
    p.add_argument("--variant", default="pimodnn", choices=VARIANTS)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", type=Path, metavar="PATH", help="write the metrics as JSON here")
    p.add_argument("--epochs", type=int, help="maximum epochs (default: Table A1, 200)")
    p.add_argument("--patience", type=int, help="early-stopping patience (default 10)")
    p.add_argument("--threads", type=int, default=1, help="torch threads (default 1: fastest here)")
    p.add_argument("--regime", help="count days from the start of this regime")
    p.add_argument(
        "--report", type=Path, metavar="DIR", help="write report.md, report.json and plots"
    )
    p.add_argument(
        "--save", type=Path, metavar="DIR", help="save the fitted model (state_dict + JSON)"
    )
    p.add_argument("--quiet", action="store_true", help="no per-epoch progress lines")
    p.set_defaults(func=run_fit)


def _load_inputs(args: argparse.Namespace) -> tuple[Any, Any]:
    """The site file and the clean table of exactly the files given (bad input: UsageError)."""
    from pipeline.site.config import load_site
    from pipeline.trends.ingest import load_clean

    for f in [args.site, *args.data]:
        if not Path(f).is_file():
            raise UsageError(f"{f}: file not found")
    site = load_site(args.site)
    try:
        clean = load_clean(site, args.data)
    except ValueError as e:  # e.g. no row of the files survived ingestion
        raise UsageError(f"{', '.join(map(str, args.data))}: {e}") from e
    return site, clean


def _model_config(args: argparse.Namespace) -> Any:
    from pipeline.modnn.config import ModelConfig

    changes: dict[str, Any] = {"variant": args.variant, "seed": args.seed, "threads": args.threads}
    if args.epochs is not None:
        changes["epochs"] = args.epochs
    if args.patience is not None:
        changes["patience"] = args.patience
    try:
        return ModelConfig(**changes)
    except ValueError as e:
        raise UsageError(str(e)) from e


def _split(args: argparse.Namespace, clean: Any) -> Any:
    from pipeline.modnn.windows import split_spans

    try:
        return split_spans(
            clean, args.train_days, args.val_days, args.test_days, regime=args.regime
        )
    except ValueError as e:
        raise UsageError(f"{', '.join(map(str, args.data))}: {e}") from e


def _summary_line(out: dict[str, Any]) -> str:
    lead = out["mae_by_lead_c"]
    by_lead = ", ".join(f"{k} {lead.get(k, float('nan')):.3f}" for k in ("1h", "6h", "24h"))
    return (
        f"{out['variant']}: MAE {out['mae_c']:.3f} C ({by_lead}), RMSE {out['rmse_c']:.3f} C, "
        f"TRV {out['trv_ch']:.4g} C*h (+{out['trv_plus_ch']:.4g} / -{out['trv_minus_ch']:.4g}), "
        f"wrong sign {out['wrong_sign_fraction']:.2%}, {out['n_test_windows']} test windows, "
        f"{out['epochs']} epochs in {out['train_seconds']:.1f} s"
    )


def run_fit(args: argparse.Namespace) -> int:
    site, clean = _load_inputs(args)
    cfg = _model_config(args)
    spans = _split(args, clean)
    # Heavy imports only once the arguments are known to be usable.
    from pipeline.consistency.report import build_report, evaluate_full
    from pipeline.modnn.train import fit, format_progress

    def progress(stats: Any, eta: float) -> None:
        if not args.quiet:
            print(format_progress(stats, eta, cfg.epochs), file=sys.stderr, flush=True)

    print(
        f"fitting {cfg.variant} (seed {cfg.seed}): "
        f"train {spans.train.start_ts:%Y-%m-%d}..{spans.train.stop_ts:%Y-%m-%d}, "
        f"val ..{spans.val.stop_ts:%Y-%m-%d}, test ..{spans.test.stop_ts:%Y-%m-%d}",
        file=sys.stderr,
    )
    result = fit(clean, spans, cfg, progress=progress)
    ev = evaluate_full(result.bundle, clean, spans, site.model.load_levels_kw)
    out = {**ev.metrics, **result.summary()}
    if args.report:
        out, md, _ = build_report(ev, args.report, result.summary(), site.model.mae_threshold_c)
        print(f"report: {md}", file=sys.stderr)
    if args.save:
        from pipeline.modnn.io import save_bundle

        save_bundle(result.bundle, args.save)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(out, indent=2, default=str))
    print(_summary_line(out))
    return 0


def main(argv: list[str] | None = None) -> int:
    """The project CLI, for callers that import this module (`main(["fit", ...])`)."""
    from pipeline.cli import main as cli_main

    return cli_main(argv)


if __name__ == "__main__":
    raise SystemExit(main())
