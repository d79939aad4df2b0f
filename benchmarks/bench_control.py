"""Control speed: the environment's steps/s (single and batched) and SAC's updates/s against
stable-baselines3's default single-env set-up on the same environment, in the same run.

    .venv/bin/python benchmarks/bench_control.py [--json PATH] [--seconds S]

The zone is the synthetic one of the tests (a randomised constrained PI-ModNN over a small
clean table): speed does not depend on the weights. `--demo-seconds` also times a demo-sized
training run (the demo's SacConfig) with the guard off (lambda = 0, one member) and on.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from pathlib import Path

import docs_page
import numpy as np
import torch
from stable_baselines3.common.callbacks import BaseCallback

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pipeline.control.envs import EnvSource, ZoneEnv, ZoneVecEnv  # noqa: E402
from pipeline.control.sac import SacConfig, make_agent  # noqa: E402
from tests.control_fixtures import zone  # noqa: E402


def env_steps_per_s(source: EnvSource, n: int, seconds: float) -> float:
    env = ZoneVecEnv(source, n)
    env.reset()
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (64, n, 3)).astype(np.float32)
    steps, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        env.step(actions[steps % 64])
        steps += 1
    return steps * n / (time.perf_counter() - t0)


class _Window(BaseCallback):
    """Times `seconds` of learning once updates have started, then stops the run."""

    def __init__(self, seconds: float) -> None:
        super().__init__()
        self.seconds, self.t0, self.u0, self.n0 = seconds, 0.0, 0, 0
        self.rate: dict[str, float] = {}

    def _on_step(self) -> bool:
        m = self.model
        if m._n_updates == 0:
            return True
        if not self.t0:
            self.t0, self.u0, self.n0 = time.perf_counter(), m._n_updates, m.num_timesteps
            return True
        dt = time.perf_counter() - self.t0
        if dt < self.seconds:
            return True
        self.rate = {
            "updates_per_s": (m._n_updates - self.u0) / dt,
            "transitions_per_s": (m.num_timesteps - self.n0) / dt,
        }
        return False


def sac_rate(agent, seconds: float) -> dict[str, float]:
    """Updates/s and transitions/s in one learn() call, warm-up excluded."""
    window = _Window(seconds)
    agent.learn(total_timesteps=10**9, callback=window)
    return window.rate


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", type=Path)
    ap.add_argument("--seconds", type=float, default=10.0, help="wall time per measurement")
    ap.add_argument("--demo-seconds", type=float, default=0.0, help="time a demo-sized run too")
    args = ap.parse_args()
    torch.set_num_threads(2)
    _, _, _, data, bundles = zone(days=40, members=3)
    ours = SacConfig()
    source = EnvSource(data, bundles[: ours.ensemble], penalty_per_f=ours.penalty_per_f)
    out: dict[str, object] = {"threads": torch.get_num_threads(), "ensemble": ours.ensemble}
    out["env_steps_per_s_single"] = env_steps_per_s(source, 1, args.seconds / 2)
    out["env_steps_per_s_batched"] = {
        n: env_steps_per_s(source, n, args.seconds / 2) for n in (64, 256, 1024)
    }
    agent, _ = make_agent(source, replace(ours, learning_starts=4096))
    r = sac_rate(agent, args.seconds)
    out["sac_updates_per_s"], out["sac_transitions_per_s"] = (
        r["updates_per_s"],
        r["transitions_per_s"],
    )
    from stable_baselines3 import SAC

    default = SAC("MlpPolicy", ZoneEnv(source), seed=0, device="cpu", learning_starts=256)
    d = sac_rate(default, args.seconds)
    out["sb3_default_updates_per_s"] = d["updates_per_s"]
    out["sb3_default_transitions_per_s"] = d["transitions_per_s"]
    out["updates_ratio"] = out["sac_updates_per_s"] / max(d["updates_per_s"], 1e-9)  # type: ignore[operator]
    out["transitions_ratio"] = out["sac_transitions_per_s"] / max(d["transitions_per_s"], 1e-9)  # type: ignore[operator]
    if args.demo_seconds:
        for name, cfg, src in (
            (
                "guard_off",
                replace(ours, penalty_per_f=0.0, ensemble=1),
                EnvSource(data, bundles[:1]),
            ),
            ("guard_on", ours, source),
        ):
            a, _ = make_agent(src, replace(cfg, learning_starts=4096))
            out[f"{name}_updates_per_s"] = sac_rate(a, args.demo_seconds)["updates_per_s"]
    for k, v in out.items():
        print(f"{k:32s} {v if not isinstance(v, float) else round(v, 1)}")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(out, indent=1))
    docs_page.write("bench_control", "Control: env steps and SAC updates per second", out)


if __name__ == "__main__":
    main()
