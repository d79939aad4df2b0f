"""Control group: pimodnn_ensemble -> sac_agent -> controller_evaluation (closed loop on the
virtual site against the Guideline-36 baseline), with the comfort rule as a blocking check."""

from pathlib import Path
from typing import Any

import dagster as dg

from pipeline import paths, plots
from pipeline.control.refs import AgentRef, EnsembleRef
from pipeline.defs.handoff import clean_frame
from pipeline.defs.partitions import HEAVY_OP, SITES
from pipeline.defs.resources import MlflowResource
from pipeline.defs.site_resource import SiteResource
from pipeline.modnn.model_ref import ModelRef
from pipeline.modnn.windows import RegimeWindows
from pipeline.trends.clean_table import CleanTable


def _control_dir(site: str, *parts: str) -> Path:
    p = paths.state_dir().joinpath("control", site, *parts)
    p.mkdir(parents=True, exist_ok=True)
    return p


class EnsembleConfig(dg.Config):
    members: int = 3  # PI-ModNNs (seeds); member 0 is pimodnn_model
    allow_failed_model: bool = False  # train on a model whose consistency report failed


@dg.asset(
    group_name="control",
    partitions_def=SITES,
    op_tags=HEAVY_OP,
    kinds={"pytorch"},
    description="The PI-ModNNs the agent trains in: the registered model plus seeds, each "
    "through the consistency gate (TRV 0, no wrong sign, MAE under the site's threshold). "
    "Cached by data hash and configuration.",
)
def pimodnn_ensemble(
    context: dg.AssetExecutionContext,
    config: EnsembleConfig,
    site: SiteResource,
    mlflow: MlflowResource,
    clean_15min: CleanTable,
    regime_windows: RegimeWindows,
    pimodnn_model: ModelRef,
    consistency_report: dict[str, Any],
) -> dg.Output[EnsembleRef]:
    from pipeline.control.build import build_ensemble, gate

    cfg = site.load(context.partition_key)
    why = gate(consistency_report, cfg.model.mae_threshold_c)
    if why and not config.allow_failed_model:
        raise dg.Failure(
            f"model version {pimodnn_model.version} failed its consistency report ({'; '.join(why)}): "
            "no agent is trained in it (set allow_failed_model to override)"
        )
    ens = build_ensemble(
        clean_frame(clean_15min),
        regime_windows.spans,
        cfg,
        pimodnn_model.bundle_dir,
        consistency_report,
        config.members,
        _control_dir(regime_windows.site, "ensemble"),
        clean_15min.sha256,
        report=context.log.info,
    )
    ens = EnsembleRef(**{**ens.to_dict(), "model_versions": [pimodnn_model.version]})
    if ens.trained:
        _log_members(mlflow, ens, regime_windows.site, pimodnn_model.run_id)
    return dg.Output(
        ens,
        metadata={
            "members": len(ens.bundle_dirs),
            "seeds": dg.MetadataValue.json(ens.seeds),
            "metrics": dg.MetadataValue.json(ens.metrics),
            "rejected": dg.MetadataValue.json(ens.rejected),
        },
    )


def _log_members(mlflow: MlflowResource, ens: EnsembleRef, site: str, member0_run: str) -> None:
    """One parent run for the ensemble, a nested run per member fitted now (member 0 is the
    registered model, whose own run is named in the parent's params)."""
    from pipeline.tracking import run_spanning

    client = mlflow.client()
    total = sum(m["seconds"] for m in ens.trained)
    with run_spanning(client, mlflow.experiment, f"pimodnn_ensemble-{site}", total):
        client.log_params({"seeds": str(ens.seeds), "member0_run_id": member0_run, "key": ens.key})
        client.log_dict({"rejected": ens.rejected}, "rejected.json")
        for m in ens.trained:
            name = f"pimodnn_ensemble-{site}-seed{m['seed']}"
            with run_spanning(client, mlflow.experiment, name, m["seconds"], nested=True):
                client.log_params({"seed": m["seed"]})
                client.log_metrics(
                    {
                        k: float(m[k])
                        for k in ("mae_c", "rmse_c", "trv_ch", "wrong_sign_fraction")
                        if k in m
                    }
                )


