"""The comfort guard: feedback from the measured zone that a learned policy cannot override.

A policy trained inside a learned model is only as good as the model on the days it meets.
On a day hotter than any it trained on, the model under-predicts the load, the policy rides
the upper bound as it learned to, and the real zone crosses it. The guard closes the loop on
the measured zone temperature: within `band_k` of a bound in force, the zone gets at least
the conditioning the rule-based prior (`prior_policy`) would give it:

- near the upper bound, the action whose zone load is the more cooling of the two;
- near the lower bound, the more heating of the two;
- elsewhere (and with `band_k` 0) the policy's own action.

It adds nothing the site does not measure, so it runs the same way in the closed-loop
evaluation and in the deployable bundle (`deploy/runtime.py`). Pure numpy, one step at a time.
"""

from __future__ import annotations

import numpy as np

from pipeline.hvac import agent_io
from pipeline.hvac.agent_io import setpoints
from pipeline.hvac.ahu import supply_load_w
from pipeline.hvac.comfort import comfort_bounds
from pipeline.hvac.prior_policy import PriorSettings, prior_action
from pipeline.site.config import Actuators, Comfort


def guard(
    action: np.ndarray,
    obs: np.ndarray,
    hour: float,
    zone_temp_c: float,
    outdoor_temp_c: float,
    comfort: Comfort,
    limits: Actuators,
    band_k: float,
    rules: PriorSettings | None = None,
) -> tuple[np.ndarray, str | None]:
    """(the action to run, why the guard took over or None) for one normalised `action` and
    its observation vector `obs` (1, N_OBS) at this local hour and these temperatures.
    `rules`: the settings of the rules the policy runs on (None: the hand rules)."""
    if band_k <= 0.0:
        return action, None
    low, high = comfort_bounds(hour, comfort)
    near_high = zone_temp_c >= high - band_k
    near_low = zone_temp_c <= low + band_k
    if not (near_high or near_low):
        return action, None
    o = np.asarray(obs).reshape(1, agent_io.N_OBS)
    theirs_action = prior_action(o, comfort, limits, rules)[0]

    def zone_load(a: np.ndarray) -> float:
        sp = setpoints(a, hour, comfort, limits, zone_temp_c, outdoor_temp_c)
        return float(supply_load_w(sp.supply_airflow_m3s, sp.supply_temp_c, zone_temp_c))

    mine, theirs = zone_load(action), zone_load(theirs_action)
    if near_high and theirs < mine:
        why = f"zone {zone_temp_c:.2f} degC within {band_k:g} K of {high:g}: rules cool"
        return theirs_action, why
    if near_low and theirs > mine:
        why = f"zone {zone_temp_c:.2f} degC within {band_k:g} K of {low:g}: rules heat"
        return theirs_action, why
    return action, None
