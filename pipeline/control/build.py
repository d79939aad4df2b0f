"""Build what control needs, cached by data hash and configuration, with no Dagster in sight:
the ensemble of PI-ModNNs (each through the consistency gate), and the SAC agent."""

from __future__ import annotations

import dataclasses
import json
import shutil
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from pipeline.consistency.gate import consistency_failures
from pipeline.control.envs import EnvSource
from pipeline.control.episodes import EpisodeData, episode_data, logged_rows
from pipeline.control.refs import AgentRef, EnsembleRef, config_key
from pipeline.control.reward import PRESETS, RewardTerms, term_scales
from pipeline.control.sac import SacConfig, train_agent
from pipeline.control.teacher import TeacherGrid
from pipeline.hvac.prior_policy import PriorSettings
from pipeline.hvac.residual import on_rules
from pipeline.modnn.io import load_bundle, save_bundle
from pipeline.modnn.train import ModelBundle
from pipeline.modnn.windows import Spans
from pipeline.site.config import SiteConfig

Report = Callable[[str], None]


def gate(metrics: dict[str, Any], mae_threshold_c: float) -> list[str]:
    """Why a model may not drive an agent (empty: it may): the consistency rule."""
    return consistency_failures(metrics, mae_threshold_c)


def build_ensemble(
    clean: pd.DataFrame,
    spans: Spans,
    site: SiteConfig,
    member0_dir: str,
    member0_metrics: dict[str, Any],
    members: int,
    cache_dir: Path,
    data_sha256: str,
    report: Report = print,
) -> EnsembleRef:
    """Member 0 is the registered model; seeds 1..K-1 are trained with its configuration and
    kept only if they pass the same gate. Cached under `cache_dir/<key>/seed<s>`."""
    from pipeline.consistency.evaluate import evaluate
    from pipeline.modnn.train import fit

    base = load_bundle(member0_dir)
    key = config_key(base.config.to_dict(), spans.to_dict(), data_sha256, members)
    dirs, seeds, metrics, rejected = [member0_dir], [base.config.seed], [member0_metrics], []
    trained: list[dict[str, Any]] = []
    for seed in range(base.config.seed + 1, base.config.seed + members):
        where = cache_dir / key / f"seed{seed}"
        meta = where / "metrics.json"
        if meta.exists():
            m = json.loads(meta.read_text())
            report(f"ensemble member seed {seed}: cached")
        else:
            report(f"ensemble member seed {seed}: training")
            t0 = time.perf_counter()
            result = fit(clean, spans, replace(base.config, seed=seed))
            m = evaluate(result.bundle, clean, spans, site.model.load_levels_kw)
            save_bundle(result.bundle, where)
            meta.write_text(json.dumps(m, default=str))
            trained.append({"seed": seed, "seconds": round(time.perf_counter() - t0, 1), **m})
        why = gate(m, site.model.mae_threshold_c)
        if why:
            rejected.append({"seed": seed, "why": why})
            continue
        dirs.append(str(where))
        seeds.append(seed)
        metrics.append({k: m[k] for k in ("mae_c", "trv_ch", "wrong_sign_fraction")})
    return EnsembleRef(dirs, seeds, metrics, rejected, key=key, trained=trained)


def env_source(
    clean: pd.DataFrame, spans: Spans, site: SiteConfig, ensemble: EnsembleRef, cfg: SacConfig
) -> tuple[EnvSource, EpisodeData]:
    data = episode_data(clean, spans, site)
    bundles: list[ModelBundle] = [load_bundle(d) for d in ensemble.bundle_dirs[: cfg.ensemble]]
    src = EnvSource(
        data,
        bundles,
        PRESETS[cfg.reward],
        cfg.penalty_per_f,
        cfg.action_support,
        cfg.margin_c,
        residual_scale=cfg.residual_scale,
    )
    return src, data


def policy_term_scales(
    policy: Callable[[np.ndarray], np.ndarray], source: EnvSource, episodes: int = 16, seed: int = 1
) -> dict[str, float]:
    """Mean |r * l| per reward term over episodes of `policy` inside the model."""
    core = source.core(episodes, seed)
    obs = core.reset()
    parts: list[RewardTerms] = []
    done = False
    while not done:
        out = core.step(policy(obs))
        parts.append(out.terms)
        obs, done = out.obs, out.truncated
    stacked = RewardTerms(
        *[np.concatenate([getattr(p, f) for p in parts]) for f in RewardTerms.__dataclass_fields__]
    )
    return term_scales(stacked)


def measured_term_scales(data: EpisodeData, source: EnvSource) -> dict[str, float]:
    """The same table on the logged (baseline) operation of the train span."""
    from pipeline.control.core import step_reward
    from pipeline.modnn.windows import X

    f = data.features
    rows = logged_rows(data)
    act, prev = data.logged_actions(rows), data.logged_actions(rows - 1)
    terms, _ = step_reward(
        source.weights,
        data.site,
        act,
        prev,
        f[rows, X],
        f[rows, 2],
        data.local_hour[rows],
        f[rows + 1, X],
    )
    return term_scales(terms)


