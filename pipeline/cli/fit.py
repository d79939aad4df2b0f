"""`thermopilot fit`: train one model variant on a site's trends and print its accuracy/consistency."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from pipeline.cli import UsageError, days, seed
from pipeline.cli.outputs import write_json
from pipeline.modnn.config import VARIANTS


def _seed_list(text: str) -> tuple[int, ...]:
    try:
        seeds = tuple(int(v) for v in text.split(",") if v.strip())
    except ValueError as e:
        raise argparse.ArgumentTypeError(f"expected comma-separated seeds, got {text!r}") from e
    if not seeds or len(set(seeds)) != len(seeds):
        raise argparse.ArgumentTypeError(f"expected distinct seeds, got {text!r}")
    return seeds


def add_problem_arguments(p: argparse.ArgumentParser) -> None:
    """The site, the files and the split: what `fit` and `tune` both take."""
    p.add_argument("--site", required=True, type=Path, help="site file (TOML)")
    p.add_argument(
        "--data", required=True, nargs="+", type=Path, metavar="FILE", help="trend export(s)"
    )
    p.add_argument("--train-days", required=True, type=days)
    p.add_argument("--val-days", required=True, type=days)
    p.add_argument("--test-days", required=True, type=days)
    p.add_argument("--variant", default="pimodnn", choices=VARIANTS)


def add_parser(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "fit",
        help="train a zone model (PI-ModNN or a baseline) and report accuracy and consistency",
        description="Days count chronologically from the start of the clean data: "
        "train, then validation (early stopping), then test.",
    )
    add_problem_arguments(p)
    p.add_argument("--seed", type=seed, default=0)
    p.add_argument(
        "--seeds",
        type=_seed_list,
        metavar="S,S,...",
        help="fit each seed (parallel processes where cores allow); JSON: runs, mean, spread",
    )
    p.add_argument("--workers", type=int, help="parallel seed processes (default: one per core)")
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
    p.add_argument(
        "--tuned",
        action="store_true",
        help="use the settings `thermopilot tune` chose on these data and days ([model.fit] wins)",
    )
    p.set_defaults(func=run_fit)


def _load_inputs(args: argparse.Namespace) -> tuple[Any, Any]:
    """The site file and the clean table of exactly the files given (bad input: UsageError)."""
    from pipeline.datasets import clean_from_files
    from pipeline.site.config import load_site

    for f in [args.site, *args.data]:
        if not Path(f).is_file():
            raise UsageError(f"{f}: file not found")
    site = load_site(args.site)
    from pipeline.trends.read import TrendFileError

    try:  # a throwaway warehouse: the fit sees these files, not what else the site holds
        clean = clean_from_files(site, args.data)
    except TrendFileError:
        raise  # it names the file already
    except ValueError as e:  # e.g. no row of the files survived ingestion
        raise UsageError(f"{', '.join(map(str, args.data))}: {e}") from e
    return site, clean


def _site_model_changes(site: Any, site_path: Path) -> dict[str, Any]:
    """The site file's [model.fit] settings (modnn.config.site_fit_changes), naming the file."""
    from pipeline.modnn.config import site_fit_changes

    try:
        return site_fit_changes(site.model.fit)
    except ValueError as e:
        raise UsageError(f"{site_path}: {e}") from e


def _model_config(args: argparse.Namespace, site: Any = None) -> Any:
    from pipeline.modnn.config import ModelConfig

    changes: dict[str, Any] = {}
    if site is not None:
        changes.update(_site_model_changes(site, args.site))
    changes.update({"variant": args.variant, "seed": args.seed, "threads": args.threads})
    if args.epochs is not None:
        changes["epochs"] = args.epochs
    if args.patience is not None:
        changes["patience"] = args.patience
    try:
        return ModelConfig(**changes)
    except ValueError as e:
        raise UsageError(str(e)) from e


def _split(args: argparse.Namespace, clean: Any) -> Any:
    from pipeline.modnn.windows import split_spans, window_starts

    files = ", ".join(map(str, args.data))
    try:
        spans = split_spans(
            clean, args.train_days, args.val_days, args.test_days, regime=args.regime
        )
    except ValueError as e:
        raise UsageError(f"{files}: {e}") from e
    for span, flag in zip(spans.all(), ("--train-days", "--val-days", "--test-days"), strict=True):
        if len(window_starts(clean, span)) == 0:  # shorter than one 192-step window, or all gaps
            raise UsageError(
                f"{files}: the {span.name} span ({flag} {getattr(args, flag[2:].replace('-', '_')):g}) "
                "holds no complete 192-step window (48 h with no long gap)"
            )
    return spans


def _summary_line(out: dict[str, Any]) -> str:
    lead = out["mae_by_lead_c"]
    by_lead = ", ".join(f"{k} {lead.get(k, float('nan')):.3f}" for k in ("1h", "6h", "24h"))
    return (
        f"{out['variant']}: MAE {out['mae_c']:.3f} C ({by_lead}), RMSE {out['rmse_c']:.3f} C, "
        f"TRV {out['trv_ch']:.4g} C*h (+{out['trv_plus_ch']:.4g} / -{out['trv_minus_ch']:.4g}), "
        f"wrong sign {out['wrong_sign_fraction']:.2%}, {out['n_test_windows']} test windows, "
        f"{out['epochs']} epochs in {out['train_seconds']:.1f} s"
    )


