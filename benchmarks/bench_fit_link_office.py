"""Training speed of ThermoPilot's PI-ModNN on the real office data, and of the reference package.

    python benchmarks/bench_fit_link_office.py [--variant pimodnn] [--seed 0] [--threads 1]
                                              [--reference | --no-reference]

Prints training seconds, seconds per epoch and training windows per second on the 30/7/15-day
split of ../shared/data/link_office_2021. When a virtual environment with the reference
implementation exists (default path benchmarks/.venv-modnn, or $MODNN_VENV), the same is
measured for it on the same 30 training days (its own random validation split, its defaults,
CPU, one thread) and the ratio is printed. Create that environment once with:

    python3.11 -m venv benchmarks/.venv-modnn
    echo '*' > benchmarks/.venv-modnn/.gitignore
    benchmarks/.venv-modnn/bin/pip install modnn==3.2.0 torch==2.13.0 "matplotlib<3.9"

(modnn 3.2.0 calls Axes.plot_date during training, which matplotlib 3.9 removed.)

Run it niced on a shared machine: the reference takes several minutes.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import docs_page

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

TRAIN_DAYS, VAL_DAYS, TEST_DAYS = 30, 7, 15

# Runs inside the reference venv; argv: csv, out_dir, seed, threads, train days, test days.
# Prints one JSON line.
_REFERENCE = r"""
import json, random, sys, time
import numpy as np, torch
csv, out = sys.argv[1], sys.argv[2]
seed, threads, train_days, test_days = (int(v) for v in sys.argv[3:7])
torch.set_num_threads(threads)
random.seed(seed); np.random.seed(seed); torch.manual_seed(seed)
import matplotlib; matplotlib.use("Agg")
from modnn import Mod, get_config
args = get_config({"datapath": csv, "device": "cpu", "output_dir": out, "startday": 0,
                   "trainday": train_days, "testday": test_days, "plott": "none"})
mod = Mod(args=args)
mod.data_ready()
n_windows = sum(len(dl.dataset) for dl in mod.dataset.TrainLoader)
t0 = time.perf_counter()
mod.train()
secs = time.perf_counter() - t0
epochs = len(mod.train_log["train_total_losses"])
print("RESULT " + json.dumps({"train_seconds": secs, "epochs": epochs, "n_train_windows": n_windows}))
"""


def reference_venv() -> Path:
    return Path(os.environ.get("MODNN_VENV", ROOT / "benchmarks" / ".venv-modnn"))


def bench_ours(variant: str, seed: int, threads: int) -> dict:
    from pipeline.consistency.evaluate import evaluate
    from pipeline.datasets import load_link_office
    from pipeline.modnn import rollout
    from pipeline.modnn.config import ModelConfig
    from pipeline.modnn.train import fit
    from pipeline.modnn.windows import split_spans

    df = load_link_office()
    spans = split_spans(df, TRAIN_DAYS, VAL_DAYS, TEST_DAYS)
    res = fit(df, spans, ModelConfig(variant=variant, seed=seed, threads=threads))  # type: ignore[arg-type]
    s = res.summary()
    m = evaluate(res.bundle, df, spans, jacobian=False)
    return {
        "best_epoch": s["best_epoch"],
        "mae_c": m["mae_c"],
        "mae_by_lead_c": m["mae_by_lead_c"],
        "step_loop": "c" if rollout.available() else "torch",
        "train_seconds": s["train_seconds"],
        "epochs": s["epochs"],
        "seconds_per_epoch": s["seconds_per_epoch"],
        "windows_per_second": s["train_windows_per_second"],
        "n_train_windows": s["n_train_windows"],
    }


def bench_reference(seed: int, threads: int) -> dict | None:
    py = reference_venv() / "bin" / "python"
    if not py.is_file():
        return None
    from pipeline.datasets import load_link_office

    df = load_link_office()
    local = df["ts_utc"].dt.tz_convert("America/New_York").dt.tz_localize(None)
    ref = df.assign(time=local).set_index("time")[
        ["zone_temp_c", "outdoor_temp_c", "solar_w_m2", "occupancy", "hvac_load_w"]
    ]
    ref.columns = ["temp_room", "temp_amb", "solar", "occ", "phvac"]
    with tempfile.TemporaryDirectory() as tmp:
        csv = Path(tmp) / "link_office_ref.csv"
        ref.to_csv(csv)
        env = {**os.environ, "OMP_NUM_THREADS": str(threads), "MPLBACKEND": "Agg"}
        t0 = time.perf_counter()
        proc = subprocess.run(
            [str(py), "-c", _REFERENCE, str(csv), str(Path(tmp) / "out")]
            + [str(v) for v in (seed, threads, TRAIN_DAYS, TEST_DAYS)],
            capture_output=True,
            text=True,
            env=env,
            cwd=tmp,
            check=False,
        )
        wall = time.perf_counter() - t0
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")]
    if proc.returncode != 0 or not lines:
        print(
            f"reference run failed (rc {proc.returncode}):\n{proc.stderr[-2000:]}", file=sys.stderr
        )
        return None
    r = json.loads(lines[-1][len("RESULT ") :])
    r["seconds_per_epoch"] = r["train_seconds"] / max(r["epochs"], 1)
    r["windows_per_second"] = r["n_train_windows"] * r["epochs"] / max(r["train_seconds"], 1e-9)
    r["wall_seconds"] = wall
    return r


def _line(name: str, r: dict) -> str:
    return (
        f"{name:<22} train {r['train_seconds']:7.1f} s  {r['epochs']:3d} epochs  "
        f"{r['seconds_per_epoch']:6.2f} s/epoch  {r['windows_per_second']:9.0f} windows/s  "
        f"({r['n_train_windows']} training windows)"
    )


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--variant", default="pimodnn")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--reference", action=argparse.BooleanOptionalAction, default=True)
    args = ap.parse_args()
    from pipeline.datasets import link_office_csv

    if not link_office_csv().is_file():
        print(f"skipped: real data not found at {link_office_csv()}")
        return 0
    ours = bench_ours(args.variant, args.seed, args.threads)
    print(_line(f"thermopilot {args.variant}", ours))
    lead = ", ".join(f"{k} {v:.3f}" for k, v in ours["mae_by_lead_c"].items())
    print(
        f"{'':<22} best epoch {ours['best_epoch']}, test MAE {ours['mae_c']:.3f} C ({lead}), "
        f"step loop: {ours['step_loop']}"
    )
    page = {k: ours[k] for k in ours if not isinstance(ours[k], list)}
    if not args.reference:
        docs_page.write("bench_fit_link_office", "One fit of the real office (30/7/15 days)", page)
        return 0
    ref = bench_reference(args.seed, args.threads)
    if ref is not None:
        page["reference_modnn_3.2.0"] = {k: v for k, v in ref.items() if not isinstance(v, list)}
    docs_page.write("bench_fit_link_office", "One fit of the real office (30/7/15 days)", page)
    if ref is None:
        print(
            f"reference modnn==3.2.0: not run (no venv at {reference_venv()}; see this file's docstring)"
        )
        return 0
    print(_line("reference modnn 3.2.0", ref))
    print(
        "note: the reference trains on shorter windows (48-step encoder, decoders of 4..48 steps "
        "by default), ours on full 96+96-step free-run windows"
    )
    print(
        f"ratio (reference / ours): training time {ref['train_seconds'] / ours['train_seconds']:.1f}x, "
        f"s/epoch {ref['seconds_per_epoch'] / ours['seconds_per_epoch']:.1f}x, "
        f"windows/s {ours['windows_per_second'] / ref['windows_per_second']:.1f}x"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
