"""Zone-model settings chosen on validation: an Optuna study over `config.SEARCH_SPACE`.

The objective is the validation span's rolling 24 h MAE of a fit on the training span. It never
reads the test span, by construction: the study sees only the rows before the test span begins
(`objective_view`), so what happens there cannot change a trial. Each trial reports the
per-epoch validation MAE, and a median pruner stops trials that are behind the others at the same
epoch (the MAE, not the loss: the loss's scale moves with alpha, which the study searches).

A study is named by what it is a function of (`problem_key`, `study_name`): the hash of the rows
it reads, the span times, the base settings, the searched space, the sampler and the pruner. The same inputs
find the same study in the storage and re-use its trials (a budget already spent is not spent
again); a changed input is a new study. With one worker, the same data, seed and trial count
give the same trials and the same best settings on one machine. Several workers (processes, or
machines on one Postgres) share one study through its storage, Optuna's own distributed mode;
their trial order, and so the best, then depends on timing.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import time
import warnings
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from multiprocessing import get_context
from pathlib import Path
from typing import Any, cast

import optuna
import pandas as pd

from pipeline.modnn.config import SEARCH_SPACE, ModelConfig, SearchParam
from pipeline.modnn.provenance import data_hash
from pipeline.modnn.windows import Span, Spans

TRIAL_SEED = 0  # every trial fits seed 0; `fit --seeds` measures the spread over seeds
# One seed's validation MAE carries that seed's luck, and the best of many trials is the one
# luck favoured most (the winner's curse). The best few trials and the base settings (the
# study's first trial) are fitted again on these seeds, and the mean over all three chooses.
# Validation only, like the study.
FINALIST_SEEDS = (1, 2)
JACOBIAN_WINDOWS = 8  # the wrong-sign check per trial, on evenly spaced validation windows
SAMPLER: dict[str, Any] = {"name": "TPESampler", "multivariate": True, "n_startup_trials": 8}
PRUNER: dict[str, Any] = {"name": "MedianPruner", "n_startup_trials": 5, "n_warmup_steps": 10}
FINISHED = (optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.PRUNED)


@dataclass(frozen=True)
class Budget:
    """Trials to finish (completed or pruned; a study re-used counts its own), a wall-clock
    cap in seconds (None: none), and worker processes sharing the study."""

    trials: int
    timeout_s: float | None = None
    workers: int = 1
    finalists: int = 4  # the best trials fitted again on FINALIST_SEEDS; under 2: none

    def __post_init__(self) -> None:
        if self.trials < 1:
            raise ValueError(f"trials must be >= 1, got {self.trials}")
        if self.timeout_s is not None and not self.timeout_s > 0:
            raise ValueError(f"timeout must be > 0 seconds, got {self.timeout_s}")
        if self.workers < 1:
            raise ValueError(f"workers must be >= 1, got {self.workers}")
        if self.finalists < 0:
            raise ValueError(f"finalists must be >= 0, got {self.finalists}")


def search_space(base: ModelConfig, fixed: Sequence[str] = ()) -> tuple[SearchParam, ...]:
    """The fields the study searches for `base.variant`: those that matter to the variant and
    that the site file's `[model.fit]` does not fix (it wins, key by key)."""
    return tuple(p for p in SEARCH_SPACE if p.applies(base) and p.name not in set(fixed))


def objective_view(clean: pd.DataFrame, spans: Spans) -> tuple[pd.DataFrame, Spans, Spans]:
    """The rows the objective may read (everything before the test span) and two span sets on
    them: one to fit on (the test span empty, at the end) and one that scores the validation
    span in the test span's place (what `evaluate_full` scores)."""
    stop = spans.val.stop
    frame = clean.iloc[:stop].reset_index(drop=True)
    end = spans.val.stop_ts
    fit_spans = Spans(spans.train, spans.val, Span("test", stop, stop, end, end))
    score = Span("test", spans.val.start, stop, spans.val.start_ts, end)
    return frame, fit_spans, Spans(spans.train, spans.val, score)


