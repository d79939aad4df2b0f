"""Closed-loop evaluation: the agent, the rules it is pulled towards and Guideline 36 (with its
economizer: the baseline of record; and without, reported) run the EnergyPlus virtual site
over the same held-out days, with the data's weather and the gains of the regime trained on.
The only module of `control/` that imports the simulator.

KPIs come from `virtual_site.report` (one definition), in BOPTEST's spirit: electric energy
(coil over the site's COPs plus the cube-law fan, `[plant]`), cost (`[tariff]`: time-of-use
energy and the monthly demand charge), CO2, peak electric demand, comfort violation
(degC*h/day; discomfort in K*h, BOPTEST's tdis), coil energy and fan energy, and the
smoothness of the actions. The headline `saving_fraction` is 1 - agent/baseline electric
kWh. The same
controllers also run inside the learned model over the same days (`model_gap`), and days whose
outdoor temperature leaves the training days' range are reported apart (`generalisation`).
"""

from __future__ import annotations

import datetime as dt
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import pandas as pd
import torch

from pipeline.constants import STEPS_PER_DAY
from pipeline.control.mpc import MpcController, MpcSettings
from pipeline.control.threads import torch_threads
from pipeline.hvac import agent_io
from pipeline.hvac.ahu import AhuAction, Controller, SiteObservation, air_side
from pipeline.hvac.baseline import BaselineSettings, Guideline36Baseline
from pipeline.hvac.comfort import bounds_array, local_hour, occupied_array
from pipeline.hvac.energy import Plant
from pipeline.hvac.policy_controller import Policy, PolicyController
from pipeline.hvac.prior_policy import PriorSettings, prior_action
from pipeline.modnn.stepper import ZoneStepper
from pipeline.modnn.train import ModelBundle
from pipeline.modnn.windows import FEATURES, Spans, X
from pipeline.site.config import SiteConfig
from pipeline.virtual_site.gains import GainsConfig, OfficeGains
from pipeline.virtual_site.report import daily_report, simulated_days, site_report
from pipeline.virtual_site.simulate import run_closed_loop

# "baseline" is Guideline 36 with its economizer (differential dry-bulb with its high limit),
# the reference a controls engineer accepts; the economizer-off sequence is reported beside it
CONTROLLERS = ("agent", "baseline", "g36_no_economizer", "prior_rules", "mpc")
KPI_KEYS = (
    "electric_kwh",
    "cost",
    "energy_cost",
    "demand_cost",
    "co2_kg",
    "peak_electric_kw",
    "comfort_violation_ch_per_day",
    "discomfort_kh",
    "coil_energy_kwh",
    "peak_coil_load_kw",
    "fan_energy_kwh",
    "fan_hours",
)


@dataclass(frozen=True)
class EvaluationPlan:
    start: dt.date  # first local day
    days: int
    weather: str = "dulles"
    regime_change: dt.date | None = None  # the gains of the regime trained on
    gains_seed: int = 0  # the virtual site's seed: the same people on the same days
    # a fleet building (virtual_site.fleet.FleetSite): its own geometry and gains; None is
    # the reference office
    building: Any = None
    gains: GainsConfig | None = None

    @property
    def dates(self) -> list[str]:
        return [(self.start + dt.timedelta(days=i)).isoformat() for i in range(self.days)]


def first_local_midnight(ts: pd.Timestamp, tz: str) -> dt.date:
    """The first local midnight at or after `ts`."""
    local = ts.tz_convert(tz)
    day = local.date()
    return day if (local.hour, local.minute) == (0, 0) else day + dt.timedelta(days=1)


def first_test_day(spans: Spans, tz: str) -> dt.date:
    """The first local midnight at or after the start of the test span."""
    return first_local_midnight(spans.test.start_ts, tz)


def baselines(site: SiteConfig) -> dict[str, Controller]:
    def g36(economizer: bool) -> Controller:
        return Guideline36Baseline(
            BaselineSettings(comfort=site.comfort, limits=site.actuators, economizer=economizer)
        )

    return {"baseline": g36(True), "g36_no_economizer": g36(False)}


def rules_controller(site: SiteConfig, s: PriorSettings | None = None) -> PolicyController:
    """The rules alone (settings `s`; None: the hand rules) as a closed-loop controller."""
    c, lim = site.comfort, site.actuators
    return PolicyController(lambda obs: prior_action(obs, c, lim, s), c, lim)


def run_on_site(controller: Controller, site: SiteConfig, plan: EvaluationPlan) -> pd.DataFrame:
    gains = OfficeGains(
        plan.gains or GainsConfig(regime_change=plan.regime_change), seed=plan.gains_seed
    )
    return run_closed_loop(
        controller,
        start=plan.start,
        days=plan.days,
        weather=plan.weather,
        gains=gains,
        comfort=site.comfort,
        limits=site.actuators,
        building=plan.building,
    )


