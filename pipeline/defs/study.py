"""prior_value_study: the paper's ablation as an asset (grid from the site file's [study],
overridable in run config). Finished cells are cached, so a re-run only trains what changed."""

import dagster as dg
import pandas as pd

from pipeline import paths
from pipeline.defs.resources import MlflowResource
from pipeline.defs.site_resource import SiteResource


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


@dg.asset(
    group_name="model",
    deps=["clean_15min"],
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
) -> dg.MaterializeResult:
    from pipeline.consistency.study import StudyGrid, run_study
    from pipeline.consistency.study_report import write_report

    cfg = site.load()
    s = cfg.study
    grid = StudyGrid(
        train_days=tuple(config.train_days or s.train_days),
        val_days=config.val_days or s.val_days,
        test_days=config.test_days or s.test_days,
        seeds=config.seeds or s.seeds,
        variants=tuple(config.variants or s.variants),
        epochs=config.epochs if config.epochs is not None else s.epochs,
        workers=config.workers or s.workers,
    )
    clean = site.clean()
    regime = config.regime or str(clean["regime"].iloc[-1])
    clean = clean[clean["regime"].astype(str) == regime].reset_index(drop=True)
    study_dir = paths.state_dir() / "study" / cfg.site.name
    try:
        result = run_study(
            clean, grid, study_dir / "cells", cfg.model.load_levels_kw, progress=context.log.info
        )
    except ValueError as e:
        raise dg.Failure(f"prior_value_study on regime {regime!r}: {e}") from e
    out = result.as_dict() | {"regime": regime, "site": cfg.site.name}
    rep = write_report(
        out, study_dir / "report", f"Value of prior knowledge — {cfg.site.name}, regime {regime}"
    )
    client = mlflow.client()
    with client.start_run(run_name=f"prior_value_study-{cfg.site.name}"):
        client.log_params({"train_days": grid.train_days, "seeds": grid.seeds, "variants": ",".join(grid.variants),
                           "val_days": grid.val_days, "test_days": grid.test_days, "regime": regime})  # fmt: skip
        client.log_artifacts(rep["dir"], artifact_path="prior_value_study")
    ri = pd.DataFrame(result.ri)
    ri_table = (
        ri[["metric", "rule", "base", "added", "train_days", "n", "median", "q25", "q75"]]
        if len(ri)
        else ri
    )
    constrained = [r for r in result.runs if r["variant"] in ("pimodnn", "modnn_l")]
    return dg.MaterializeResult(
        metadata={
            "runs": len(result.runs),
            "cached_runs": result.cached,
            "seconds": round(result.seconds, 1),
            "constrained_runs_max_trv_ch": max((r["trv_ch"] for r in constrained), default=0.0),
            "constrained_runs_max_wrong_sign": max(
                (r["wrong_sign_fraction"] for r in constrained), default=0.0
            ),
            "summary": dg.MetadataValue.md(rep["summary"].to_markdown(index=False, floatfmt=".4g")),
            "rule_importance": dg.MetadataValue.md(
                ri_table.to_markdown(index=False, floatfmt=".3g")
            ),
            "report": dg.MetadataValue.md(rep["markdown_embedded"]),
            "report_path": dg.MetadataValue.path(rep["markdown_path"]),
        }
    )
