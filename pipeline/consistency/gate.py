"""The consistency rule, written once: a model may drive an agent or a controller only with
no temperature response violation, no wrong sign of dT/du and a MAE under the site's
threshold. The ensemble gate (control), the registry gate (deploy) and the asset checks read
the same reasons. A metric that is missing or not a finite number fails: a gate that cannot
read its number does not pass."""

from __future__ import annotations

import math
import numbers
from typing import Any

RULE_METRICS = ("trv_ch", "wrong_sign_fraction", "mae_c")


def _finite(metrics: dict[str, Any], key: str) -> float | None:
    value = metrics.get(key)
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        return None
    value = float(value)
    return value if math.isfinite(value) else None


def consistency_failures(metrics: dict[str, Any], mae_threshold_c: float) -> list[str]:
    """Why the model fails the rule (empty: it passes)."""
    values = {k: _finite(metrics, k) for k in RULE_METRICS}
    why = [f"no finite {k} in the report" for k, v in values.items() if v is None]
    trv, wrong, mae = (values[k] for k in RULE_METRICS)
    if trv is not None and trv != 0:
        why.append(f"TRV {trv:.3g} degC*h (must be 0)")
    if wrong is not None and wrong != 0:
        why.append(f"wrong sign of dT/du in {wrong:.2%}")
    if mae is not None and mae > mae_threshold_c:
        why.append(f"MAE {mae:.3f} > {mae_threshold_c} degC")
    return why
