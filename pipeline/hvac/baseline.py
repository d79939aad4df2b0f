"""A rule-based AHU-VAV sequence in the spirit of ASHRAE Guideline 36, plus excitation.

- Modes: occupied 6:00-18:00 (entered 1-4 h early by an optimal start that looks at how far
  the zone is from the occupied band) and unoccupied setback/setup, with setpoints a margin inside the site's comfort bounds.
- Two PI loops on zone temperature (cooling, heating) with outputs 0..1.
- Cooling: supply airflow from the cooling loop between the occupied minimum and the
  maximum; supply-air temperature reset from the outdoor temperature (G36 5.16.2: 12.8 degC
  when it is warm outside, up to 18 degC when it is cool).
- Heating: at minimum airflow the supply temperature rises with the heating loop up to
  11 K above the space (G36's limit on discharge air), then airflow rises to the maximum.
- Outdoor air at the G36 minimum while occupied, damper closed when unoccupied; optionally
  a differential dry-bulb economizer with a high limit.
- Excitation: random, bounded, piecewise-constant perturbations of the outputs and, at
  night, short heating/cooling pulses inside the unoccupied band, so logged data carries
  enough variation of u to identify the dynamics.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from pipeline.hvac.ahu import AhuAction, SiteObservation, clip_action, mixed_air_temp
from pipeline.hvac.comfort import comfort_bounds, is_occupied, local_hour
from pipeline.site.config import Actuators, Comfort


@dataclass(frozen=True)
class BaselineSettings:
    comfort: Comfort = field(default_factory=Comfort)
    limits: Actuators = field(default_factory=Actuators)
    setpoint_margin_c: float = 0.5
    # optimal start (G36 5.1.20 in spirit): begin conditioning early enough to reach the
    # occupied band by its start, at an assumed recovery rate, between these limits
    prestart_hours: tuple[float, float] = (1.0, 4.0)
    recovery_k_per_hour: float = 1.5
    cool_sat_warm_c: float = 12.8  # SAT setpoint when outdoor >= reset_oat_high_c
    cool_sat_cool_c: float = 18.0  # SAT setpoint when outdoor <= reset_oat_low_c
    reset_oat_low_c: float = 15.6  # 60 degF
    reset_oat_high_c: float = 21.1  # 70 degF
    heat_rise_max_c: float = 11.0  # discharge at most 11 K (20 degF) above the space
    heat_airflow_max_frac: float = 1.0  # this AHU's heating design airflow is its maximum
    kp_per_k: float = 0.6
    ti_steps: float = 3.0  # integral time in 15-minute steps
    economizer: bool = False
    economizer_high_limit_c: float = 23.9  # G36 fixed dry-bulb high limit (75 degF)


class PiLoop:
    """Direct-acting PI loop with output and integral clamped to 0..1 (anti-windup)."""

    def __init__(self, kp: float, ti_steps: float) -> None:
        self.kp, self.ti_steps, self.integral = kp, ti_steps, 0.0

    def update(self, error: float) -> float:
        self.integral = min(max(self.integral + self.kp * error / self.ti_steps, 0.0), 1.0)
        return min(max(self.kp * error + self.integral, 0.0), 1.0)


def _lerp_clamped(x: float, x0: float, x1: float, y0: float, y1: float) -> float:
    t = min(max((x - x0) / (x1 - x0), 0.0), 1.0)
    return y0 + t * (y1 - y0)


class Guideline36Baseline:
    """The baseline sequence; call act() once per 15-minute step, in time order."""

    def __init__(self, settings: BaselineSettings | None = None) -> None:
        self.s = settings or BaselineSettings()
        self.cooling = PiLoop(self.s.kp_per_k, self.s.ti_steps)
        self.heating = PiLoop(self.s.kp_per_k, self.s.ti_steps)

    def supply_temp_reset(self, outdoor_temp_c: float) -> float:
        s = self.s
        return _lerp_clamped(
            outdoor_temp_c,
            s.reset_oat_low_c,
            s.reset_oat_high_c,
            s.cool_sat_cool_c,
            s.cool_sat_warm_c,
        )

    def act(self, obs: SiteObservation) -> AhuAction:
        s, c, lim = self.s, self.s.comfort, self.s.limits
        hour = local_hour(obs.local_time)
        occupied_mode = is_occupied(hour, c) or is_occupied(hour + self._lead_hours(obs), c)
        low, high = (
            (c.occupied_low_c, c.occupied_high_c)
            if occupied_mode
            else (c.unoccupied_low_c, c.unoccupied_high_c)
        )
        heat_sp, cool_sp = low + s.setpoint_margin_c, high - s.setpoint_margin_c
        t_zone, t_out = obs.zone_temp_c, obs.outdoor_temp_c
        cool = self.cooling.update(t_zone - cool_sp)
        heat = self.heating.update(heat_sp - t_zone)
        sat = self.supply_temp_reset(t_out)
        q_max = lim.supply_airflow_max_m3s

        if occupied_mode:
            q_min = lim.supply_airflow_min_occupied_m3s
            q_oa = lim.min_outdoor_airflow_m3s
            if heat > 0.0:
                q_heat = max(q_min, s.heat_airflow_max_frac * q_max)
                q = q_min + max(0.0, (heat - 0.5) / 0.5) * (q_heat - q_min)
                t_base = self._deadband_supply(q, q_oa, t_zone, t_out, sat, heat_sp)
                t_hi = min(lim.supply_temp_max_c, t_zone + s.heat_rise_max_c)
                t_sup = t_base + min(heat / 0.5, 1.0) * max(t_hi - t_base, 0.0)
            elif cool > 0.0:
                q = q_min + cool * (q_max - q_min)
                t_sup = sat
                q_oa = self._economizer_oa(q, q_oa, t_zone, t_out, sat)
            else:
                q = q_min
                t_sup = self._deadband_supply(q, q_oa, t_zone, t_out, sat, heat_sp)
            return clip_action(AhuAction(q, min(q_oa, q), t_sup), lim, occupied=True)

        # unoccupied: fan off unless the setback/setup loops call for it; damper closed
        if heat > 0.0:
            q = max(heat, 0.2) * s.heat_airflow_max_frac * q_max
            t_sup = min(lim.supply_temp_max_c, t_zone + s.heat_rise_max_c)
        elif cool > 0.0:
            q, t_sup = max(cool, 0.2) * q_max, sat
        else:
            q, t_sup = 0.0, t_zone
        return clip_action(AhuAction(q, 0.0, t_sup), lim, occupied=False)

    def _lead_hours(self, obs: SiteObservation) -> float:
        s, c = self.s, self.s.comfort
        gap = max(
            c.occupied_low_c + s.setpoint_margin_c - obs.zone_temp_c,
            obs.zone_temp_c - (c.occupied_high_c - s.setpoint_margin_c),
            0.0,
        )
        return min(max(gap / s.recovery_k_per_hour, s.prestart_hours[0]), s.prestart_hours[1])

    def _deadband_supply(
        self, q: float, q_oa: float, t_zone: float, t_out: float, sat: float, heat_sp: float
    ) -> float:
        # coil off while the mixed air is between the SAT setpoint and the heating setpoint
        t_mix = mixed_air_temp(AhuAction(q, min(q_oa, q), 0.0), t_zone, t_out)
        return min(max(t_mix, sat), heat_sp)

    def _economizer_oa(
        self, q: float, q_oa_min: float, t_zone: float, t_out: float, sat: float
    ) -> float:
        s = self.s
        if not s.economizer or t_out >= t_zone or t_out >= s.economizer_high_limit_c:
            return q_oa_min
        # outdoor fraction that brings the mixed air to the SAT setpoint (coil off)
        frac = (t_zone - sat) / max(t_zone - t_out, 1e-6)
        return max(q_oa_min, min(frac, 1.0) * q)


@dataclass(frozen=True)
class ExcitationSettings:
    airflow_m3s: float = 0.05  # half-width of the airflow perturbation
    supply_temp_c: float = 2.5  # half-width of the supply-temperature perturbation
    outdoor_airflow_m3s: float = 0.03  # extra outdoor air, 0..this
    hold_steps: tuple[int, int] = (2, 12)  # each perturbation holds 30 min to 3 h
    night_pulse_probability: float = 0.3  # share of unoccupied hold periods with a pulse
    safety_margin_c: float = 1.0  # no night pulse this close to the unoccupied bounds


class Excitation:
    """Bounded, seeded, piecewise-constant perturbations of a controller's outputs."""

    def __init__(self, settings: ExcitationSettings | None = None, seed: int = 0) -> None:
        self.s = settings or ExcitationSettings()
        self.rng = np.random.default_rng(seed)
        self._left = 0
        self._dq = self._dt = self._doa = 0.0
        self._pulse: tuple[float, float] | None = None

    def _draw(self) -> None:
        s, rng = self.s, self.rng
        self._left = int(rng.integers(s.hold_steps[0], s.hold_steps[1] + 1))
        self._dq = float(rng.uniform(-s.airflow_m3s, s.airflow_m3s))
        self._dt = float(rng.uniform(-s.supply_temp_c, s.supply_temp_c))
        self._doa = float(rng.uniform(0.0, s.outdoor_airflow_m3s))
        self._pulse = None
        if rng.random() < s.night_pulse_probability:
            self._pulse = (float(rng.uniform(0.05, 0.15)), float(rng.uniform(15.0, 28.0)))

    def apply(
        self, action: AhuAction, obs: SiteObservation, comfort: Comfort, limits: Actuators
    ) -> AhuAction:
        if self._left <= 0:
            self._draw()
        self._left -= 1
        hour = local_hour(obs.local_time)
        occupied = is_occupied(hour, comfort)
        if action.supply_airflow_m3s > 0.0:
            perturbed = AhuAction(
                action.supply_airflow_m3s + self._dq,
                action.outdoor_airflow_m3s + (self._doa if occupied else 0.0),
                action.supply_temp_c + self._dt,
            )
            return clip_action(perturbed, limits, occupied)
        low, high = comfort_bounds(hour, comfort)
        m = self.s.safety_margin_c
        if self._pulse is not None and low + m < obs.zone_temp_c < high - m:
            q, t_sup = self._pulse
            return clip_action(AhuAction(q, 0.0, t_sup), limits, occupied)
        return action