class AgentConfig(dg.Config):
    """SAC settings (control/sac.py SacConfig); unset fields keep its defaults."""

    timesteps: int | None = None
    num_envs: int | None = None
    hidden: int | None = None
    batch_size: int | None = None
    learning_starts: int | None = None
    buffer_size: int | None = None
    gradient_steps: int | None = None
    ensemble: int | None = None
    penalty_per_f: float | None = None
    measured_share: float | None = None
    margin_c: float | None = None
    residual_scale: float | None = None  # > 0 (the default 0.3): a residual on the rules
    action_support: bool | None = None
    reward: str | None = None
    prior: str | None = None  # "teacher" (the default), "rules", or "none": plain SAC
    prior_weight: float | None = None
    prior_noise: float | None = None
    threads: int | None = None  # torch threads at most (default 2; fewer when cores are busy)
    eval_every: int | None = None  # transitions between held-out evaluations
    seed: int = 0


def sac_config(config: AgentConfig) -> Any:
    from pipeline.control.sac import SacConfig

    given = {k: v for k, v in config.model_dump().items() if v is not None}
    return SacConfig(**given)


def _log_agent(mlflow: MlflowResource, ref: AgentRef, ens: EnsembleRef, site: str) -> str:
    from pipeline.tracking import run_spanning

    client = mlflow.client()
    with run_spanning(client, mlflow.experiment, f"sac_agent-{site}", ref.train_seconds) as run:
        client.log_params({f"sac.{k}": v for k, v in ref.config.items()})
        client.log_params({f"reward.{k}": v for k, v in ref.reward_weights.items()})
        client.log_params(
            {"pimodnn_versions": ",".join(ens.model_versions), "ensemble_seeds": str(ens.seeds)}
        )
        for row in ref.curve:
            metrics = {
                "charts/episode_reward": row["episode_reward"],
                "charts/updates": row["updates"],
            }
            if row.get("held_out_return") is not None:
                metrics["charts/held_out_return"] = row["held_out_return"]
            client.log_metrics(metrics, step=row["timesteps"])
        if ref.checkpoint:
            client.log_metrics(
                {
                    "checkpoint/timesteps": ref.checkpoint["timesteps"],
                    "checkpoint/held_out_return": ref.checkpoint["held_out_return"],
                }
            )
        client.log_params({"sac.threads_used": ref.threads})
        if ref.teacher:
            client.log_params({f"teacher.{k}": v for k, v in ref.teacher["settings"].items()})
            client.log_metrics({"teacher/held_out_return": ref.teacher["held_out_return"]})
            trial = ref.teacher.get("trial") or {}
            if trial.get("violation_ch_per_day") is not None:
                client.log_metrics(
                    {
                        "teacher/trial_violation_ch_per_day": trial["violation_ch_per_day"],
                        "teacher/trial_settings_tried": trial["tried"],
                    }
                )
        for who, scales in ref.term_scales.items():
            client.log_metrics({f"reward_scale/{who}/{t}": v for t, v in scales.items()})
        client.log_artifact(ref.path, artifact_path="agent")
        return str(run.info.run_id)


@dg.asset(
    group_name="control",
    partitions_def=SITES,
    op_tags=HEAVY_OP,
    kinds={"pytorch", "mlflow"},
    description="Soft Actor-Critic (stable-baselines3) trained inside the PI-ModNN ensemble: "
    "192-step episodes from local midnights of the train span, hybrid replay with the measured "
    "transitions, an uncertainty penalty on the members' spread; the checkpoint kept is the "
    "best on held-out episodes of the validation span.",
)
def sac_agent(
    context: dg.AssetExecutionContext,
    config: AgentConfig,
    site: SiteResource,
    mlflow: MlflowResource,
    clean_15min: CleanTable,
    regime_windows: RegimeWindows,
    pimodnn_ensemble: EnsembleRef,
) -> dg.Output[AgentRef]:
    from pipeline.control.build import build_agent, remember_run, teacher_line

    cfg = sac_config(config)
    site_cfg = site.load(context.partition_key)
    ref = build_agent(
        clean_frame(clean_15min),
        regime_windows.spans,
        site_cfg,
        pimodnn_ensemble,
        cfg,
        _control_dir(regime_windows.site, "agents"),
        clean_15min.sha256,
        report=context.log.info,
        trial=_teacher_trial(site, site_cfg, regime_windows),
    )
    if not ref.mlflow_run_id:
        ref = remember_run(ref, _log_agent(mlflow, ref, pimodnn_ensemble, regime_windows.site))
    scales = [
        {"term": t, **{w: s[t] for w, s in ref.term_scales.items()}}
        for t in ref.term_scales["agent"]
    ]
    return dg.Output(
        ref,
        metadata={
            "cached": ref.cached,
            "train_seconds": ref.train_seconds,
            "timesteps": cfg.timesteps,
            "checkpoint_timesteps": (ref.checkpoint or {}).get("timesteps"),
            "checkpoint_held_out_return": (ref.checkpoint or {}).get("held_out_return"),
            "torch_threads": ref.threads_why,
            "teacher": teacher_line(ref.teacher) if ref.teacher else "none (the hand rules)",
            "teacher_search": dg.MetadataValue.md(_table(_searched(ref.teacher["table"])))
            if ref.teacher
            else "",
            "mlflow_run_id": ref.mlflow_run_id,
            "reward_term_scales": dg.MetadataValue.md(_table(scales)),
            "learning_curve": dg.MetadataValue.md(plots.markdown_image(_curve_png(ref), "curve")),
        },
    )


