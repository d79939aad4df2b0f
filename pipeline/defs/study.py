"""prior_value_study: the paper's ablation as an asset (grid from the site file's [study],
overridable in run config). Finished cells are cached, so a re-run only trains what changed."""

from typing import Any

import dagster as dg
import pandas as pd

from pipeline import paths
from pipeline.defs.handoff import clean_frame
from pipeline.defs.partitions import HEAVY_OP, SITES
from pipeline.defs.resources import MlflowResource
from pipeline.defs.site_resource import SiteResource
from pipeline.modnn.config import CONSTRAINED_VARIANTS
from pipeline.trends.clean_table import CleanTable


class StudyConfig(dg.Config):
    """Leave a field unset to take the site file's [study] value."""

    train_days: list[int] | None = None
    val_days: int | None = None
    test_days: int | None = None
    seeds: int | None = None
    variants: list[str] | None = None
    epochs: int | None = None
    workers: int | None = None
    regime: str | None = None  # default: the regime in force at the end of the data


def _grid(config: StudyConfig, cfg: Any) -> Any:
    from pipeline.study.runner import STUDY_VARIANTS, StudyGrid

    s = cfg.study
    return StudyGrid(
        train_days=tuple(config.train_days or s.train_days),
        val_days=config.val_days or s.val_days,
        test_days=config.test_days or s.test_days,
        seeds=config.seeds or s.seeds,
        variants=tuple(config.variants or s.variants or STUDY_VARIANTS),
        epochs=config.epochs if config.epochs is not None else s.epochs,
        workers=config.workers or s.workers,
    )


def _log_study(
    mlflow: MlflowResource, grid: Any, regime: str, site: str, report_dir: str, seconds: float
) -> None:
    from pipeline.tracking import run_spanning

    params = {"train_days": grid.train_days, "seeds": grid.seeds, "val_days": grid.val_days}
    params |= {"variants": ",".join(grid.variants), "test_days": grid.test_days, "regime": regime}
    client = mlflow.client()
    with run_spanning(client, mlflow.experiment, f"prior_value_study-{site}", seconds):
        client.log_params(params)
        client.log_artifacts(report_dir, artifact_path="prior_value_study")


def _study_metadata(result: Any, rep: dict[str, Any]) -> dict[str, Any]:
    ri = pd.DataFrame(result.ri)
    cols = ["metric", "rule", "base", "added", "train_days", "n", "median", "q25", "q75"]
    ri_table = ri[cols] if len(ri) else ri
    constrained = [r for r in result.runs if r["variant"] in CONSTRAINED_VARIANTS]
    return {
        "runs": len(result.runs),
        "cached_runs": result.cached,
        "seconds": round(result.seconds, 1),
        "constrained_runs_max_trv_ch": max((r["trv_ch"] for r in constrained), default=0.0),
        "constrained_runs_max_wrong_sign": max(
            (r["wrong_sign_fraction"] for r in constrained), default=0.0
        ),
        "summary": dg.MetadataValue.md(rep["summary"].to_markdown(index=False, floatfmt=".4g")),
        "rule_importance": dg.MetadataValue.md(ri_table.to_markdown(index=False, floatfmt=".3g")),
        "report": dg.MetadataValue.md(rep["markdown_embedded"]),
        "report_path": dg.MetadataValue.path(rep["markdown_path"]),
    }


@dg.asset(
    group_name="model",
    partitions_def=SITES,
    op_tags=HEAVY_OP,
    kinds={"pytorch", "mlflow"},
    description="Value of prior knowledge (paper §2.2.3.3): five variants x training sizes x seeds on "
    "one fixed test span; MAE, TRV and wrong-sign fraction per run, rule importance per rule and "
    "size, the paper's Figures 5, 6, 8, 9, 14 and a report that checks the paper's claims.",
)
def prior_value_study(
    context: dg.AssetExecutionContext,
    config: StudyConfig,
    site: SiteResource,
    mlflow: MlflowResource,
    clean_15min: CleanTable,
) -> dg.Output[dict[str, Any]]:
    from pipeline.study.report import write_report
    from pipeline.study.runner import run_study

    cfg = site.load(context.partition_key)
    grid = _grid(config, cfg)
    clean = clean_frame(clean_15min)
    regime = config.regime or str(clean["regime"].iloc[-1])
    clean = clean[clean["regime"].astype(str) == regime].reset_index(drop=True)
    study_dir = paths.state_dir() / "study" / clean_15min.site
    try:
        result = run_study(
            clean, grid, study_dir / "cells", cfg.model.load_levels_kw, progress=context.log.info
        )
    except ValueError as e:
        raise dg.Failure(f"prior_value_study on regime {regime!r}: {e}") from e
    out = result.as_dict() | {"regime": regime, "site": clean_15min.site}
    title = f"Value of prior knowledge — {clean_15min.site}, regime {regime}"
    rep = write_report(out, study_dir / "report", title)
    _log_study(mlflow, grid, regime, clean_15min.site, rep["dir"], result.seconds)
    return dg.Output(out, metadata=_study_metadata(result, rep))
