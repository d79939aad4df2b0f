"""The held-out return: how the checkpoint that ships and the teacher are chosen."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from pipeline.control.envs import EnvSource
from pipeline.control.episodes import EPISODE_STEPS


def held_out_return(policy: Callable[[np.ndarray], np.ndarray], source: EnvSource) -> float:
    """Mean return of the deterministic `policy` over the held-out episodes: every
    validation-span start day on every ensemble member, the same reward as in training. NaN
    when the validation span holds no episode."""
    starts = source.data.val_starts
    if len(starts) == 0:
        return float("nan")
    members = np.arange(len(source.bundles))
    core = source.core(len(starts) * len(members))
    obs = core.reset(np.repeat(starts, len(members)), np.tile(members, len(starts)))
    total = np.zeros(core.num_envs)
    for _ in range(EPISODE_STEPS):
        out = core.step(policy(obs))
        total += out.reward
        obs = out.obs
    return float(total.mean())
