"""A policy over the agent's observation vector as an hvac `Controller`.

The same adapter drives the closed-loop evaluation (a torch/SB3 policy) and the deployable
bundle (an ONNX policy): observation from the BMS points and the previous action, action in
[-1, 1]^3 -> setpoints -> the site's clip with minimum outdoor air, as in training.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from pipeline.hvac import agent_io
from pipeline.hvac.ahu import (
    AhuAction,
    SiteObservation,
    clip_arrays,
    coil_deadband,
    mixed_temp_c,
)
from pipeline.hvac.comfort import local_hour, occupied_array
from pipeline.site.config import Actuators, Comfort

Policy = Callable[[np.ndarray], np.ndarray]  # (N, N_OBS) float32 -> (N, 3) in [-1, 1]


def setpoints(
    action: np.ndarray,
    hour: float,
    comfort: Comfort,
    limits: Actuators,
    zone_temp_c: float,
    outdoor_temp_c: float,
) -> AhuAction:
    """A normalised action as the AHU setpoints the site accepts at this local hour and these
    zone and outdoor temperatures (the supply action is relative to the mixed air); a supply
    setpoint inside the coil deadband around the mixed air becomes the mixed air (both coils
    off), as in the training environment."""
    occupied = occupied_array(np.array([hour]), comfort)
    wanted = agent_io.to_setpoints(action, limits, zone_temp_c, outdoor_temp_c, occupied)
    q_sup, q_out, t_sup = clip_arrays(*wanted, limits, occupied, min_outdoor_air=True)
    t_sup = coil_deadband(t_sup, mixed_temp_c(q_sup, q_out, zone_temp_c, outdoor_temp_c))
    t_sup = np.clip(t_sup, limits.supply_temp_min_c, limits.supply_temp_max_c)
    return AhuAction(float(q_sup[0]), float(q_out[0]), float(t_sup[0]))


class PolicyController:
    """Keeps the previous action (part of the observation), as the training environment does."""

    def __init__(self, policy: Policy, comfort: Comfort, limits: Actuators) -> None:
        self.policy, self.comfort, self.limits = policy, comfort, limits
        self.prev = np.zeros(agent_io.N_ACTIONS)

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
        a = np.clip(np.asarray(self.policy(self.observe(obs)), float).reshape(-1)[:3], -1, 1)
        self.prev = a
        hour = local_hour(obs.local_time)
        return setpoints(a, hour, self.comfort, self.limits, obs.zone_temp_c, obs.outdoor_temp_c)
