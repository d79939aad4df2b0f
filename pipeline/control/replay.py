"""Hybrid replay (paper §2.3: training mixes measured transitions with simulated ones).

The measured transitions of the train span are kept apart from the simulated ones, so a fixed
share of every batch is real operation however many simulated transitions pile up. Used as
SAC's `replay_buffer_class`, with `replay_buffer_kwargs={"measured": ..., "measured_share": ...}`.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.type_aliases import ReplayBufferSamples

from pipeline.control.episodes import MeasuredTransitions


class HybridReplayBuffer(ReplayBuffer):
    def __init__(
        self,
        *args: Any,
        measured: MeasuredTransitions | None = None,
        measured_share: float = 0.0,
        **kwargs: Any,
    ) -> None:
        super().__init__(*args, **kwargs)
        if not 0.0 <= measured_share < 1.0:
            raise ValueError(f"measured_share must be in [0, 1), got {measured_share}")
        if measured_share > 0 and (measured is None or len(measured.rewards) == 0):
            raise ValueError("measured_share > 0 needs measured transitions")
        self.measured, self.measured_share = measured, measured_share
        self.rng = np.random.default_rng(0)

    def n_measured(self, batch_size: int) -> int:
        return int(round(self.measured_share * batch_size))

    def sample(self, batch_size: int, env: Any = None) -> ReplayBufferSamples:
        k = self.n_measured(batch_size)
        simulated = super().sample(batch_size - k, env)
        if k == 0 or self.measured is None:
            return simulated
        m = self.measured
        idx = self.rng.integers(0, len(m.rewards), size=k)

        def t(a: np.ndarray) -> torch.Tensor:
            return torch.as_tensor(np.asarray(a, dtype=np.float32), device=self.device)

        real = ReplayBufferSamples(
            observations=t(m.obs[idx]),
            actions=t(m.actions[idx]),
            next_observations=t(m.next_obs[idx]),
            dones=t(np.zeros((k, 1))),  # logged operation never terminates
            rewards=t(m.rewards[idx, None]),
        )
        return ReplayBufferSamples(
            *[torch.cat([s, r]) for s, r in zip(simulated[:5], real[:5], strict=True)]
        )