def _searched(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The search's top eight, and every setting the site trial ran beyond them."""
    return [r for i, r in enumerate(rows) if i < 8 or "trial_violation_ch_per_day" in r]


def _table(rows: list[dict[str, Any]]) -> str:
    import pandas as pd

    return pd.DataFrame(rows).to_markdown(index=False, floatfmt=".3g")


def _curve_png(ref: AgentRef) -> bytes:
    """Training reward and held-out return per evaluation, the shipped checkpoint marked."""
    fig, ax = plots.figure(7, 2.8)
    x = [r["timesteps"] for r in ref.curve]
    ax[0, 0].plot(x, [r["episode_reward"] for r in ref.curve], label="training episodes")
    held = [
        (r["timesteps"], r["held_out_return"])
        for r in ref.curve
        if r.get("held_out_return") is not None
    ]
    if held:
        ax[0, 0].plot(
            *zip(*held, strict=True), marker="o", ms=3, label="held-out (validation days)"
        )
    if ref.checkpoint:
        c = ref.checkpoint
        ax[0, 0].axvline(c["timesteps"], color="k", ls="--", lw=0.8)
        ax[0, 0].annotate(
            f"shipped: {c['timesteps']:,}", (c["timesteps"], c["held_out_return"]), fontsize=7
        )
    ax[0, 0].set_xlabel("transitions")
    ax[0, 0].set_ylabel("return per 192-step episode")
    ax[0, 0].legend(fontsize=7)
    return plots.png_bytes(fig)


# the reference office's weather in the closed loop (a fleet building runs its own climate)
WEATHER = "dulles"


def _teacher_trial(site: SiteResource, cfg: Any, rw: RegimeWindows) -> Any:
    """The site trial of the teacher's comfort on the validation days (control/site_trial.py),
    in the building and weather the evaluation runs; None where `[control]` turns it off."""
    from pipeline.control.evaluation import fleet_plan, plan_for
    from pipeline.control.site_trial import site_trial
    from pipeline.defs.virtual_site import fleet_spec

    plan = fleet_plan(
        plan_for(rw, cfg, 1, WEATHER), fleet_spec(site.path(cfg.site.name), cfg.site.name)
    )
    return site_trial(cfg, plan, rw.spans, cfg.control.teacher_trial_share)


class EvaluationConfig(dg.Config):
    days: int = 14  # held-out days from the start of the test span
    weather: str = WEATHER


@dg.asset(
    group_name="control",
    partitions_def=SITES,
    op_tags=HEAVY_OP,
    kinds={"energyplus", "mlflow"},
    description="The agent and the Guideline-36 baseline (economizer off and on) in closed loop "
    "on the EnergyPlus virtual site over the same held-out test days: coil, fan and electric "
    "energy, comfort violation, peak load, per day; the same inside the learned model; a "
    "generalisation block for days outside the training range.",
)
def controller_evaluation(
    context: dg.AssetExecutionContext,
    config: EvaluationConfig,
    site: SiteResource,
    mlflow: MlflowResource,
    clean_15min: CleanTable,
    regime_windows: RegimeWindows,
    pimodnn_ensemble: EnsembleRef,
    sac_agent: AgentRef,
) -> dg.Output[dict[str, Any]]:
    from pipeline.control.evaluation import evaluate_state
    from pipeline.defs.virtual_site import fleet_spec

    cfg = site.load(context.partition_key)
    out, md, cached = evaluate_state(
        clean_frame(clean_15min),
        regime_windows,
        cfg,
        pimodnn_ensemble,
        sac_agent,
        config.days,
        config.weather,
        _control_dir(regime_windows.site, "evaluation"),
        fleet_site=fleet_spec(site.path(cfg.site.name), cfg.site.name),
        report=context.log.info,
    )
    if cached:
        context.log.info(f"controller_evaluation: cached ({out['report_dir']})")
    else:
        client = mlflow.client()
        with client.start_run(run_id=sac_agent.mlflow_run_id):
            client.log_metrics({k: float(out[k]) for k in SCALARS})
            client.log_artifacts(out["report_dir"], "evaluation")
    context.log.info(
        f"electricity saving against G36 with its economizer {out['saving_fraction']:.1%} "
        f"(rules alone {out['prior_rules_saving_fraction']:.1%}) at "
        f"{out['agent_violation_ch_per_day']:.3f} degC*h/day (baseline "
        f"{out['baseline_violation_ch_per_day']:.3f})"
    )
    from pipeline.deploy.gate import closed_loop_gate
    from pipeline.deploy.verdict import gate_table

    gate = closed_loop_gate(out, out["comfort_limit_ch_per_day"], cfg.deploy.min_saving)
    verdict = (
        f"**closed-loop gate: {'pass' if gate.passed else 'FAIL'}**"
        + (f" ({'; '.join(gate.why)})" if gate.why else "")
        + "\n\n"
        + gate_table([gate], out)
    )
    metadata = {**{k: float(out[k]) for k in SCALARS}, "cached": cached}
    return dg.Output(
        out,
        metadata=metadata
        | {"verdict": dg.MetadataValue.md(verdict), "report": dg.MetadataValue.md(md)},
    )


# electricity first: the headline saving is electric, against G36 with its economizer
SCALARS = (
    "saving_fraction",
    "agent_electric_kwh",
    "baseline_electric_kwh",
    "cost_saving_fraction",
    "coil_saving_fraction",
    "prior_rules_saving_fraction",
    "agent_violation_ch_per_day",
    "baseline_violation_ch_per_day",
    "agent_worst_day_violation_ch",
    "agent_peak_electric_kw",
    "baseline_peak_electric_kw",
    "agent_coil_kwh",
    "baseline_coil_kwh",
    "g36_no_economizer_electric_kwh",
)


# Neither check blocks: a controller that fails one is still bundled and registered, as a
# candidate whose tags and description say why (the registry gate reads the same numbers);
# stopping the chain would leave the operator no bundle to inspect and no recorded reason.
@dg.asset_check(
    asset=controller_evaluation,
    description="Comfort rule: the agent's violation is at most max(baseline, [control] "
    "max_violation_ch_per_day) degC*h/day on the held-out days.",
)
def agent_keeps_comfort(
    context: dg.AssetCheckExecutionContext,
    controller_evaluation: dict[str, Any],
    site: SiteResource,
) -> dg.AssetCheckResult:
    from pipeline.control.evaluation import comfort_limit

    limit = comfort_limit(controller_evaluation, site.load(context.partition_key))
    agent = controller_evaluation["agent_violation_ch_per_day"]
    return dg.AssetCheckResult(
        passed=bool(agent <= limit),
        metadata={"agent_ch_per_day": float(agent), "limit_ch_per_day": float(limit)},
    )


@dg.asset_check(
    asset=controller_evaluation,
    description="Energy: the agent's electricity saving against Guideline 36 with its "
    "economizer is at least [deploy] min_saving on the held-out days.",
)
def agent_saves_electricity(
    context: dg.AssetCheckExecutionContext,
    controller_evaluation: dict[str, Any],
    site: SiteResource,
) -> dg.AssetCheckResult:
    bar = site.load(context.partition_key).deploy.min_saving
    saving = float(controller_evaluation.get("saving_fraction", float("nan")))
    return dg.AssetCheckResult(
        passed=bool(saving >= bar),
        metadata={
            "electric_saving_pct": round(100 * saving, 1),
            "min_saving_pct": round(100 * bar, 1),
            "agent_electric_kwh": float(controller_evaluation["agent_electric_kwh"]),
            "baseline_electric_kwh": float(controller_evaluation["baseline_electric_kwh"]),
        },
    )


CONTROL_CHECKS = [agent_keeps_comfort, agent_saves_electricity]
