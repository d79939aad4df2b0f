"""The consistency rule, written once: a model may drive an agent or a controller only with
no temperature response violation, no wrong sign of dT/du and a MAE under the site's
threshold. The ensemble gate (control), the registry gate (deploy) and the asset checks read
the same reasons."""

from __future__ import annotations

from typing import Any


def consistency_failures(metrics: dict[str, Any], mae_threshold_c: float) -> list[str]:
    """Why the model fails the rule (empty: it passes)."""
    why = []
    if metrics.get("trv_ch", 0) != 0:
        why.append(f"TRV {metrics['trv_ch']:.3g} degC*h (must be 0)")
    if metrics.get("wrong_sign_fraction") not in (0, 0.0, None):
        why.append(f"wrong sign of dT/du in {metrics['wrong_sign_fraction']:.2%}")
    if metrics.get("mae_c", 0) > mae_threshold_c:
        why.append(f"MAE {metrics['mae_c']:.3f} > {mae_threshold_c} degC")
    return why