def problem_key(
    clean: pd.DataFrame,
    spans: Spans,
    base: ModelConfig,
    space: Sequence[SearchParam],
    levels_kw: Sequence[float],
) -> str:
    """What the tuning problem is a function of, hashed: the rows the objective reads, the span
    times, the base settings (not the seed or thread count of a later fit) and the space.
    `fit --tuned` and `pimodnn_model` find the stored best settings by it."""
    read = clean.iloc[spans.train.start : spans.val.stop]
    basis = {
        "data": data_hash(read),
        "spans": [str(t) for t in (spans.train.start_ts, spans.val.start_ts, spans.val.stop_ts)],
        "base": {k: v for k, v in base.to_dict().items() if k not in ("seed", "threads")},
        "space": [dataclasses.asdict(p) for p in space],
        "levels_kw": [float(v) for v in levels_kw],
        "trial_seed": TRIAL_SEED,
    }
    return hashlib.sha256(json.dumps(basis, sort_keys=True).encode()).hexdigest()[:16]


def study_name(site: str, variant: str, key: str, seed: int) -> str:
    """The study in the storage: the problem, the sampler (with its seed) and the pruner."""
    how = hashlib.sha256(json.dumps([SAMPLER, PRUNER, seed]).encode()).hexdigest()[:6]
    return f"{site}-{variant}-{key}-s{seed}-{how}"


