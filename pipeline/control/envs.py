"""The zone environment in three APIs over one `ZoneCore`:

- `ZoneEnv`: a `gymnasium.Env` (one zone), registered as `ThermoPilot/Zone-v0`;
- `ZoneVectorEnv`: its `vector_entry_point`, so `gymnasium.make_vec("ThermoPilot/Zone-v0",
  num_envs=N, vectorization_mode="vector_entry_point", source=...)` steps N zones in one call
  (same-step autoreset: on truncation the returned observation is the next episode's first);
- `ZoneVecEnv`: a stable-baselines3 `VecEnv` (autoreset, `terminal_observation`,
  `TimeLimit.truncated`), what SAC trains on.

`source` is an `EnvSource`: the episode data, the ensemble, and the reward settings.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env.base_vec_env import VecEnv

from pipeline.control.core import StepOutput, ZoneCore
from pipeline.control.episodes import EPISODE_STEPS, EpisodeData
from pipeline.control.reward import DEFAULT, RewardWeights
from pipeline.hvac import agent_io
from pipeline.hvac.prior_policy import PriorSettings
from pipeline.modnn.train import ModelBundle

ENV_ID = "ThermoPilot/Zone-v0"


@dataclass(frozen=True)
class EnvSource:
    data: EpisodeData
    bundles: list[ModelBundle]
    weights: RewardWeights = DEFAULT
    penalty_per_f: float = 0.0
    action_support: bool = False
    margin_c: float = 0.0
    extra: dict[str, Any] = field(default_factory=dict)
    residual_scale: float = 0.0
    rules: PriorSettings | None = None  # what a residual is on (None: the hand rules)

    def core(self, num_envs: int, seed: int = 0) -> ZoneCore:
        return ZoneCore(
            self.data,
            self.bundles,
            num_envs,
            self.weights,
            self.penalty_per_f,
            self.action_support,
            seed,
            self.margin_c,
            self.residual_scale,
            self.rules,
        )


def observation_space(n: int | None = None) -> spaces.Box:
    shape = (agent_io.N_OBS,) if n is None else (n, agent_io.N_OBS)
    return spaces.Box(-np.inf, np.inf, shape=shape, dtype=np.float32)


def action_space(n: int | None = None) -> spaces.Box:
    shape = (agent_io.N_ACTIONS,) if n is None else (n, agent_io.N_ACTIONS)
    return spaces.Box(-1.0, 1.0, shape=shape, dtype=np.float32)


def _info(out: StepOutput, i: int | slice) -> dict[str, Any]:
    return {
        "coil_load_w": out.air.coil_load_w[i],
        "zone_load_w": out.air.zone_load_w[i],
        "ensemble_spread_c": out.spread_c[i],
        "zone_temp_c": out.next_temp_c[i],
    }


class ZoneEnv(gym.Env):
    """One zone inside the learned model; episodes of 192 steps (truncated, never terminated)."""

    metadata: dict[str, Any] = {"render_modes": []}

    def __init__(self, source: EnvSource, seed: int = 0) -> None:
        self.core = source.core(1, seed)
        self.observation_space = observation_space()
        self.action_space = action_space()

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        if seed is not None:
            self.core.seed_rng(seed)
        return self.core.reset()[0], {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        out = self.core.step(np.asarray(action)[None])
        return out.obs[0], float(out.reward[0]), False, out.truncated, _info(out, 0)


class ZoneVectorEnv(gym.vector.VectorEnv):
    """N zones in one call (gymnasium's vector API, same-step autoreset)."""

    metadata: dict[str, Any] = {"autoreset_mode": gym.vector.AutoresetMode.SAME_STEP}

    def __init__(self, source: EnvSource, num_envs: int = 1, seed: int = 0, **_: Any) -> None:
        self.core = source.core(num_envs, seed)
        self.num_envs = num_envs
        self.single_observation_space, self.single_action_space = (
            observation_space(),
            action_space(),
        )
        self.observation_space = observation_space(num_envs)
        self.action_space = action_space(num_envs)

    def reset(
        self, *, seed: int | list[int] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        if seed is not None:
            self.core.seed_rng(seed if isinstance(seed, int) else seed[0])
        return self.core.reset(), {}

    def step(self, actions: np.ndarray) -> tuple[Any, ...]:
        out = self.core.step(actions)
        truncated = np.full(self.num_envs, out.truncated)
        info = _info(out, slice(None))
        obs = out.obs
        if out.truncated:
            info = {**info, "final_obs": out.obs, "_final_obs": truncated.copy()}
            obs = self.core.reset()
        return obs, out.reward, np.zeros(self.num_envs, bool), truncated, info


class ZoneVecEnv(VecEnv):
    """The same core as a stable-baselines3 VecEnv."""

    def __init__(self, source: EnvSource, num_envs: int = 1, seed: int = 0) -> None:
        self.core = source.core(num_envs, seed)
        self.render_mode = None
        super().__init__(num_envs, observation_space(), action_space())
        self._actions: np.ndarray | None = None

    def reset(self) -> np.ndarray:
        seed = self._seeds[0]
        if seed is not None:
            self.core.seed_rng(seed)
        self._reset_seeds()
        return self.core.reset()

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        assert self._actions is not None, "step_async first"
        out = self.core.step(self._actions)
        self.last = out  # the step's air side and terms for all envs (per-env dicts are slow)
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        dones = np.full(self.num_envs, out.truncated)
        obs = out.obs
        if out.truncated:
            for i, info in enumerate(infos):
                info["terminal_observation"] = out.obs[i]
                info["TimeLimit.truncated"] = True
            obs = self.core.reset()
        return obs, out.reward, dones, infos

    def close(self) -> None:
        return None

    def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
        return [getattr(self, attr_name) for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
        setattr(self, attr_name, value)

    def env_method(self, method_name: str, *args: Any, indices: Any = None, **kw: Any) -> list[Any]:
        return [getattr(self, method_name)(*args, **kw) for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class: type, indices: Any = None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]


def register() -> None:
    """Register ThermoPilot/Zone-v0 with gymnasium (idempotent)."""
    if ENV_ID not in gym.registry:
        gym.register(
            id=ENV_ID,
            entry_point="pipeline.control.envs:ZoneEnv",
            vector_entry_point="pipeline.control.envs:ZoneVectorEnv",
            max_episode_steps=EPISODE_STEPS,
        )


register()
