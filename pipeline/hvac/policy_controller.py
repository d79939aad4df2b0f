"""A policy over the agent's observation vector as an hvac `Controller`.

The same adapter drives the closed-loop evaluation (a torch/SB3 policy) and the deployable
bundle (an ONNX policy): observation from the BMS points and the previous action, action in
[-1, 1]^3 -> setpoints -> the site's clip with minimum outdoor air, as in training.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from pipeline.hvac import agent_io
from pipeline.hvac.agent_io import setpoints
from pipeline.hvac.ahu import AhuAction, SiteObservation
from pipeline.hvac.comfort import local_hour
from pipeline.hvac.comfort_guard import guard
from pipeline.hvac.prior_policy import PriorSettings
from pipeline.site.config import Actuators, Comfort

Policy = Callable[[np.ndarray], np.ndarray]  # (N, N_OBS) float32 -> (N, 3) in [-1, 1]


class PolicyController:
    """Keeps the previous action (part of the observation), as the training environment does.

    With `guard_band_k` > 0 the comfort guard (`hvac/comfort_guard.py`) runs on each step, as
    it does in the deployable bundle; `guarded` counts the steps it took over."""

    def __init__(
        self,
        policy: Policy,
        comfort: Comfort,
        limits: Actuators,
        guard_band_k: float = 0.0,
        rules: PriorSettings | None = None,
    ) -> None:
        self.policy, self.comfort, self.limits = policy, comfort, limits
        self.guard_band_k, self.rules = guard_band_k, rules
        self.prev = np.zeros(agent_io.N_ACTIONS)
        self.steps = self.guarded = 0

    def observe(self, obs: SiteObservation) -> np.ndarray:
        return agent_io.observation(
            obs.zone_temp_c,
            obs.outdoor_temp_c,
            obs.solar_w_m2,
            obs.occupancy,
            local_hour(obs.local_time),
            self.prev,
            self.comfort,
        )

    def act(self, obs: SiteObservation) -> AhuAction:
        vec = self.observe(obs)
        a = np.clip(np.asarray(self.policy(vec), float).reshape(-1)[:3], -1, 1)
        hour = local_hour(obs.local_time)
        a, why = guard(
            a,
            vec,
            hour,
            obs.zone_temp_c,
            obs.outdoor_temp_c,
            self.comfort,
            self.limits,
            self.guard_band_k,
            self.rules,
        )
        self.steps += 1
        self.guarded += why is not None
        self.prev = a
        return setpoints(a, hour, self.comfort, self.limits, obs.zone_temp_c, obs.outdoor_temp_c)
