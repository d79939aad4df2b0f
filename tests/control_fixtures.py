"""Small synthetic zones for the control tests: a clean table with an air side, its spans and
a (randomised, constrained) PI-ModNN. Real parts, small data."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import torch

from pipeline.constants import RHO_CP
from pipeline.control.episodes import EpisodeData, episode_data
from pipeline.modnn.config import ModelConfig
from pipeline.modnn.model import build_model
from pipeline.modnn.train import ModelBundle
from pipeline.modnn.windows import Scaler, Spans, split_spans
from pipeline.paths import PROJECT_ROOT
from pipeline.site.config import SiteConfig, load_site

SITE_FILE = PROJECT_ROOT / "sites" / "virtual_office.toml"


def clean_table(days: int = 20, seed: int = 0) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    ts = pd.date_range("2025-07-01 04:00", periods=days * 96, freq="15min", tz="UTC")
    hours = ts.tz_convert("America/New_York")
    hour = np.asarray(hours.hour + hours.minute / 60.0)
    occupied = (hour >= 6) & (hour < 18)
    t_out = 25 + 6 * np.sin(2 * np.pi * (hour - 9) / 24) + rng.normal(0, 0.3, len(ts))
    q_sup = np.where(occupied, 0.15, 0.0) + rng.uniform(0, 0.05, len(ts))
    q_out = np.minimum(np.where(occupied, 0.04, 0.0), q_sup)
    t_sup = 14 + rng.uniform(0, 3, len(ts))
    zone = 23 + 0.8 * np.sin(2 * np.pi * (hour - 14) / 24) + rng.normal(0, 0.1, len(ts))
    angle = 2 * np.pi * hour / 24
    return pd.DataFrame(
        {
            "ts_utc": ts,
            "zone_temp_c": zone,
            "outdoor_temp_c": t_out,
            "solar_w_m2": np.clip(600 * np.sin(np.pi * (hour - 6) / 12), 0, None),
            "occupancy": np.where(occupied, 4.0, 0.0),
            "hvac_load_w": RHO_CP * q_sup * (t_sup - zone),
            "supply_airflow_m3s": q_sup,
            "outdoor_airflow_m3s": q_out,
            "supply_temp_c": t_sup,
            "tod_sin": np.sin(angle),
            "tod_cos": np.cos(angle),
            "regime": "base",
            "gap_flag": np.zeros(len(ts), dtype="int8"),
        }
    )


def bundle(clean: pd.DataFrame, spans: Spans, seed: int = 0) -> ModelBundle:
    cfg = ModelConfig(seed=seed)
    torch.manual_seed(seed)
    model = build_model(cfg).eval()
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in model.parameters():
            p.add_(torch.randn(p.shape, generator=g) * 0.2)
    train = clean.iloc[spans.train.start : spans.train.stop]
    return ModelBundle(model, cfg, Scaler.fit(train))


def zone(
    days: int = 20, members: int = 2
) -> tuple[SiteConfig, pd.DataFrame, Spans, EpisodeData, list[ModelBundle]]:
    site = load_site(SITE_FILE)
    clean = clean_table(days)
    spans = split_spans(clean, 10, 4, 4)
    data = episode_data(clean, spans, site)
    return site, clean, spans, data, [bundle(clean, spans, s) for s in range(members)]


def small_bundle(folder: Path) -> Path:
    """A controller bundle of a briefly trained agent on the synthetic zone, in `folder`
    (for what needs a real bundle but not a good one: the docs' examples, bench_act)."""
    from pipeline.control.envs import EnvSource
    from pipeline.control.sac import SacConfig, make_agent
    from pipeline.deploy.bundle import make_bundle

    site, _, _, data, bundles = zone(members=1)
    agent, _ = make_agent(
        EnvSource(data, bundles), SacConfig(num_envs=4, learning_starts=64, batch_size=64)
    )
    agent.learn(256)
    make_bundle(agent, site, {"note": "a small bundle for tests and benchmarks"}, folder)
    return folder