def suggest(trial: optuna.Trial, space: Sequence[SearchParam]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for p in space:
        if p.kind == "bool":
            out[p.name] = trial.suggest_categorical(p.name, [False, True])
        elif p.kind == "int":
            out[p.name] = trial.suggest_int(p.name, int(p.low), int(p.high), log=p.log)
        else:
            out[p.name] = trial.suggest_float(p.name, p.low, p.high, log=p.log)
    return out


@dataclass(frozen=True)
class Problem:
    """One tuning problem: the rows and spans the objective reads, the base settings and space."""

    frame: pd.DataFrame
    fit_spans: Spans
    score_spans: Spans
    base: ModelConfig
    space: tuple[SearchParam, ...]
    levels_kw: tuple[float, ...]

    @classmethod
    def make(
        cls,
        clean: pd.DataFrame,
        spans: Spans,
        base: ModelConfig,
        space: Sequence[SearchParam],
        levels_kw: Sequence[float],
    ) -> Problem:
        frame, fit_spans, score_spans = objective_view(clean, spans)
        base = base.replace(seed=TRIAL_SEED, threads=1)
        return cls(frame, fit_spans, score_spans, base, tuple(space), tuple(levels_kw))

    def score(self, cfg: ModelConfig, progress: Any = None) -> tuple[dict[str, Any], int]:
        """Fit `cfg` on the training span; (the validation span's metrics, epochs run)."""
        from pipeline.consistency.evaluate import evaluate_full
        from pipeline.modnn.train import fit

        result = fit(self.frame, self.fit_spans, cfg, progress=progress)
        ev = evaluate_full(
            result.bundle,
            self.frame,
            self.score_spans,
            self.levels_kw,
            jacobian_windows=JACOBIAN_WINDOWS,
        )
        return ev.metrics, result.epochs

    def objective(self, trial: optuna.Trial) -> float:
        cfg = self.base.replace(**suggest(trial, self.space))

        def report(stats: Any, _eta: float) -> None:
            trial.report(stats.val_mae_c, stats.epoch)
            if trial.should_prune():
                trial.set_user_attr("pruned_at_epoch", stats.epoch)
                raise optuna.TrialPruned(f"epoch {stats.epoch}: val MAE {stats.val_mae_c:.3f} C")

        t0 = time.perf_counter()
        m, epochs = self.score(cfg, report)
        trial.set_user_attr("trv_ch", m["trv_ch"])
        trial.set_user_attr("wrong_sign_fraction", m["wrong_sign_fraction"])
        trial.set_user_attr("epochs", epochs)
        trial.set_user_attr("seconds", round(time.perf_counter() - t0, 2))
        return float(m["mae_c"])

    def to_dict(self) -> dict[str, Any]:
        """Everything but the frame (a worker reads it from a parquet file)."""
        return {
            "fit_spans": self.fit_spans.to_dict(),
            "score_spans": self.score_spans.to_dict(),
            "base": self.base.to_dict(),
            "space": [p.name for p in self.space],
            "levels_kw": list(self.levels_kw),
        }

    @classmethod
    def from_dict(cls, frame: pd.DataFrame, d: dict[str, Any]) -> Problem:
        return cls(
            frame,
            Spans.from_dict(d["fit_spans"]),
            Spans.from_dict(d["score_spans"]),
            ModelConfig.from_dict(d["base"]),
            tuple(p for p in SEARCH_SPACE if p.name in d["space"]),
            tuple(d["levels_kw"]),
        )


def base_params(problem: Problem) -> dict[str, Any]:
    """The base settings' value of each searched field (the defaults, or the site's)."""
    return {p.name: getattr(problem.base, p.name) for p in problem.space}


def _sampler(seed: int) -> optuna.samplers.BaseSampler:
    with warnings.catch_warnings():  # multivariate/constant_liar still warn as experimental
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        return optuna.samplers.TPESampler(
            seed=seed,
            multivariate=bool(SAMPLER["multivariate"]),
            n_startup_trials=int(SAMPLER["n_startup_trials"]),
            constant_liar=True,  # workers sharing a study do not all try the same point
        )


def _pruner() -> optuna.pruners.BasePruner:
    return optuna.pruners.MedianPruner(
        n_startup_trials=int(PRUNER["n_startup_trials"]),
        n_warmup_steps=int(PRUNER["n_warmup_steps"]),
    )


def storage_for(url: str) -> optuna.storages.RDBStorage:
    """Optuna's RDB storage; SQLite waits for a busy file instead of failing at once."""
    kwargs = {"connect_args": {"timeout": 120}} if url.startswith("sqlite") else {}
    return optuna.storages.RDBStorage(url, engine_kwargs=kwargs)


def sqlite_url(folder: Path) -> str:
    folder.mkdir(parents=True, exist_ok=True)
    return f"sqlite:///{(folder / 'optuna.db').resolve()}"


def open_study(storage: str, name: str, seed: int) -> optuna.Study:
    optuna.logging.set_verbosity(optuna.logging.WARNING)  # the caller prints one line a trial
    return optuna.create_study(
        study_name=name,
        storage=storage_for(storage),
        sampler=_sampler(seed),
        pruner=_pruner(),
        direction="minimize",
        load_if_exists=True,
    )


def finished(study: optuna.Study) -> int:
    return len(study.get_trials(deepcopy=False, states=FINISHED))


TrialLine = Callable[[optuna.Study, optuna.trial.FrozenTrial], None]


def trial_line(study: optuna.Study, t: optuna.trial.FrozenTrial, trials: int) -> str:
    """One progress line per trial, with the best so far."""
    head = f"trial {t.number + 1}/{trials}"
    secs = t.user_attrs.get("seconds")
    if secs is None and t.datetime_complete and t.datetime_start:
        secs = (t.datetime_complete - t.datetime_start).total_seconds()
    took = f" in {secs:.1f} s" if secs is not None else ""
    if t.state == optuna.trial.TrialState.PRUNED:
        what = f"pruned at epoch {t.user_attrs.get('pruned_at_epoch', '?')}{took}"
    elif t.state == optuna.trial.TrialState.COMPLETE:
        what = (
            f"val MAE {t.value:.3f} C, TRV {t.user_attrs.get('trv_ch', float('nan')):.3g}, "
            f"{t.user_attrs.get('epochs', '?')} epochs{took}"
        )
    else:
        what = f"{t.state.name.lower()}"
    try:
        best = f"best {study.best_value:.3f} C (trial {study.best_trial.number + 1})"
    except ValueError:  # no completed trial yet
        best = "no completed trial yet"
    return f"{head}: {what}; {best}"


def run(
    problem: Problem,
    storage: str,
    name: str,
    budget: Budget,
    seed: int = 0,
    on_trial: TrialLine | None = None,
) -> optuna.Study:
    """Finish `budget.trials` trials in the study (counting those it already has)."""
    from pipeline.modnn.train import FitFailed

    study = open_study(storage, name, seed)
    if not study.get_trials(deepcopy=False):
        # the base settings are the first trial: the study's best is never worse on validation
        study.enqueue_trial(base_params(problem), user_attrs={"base_settings": True})
    remaining = budget.trials - finished(study)
    if remaining <= 0:
        return study
    callbacks = [] if on_trial is None else [lambda s, t: on_trial(s, t)]
    if budget.workers == 1:
        study.optimize(
            problem.objective,
            n_trials=remaining,
            timeout=budget.timeout_s,
            catch=(FitFailed,),
            callbacks=callbacks,
        )
        return study
    _run_workers(problem, storage, name, budget, seed)
    return open_study(storage, name, seed)


def _worker(
    frame_path: str,
    problem_d: dict[str, Any],
    storage: str,
    name: str,
    trials: int,
    timeout_s: float | None,
    seed: int,
    worker: int,
) -> int:
    import sys

    import torch

    from pipeline.modnn.train import FitFailed

    torch.set_num_threads(1)
    problem = Problem.from_dict(pd.read_parquet(frame_path), problem_d)
    study = open_study(storage, name, seed + worker)  # each worker its own sampler stream

    def line(s: optuna.Study, t: optuna.trial.FrozenTrial) -> None:
        print(f"[worker {worker}] {trial_line(s, t, trials)}", file=sys.stderr, flush=True)

    study.optimize(
        problem.objective,
        timeout=timeout_s,
        catch=(FitFailed,),
        callbacks=[optuna.study.MaxTrialsCallback(trials, states=FINISHED), line],
    )
    return finished(study)


def _run_workers(problem: Problem, storage: str, name: str, budget: Budget, seed: int) -> None:
    import tempfile

    from pipeline.study.workers import die_with_parent

    d = problem.to_dict()
    with tempfile.TemporaryDirectory(prefix="thermopilot-tune-") as tmp:
        path = str(Path(tmp) / "frame.parquet")
        problem.frame.to_parquet(path, index=False)
        n = min(budget.workers, os.cpu_count() or 1, budget.trials)
        with ProcessPoolExecutor(
            n, mp_context=get_context("spawn"), initializer=die_with_parent
        ) as pool:
            futures = [
                pool.submit(
                    _worker, path, d, storage, name, budget.trials, budget.timeout_s, seed, k
                )
                for k in range(n)
            ]
            for f in futures:
                f.result()


def _score_worker(
    frame_path: str, problem_d: dict[str, Any], params: dict[str, Any], seed: int
) -> Any:
    import torch

    torch.set_num_threads(1)
    problem = Problem.from_dict(pd.read_parquet(frame_path), problem_d)
    return _score_one(problem, params, seed)


def _score_one(problem: Problem, params: dict[str, Any], seed: int) -> dict[str, Any] | None:
    from pipeline.modnn.train import FitFailed

    try:
        m, epochs = problem.score(problem.base.replace(**params, seed=seed))
    except FitFailed:
        return None
    return {
        "value_c": float(m["mae_c"]),
        "trv_ch": float(m["trv_ch"]),
        "wrong_sign_fraction": float(m["wrong_sign_fraction"] or 0.0),
        "epochs": epochs,
    }


def _scores(problem: Problem, jobs: list[tuple[dict[str, Any], int]], workers: int) -> list[Any]:
    """Each (params, seed) fitted and scored on validation, in processes where allowed."""
    import tempfile

    from pipeline.study.workers import die_with_parent

    n = min(workers, os.cpu_count() or 1, len(jobs))
    if n <= 1:
        return [_score_one(problem, p, s) for p, s in jobs]
    with tempfile.TemporaryDirectory(prefix="thermopilot-tune-") as tmp:
        path = str(Path(tmp) / "frame.parquet")
        problem.frame.to_parquet(path, index=False)
        d = problem.to_dict()
        with ProcessPoolExecutor(
            n, mp_context=get_context("spawn"), initializer=die_with_parent
        ) as pool:
            futures = [pool.submit(_score_worker, path, d, p, s) for p, s in jobs]
            return [f.result() for f in futures]


def finalists(
    problem: Problem, study: optuna.Study, budget: Budget, say: Callable[[str], None] | None = None
) -> list[dict[str, Any]]:
    """The best `budget.finalists` completed trials, each fitted again on FINALIST_SEEDS, with
    the mean validation MAE over seed 0 and those. Kept in the study's user attributes, so a
    re-used study does not fit them again (and workers on other machines see them)."""
    done = study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,))
    if budget.finalists < 2 or len(done) < 2:
        return []
    best = sorted(done, key=lambda t: (t.value, t.number))[: budget.finalists]
    # the base settings are always a finalist: tuned settings replace them only when they win
    # on the three-seed mean, not on seed 0's luck
    base = [t for t in done if t.user_attrs.get("base_settings")]
    best += [t for t in base if t not in best]
    attrs = study.user_attrs
    todo = [(t, s) for t in best for s in FINALIST_SEEDS if f"finalist:{t.number}:{s}" not in attrs]
    if todo:
        if say is not None:
            say(
                f"fitting the {len(best)} best trials again on seeds "
                f"{', '.join(map(str, FINALIST_SEEDS))} ({len(todo)} fits, validation only)"
            )
        got = _scores(problem, [(dict(t.params), s) for t, s in todo], budget.workers)
        for (t, s), v in zip(todo, got, strict=True):
            study.set_user_attr(f"finalist:{t.number}:{s}", v)
        attrs = study.user_attrs
    rows = []
    for t in best:
        runs = [attrs[f"finalist:{t.number}:{s}"] for s in FINALIST_SEEDS]
        values = [float(t.value or math.inf), *(r["value_c"] if r else math.inf for r in runs)]
        rows.append(
            {
                "trial": t.number,
                "base_settings": bool(t.user_attrs.get("base_settings")),
                "params": dict(t.params),
                "value_by_seed_c": {
                    str(s): _round(v)
                    for s, v in zip((TRIAL_SEED, *FINALIST_SEEDS), values, strict=True)
                },
                "mean_c": _round(float(sum(values) / len(values))),
                "max_trv_ch": max(
                    [t.user_attrs.get("trv_ch", 0.0)] + [r["trv_ch"] for r in runs if r]
                ),
                "max_wrong_sign_fraction": max(
                    [t.user_attrs.get("wrong_sign_fraction") or 0.0]
                    + [r["wrong_sign_fraction"] for r in runs if r]
                ),
            }
        )
    if say is not None:
        for r in rows:
            by = ", ".join(f"seed {k} {v:.3f}" for k, v in r["value_by_seed_c"].items())
            say(f"finalist trial {r['trial'] + 1}: mean {r['mean_c']:.3f} C ({by})")
    return rows


