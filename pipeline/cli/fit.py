"""`thermopilot fit`: train one model variant on a site's trends and print its accuracy/consistency."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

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
    p.add_argument("--train-days", required=True, type=float)
    p.add_argument("--val-days", required=True, type=float)
    p.add_argument("--test-days", required=True, type=float)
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


def _error(msg: str) -> int:
    print(f"thermopilot fit: error: {msg}", file=sys.stderr)
    return 2


def run_fit(args: argparse.Namespace) -> int:
    for f in [args.site, *args.data]:
        if not Path(f).is_file():
            return _error(f"{f}: file not found")
    if min(args.train_days, args.val_days, args.test_days) <= 0:
        return _error("--train-days, --val-days and --test-days must be > 0")
    # Heavy imports only once the arguments are known to be usable.
    from pipeline.consistency.report import DEFAULT_LEVELS_KW, build_report, evaluate_full
    from pipeline.modnn.config import ModelConfig
    from pipeline.modnn.train import fit, format_progress
    from pipeline.modnn.windows import split_spans
    from pipeline.site.config import SiteFileError, load_site

    try:
        site = load_site(args.site)
    except SiteFileError as e:
        return _error(str(e))
    try:
        from pipeline.trends.ingest import load_clean

        clean = load_clean(site, args.data)
    except Exception as e:  # any unreadable input: one line, exit code 2
        return _error((str(e).splitlines() or [type(e).__name__])[0])
    changes: dict[str, Any] = {"variant": args.variant, "seed": args.seed, "threads": args.threads}
    if args.epochs is not None:
        changes["epochs"] = args.epochs
    if args.patience is not None:
        changes["patience"] = args.patience
    try:
        cfg = ModelConfig(**changes)
        spans = split_spans(
            clean, args.train_days, args.val_days, args.test_days, regime=args.regime
        )
    except ValueError as e:
        return _error(str(e))

    def progress(stats: Any, eta: float) -> None:
        if not args.quiet:
            print(format_progress(stats, eta, cfg.epochs), file=sys.stderr, flush=True)

    print(
        f"fitting {cfg.variant} (seed {cfg.seed}): train {spans.train.start_ts:%Y-%m-%d}..{spans.train.stop_ts:%Y-%m-%d}, "
        f"val ..{spans.val.stop_ts:%Y-%m-%d}, test ..{spans.test.stop_ts:%Y-%m-%d}",
        file=sys.stderr,
    )
    try:
        result = fit(clean, spans, cfg, progress=progress)
        levels = getattr(getattr(site, "model", None), "load_levels_kw", DEFAULT_LEVELS_KW)
        ev = evaluate_full(result.bundle, clean, spans, levels)
    except ValueError as e:
        return _error(str(e))
    out = {**ev.metrics, **result.summary()}
    if args.report:
        threshold = getattr(getattr(site, "model", None), "mae_threshold_c", 0.5)
        out, md, _ = build_report(ev, args.report, result.summary(), threshold)
        print(f"report: {md}", file=sys.stderr)
    if args.save:
        from pipeline.modnn.io import save_bundle

        save_bundle(result.bundle, args.save)
    text = json.dumps(out, indent=2, default=str)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(text)
    lead = out["mae_by_lead_c"]
    print(
        f"{cfg.variant}: MAE {out['mae_c']:.3f} C (1h {lead.get('1h', float('nan')):.3f}, "
        f"6h {lead.get('6h', float('nan')):.3f}, 24h {lead.get('24h', float('nan')):.3f}), "
        f"RMSE {out['rmse_c']:.3f} C, TRV {out['trv_ch']:.4g} C*h "
        f"(+{out['trv_plus_ch']:.4g} / -{out['trv_minus_ch']:.4g}), "
        f"wrong sign {out['wrong_sign_fraction']:.2%}, {out['n_test_windows']} test windows, "
        f"{out['epochs']} epochs in {out['train_seconds']:.1f} s"
    )
    return 0


def main(argv: list[str] | None = None) -> int:
    """Stand-alone entry (the project CLI registers `add_parser` instead)."""
    parser = argparse.ArgumentParser(prog="thermopilot")
    add_parser(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(argv)
    return int(args.func(args))


if __name__ == "__main__":
    raise SystemExit(main())
