"""Make a controller bundle from a trained SAC agent (the training side: torch, SB3).

The folder holds `policy.onnx` (the deterministic SAC actor, output in [-1, 1]), `bundle.json`
(observation layout, action mapping and the site's bounds, units and time zone),
`model_card.json` and `model_card.md`, and `SHA256SUMS` over all of them.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.deploy.runtime import CHECKSUMS, INPUT_ROLES, OUTPUTS, sha256
from pipeline.hvac import agent_io
from pipeline.site.config import SiteConfig

BUNDLE_FORMAT = 1


def export_actor_onnx(agent: Any, path: Path) -> None:
    """The deterministic actor, obs (N, N_OBS) float32 -> action (N, 3) in [-1, 1]."""
    import torch

    class Deterministic(torch.nn.Module):
        """SB3's deterministic SAC action, tanh(mu(latent(obs))), without the Normal
        distribution object (its argument validation does not export)."""

        def __init__(self, actor: Any) -> None:
            super().__init__()
            self.actor = actor

        def forward(self, obs: torch.Tensor) -> torch.Tensor:
            a = self.actor
            features = a.extract_features(obs, a.features_extractor)
            return torch.tanh(a.mu(a.latent_pi(features)))

    module = Deterministic(agent.policy.actor).eval()
    example = torch.zeros(1, agent_io.N_OBS)
    batch = torch.export.Dim("batch", min=1, max=1_000_000)
    torch.onnx.export(
        module,
        (example,),
        str(path),
        input_names=["obs"],
        output_names=["action"],
        dynamic_shapes={"obs": {0: batch}},
        dynamo=True,
        external_data=False,
    )


def onnx_matches_torch(agent: Any, path: Path, n: int = 512, seed: int = 0) -> float:
    """Largest |ONNX - torch| over random observations (the bundle gate wants < 1e-5)."""
    import onnxruntime as ort
    import torch

    obs = np.random.default_rng(seed).normal(0, 1, (n, agent_io.N_OBS)).astype(np.float32)
    with torch.no_grad():
        ref = agent.policy.actor(torch.from_numpy(obs), deterministic=True).numpy()
    got = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"]).run(
        None, {"obs": obs}
    )[0]
    return float(np.abs(got - ref).max())


def bundle_spec(
    site: SiteConfig, residual_scale: float = 0.0, rules: dict[str, float] | None = None
) -> dict[str, Any]:
    units = {r: site.points[r].unit for r in INPUT_ROLES}
    for role, si_unit in OUTPUTS.values():
        units[role] = site.points[role].unit if role in site.points else si_unit
    return {
        "format": BUNDLE_FORMAT,
        "site": site.site.name,
        "timezone": site.site.timezone,
        "policy": "policy.onnx",
        "observation": list(agent_io.OBS_NAMES),
        "action": ["supply_airflow", "outdoor_airflow", "supply_temp"],
        "action_mapping": f"airflows: a < {agent_io.OFF_BELOW} is off, then linear to Q_max m3/s; "
        f"then Table 2 by local time, Q_out <= Q_sup, the minimum outdoor air while occupied; "
        f"T_sup relative to the mixed air of those airflows: |a| < {agent_io.COIL_OFF_BAND} is "
        "the mixed air (coil off), below it linear down to T_min at -1, above it up to T_max at +1; "
        "a setpoint within 1 K of the mixed air leaves the coils off",
        "comfort": site.comfort.model_dump(),
        "actuators": site.actuators.model_dump(),
        "comfort_guard_k": site.control.comfort_guard_k,
        # > 0: the policy's output is a residual on the rules (hvac/residual.py), times this
        "residual_scale": residual_scale,
        # the settings of the rules the residual is on (its teacher's); absent: the hand rules
        **({"rules": rules} if rules else {}),
        "units": units,
        "plausible_ranges": {r: list(site.plausible_range(r)) for r in INPUT_ROLES},
        "obs_scaling": {
            "temp_center_c": agent_io.TEMP_CENTER_C,
            "temp_scale_c": agent_io.TEMP_SCALE_C,
            "solar_scale": agent_io.SOLAR_SCALE,
            "occ_scale": agent_io.OCC_SCALE,
        },
    }


def card_markdown(card: dict[str, Any]) -> str:
    lines = [f"# Controller bundle — {card['site']}", ""]
    for section, values in card.items():
        if isinstance(values, dict):
            lines += [f"## {section}", "", *[f"- **{k}**: {v}" for k, v in values.items()], ""]
        else:
            lines.append(f"- **{section}**: {values}")
    return "\n".join(lines) + "\n"


def write_checksums(folder: Path) -> None:
    files = sorted(p for p in folder.iterdir() if p.is_file() and p.name != CHECKSUMS)
    (folder / CHECKSUMS).write_text("".join(f"{sha256(p)}  {p.name}\n" for p in files))


def make_bundle(
    agent: Any,
    site: SiteConfig,
    card: dict[str, Any],
    folder: Path,
    residual_scale: float = 0.0,
    rules: dict[str, float] | None = None,
) -> dict[str, Any]:
    """Write the bundle into `folder` (replaced whole); returns the bundle's own checks.
    `residual_scale` > 0: the agent's actions are residuals on the rules (`hvac/residual.py`),
    whose settings are `rules` (PriorSettings fields; None: the hand rules)."""
    tmp = folder.with_name(folder.name + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    export_actor_onnx(agent, tmp / "policy.onnx")
    diff = onnx_matches_torch(agent, tmp / "policy.onnx")
    (tmp / "bundle.json").write_text(json.dumps(bundle_spec(site, residual_scale, rules), indent=1))
    card = {"site": site.site.name, **card, "onnx_max_abs_diff": diff}
    (tmp / "model_card.json").write_text(json.dumps(card, indent=1, default=str))
    (tmp / "model_card.md").write_text(card_markdown(card))
    write_checksums(tmp)
    shutil.rmtree(folder, ignore_errors=True)
    tmp.rename(folder)
    return {"onnx_max_abs_diff": diff}
