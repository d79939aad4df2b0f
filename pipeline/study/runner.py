"""The prior-value study (paper §2.2.4, §3.1-3.3): five variants x training sizes x seeds on
one fixed test span, then rule importance.

Spans: the test span is fixed at the end of the largest split (max train + val + test days
from the start of the data); the validation span sits right before it; each training size
takes the N days right before validation. So every run is scored on the same test days
with the same validation days, and only the amount of history differs.

Cells are independent: they run in a process pool (spawned, one torch thread each) and
each finished cell is cached as JSON under a key of its configuration and the data's hash,
so a re-run skips what is done.
"""

from __future__ import annotations

import hashlib
import json
import os
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass, field
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import pandas as pd

from pipeline.modnn.config import VARIANTS
from pipeline.modnn.provenance import data_hash
from pipeline.study.rule_importance import ri_table
from pipeline.study.workers import die_with_parent

STUDY_VARIANTS = VARIANTS  # in the order the priors are added
# the two variants whose TRV per epoch the study records (the paper's Figure 14)
CURVE_VARIANTS = ("pimodnn", "lstm")
# the paper's two indices, plus the wrong-sign share of dT/du (TRV can be 0 while signs are wrong)
RI_METRICS = ("mae_c", "trv_ch", "wrong_sign_fraction")
# bump when a change of the model or metrics makes cached cells stale
STUDY_CODE_VERSION = (
    "3"  # 2: the C step loop (other rounding), seed means; 3: gates and gradients in C
)


@dataclass(frozen=True)
class StudyGrid:
    train_days: tuple[int, ...] = (7, 14, 30)
    val_days: int = 7
    test_days: int = 15
    seeds: int = 3
    variants: tuple[str, ...] = STUDY_VARIANTS
    epochs: int | None = None  # cap on epochs (None: the model's default with early stopping)
    workers: int = 2
    curves: bool = True  # record TRV per epoch (the paper's Figure 14) for pimodnn and lstm
    max_train_windows: int | None = None  # per-epoch subsample for long training spans

    def __post_init__(self) -> None:
        if not self.train_days or min(self.train_days) <= 0:
            raise ValueError("train_days must be positive")
        if self.seeds < 1:
            raise ValueError("seeds must be >= 1")
        unknown = set(self.variants) - set(STUDY_VARIANTS)
        if unknown:
            raise ValueError(f"unknown variant(s) {', '.join(sorted(unknown))}")

    def cells(self) -> list[Cell]:
        longest = max(self.train_days)
        return [
            Cell(
                v,
                d,
                s,
                self.val_days,
                self.test_days,
                longest,
                self.epochs,
                self.curves and v in CURVE_VARIANTS,
                self.max_train_windows,
            )
            for d in sorted(self.train_days)
            for s in range(self.seeds)
            for v in self.variants
        ]


@dataclass(frozen=True)
class Cell:
    variant: str
    train_days: int
    seed: int
    val_days: int
    test_days: int
    max_train_days: int  # anchors the fixed validation and test spans
    epochs: int | None
    curves: bool
    max_train_windows: int | None = None

    def key(self, data_hash: str) -> str:
        d = asdict(self)
        if d["max_train_windows"] is None:  # added later: unset, it keeps older cells' keys
            del d["max_train_windows"]
        blob = json.dumps([d, data_hash, STUDY_CODE_VERSION], sort_keys=True)
        return hashlib.sha256(blob.encode()).hexdigest()[:20]


@dataclass
class StudyResult:
    grid: StudyGrid
    runs: list[dict[str, Any]]
    ri: list[dict[str, Any]]
    data_hash: str
    cached: int = 0
    seconds: float = 0.0
    meta: dict[str, Any] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        return {
            "grid": asdict(self.grid),
            "data_hash": self.data_hash,
            "runs": self.runs,
            "ri": self.ri,
            "cached_runs": self.cached,
            "seconds": round(self.seconds, 1),
            **self.meta,
        }


def study_spans(clean: pd.DataFrame, cell: Cell) -> Any:
    """Fixed validation and test spans; this cell's N training days right before them."""
    from pipeline.modnn.windows import spans_from_edges

    ts = pd.DatetimeIndex(clean["ts_utc"])
    t0 = ts[0]
    day = pd.Timedelta(days=1)
    val_start = t0 + cell.max_train_days * day
    edges = [
        val_start - cell.train_days * day,
        val_start,
        val_start + cell.val_days * day,
        val_start + (cell.val_days + cell.test_days) * day,
    ]
    if edges[-1] > ts[-1] + pd.Timedelta(minutes=15):
        have = (ts[-1] - t0) / day
        need = cell.max_train_days + cell.val_days + cell.test_days
        raise ValueError(f"the study needs {need} days of clean data, the data has {have:.1f}")
    return spans_from_edges(ts, edges)