def build_agent(
    clean: pd.DataFrame,
    spans: Spans,
    site: SiteConfig,
    ensemble: EnsembleRef,
    cfg: SacConfig,
    cache_dir: Path,
    data_sha256: str,
    report: Report = print,
    trial: Any = None,
) -> AgentRef:
    """Train SAC in the ensemble (or reuse the cached agent of the same inputs). `trial`
    (control/site_trial.py SiteTrial): the site's veto on the teacher's comfort."""
    # the rules the actor is pulled towards are part of what the agent is made of
    prior = dataclasses.asdict(PriorSettings()) if cfg.prior != "none" else None
    if cfg.prior == "teacher":  # and the grid its teacher is searched over
        prior = {"rules": prior, "teacher_grid": dataclasses.asdict(TeacherGrid())}
        if trial is not None:  # the site's verdicts choose among them
            prior["trial"] = trial.key()
    key = config_key(
        cfg.to_dict(), ensemble.key, ensemble.seeds, spans.to_dict(), data_sha256, prior
    )
    where = cache_dir / key
    meta = where / "agent.json"
    if meta.exists():
        report(f"sac_agent: cached ({where})")
        return replace(AgentRef.from_dict(json.loads(meta.read_text())), cached=True)
    source, data = env_source(clean, spans, site, ensemble, cfg)
    report(
        f"sac_agent: {cfg.timesteps} transitions in {cfg.num_envs} envs, {len(data.starts)} start days"
    )
    if cfg.prior == "teacher" and len(data.val_starts):
        report(
            f"sac_agent: first the teacher: {len(TeacherGrid().settings())} settings of the rules "
            "rolled out on the held-out episodes"
        )
    t0 = time.perf_counter()
    agent, training = train_agent(
        source, cfg, report=lambda row: report(_progress(row, cfg)), trial=trial
    )
    seconds = time.perf_counter() - t0
    report(f"sac_agent: torch threads {training.threads_why}")
    if training.teacher:
        report(f"sac_agent: {teacher_line(training.teacher)}")
    if training.checkpoint:
        c = training.checkpoint
        report(
            f"sac_agent: kept the checkpoint at {c['timesteps']} of {c['of']} transitions "
            f"(held-out return {c['held_out_return']:.2f}, the best)"
        )
    where.mkdir(parents=True, exist_ok=True)
    agent.save(where / "agent.zip")

    def policy(obs: np.ndarray) -> np.ndarray:
        return agent.predict(obs, deterministic=True)[0]

    scales = {
        "baseline": measured_term_scales(data, source),
        "agent": policy_term_scales(policy, source),
    }
    ref = AgentRef(
        path=str(where / "agent.zip"),
        key=key,
        config=cfg.to_dict(),
        reward_weights=source.weights.to_dict(),
        curve=training.curve,
        term_scales=scales,
        train_seconds=round(seconds, 1),
        checkpoint=training.checkpoint,
        threads=training.threads,
        threads_why=training.threads_why,
        teacher=training.teacher,
    )
    meta.write_text(json.dumps(ref.to_dict(), indent=1, default=str))
    return ref


def remember_run(ref: AgentRef, run_id: str) -> AgentRef:
    """Record the MLflow run an agent was logged in, so a cache hit logs no second run."""
    ref = replace(ref, mlflow_run_id=run_id)
    meta = Path(ref.path).with_name("agent.json")
    meta.write_text(json.dumps(replace(ref, cached=False).to_dict(), indent=1, default=str))
    return ref


def _progress(row: dict[str, Any], cfg: SacConfig) -> str:
    pct = 100.0 * row["timesteps"] / cfg.timesteps
    held = row.get("held_out_return")
    held_text = "" if held is None else f", held-out {held:.1f} (best at {row['best_timesteps']})"
    return (
        f"sac_agent: {row['timesteps']}/{cfg.timesteps} transitions ({pct:.0f} %), "
        f"{row['updates']} updates, {row['seconds']:.0f} s, about {row['eta_seconds']:.0f} s "
        f"left, episode reward {row['episode_reward']:.1f}{held_text}"
    )


def teacher_line(teacher: dict[str, Any]) -> str:
    s = teacher["settings"]
    return (
        f"teacher: the rules held {s['cool_margin_k']:g} K under the upper bound, cooled "
        f"{s['prestart_hours']:g} h before occupancy, coasting {s['coast_minutes']:g} min at "
        f"its end (held-out return {teacher['held_out_return']:.2f}; the hand rules "
        f"{teacher['rules_held_out_return']:.2f})" + _trial_text(teacher.get("trial"))
    )


def _trial_text(trial: dict[str, Any] | None) -> str:
    if not trial:
        return ""
    if trial["violation_ch_per_day"] is None:
        return f"; no setting passed the site trial ({trial['tried']} tried): the hand rules"
    days = trial["days"]
    verdict = "within" if trial["passed"] else "OVER"
    return (
        f"; site trial {days[0]}..{days[-1]}: {trial['violation_ch_per_day']:.3f} degC*h/day, "
        f"{verdict} {trial['limit_ch_per_day']:.3f}, setting {trial['tried']} in the model's "
        "order"
    )


def agent_rules(ref: AgentRef) -> PriorSettings | None:
    """The settings of the rules the agent runs on: its teacher's, or None (the hand rules)."""
    return PriorSettings(**ref.teacher["settings"]) if ref.teacher else None


def load_policy(ref: AgentRef, site: SiteConfig) -> Callable[[np.ndarray], np.ndarray]:
    """The agent as a policy over observations: its own output, or for a residual agent
    (`residual_scale` > 0) that output on the rules it was trained on (`agent_rules`)."""
    from stable_baselines3 import SAC

    agent = SAC.load(ref.path, device="cpu")
    scale, rules = float(ref.config.get("residual_scale", 0.0)), agent_rules(ref)
    if scale <= 0.0:
        return lambda obs: agent.predict(obs, deterministic=True)[0]

    def policy(obs: np.ndarray) -> np.ndarray:
        residual = agent.predict(obs, deterministic=True)[0]
        return on_rules(obs, residual, site.comfort, site.actuators, scale, rules)

    return policy


def remove_cache(cache_dir: Path) -> None:
    shutil.rmtree(cache_dir, ignore_errors=True)
