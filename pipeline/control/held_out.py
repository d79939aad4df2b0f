"""The held-out return: how the checkpoint that ships and the teacher are chosen."""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from pipeline.control.envs import EnvSource
from pipeline.control.episodes import EPISODE_STEPS

Policy = Callable[[np.ndarray], np.ndarray]


def held_out_return(policy: Policy, source: EnvSource) -> float:
    """Mean return of the deterministic `policy` over the held-out episodes: every
    validation-span start day on every ensemble member, the same reward as in training. NaN
    when the validation span holds no episode."""
    return held_out_returns([policy], source)[0]


def held_out_returns(policies: Sequence[Policy], source: EnvSource) -> list[float]:
    """`held_out_return` of each policy, all in one batch: the model steps once for every
    policy's episodes (a teacher search is 37 policies; one at a time it is 37 x the model's
    per-step overhead). Each env's trajectory depends only on its own start, member and
    actions, so a policy's return is the one it has alone, up to the float rounding of the
    batched kernels."""
    starts = source.data.val_starts
    if len(starts) == 0:
        return [float("nan")] * len(policies)
    members = np.arange(len(source.bundles))
    n = len(starts) * len(members)  # one policy's episodes
    k = len(policies)
    core = source.core(n * k)
    obs = core.reset(np.tile(np.repeat(starts, len(members)), k), np.tile(members, len(starts) * k))
    total = np.zeros(core.num_envs)
    for _ in range(EPISODE_STEPS):
        action = np.concatenate([p(obs[i * n : (i + 1) * n]) for i, p in enumerate(policies)])
        out = core.step(action)
        total += out.reward
        obs = out.obs
    return [float(total[i * n : (i + 1) * n].mean()) for i in range(k)]