def run_cell(clean_path: str, cell: Cell, levels_kw: Sequence[float]) -> dict[str, Any]:
    """Train and score one cell (runs in a worker process)."""
    import torch

    from pipeline.consistency.evaluate import evaluate
    from pipeline.modnn.config import ModelConfig
    from pipeline.modnn.train import fit

    torch.set_num_threads(1)
    clean = pd.read_parquet(clean_path)
    spans = study_spans(clean, cell)
    cfg = ModelConfig(variant=cell.variant, seed=cell.seed)  # type: ignore[arg-type]
    if cell.epochs is not None:
        cfg = cfg.replace(epochs=cell.epochs)
    if cell.max_train_windows is not None:
        cfg = cfg.replace(max_train_windows=cell.max_train_windows)
    curve: list[dict[str, float]] = []
    epoch_hook = _trv_curve_hook(clean, spans, levels_kw, curve) if cell.curves else None
    result = fit(clean, spans, cfg, epoch_hook=epoch_hook)
    metrics = evaluate(result.bundle, clean, spans, levels_kw=levels_kw)
    run = {
        "variant": cell.variant,
        "train_days": cell.train_days,
        "seed": cell.seed,
        **{
            k: metrics[k]
            for k in (
                "mae_c",
                "rmse_c",
                "mae_by_lead_c",
                "trv_ch",
                "trv_plus_ch",
                "trv_minus_ch",
                "wrong_sign_fraction",
                "n_test_windows",
            )
        },
        "epochs": result.epochs,
        "train_seconds": round(result.train_seconds, 2),
        "history": [
            {
                "epoch": h.epoch,
                "train_loss": h.train_loss,
                "val_loss": h.val_loss,
                "val_mae_c": h.val_mae_c,
            }
            for h in result.history
        ],
        "trv_curve": curve,
    }
    return run


def _trv_curve_hook(
    clean: pd.DataFrame, spans: Any, levels_kw: Sequence[float], out: list[dict[str, float]]
) -> Callable[[int, Any], None]:
    """After each epoch: TRV and test MAE of the current weights on a subsample of windows."""
    from pipeline.consistency.evaluate import evaluate

    def hook(epoch: int, bundle: Any) -> None:
        m = evaluate(bundle, clean, spans, levels_kw=levels_kw, max_windows=64, jacobian=False)
        out.append({"epoch": epoch, "trv_ch": m["trv_ch"], "test_mae_c": m["mae_c"]})

    return hook


def run_study(
    clean: pd.DataFrame,
    grid: StudyGrid,
    cache_dir: Path,
    levels_kw: Sequence[float] = (-4.0, -2.0, 0.0, 2.0, 4.0),
    progress: Callable[[str], None] = print,
) -> StudyResult:
    """Run (or fetch from cache) every cell of the grid, then compute rule importance."""
    start = time.perf_counter()
    cache_dir.mkdir(parents=True, exist_ok=True)
    digest = data_hash(clean)
    clean_path = cache_dir / f"clean-{digest}.parquet"
    if not clean_path.exists():
        clean.to_parquet(clean_path, index=False)
    cells = grid.cells()
    study_spans(clean, cells[0])  # fail fast, before any process starts, if data is short
    runs: dict[Cell, dict[str, Any]] = {}
    todo = []
    for cell in cells:
        f = cache_dir / f"cell-{cell.key(digest)}.json"
        if f.exists():
            runs[cell] = json.loads(f.read_text())
        else:
            todo.append(cell)
    cached = len(runs)
    progress(
        f"study: {len(cells)} runs, {cached} cached, {len(todo)} to train on {grid.workers} worker(s)"
    )
    done_t: list[float] = []
    if todo:
        workers = max(1, min(grid.workers, len(todo), os.cpu_count() or 1))
        with ProcessPoolExecutor(
            workers, mp_context=get_context("spawn"), initializer=die_with_parent
        ) as pool:
            futures = {pool.submit(run_cell, str(clean_path), c, tuple(levels_kw)): c for c in todo}
            for fut in as_completed(futures):
                cell = futures[fut]
                run = fut.result()
                (cache_dir / f"cell-{cell.key(digest)}.json").write_text(json.dumps(run))
                runs[cell] = run
                done_t.append(time.perf_counter())
                left = len(todo) - len(done_t)
                rate = (done_t[-1] - start) / len(done_t)
                progress(
                    f"study: {cell.variant:<8} {cell.train_days:>3} d seed {cell.seed}: "
                    f"MAE {run['mae_c']:.3f} °C, TRV {run['trv_ch']:.4g} °C·h, "
                    f"wrong sign {run['wrong_sign_fraction']:.3%} "
                    f"({len(done_t)}/{len(todo)}, ~{left * rate:.0f} s left)"
                )
    ordered = [runs[c] for c in cells]
    return StudyResult(
        grid, ordered, ri_table(ordered, RI_METRICS), digest, cached, time.perf_counter() - start
    )
