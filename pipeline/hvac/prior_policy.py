"""A rule-based policy over the agent's observation vector: the prior SAC starts from.

The rules a controls engineer would write for an AHU-VAV zone, in the agent's own interface
(observation in, normalised action out), so they run wherever a policy runs (the training
environment, the closed loop, inside the learned model) and the agent can be regularised
towards them (`control/sac.py`):

- cooling: an integrating loop on the zone temperature asks for a cooling power that holds
  the zone a small margin under the upper bound in force (not mid-band, where Guideline 36's
  setpoint sits); the loop's state is the cooling the previous action delivered, read back
  from the observation (its previous-action columns), so the rules stay a function of the
  observation;
- that cooling is delivered at the least electric power: over supply temperatures and the
  minimum or all outdoor air, the airflow that delivers it, the coil over its COP and the
  cube-law fan (`cheapest_supply`); this is the economizer (all outdoor air when it is the
  cheaper way) and the supply-air reset (a low supply temperature spares fan power, a higher one
  the coil when the outdoor air is cool) of one rule;
- heating: minimum airflow with the discharge up to 11 K above the zone;
- unoccupied: fan off, except night flushing (outdoor air, coil off) while the outdoor air is
  well below the zone and the zone is above the pre-cool target, and the setback/setup loop;
- the last hours before occupancy: cool towards the coming occupied bound (optimal start).

The plant the rules assume is the reference one (COP 3 both ways, a fan of 250 W per 0.28 m3/s
at the site's maximum airflow): the deployable bundle runs them too, and carries no plant.
Pure numpy, batched over the first axis.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, fields
from typing import Any, cast

import numpy as np

from pipeline.constants import RHO_CP
from pipeline.hvac import agent_io
from pipeline.hvac.ahu import clip_arrays, mixed_temp_c
from pipeline.hvac.comfort import bounds_array, occupied_array
from pipeline.hvac.energy import Plant, coil_electric_w, fan_power_w
from pipeline.site.config import Actuators, Comfort, PlantSettings


@dataclass(frozen=True)
class PriorSettings:
    """The hand rules' settings. The margin and gain were chosen on the virtual office's train
    and validation days (2025-07-01 .. 08-06, never the test days) against Guideline 36 with its
    economizer (`benchmarks/choose_rules.py`: the largest saving at a tenth of the comfort
    limit): electric saving 6.5 % at 0.078 degC*h/day with the earlier rules (a proportional
    band and fixed airflow stages), 13.4 % at 0.004 with these."""

    cool_margin_k: float = 0.15
    """the cooling loop holds the zone this far under the upper bound in force ..."""
    cool_gain: float = 0.7
    """... adding, per K above that and per step, this share of the zone's design cooling
    (the maximum airflow from the zone at the upper bound down to the coldest supply)"""
    cool_release_k: float = 0.5
    """and lets go (the coil off) once the zone is this far under its target"""
    heat_above_low_k: float = 0.5
    flush_margin_k: float = 2.0
    """night flushing needs the outdoor air this much below the zone"""
    flush_above_low_k: float = 0.8
    """pre-cool target of the flush: the occupied lower bound plus this"""
    prestart_hours: float = 1.5
    """cool towards the coming occupied bound this long before occupancy"""
    flush_airflow_fraction: float = 0.5
    """night-flush airflow as a share of the maximum (the fan's power goes with its cube)"""
    coast_minutes: float = 0.0
    """coast this long before the occupied period ends: the loop's target moves
    `COAST_ABOVE_K` over the upper bound, so the coil rests unless the zone is further over it
    than that (the heat it lets in is removed, if at all, by the night's outdoor air). 0 in the hand
    rules; the teacher searched in the learned model (`control/teacher.py`) may set it."""


# the range each setting may take where settings come from outside (a bundle's `rules`):
# heat_above_low_k divides, so it must be above 0
SETTING_RANGES: dict[str, tuple[float, float]] = {
    "cool_margin_k": (0.0, 2.0),
    "cool_gain": (0.0, 5.0),
    "cool_release_k": (0.0, 5.0),
    "heat_above_low_k": (0.01, 5.0),
    "flush_margin_k": (0.0, 20.0),
    "flush_above_low_k": (0.0, 10.0),
    "prestart_hours": (0.0, 12.0),
    "flush_airflow_fraction": (0.0, 1.0),
    "coast_minutes": (0.0, 240.0),
}


def stacked(settings: Sequence[PriorSettings], rows: int) -> PriorSettings:
    """One settings object whose fields are arrays: settings[i]'s values on rows [i*rows,
    (i+1)*rows). The rules are elementwise over rows, so one call of `prior_action` on all
    the rows runs every setting (a teacher search is 37 settings; one call each costs 37 x
    the rules' numpy overhead)."""
    values = {
        f.name: np.repeat([getattr(s, f.name) for s in settings], rows)
        for f in fields(PriorSettings)
    }
    return PriorSettings(**cast(dict[str, Any], values))


COAST_ABOVE_K = 0.6  # the coasting loop's target over the upper bound (see coast_minutes)
SUPPLY_STEPS = 24  # supply temperatures tried between the coldest and 0.5 K under the zone


def _hour(obs: np.ndarray) -> np.ndarray:
    """The local hour the observation's time of day encodes, to the nearest second: its sine
    and cosine (float32 in the agent) give it back within milliseconds, and unsnapped an hour
    on a schedule's edge (06:00) would fall on either side of it by that rounding."""
    i = agent_io.OBS_NAMES.index("tod_sin")
    angle = np.arctan2(obs[:, i], obs[:, i + 1])
    return np.mod(np.round(angle * 24.0 * 3600.0 / (2.0 * np.pi)) / 3600.0, 24.0)


def design_cooling_w(comfort: Comfort, limits: Actuators) -> float:
    """The zone's design cooling [W]: the maximum airflow from the occupied upper bound down to
    the coldest supply."""
    span = max(comfort.occupied_high_c - limits.supply_temp_min_c, 1.0)
    return RHO_CP * limits.supply_airflow_max_m3s * span


def cheapest_supply(
    demand_w: np.ndarray,
    zone_temp_c: np.ndarray,
    outdoor_temp_c: np.ndarray,
    occupied: np.ndarray,
    limits: Actuators,
    plant: Plant,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(Q_sup, Q_out, T_sup) that cool the zone by `demand_w` [W] at the least electric power.

    Candidates: supply temperatures on a grid from the coldest to 0.5 K under the zone, with
    the minimum outdoor air or with all of it (only while the outdoor air is below the zone,
    and then also the outdoor air itself, coil off). Each gets the airflow that delivers the
    demand, raised to the occupied minimum (its supply then warms to deliver no more), and
    costs the coil over its COP plus the fan. Where none delivers the demand: the maximum
    airflow at the coldest supply, with all outdoor air if it is below the zone."""
    t = np.asarray(zone_temp_c, float)[:, None]
    t_out = np.asarray(outdoor_temp_c, float)[:, None]
    d = np.maximum(np.asarray(demand_w, float), 0.0)[:, None]
    q_min = np.where(occupied, limits.supply_airflow_min_occupied_m3s, 0.0)[:, None]
    oa_min = np.where(occupied, limits.min_outdoor_airflow_m3s, 0.0)[:, None]
    q_max, t_lo = limits.supply_airflow_max_m3s, limits.supply_temp_min_c
    grid = t_lo + np.linspace(0.0, 1.0, SUPPLY_STEPS)[None, :] * np.maximum(t - 0.5 - t_lo, 0.0)
    n, k = grid.shape
    s = np.concatenate([grid, grid, t_out], axis=1)
    all_outdoor = np.repeat(np.arange(3) > 0, [k, k, 1])[None, :]
    q = np.maximum(d / (RHO_CP * np.maximum(t - s, 1e-6)), q_min)
    s = t - d / (RHO_CP * np.maximum(q, 1e-9))  # the occupied minimum delivers no more
    q_out = np.where(all_outdoor, q, np.minimum(oa_min, q))
    mix = mixed_temp_c(q, q_out, t, t_out)
    cost = coil_electric_w(RHO_CP * q * (s - mix), plant) + fan_power_w(q, plant)
    ok = (q <= q_max) & (s < t) & (~all_outdoor | (t_out < t))
    j = np.argmin(np.where(ok, cost, np.inf), axis=1)
    rows = np.arange(n)
    found = ok[rows, j]
    q_fb = np.full(n, q_max)
    oa_fb = np.where(t_out[:, 0] < t[:, 0], q_max, oa_min[:, 0])
    return (
        np.where(found, q[rows, j], q_fb),
        np.where(found, q_out[rows, j], oa_fb),
        np.where(found, s[rows, j], t_lo),
    )


def delivered_cooling_w(
    prev_action: np.ndarray,
    zone_temp_c: np.ndarray,
    outdoor_temp_c: np.ndarray,
    occupied: np.ndarray,
    limits: Actuators,
) -> np.ndarray:
    """The cooling [W, >= 0] the previous normalised action gives the zone at its present
    temperature: the state of the rules' integrating loop."""
    wanted = agent_io.to_setpoints(prev_action, limits, zone_temp_c, outdoor_temp_c, occupied)
    q, _, t_sup = clip_arrays(*wanted, limits, occupied, min_outdoor_air=True)
    return np.maximum(RHO_CP * q * (np.asarray(zone_temp_c, float) - t_sup), 0.0)


def prior_setpoints(
    zone_temp_c: np.ndarray,
    outdoor_temp_c: np.ndarray,
    hour: np.ndarray,
    comfort: Comfort,
    limits: Actuators,
    s: PriorSettings = PriorSettings(),
    prev_action: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(Q_sup, Q_out, T_sup) of the rules for arrays of zone/outdoor temperature and hour, and
    the previous normalised actions (N, 3) whose cooling the loop integrates from (None: none)."""
    t, t_out = np.asarray(zone_temp_c, float), np.asarray(outdoor_temp_c, float)
    occupied = occupied_array(hour, comfort)
    soon = ~occupied & occupied_array((hour + s.prestart_hours) % 24.0, comfort)
    low, high = bounds_array(hour, comfort)
    low = np.where(soon, comfort.occupied_low_c, low)
    high = np.where(soon, comfort.occupied_high_c, high)
    q_min = np.where(occupied, limits.supply_airflow_min_occupied_m3s, 0.0)
    q_max = limits.supply_airflow_max_m3s
    t_lo, t_hi = limits.supply_temp_min_c, limits.supply_temp_max_c
    oa_min = np.where(occupied, limits.min_outdoor_airflow_m3s, 0.0)
    plant = Plant.of(PlantSettings(), limits)

    # cooling: integrate from the cooling the previous action delivered
    ending = occupied & (hour >= comfort.occupied_end_hour - s.coast_minutes / 60.0)
    error = t - np.where(ending, high + COAST_ABOVE_K, high - s.cool_margin_k)
    before = (
        np.zeros_like(t)
        if prev_action is None
        else delivered_cooling_w(prev_action, t, t_out, occupied, limits)
    )
    gain = s.cool_gain * design_cooling_w(comfort, limits)
    demand = np.clip(before + gain * error, 0.0, None)
    cooling = (error > -s.cool_release_k) & (demand > 1.0)
    q_c, q_out_c, t_c = cheapest_supply(demand, t, t_out, occupied, limits, plant)
    # neither: minimum airflow (none unoccupied) and outdoor air, coil off (supply = mixed air)
    q_sup = np.where(cooling, q_c, q_min)
    q_out = np.where(cooling, q_out_c, oa_min)
    t_sup = np.where(cooling, t_c, mixed_temp_c(q_min, oa_min, t, t_out))
    # heating: minimum airflow (a fifth of the maximum unoccupied), discharge up to 11 K above
    heat = np.clip((low + s.heat_above_low_k - t) / s.heat_above_low_k, 0.0, 1.0)
    heating = heat > 0.0
    q_heat = np.where(occupied, q_min, 0.2 * q_max)
    q_sup = np.where(heating, q_heat, q_sup)
    q_out = np.where(heating, oa_min, q_out)
    t_sup = np.where(heating, np.minimum(t + 11.0 * heat, t_hi), t_sup)
    # night flush: unoccupied, outdoor air well below the zone, zone above the pre-cool target
    flush = (
        ~occupied
        & ~soon
        & ~heating
        & (t_out < t - s.flush_margin_k)
        & (t > comfort.occupied_low_c + s.flush_above_low_k)
    )
    q_flush = s.flush_airflow_fraction * q_max
    q_sup = np.where(flush, q_flush, q_sup)
    q_out = np.where(flush, q_flush, q_out)
    t_sup = np.where(flush, np.maximum(t_out, t_lo), t_sup)
    return q_sup, q_out, np.clip(t_sup, t_lo, t_hi)


def prior_action(
    obs: np.ndarray, comfort: Comfort, limits: Actuators, s: PriorSettings | None = None
) -> np.ndarray:
    """(N, 3) normalised actions of the rules for (N, N_OBS) observations, with settings `s`
    (None: the hand rules' defaults)."""
    o = np.asarray(obs, dtype=float).reshape(-1, agent_io.N_OBS)
    t = o[:, 0] * agent_io.TEMP_SCALE_C + agent_io.TEMP_CENTER_C
    t_out = o[:, 1] * agent_io.TEMP_SCALE_C + agent_io.TEMP_CENTER_C
    hour = _hour(o)
    prev = o[:, -agent_io.N_ACTIONS :]
    sp = np.stack(
        prior_setpoints(t, t_out, hour, comfort, limits, s or PriorSettings(), prev), axis=-1
    )
    occupied = occupied_array(hour, comfort)
    return np.clip(agent_io.from_setpoints(sp, limits, t, t_out, occupied), -1.0, 1.0)