def _round(v: Any) -> Any:
    return round(v, 6) if isinstance(v, float) and math.isfinite(v) else v


def summary(
    study: optuna.Study,
    problem: Problem,
    key: str,
    seconds: float,
    final: list[dict[str, Any]] | None = None,
) -> dict[str, Any]:
    """The study as JSON: the chosen settings and their value (the finalist with the lowest
    mean over seeds, else the best trial), counts, the space, each trial, importances."""
    trials = study.get_trials(deepcopy=False)
    rows = [
        {
            "number": t.number,
            "state": t.state.name.lower(),
            "value_c": _round(t.value) if t.value is not None else None,
            "params": {k: _round(v) for k, v in t.params.items()},
            **{k: _round(v) for k, v in t.user_attrs.items()},
        }
        for t in trials
    ]
    complete = [t for t in trials if t.state == optuna.trial.TrialState.COMPLETE]
    if not complete:
        raise ValueError(
            f"study {study.study_name}: no trial completed "
            f"({len(trials)} tried: {', '.join(sorted({r['state'] for r in rows}))})"
        )
    best = study.best_trial
    chosen = min(final, key=lambda r: (r["mean_c"], r["trial"])) if final else None
    seeds = ", ".join(map(str, (TRIAL_SEED, *FINALIST_SEEDS)))
    return {
        "study": study.study_name,
        "key": key,
        "variant": problem.base.variant,
        "objective": "validation rolling 24 h MAE [C] (test span never read)",
        "selection": (
            f"the lowest mean validation MAE over seeds {seeds} among {len(final)} finalists "
            "(the best trials and the base settings)"
            if final
            else f"the best trial (seed {TRIAL_SEED})"
        ),
        "best_params": dict(chosen["params"] if chosen else best.params),
        "best_value_c": _round(chosen["mean_c"] if chosen else best.value),
        "best_trial": chosen["trial"] if chosen else best.number,
        "study_best_trial": best.number,
        "study_best_value_c": _round(best.value),
        "finalists": final or [],
        "n_trials": len(trials),
        "n_complete": len(complete),
        "n_pruned": sum(t.state == optuna.trial.TrialState.PRUNED for t in trials),
        "n_failed": sum(t.state == optuna.trial.TrialState.FAIL for t in trials),
        "max_trv_ch": max(float(t.user_attrs.get("trv_ch", 0.0)) for t in complete),
        "max_wrong_sign_fraction": max(
            float(t.user_attrs.get("wrong_sign_fraction") or 0.0) for t in complete
        ),
        "seconds": round(seconds, 1),
        "space": [dataclasses.asdict(p) for p in problem.space],
        "base": problem.base.to_dict(),
        "spans": {k: v for k, v in problem.fit_spans.to_dict().items() if k != "test"},
        "importances": importances(study),
        "trials": rows,
    }


