"""`thermopilot tune`: choose a site's zone-model settings on validation (an Optuna study).

The study never reads the test span (pipeline/study/tuning.py). Its best settings are stored
under the site's state, found again by `thermopilot fit --tuned` on the same data and split.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from pipeline.cli import UsageError, seed
from pipeline.cli.fit import add_problem_arguments
from pipeline.cli.outputs import write_json


def _positive(kind: type) -> Any:
    def parse(text: str) -> Any:
        try:
            v = kind(text)
        except ValueError as e:
            raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from e
        if not v > 0:
            raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
        return v

    return parse


def add_parser(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "tune",
        help="choose the zone model's settings on the validation span (Optuna, TPE + pruning)",
        description="Days count chronologically from the start of the clean data: train, then "
        "validation (the objective), then test (never read). The best settings are stored "
        "under the state folder; `thermopilot fit --tuned` with the same data and days uses them.",
    )
    add_problem_arguments(p)
    p.add_argument("--trials", required=True, type=_positive(int), help="trials to finish")
    p.add_argument(
        "--timeout",
        type=_positive(float),
        metavar="S",
        help="start no trial after S seconds (the finalists' fits come after)",
    )
    p.add_argument(
        "--workers", type=_positive(int), default=1, help="processes sharing the study (default 1)"
    )
    p.add_argument(
        "--finalists",
        type=int,
        default=4,
        help="fit the N best trials again on seeds 1 and 2; the mean over three seeds chooses "
        "(default 4; 0 or 1: the best trial alone)",
    )
    p.add_argument("--json", type=Path, metavar="PATH", help="write the study's result here")
    p.add_argument("--seed", type=seed, default=0, help="the sampler's seed (default 0)")
    p.add_argument("--epochs", type=int, help="maximum epochs per trial (default 200)")
    p.add_argument("--patience", type=int, help="early-stopping patience (default 10)")
    p.add_argument("--regime", help="count days from the start of this regime")
    p.add_argument(
        "--storage",
        metavar="URL",
        help="Optuna RDB storage (default: sqlite under state/tuning/SITE; a postgresql+psycopg2:// "
        "URL lets several machines tune one study)",
    )
    p.set_defaults(func=run_tune, threads=1)


def problem_inputs(args: argparse.Namespace) -> tuple[Any, Any, Any, Any, list[str]]:
    """The site, clean table, spans, base settings and the keys its [model.fit] fixes: what
    `tune` and `fit --tuned` share, so both compute the same problem key."""
    from pipeline.cli.fit import _load_inputs, _model_config, _site_model_changes, _split

    site, clean = _load_inputs(args)
    base = _model_config(args, site)
    spans = _split(args, clean)
    return site, clean, spans, base, sorted(_site_model_changes(site, args.site))


def run_tune(args: argparse.Namespace) -> int:
    from pipeline.study import tuning

    site, clean, spans, base, fixed = problem_inputs(args)
    try:
        budget = tuning.Budget(args.trials, args.timeout, args.workers, args.finalists)
    except ValueError as e:
        raise UsageError(str(e)) from e
    space = tuning.search_space(base, fixed)
    print(
        f"tuning {base.variant} for {site.site.name}: {args.trials} trials"
        f"{f' or {args.timeout:g} s' if args.timeout else ''}, {args.workers} worker(s), over "
        f"{', '.join(p.name for p in space)}; objective: validation "
        f"{spans.val.start_ts:%Y-%m-%d}..{spans.val.stop_ts:%Y-%m-%d} (test span never read)",
        file=sys.stderr,
    )
    if fixed:
        print(f"fixed by {args.site} [model.fit]: {', '.join(fixed)}", file=sys.stderr)

    def line(study: Any, trial: Any) -> None:
        print(tuning.trial_line(study, trial, args.trials), file=sys.stderr, flush=True)

    def say(text: str) -> None:
        print(text, file=sys.stderr, flush=True)

    try:
        out = tuning.tune(
            site.site.name,
            clean,
            spans,
            base,
            fixed,
            site.model.load_levels_kw,
            budget,
            folder=tuning.tuning_dir(site.site.name),
            storage=args.storage,
            seed=args.seed,
            on_trial=line,
            say=say,
        )
    except ValueError as e:  # nothing to tune, or no trial completed
        raise UsageError(f"{args.site}: {e}") from e
    if out["reused_trials"]:
        print(f"re-used {out['reused_trials']} trial(s) of study {out['study']}", file=sys.stderr)
    print(best_line(out))
    if args.json:
        write_json(args.json, out)
    return 0


def best_line(out: dict[str, Any]) -> str:
    params = ", ".join(
        f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}"
        for k, v in sorted(out["best_params"].items())
    )
    return (
        f"chosen: trial {out['best_trial'] + 1}, validation MAE {out['best_value_c']:.3f} C "
        f"({out['selection']}; {out['n_trials']} trials: {out['n_complete']} complete, "
        f"{out['n_pruned']} pruned, "
        f"{out['n_failed']} failed; worst TRV {out['max_trv_ch']:.3g} C*h, worst wrong sign "
        f"{out['max_wrong_sign_fraction']:.2%}) in {out['seconds']:.0f} s: {params}"
    )
