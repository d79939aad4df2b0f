"""The reward of paper Eq 10-15, one named function per term, in the paper's units:

    R = r1 l_s + r2 l_a + r3 l_e + r4 l_Q + r5 l_c + r6 l_r

- l_s  comfort violation: degF outside that hour's bounds (Eq 11)
- l_a  action violation: what the clip removed, CFM for airflows and degF for T_sup (Eq 12)
- l_e  energy in kW (Eq 13): the paper's |coil load| (`paper`), or the electric power the meter
       bills (`default`): heating / COP + cooling / COP + the cube-law fan (`hvac/energy.py`)
- l_Q  supply airflow in CFM
- l_c  comfort bonus: 1 when l_s = l_a = 0 (Eq 14)
- l_r  smoothness: sum of |a_t - a_{t-1}| in normalised actions (Eq 15)

Scale: with the printed weights (Table A3, `PAPER`) the energy term on the virtual site's
baseline is about 1e-4 per step against a bonus of 0.04, so an agent ignores energy. `DEFAULT`
(below) rebalances r3 and r1; `term_scales` measures mean |r * l| per term so that the balance
is shown, not assumed.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

CFM_PER_M3S = 2118.880003
F_PER_K = 1.8


@dataclass(frozen=True)
class RewardWeights:
    comfort: float  # r1, per degF
    action_airflow: float  # r2 for Q_sup and Q_out, per CFM
    action_temp: float  # r2 for T_sup, per degF
    energy: float  # r3, per kW
    airflow: float  # r4, per CFM
    bonus: float  # r5
    smoothness: float  # r6, per unit of normalised action change
    energy_basis: str = "coil"  # l_e: "coil" (|coil load|, Eq 13 as printed) or "electric"

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


PAPER = RewardWeights(
    comfort=-0.1,
    action_airflow=-0.01,
    action_temp=-0.033,
    energy=-1e-4,
    airflow=-2.5e-5,
    bonus=0.04,
    smoothness=-1e-3,
)
# The default changes Table A3 in three ways, and says so:
# - l_e is electric kW (coil over its COPs plus the cube-law fan), what the meter bills, not
#   the coil's thermal kW: an agent rewarded on coil heat buys it back with fan power (measured:
#   a 21 % coil saving at 12 % more electricity);
# - r3 (energy) -1e-4 -> -0.24 per electric kW: the baseline's mean electric demand on the
#   virtual site's train span (~0.4 kW) then costs ~0.09 per step, 2.3x the comfort bonus
#   (inside 0.3-3x), instead of ~1e-4, which an agent ignores (the earlier -0.08 per coil kW
#   at COP 3, the same scale);
# - r1 (comfort) -0.1 -> -1.0 per degF: with energy now worth something, a tenth of a degF
#   outside the bounds must still cost more than the energy it saves, or the agent trades
#   comfort for kWh (measured: violations of 0.3-0.7 degC*h/day at -0.1).
DEFAULT = replace(PAPER, energy=-0.24, comfort=-1.0, energy_basis="electric")
PRESETS = {"default": DEFAULT, "paper": PAPER}
TERMS = ("comfort", "action", "energy", "airflow", "bonus", "smoothness")


def comfort_violation_f(temp_c: ArrayLike, low_c: ArrayLike, high_c: ArrayLike) -> np.ndarray:
    """l_s: degF above the upper or below the lower bound (0 inside)."""
    t = np.asarray(temp_c, dtype=float)
    return (np.maximum(t - high_c, 0.0) + np.maximum(np.asarray(low_c) - t, 0.0)) * F_PER_K


def action_violation(
    wanted: tuple[ArrayLike, ArrayLike, ArrayLike], applied: tuple[ArrayLike, ArrayLike, ArrayLike]
) -> tuple[np.ndarray, np.ndarray]:
    """l_a in its two units: (CFM removed from Q_sup and Q_out, degF removed from T_sup)."""
    d = [
        np.abs(np.asarray(w, float) - np.asarray(a, float))
        for w, a in zip(wanted, applied, strict=True)
    ]
    return (d[0] + d[1]) * CFM_PER_M3S, d[2] * F_PER_K


def energy_kw(coil_load_w: ArrayLike) -> np.ndarray:
    """l_e: the coil's load in kW, heating or cooling."""
    return np.abs(np.asarray(coil_load_w, dtype=float)) / 1000.0


def airflow_cfm(supply_airflow_m3s: ArrayLike) -> np.ndarray:
    """l_Q: supply airflow in CFM."""
    return np.asarray(supply_airflow_m3s, dtype=float) * CFM_PER_M3S


def comfort_bonus(l_s: ArrayLike, l_a_cfm: ArrayLike, l_a_f: ArrayLike) -> np.ndarray:
    """l_c: 1 when the zone is inside its bounds and the action needed no clipping."""
    ok = (np.asarray(l_s) == 0) & (np.asarray(l_a_cfm) == 0) & (np.asarray(l_a_f) == 0)
    return ok.astype(float)


def smoothness(action: ArrayLike, prev_action: ArrayLike) -> np.ndarray:
    """l_r: sum over the three actions of |a_t - a_{t-1}|, normalised units."""
    return np.abs(np.asarray(action, float) - np.asarray(prev_action, float)).sum(axis=-1)


@dataclass(frozen=True)
class RewardTerms:
    """Each term already multiplied by its weight; `total` is their sum (Eq 10)."""

    comfort: np.ndarray
    action: np.ndarray
    energy: np.ndarray
    airflow: np.ndarray
    bonus: np.ndarray
    smoothness: np.ndarray

    @property
    def total(self) -> np.ndarray:
        return sum((getattr(self, t) for t in TERMS), start=np.zeros_like(self.comfort))


def reward_terms(
    w: RewardWeights,
    *,
    temp_c: ArrayLike,
    low_c: ArrayLike,
    high_c: ArrayLike,
    wanted: tuple[ArrayLike, ArrayLike, ArrayLike],
    applied: tuple[ArrayLike, ArrayLike, ArrayLike],
    coil_load_w: ArrayLike,
    action: ArrayLike,
    prev_action: ArrayLike,
    electric_w: ArrayLike | None = None,
) -> RewardTerms:
    """Eq 10's terms. `electric_w` (the step's electric power) is l_e when the weights'
    energy basis is electric; it must then be given."""
    l_s = comfort_violation_f(temp_c, low_c, high_c)
    if w.energy_basis == "electric":
        if electric_w is None:
            raise ValueError("electric energy basis needs the step's electric power")
        l_e = np.asarray(electric_w, dtype=float) / 1000.0
    else:
        l_e = energy_kw(coil_load_w)
    l_a_cfm, l_a_f = action_violation(wanted, applied)
    return RewardTerms(
        comfort=w.comfort * l_s,
        action=w.action_airflow * l_a_cfm + w.action_temp * l_a_f,
        energy=w.energy * l_e,
        airflow=w.airflow * airflow_cfm(applied[0]),
        bonus=w.bonus * comfort_bonus(l_s, l_a_cfm, l_a_f),
        smoothness=w.smoothness * smoothness(action, prev_action),
    )


def term_scales(terms: RewardTerms) -> dict[str, Any]:
    """Mean |r * l| per term: the table that shows whether any term drowns the others."""
    return {t: float(np.nanmean(np.abs(getattr(terms, t)))) for t in TERMS}  # NaN: a gap
