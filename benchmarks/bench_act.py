"""Latency of a controller bundle's `act`: median and p99 over many calls, policy and fallback.

    .venv/bin/python benchmarks/bench_act.py [--bundle PATH] [--json PATH] [-n 10000]

Default bundle: the demo's (state/deploy/virtual-office/current); without one, a bundle of a
briefly trained agent on the tests' synthetic zone is made in a temporary folder.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import docs_page
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pipeline import paths  # noqa: E402
from pipeline.deploy.runtime import load_controller  # noqa: E402
from tests.observations import GOOD_OBS, OBS_NOW  # noqa: E402

NOW = OBS_NOW  # 12:00 in New York: occupied
GOOD = GOOD_OBS


def make_bundle_here(folder: Path) -> Path:
    from tests.control_fixtures import small_bundle

    return small_bundle(folder)


def time_calls(controller, obs: dict, n: int) -> np.ndarray:
    out = np.empty(n)
    for i in range(n):
        t0 = time.perf_counter()
        controller.act(obs, now=NOW)
        out[i] = time.perf_counter() - t0
    return out * 1000.0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bundle", type=Path)
    ap.add_argument("--json", type=Path)
    ap.add_argument("-n", type=int, default=10_000)
    args = ap.parse_args()
    demo = paths.state_dir() / "deploy" / "virtual-office" / "current"
    tmp = None
    bundle = args.bundle or (demo if demo.exists() else None)
    if bundle is None:
        tmp = tempfile.TemporaryDirectory()
        bundle = make_bundle_here(Path(tmp.name) / "bundle")
    c = load_controller(bundle)
    for _ in range(200):  # warm-up
        c.act(GOOD, now=NOW)
    policy = time_calls(c, GOOD, args.n)
    fallback = time_calls(c, GOOD | {"zone_temp": float("nan")}, args.n)
    out = {
        "bundle": str(bundle),
        "n": args.n,
        "p50_ms": float(np.percentile(policy, 50)),
        "p99_ms": float(np.percentile(policy, 99)),
        "fallback_p50_ms": float(np.percentile(fallback, 50)),
        "fallback_p99_ms": float(np.percentile(fallback, 99)),
    }
    for k, v in out.items():
        print(f"{k:18s} {v if isinstance(v, str | int) else round(v, 4)}")
    print(f"p99 < 1 ms: {out['p99_ms'] < 1.0 and out['fallback_p99_ms'] < 1.0}")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(out, indent=1))
    docs_page.write("bench_act", "The bundle's act: latency", out)


if __name__ == "__main__":
    main()