def smoothness(truth: pd.DataFrame, site: SiteConfig) -> float:
    """Mean of sum |a_t - a_{t-1}| in normalised actions (the reward's l_r)."""
    cols = ["supply_airflow_m3s", "outdoor_airflow_m3s", "supply_temp_c"]
    hours = truth["local_time"].map(local_hour).to_numpy(float)
    a = agent_io.from_setpoints(
        truth[cols].to_numpy(float),
        site.actuators,
        truth["zone_temp_c"].to_numpy(float),
        truth["outdoor_temp_c"].to_numpy(float),
        occupied_array(hours, site.comfort),
    )
    return float(np.abs(np.diff(a, axis=0)).sum(axis=1).mean()) if len(a) > 1 else 0.0


def plant(site: SiteConfig) -> Plant:
    """The site's plant: `[plant]`'s COPs and fan (its design airflow by default the site's
    maximum supply airflow)."""
    return Plant.of(site.plant, site.actuators)


def kpis(truth: pd.DataFrame, site: SiteConfig) -> dict[str, Any]:
    rep = site_report(truth, plant(site), site.tariff)
    out = {k: rep[k] for k in KPI_KEYS}
    out["smoothness"] = round(smoothness(truth, site), 4)
    out["tdis_kh"] = rep["discomfort_kh"]
    return out


def rollout_in_model(
    controller: Controller,
    bundle: ModelBundle,
    history: np.ndarray,
    truth: pd.DataFrame,
    site: SiteConfig,
) -> pd.DataFrame:
    """The controller inside the learned model over the days of `truth` (its weather and
    occupancy), from the measured `history` (E rows up to the first day's midnight)."""
    stepper = ZoneStepper(bundle)
    hours = truth["local_time"].map(local_hour).to_numpy(float)
    angle = 2 * np.pi * hours / 24
    w = np.stack(
        [
            truth["outdoor_temp_c"],
            truth["solar_w_m2"],
            truth["occupancy"],
            np.sin(angle),
            np.cos(angle),
        ],
        axis=-1,
    ).astype(np.float32)
    state = stepper.precompute(
        stepper.begin(torch.from_numpy(history[None]).float()), torch.from_numpy(w[None])
    )
    temp = float(history[-1, X])
    low, high = bounds_array(hours, site.comfort)
    occupied = occupied_array(hours, site.comfort)
    rows = []
    for k, now in enumerate(truth["local_time"]):
        obs = SiteObservation(now, temp, float(w[k, 0]), float(w[k, 1]), int(w[k, 2]))
        action: AhuAction = controller.act(obs)
        air = air_side(action, temp, obs.outdoor_temp_c)
        state, nxt = stepper.step(
            state, torch.tensor([air.zone_load_w]), torch.from_numpy(w[k : k + 1])
        )
        rows.append(
            {
                "local_time": now,
                "zone_temp_c": temp,
                "outdoor_temp_c": obs.outdoor_temp_c,
                "supply_airflow_m3s": action.supply_airflow_m3s,
                "outdoor_airflow_m3s": action.outdoor_airflow_m3s,
                "supply_temp_c": action.supply_temp_c,
                "coil_load_w": air.coil_load_w,
                "low_c": low[k],
                "high_c": high[k],
                "occupied": bool(occupied[k]),
            }
        )
        temp = float(nxt[0])
    return pd.DataFrame(rows)


def history_before(clean: pd.DataFrame, start: dt.date, tz: str, encoder_len: int) -> np.ndarray:
    ts = pd.DatetimeIndex(pd.to_datetime(clean["ts_utc"], utc=True))
    midnight = pd.Timestamp(start).tz_localize(tz).tz_convert("UTC")
    r0 = int(ts.searchsorted(midnight))
    if r0 >= len(clean) or ts[r0] != midnight or r0 < encoder_len - 1:
        raise ValueError(f"no measured history in the clean table up to {midnight} for the model")
    return clean[list(FEATURES)].to_numpy(float)[r0 - encoder_len + 1 : r0 + 1]


def _saving(agent: float, other: float) -> float:
    return round(1.0 - agent / other, 4) if other > 0 else 0.0


def _local_days(df: pd.DataFrame) -> np.ndarray:
    return simulated_days(df)


