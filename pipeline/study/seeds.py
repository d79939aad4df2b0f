"""One fit per seed, in parallel processes where cores allow, and their mean and spread.

A seed's run is the single-seed fit JSON; `mean` averages every number over the runs (nested
dicts key by key), `spread` is their population standard deviation, and `seeds` lists them.
Workers are spawned (one torch thread each) and read the clean table from a parquet file, so a
seed's numbers do not depend on which worker ran it or on how many ran beside it.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from typing import Any

import numpy as np
import pandas as pd

from pipeline.modnn.config import ModelConfig
from pipeline.study.workers import die_with_parent


def fit_and_score(
    clean: pd.DataFrame, spans: Any, cfg: ModelConfig, levels_kw: Sequence[float], progress: Any
) -> tuple[dict[str, Any], Any, Any]:
    """The single-seed fit: train, evaluate, and the JSON (metrics, summary, provenance)."""
    from pipeline.consistency.report import evaluate_full
    from pipeline.modnn.provenance import provenance
    from pipeline.modnn.train import fit

    result = fit(clean, spans, cfg, progress=progress)
    ev = evaluate_full(result.bundle, clean, spans, levels_kw)
    out = {**ev.metrics, **result.summary(), "seed": cfg.seed}
    out["provenance"] = provenance(clean, cfg, spans)
    return out, result, ev


def _seed_worker(
    clean_path: str, spans_d: dict[str, Any], cfg_d: dict[str, Any], levels: tuple[float, ...]
) -> dict[str, Any]:
    import torch

    from pipeline.modnn.windows import Spans

    torch.set_num_threads(1)
    cfg = ModelConfig.from_dict(cfg_d)
    out, _, _ = fit_and_score(
        pd.read_parquet(clean_path), Spans.from_dict(spans_d), cfg, levels, None
    )
    return out


def run_seeds(
    clean_path: str,
    spans: Any,
    cfg: ModelConfig,
    seeds: Sequence[int],
    levels_kw: Sequence[float],
    workers: int | None = None,
    done: Callable[[dict[str, Any]], None] | None = None,
) -> list[dict[str, Any]]:
    """The single-seed JSON of every seed, in the order of `seeds`."""
    n = workers or max(1, min(len(seeds), os.cpu_count() or 1))
    args = [
        (clean_path, spans.to_dict(), cfg.replace(seed=s).to_dict(), tuple(levels_kw))
        for s in seeds
    ]
    with ProcessPoolExecutor(
        n, mp_context=get_context("spawn"), initializer=die_with_parent
    ) as pool:
        futures = [pool.submit(_seed_worker, *a) for a in args]
        runs = []
        for fut in futures:
            runs.append(fut.result())
            if done is not None:
                done(runs[-1])
    return runs


def _mean_spread(values: list[Any]) -> tuple[Any, Any] | None:
    """(mean, std) of numbers or of dicts of numbers, key by key; None if not numeric."""
    if all(isinstance(v, bool) for v in values):
        return None
    if all(isinstance(v, int | float) and v is not None for v in values):
        a = np.asarray(values, dtype=float)
        return float(a.mean()), float(a.std())
    if all(isinstance(v, dict) for v in values) and values:
        keys = [k for k in values[0] if all(k in v for v in values)]
        pairs = {k: _mean_spread([v[k] for v in values]) for k in keys}
        kept = {k: p for k, p in pairs.items() if p is not None}
        if not kept:
            return None
        return {k: p[0] for k, p in kept.items()}, {k: p[1] for k, p in kept.items()}
    return None


def summarise(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """{seeds, runs, mean, spread}: every number averaged over the seeds, and its std."""
    mean: dict[str, Any] = {}
    spread: dict[str, Any] = {}
    for key in runs[0]:
        values = [r.get(key) for r in runs]
        ms = None if key in ("seed", "provenance") else _mean_spread(values)
        if ms is not None:
            mean[key], spread[key] = ms
        elif all(v == values[0] for v in values):
            mean[key] = values[0]  # the same in every run (variant, spans, levels)
    return {"seeds": [r["seed"] for r in runs], "runs": runs, "mean": mean, "spread": spread}
