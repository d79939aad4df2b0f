"""The agent's action as a residual on the rules: what runs is the rules' action for the same
observation plus the policy's output times a scale, held to [-1, 1].

Why: a policy trained in a ~3-minute budget inside a learned model approximates the rules'
switches (night flush on, coil off, the integrating loop's ramp) with a smooth network and
ends behind them (measured: 12.0 % electric saving against the rules' 13.4 % on the office's
train and validation days). On the rules, the untrained policy (output 0) is the rules
exactly, and training only has to find where to depart from them. The same composition runs
in the training environment, the closed-loop evaluation and the deployable bundle. Pure numpy.
"""

from __future__ import annotations

import numpy as np

from pipeline.hvac.prior_policy import PriorSettings, prior_action
from pipeline.site.config import Actuators, Comfort


def on_rules(
    obs: np.ndarray,
    residual: np.ndarray,
    comfort: Comfort,
    limits: Actuators,
    scale: float,
    rules: PriorSettings | None = None,
) -> np.ndarray:
    """(N, 3) actions in [-1, 1]: the rules' for the (N, N_OBS) observations plus `scale` times
    the (N, 3) residuals (each in [-1, 1]). `rules`: the rules' settings (None: the hand
    rules; an agent with a teacher runs on the teacher's, `control/teacher.py`)."""
    r = np.clip(np.asarray(residual, dtype=float).reshape(-1, 3), -1.0, 1.0)
    base = prior_action(obs, comfort, limits, rules)
    return np.clip(base + scale * r, -1.0, 1.0)


def reaching(action: np.ndarray, rules: np.ndarray, scale: float) -> np.ndarray:
    """The (N, 3) residuals in [-1, 1] that bring the `rules`' actions closest to `action` at
    this `scale` (> 0): the inverse of `on_rules` where the action is within reach."""
    return np.clip((np.asarray(action, float) - np.asarray(rules, float)) / scale, -1.0, 1.0)
