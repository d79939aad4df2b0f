"""The held-out return: how the checkpoint that ships and the teacher are chosen."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from pipeline.control.envs import EnvSource
from pipeline.control.episodes import EPISODE_STEPS

Policy = Callable[[np.ndarray], np.ndarray]


def held_out_return(policy: Policy, source: EnvSource) -> float:
    """Mean return of the deterministic `policy` over the held-out episodes: every
    validation-span start day on every ensemble member, the same reward as in training. NaN
    when the validation span holds no episode."""
    return held_out_returns(policy, 1, source)[0]


def held_out_returns(policy: Policy, k: int, source: EnvSource) -> list[float]:
    """`held_out_return` of k policies in one batch, the model stepping once for all: `policy`
    decides for k equal blocks of rows, block i being policy i's episodes (a teacher search is
    37 settings; one batch each costs 37 x the model's per-step overhead). Each env's
    trajectory depends only on its own start, member and actions, so a block's return is the
    one it has alone, up to the float rounding of the batched kernels."""
    starts = source.data.val_starts
    if len(starts) == 0:
        return [float("nan")] * k
    members = np.arange(len(source.bundles))
    n = len(starts) * len(members)  # one policy's episodes
    core = source.core(n * k)
    obs = core.reset(np.tile(np.repeat(starts, len(members)), k), np.tile(members, len(starts) * k))
    total = np.zeros(core.num_envs)
    for _ in range(EPISODE_STEPS):
        out = core.step(policy(obs))
        total += out.reward
        obs = out.obs
    return [float(total[i * n : (i + 1) * n].mean()) for i in range(k)]