def generalisation(
    runs: dict[str, pd.DataFrame], site: SiteConfig, train_range_c: tuple[float, float]
) -> dict[str, Any]:
    """The days whose outdoor temperature leaves the range of the training episodes: does the
    agent still keep comfort there (guideline step 4)?"""
    lo, hi = train_range_c
    agent = runs["agent"]
    outside = sorted(
        str(d)
        for d, g in agent.groupby(_local_days(agent))["outdoor_temp_c"]
        if g.min() < lo or g.max() > hi
    )
    block: dict[str, Any] = {
        "train_outdoor_range_c": [round(lo, 2), round(hi, 2)],
        "days_outside": outside,
    }
    if not outside:
        return block | {"status": "no days outside the training range"}
    sel = {k: df[np.isin(_local_days(df), outside)] for k, df in runs.items()}
    a, b = kpis(sel["agent"], site), kpis(sel["baseline"], site)
    ok = a["comfort_violation_ch_per_day"] <= max(b["comfort_violation_ch_per_day"], 0.10)
    return block | {
        "agent": a,
        "baseline": b,
        "saving_fraction": _saving(a["electric_kwh"], b["electric_kwh"]),
        "status": "pass" if ok else "fail",
    }


def evaluate_agent(
    policy: Policy,
    bundle: ModelBundle,
    clean: pd.DataFrame,
    site: SiteConfig,
    plan: EvaluationPlan,
    train_range_c: tuple[float, float],
    ensemble: list[ModelBundle] | None = None,
    mpc: MpcSettings | None = None,
    report: Callable[[str], None] = lambda line: None,
    rules: PriorSettings | None = None,
) -> dict[str, Any]:
    """The evaluate-controller JSON contract (docs/control.md). With `ensemble`, the
    model-predictive peer (`control/mpc.py`, over those members) runs as one more row.
    `rules`: the settings of the rules the agent runs on (its comfort guard's; None: the hand
    rules, which the `prior_rules` row always is)."""
    band = site.control.comfort_guard_k
    agents: list[PolicyController] = []  # the on-site run's, for the comfort guard's share

    def agent() -> PolicyController:
        agents.append(PolicyController(policy, site.comfort, site.actuators, band, rules))
        return agents[-1]

    controllers: dict[str, Any] = {"agent": agent}
    controllers |= {k: (lambda c=c: c) for k, c in baselines(site).items()}
    controllers["prior_rules"] = lambda: rules_controller(site)
    runs: dict[str, pd.DataFrame] = {}
    mpc_seconds = None
    t0, total = time.perf_counter(), len(controllers) + bool(ensemble)
    if ensemble:
        # small batched model calls: the thread rule of training (control/threads.py)
        with torch_threads(2) as (_, why):
            report(f"closed loop: mpc on the site, {plan.days} days (1/{total}; threads {why})")
            mpc_controller = MpcController(ensemble, site, clean, mpc)
            runs["mpc"] = run_on_site(mpc_controller, site, plan)
        mpc_seconds = mpc_controller.seconds_per_decision()
    t1 = time.perf_counter()  # the rule-based and policy runs take about as long each
    for done, (name, make) in enumerate(controllers.items()):
        left = (time.perf_counter() - t1) / done * (len(controllers) - done) if done else None
        report(
            f"closed loop: {name} on the site ({len(runs) + 1}/{total}, "
            f"{time.perf_counter() - t0:.0f} s so far"
            + (f", about {left:.0f} s left)" if left is not None else ")")
        )
        runs[name] = run_on_site(make(), site, plan)
    on_site = agents[0]
    k = {name: kpis(df, site) for name, df in runs.items()}
    history = history_before(clean, plan.start, site.site.timezone, bundle.config.encoder_len)
    in_model = {
        name: kpis(rollout_in_model(make(), bundle, history, runs[name], site), site)
        for name, make in controllers.items()
        if name != "g36_no_economizer"
    }
    r, a, b, n = k["prior_rules"], k["agent"], k["baseline"], k["g36_no_economizer"]
    p = plant(site)
    peer: dict[str, Any] = {}
    if "mpc" in k:
        m = k["mpc"]
        peer = {
            "mpc_saving_fraction": _saving(m["electric_kwh"], b["electric_kwh"]),
            "mpc_electric_kwh": m["electric_kwh"],
            "mpc_violation_ch_per_day": m["comfort_violation_ch_per_day"],
            "mpc_seconds_per_decision": round(float(mpc_seconds or 0.0), 4),
            "mpc_settings": asdict(mpc or MpcSettings()),
            "saving_fraction_vs_mpc": _saving(a["electric_kwh"], m["electric_kwh"]),
        }
    return peer | {
        "days": plan.days,
        "dates": plan.dates,
        # the headline: electricity against Guideline 36 with its economizer
        "saving_fraction": _saving(a["electric_kwh"], b["electric_kwh"]),
        "coil_saving_fraction": _saving(a["coil_energy_kwh"], b["coil_energy_kwh"]),
        "cost_saving_fraction": _saving(a["cost"], b["cost"]),
        "agent_violation_ch_per_day": a["comfort_violation_ch_per_day"],
        "baseline_violation_ch_per_day": b["comfort_violation_ch_per_day"],
        # the comfort guard (hvac/comfort_guard.py), as the bundle runs it
        "comfort_guard_k": band,
        "agent_guard_share": round(on_site.guarded / max(on_site.steps, 1), 4),
        "agent_electric_kwh": a["electric_kwh"],
        "baseline_electric_kwh": b["electric_kwh"],
        "agent_cost": a["cost"],
        "baseline_cost": b["cost"],
        "agent_co2_kg": a["co2_kg"],
        "baseline_co2_kg": b["co2_kg"],
        "agent_peak_electric_kw": a["peak_electric_kw"],
        "baseline_peak_electric_kw": b["peak_electric_kw"],
        "agent_coil_kwh": a["coil_energy_kwh"],
        "baseline_coil_kwh": b["coil_energy_kwh"],
        "agent_peak_kw": a["peak_coil_load_kw"],
        "baseline_peak_kw": b["peak_coil_load_kw"],
        "agent_fan_kwh": a["fan_energy_kwh"],
        "baseline_fan_kwh": b["fan_energy_kwh"],
        # kept for scripts that read them: the baseline is now the economizer sequence, so
        # these equal the headline and the baseline's figures
        "electric_saving_fraction": _saving(a["electric_kwh"], b["electric_kwh"]),
        "saving_fraction_vs_economizer": _saving(a["electric_kwh"], b["electric_kwh"]),
        "economizer_coil_kwh": b["coil_energy_kwh"],
        "economizer_violation_ch_per_day": b["comfort_violation_ch_per_day"],
        # Guideline 36 with its economizer off: the earlier baseline, a reported row
        "g36_no_economizer_electric_kwh": n["electric_kwh"],
        "g36_no_economizer_coil_kwh": n["coil_energy_kwh"],
        "g36_no_economizer_cost": n["cost"],
        "g36_no_economizer_violation_ch_per_day": n["comfort_violation_ch_per_day"],
        "g36_no_economizer_saving_fraction": _saving(a["electric_kwh"], n["electric_kwh"]),
        # the rules the actor was regularised towards, on the same days: what SAC added to them
        "prior_rules_saving_fraction": _saving(r["electric_kwh"], b["electric_kwh"]),
        "prior_rules_coil_saving_fraction": _saving(r["coil_energy_kwh"], b["coil_energy_kwh"]),
        "prior_rules_electric_kwh": r["electric_kwh"],
        "prior_rules_violation_ch_per_day": r["comfort_violation_ch_per_day"],
        "saving_fraction_vs_prior_rules": _saving(a["electric_kwh"], r["electric_kwh"]),
        "kpis": k,
        "model_gap": {"in_model": in_model, "on_site": {n: k[n] for n in in_model}},
        "generalisation": generalisation(runs, site, train_range_c),
        "per_day": _per_day(runs, site),
        "assumptions": {
            "cop_heating": p.cop_heating,
            "cop_cooling": p.cop_cooling,
            "fan_design_w": round(p.fan_design_w, 2),
            "fan_design_m3s": p.fan_design_m3s,
            "tariff": site.tariff.model_dump(mode="json"),
            "baseline": "Guideline 36 with its economizer (differential dry-bulb, high limit "
            f"{BaselineSettings().economizer_high_limit_c} degC)",
        },
        "steps_per_day": STEPS_PER_DAY,
    }


def _per_day(runs: dict[str, pd.DataFrame], site: SiteConfig) -> list[dict[str, Any]]:
    daily = {name: daily_report(df, plant(site), site.tariff) for name, df in runs.items()}
    out = []
    for i, a in enumerate(daily["agent"]):
        row: dict[str, Any] = {"date": a["date"]}
        for name in CONTROLLERS:
            if name not in daily:
                continue
            d = daily[name][i]
            row[f"{name}_electric_kwh"] = d["electric_kwh"]
            row[f"{name}_coil_kwh"] = d["coil_energy_kwh"]
            row[f"{name}_fan_kwh"] = d["fan_energy_kwh"]
            row[f"{name}_violation_ch"] = d["comfort_violation_ch_per_day"]
            row[f"{name}_peak_kw"] = d["peak_coil_load_kw"]
            row[f"{name}_peak_electric_kw"] = d["peak_electric_kw"]
        out.append(row)
    return out