def _tuned(args: argparse.Namespace, site: Any, clean: Any, spans: Any, cfg: Any) -> Any:
    """(settings, tuning record): the stored best of `thermopilot tune` on the same problem."""
    from pipeline.study import tuning

    fit_table = _site_model_changes(site, args.site)
    space = tuning.search_space(cfg, sorted(fit_table))
    key = tuning.problem_key(clean, spans, cfg, space, site.model.load_levels_kw)
    result = tuning.stored(tuning.tuning_dir(site.site.name), key)
    if result is None:
        raise UsageError(
            f"{args.site}: no tuned settings for {cfg.variant} on these data and days (problem "
            f"{key}): run `thermopilot tune` with the same --site, --data, --*-days, --epochs "
            "and --patience first"
        )
    record = tuning_record(result)
    print(
        f"tuned settings of study {result['study']} (validation MAE "
        f"{result['best_value_c']:.3f} C): {record['params']}",
        file=sys.stderr,
    )
    return tuning.tuned_config(cfg, result, fit_table), record


def tuning_record(result: dict[str, Any]) -> dict[str, Any]:
    """What a fit records of the study its settings came from (provenance, MLflow, report)."""
    return {
        "study": result["study"],
        "key": result["key"],
        "storage": result.get("storage"),
        "params": result["best_params"],
        "best_value_c": result["best_value_c"],
        "n_trials": result["n_trials"],
        "seconds": result["seconds"],
    }


def run_fit(args: argparse.Namespace) -> int:
    site, clean = _load_inputs(args)
    cfg = _model_config(args, site)
    spans = _split(args, clean)
    record = None
    if args.tuned:
        cfg, record = _tuned(args, site, clean, spans, cfg)
    if args.workers is not None and args.workers < 1:
        raise UsageError(f"--workers must be >= 1, got {args.workers}")
    seeds = args.seeds or (cfg.seed,)
    print(
        f"fitting {cfg.variant} (seed{'s' if args.seeds else ''} {', '.join(map(str, seeds))}): "
        f"train {spans.train.start_ts:%Y-%m-%d}..{spans.train.stop_ts:%Y-%m-%d}, "
        f"val ..{spans.val.stop_ts:%Y-%m-%d}, test ..{spans.test.stop_ts:%Y-%m-%d}",
        file=sys.stderr,
    )
    from pipeline.modnn.train import FitFailed

    try:
        out = (
            _fit_seeds(args, site, clean, spans, cfg)
            if args.seeds
            else _fit_one(args, site, clean, spans, cfg, record)
        )
    except FitFailed as e:  # exit 2 naming the cause; no model was saved or registered
        raise UsageError(f"{args.site or 'fit'}: {e}") from e
    if record is not None:
        out["tuning"] = record
        for run in out.get("runs", [out]):
            run["provenance"]["tuning"] = record
    if args.json:
        write_json(args.json, out)
    return 0


def _fit_one(
    args: argparse.Namespace, site: Any, clean: Any, spans: Any, cfg: Any, record: Any = None
) -> dict[str, Any]:
    # Heavy imports only once the arguments are known to be usable.
    from pipeline.consistency.report import build_report
    from pipeline.modnn.train import format_progress
    from pipeline.study.seeds import fit_and_score

    def progress(stats: Any, eta: float) -> None:
        if not args.quiet:
            print(format_progress(stats, eta, cfg.epochs), file=sys.stderr, flush=True)

    out, result, ev = fit_and_score(clean, spans, cfg, site.model.load_levels_kw, progress)
    if args.report:
        extra = None if record is None else {"tuning": record}
        report, md, _ = build_report(
            ev, args.report, result.summary(), site.model.mae_threshold_c, extra=extra
        )
        out = {**report, "seed": out["seed"], "provenance": out["provenance"]}
        print(f"report: {md}", file=sys.stderr)
    if args.save:
        from pipeline.modnn.io import save_bundle

        save_bundle(result.bundle, args.save)
    print(_summary_line(out))
    return out


def _fit_seeds(
    args: argparse.Namespace, site: Any, clean: Any, spans: Any, cfg: Any
) -> dict[str, Any]:
    """Every seed in its own process; JSON {seeds, runs, mean, spread}."""
    import tempfile

    from pipeline.study.seeds import run_seeds, summarise

    if args.report or args.save:
        raise UsageError("--report and --save take one model: use --seed, not --seeds")
    with tempfile.TemporaryDirectory(prefix="thermopilot-seeds-") as tmp:
        clean_path = Path(tmp) / "clean.parquet"
        clean.to_parquet(clean_path, index=False)

        def done(run: dict[str, Any]) -> None:
            print(f"seed {run['seed']}: {_summary_line(run)}", file=sys.stderr, flush=True)

        runs = run_seeds(
            str(clean_path), spans, cfg, args.seeds, site.model.load_levels_kw, args.workers, done
        )
    out = summarise(runs)
    print(f"mean of {len(runs)} seeds: {_summary_line(out['mean'])}")
    print(_spread_line(out))
    return out


def _spread_line(out: dict[str, Any]) -> str:
    m, s = out["mean"], out["spread"]
    lead = ", ".join(
        f"{k} {m['mae_by_lead_c'][k]:.3f} ± {s['mae_by_lead_c'][k]:.3f}"
        for k in ("1h", "6h", "24h")
        if k in m.get("mae_by_lead_c", {})
    )
    worst_trv = max(r["trv_ch"] for r in out["runs"])
    worst_sign = max(r["wrong_sign_fraction"] or 0.0 for r in out["runs"])
    return (
        f"MAE {m['mae_c']:.3f} ± {s['mae_c']:.3f} C (std over seeds {out['seeds']}; {lead}); "
        f"worst run: TRV {worst_trv:.4g} C*h, wrong sign {worst_sign:.2%}"
    )


def main(argv: list[str] | None = None) -> int:
    """The project CLI, for callers that import this module (`main(["fit", ...])`)."""
    from pipeline.cli import main as cli_main

    return cli_main(argv)


if __name__ == "__main__":
    raise SystemExit(main())