def importances(study: optuna.Study) -> dict[str, float]:
    """fANOVA importance of each searched field (seeded); {} with under two completed trials."""
    complete = study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,))
    if len(complete) < 2:
        return {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        evaluator = optuna.importance.FanovaImportanceEvaluator(seed=0)
        try:
            imp = optuna.importance.get_param_importances(study, evaluator=evaluator)
        except (ValueError, RuntimeError):  # e.g. every completed trial at one point
            return {}
    return {k: round(float(v), 4) for k, v in imp.items()}


def plots(study: optuna.Study, out: Path) -> dict[str, Path]:
    """The optimisation history and the parameter importances as PNGs (matplotlib Agg)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.figure import Figure
    from optuna.visualization import matplotlib as ovm

    out.mkdir(parents=True, exist_ok=True)
    made: dict[str, Path] = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the matplotlib plots still warn as experimental
        axes = {"optimization_history": ovm.plot_optimization_history(study)}
        if importances(study):
            evaluator = optuna.importance.FanovaImportanceEvaluator(seed=0)
            axes["param_importances"] = ovm.plot_param_importances(study, evaluator=evaluator)
    for name, ax in axes.items():
        fig = cast(Figure, ax.figure)
        fig.set_size_inches(8, 4)
        fig.tight_layout()
        made[name] = out / f"{name}.png"
        fig.savefig(made[name], dpi=100)
        plt.close(fig)
    return made


def tuned_config(
    base: ModelConfig, result: dict[str, Any], site_fit: dict[str, Any]
) -> ModelConfig:
    """The fitted settings: the model's defaults, then the study's best, then the site file's
    `[model.fit]` (it wins, key by key), then the run's own variant, seed and threads."""
    return base.replace(**{**result["best_params"], **site_fit})


def tuning_dir(site: str) -> Path:
    """Where a site's studies (optuna.db) and their results (<problem key>.json) live."""
    from pipeline import paths

    return paths.state_dir() / "tuning" / site


def stored(folder: Path, key: str) -> dict[str, Any] | None:
    """The stored result of the tuning problem `key`, or None when it was never tuned."""
    path = folder / f"{key}.json"
    return json.loads(path.read_text()) if path.is_file() else None


def tune(
    site: str,
    clean: pd.DataFrame,
    spans: Spans,
    base: ModelConfig,
    fixed: Sequence[str],
    levels_kw: Sequence[float],
    budget: Budget,
    *,
    folder: Path,
    storage: str | None = None,
    seed: int = 0,
    on_trial: TrialLine | None = None,
    say: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Run (or resume) the site's study, fit its finalists on more seeds, and store its result beside it: `<key>.json` and the
    plots in `<key>/`. `storage` None: the folder's SQLite file."""
    space = search_space(base, fixed)
    if not space:
        raise ValueError(f"nothing to tune for {base.variant}: [model.fit] fixes every field")
    problem = Problem.make(clean, spans, base, space, levels_kw)
    key = problem_key(clean, spans, base, space, levels_kw)
    name = study_name(site, base.variant, key, seed)
    url = storage or sqlite_url(folder)
    t0 = time.perf_counter()
    opened = open_study(url, name, seed)
    before, spent = finished(opened), float(opened.user_attrs.get("seconds_spent", 0.0))
    study = run(problem, url, name, budget, seed, on_trial)
    final = finalists(problem, study, budget, say)
    elapsed = time.perf_counter() - t0
    study.set_user_attr("seconds_spent", spent + elapsed)  # over every call that added to it
    out = summary(study, problem, key, elapsed, final)
    out["study_seconds"] = round(spent + elapsed, 1)
    out |= {
        "site": site,
        "storage": _redacted(url),
        "sampler_seed": seed,
        "reused_trials": before,
        "budget": dataclasses.asdict(budget),
        "fixed_by_site_file": sorted(fixed),
    }
    out["plots"] = {k: str(v) for k, v in plots(study, folder / key).items()}
    folder.mkdir(parents=True, exist_ok=True)
    tmp = folder / f".{key}.json.tmp"
    tmp.write_text(json.dumps(out, indent=1, default=str))
    tmp.replace(folder / f"{key}.json")
    return out


def _redacted(url: str) -> str:
    """A storage URL without its password (it goes into JSON, MLflow and Dagster metadata)."""
    from sqlalchemy.engine import make_url

    return make_url(url).render_as_string(hide_password=True)
