"""`thermopilot story drift [--days-after N] [--no-change] [--restart-after K] [--interval S]
[--timeout MIN] [--state DIR] [--json PATH] [--page PATH]`: the paper's drift story end to end,
run by Dagster's own machinery (a real instance with `dagster-daemon`), not by function calls.

1. The virtual site simulates June and the days after it, with an undeclared change of internal
   gains (people -> heat lamps) on 2025-07-01 (none with `--no-change`). The story's site file
   does not know it.
2. June lands in the landing folder; `landing_sensor` ingests it. A person (this command) runs
   `model_retrain_job` once: the zone model passes its consistency report and is `production`.
3. Each later day lands as its own export, as a BMS sends them. Without a human,
   `landing_sensor` ingests each one and refreshes `model_residuals`; `residual_drift_sensor`
   records the boundary the residuals suggest and, once the new regime holds `[drift]
   min_regime_days`, requests the retrain (`model_retrain_job`, the site's `[drift] retrain`).
4. The command prints the timeline, the runs with what triggered each, the old and new model's
   error on the new regime's test days, and whether each promise held.

`--restart-after K` stops the daemon (SIGTERM) right after the K-th daily batch lands and
starts it again: the cursors must carry every batch once and the retrain once. The story keeps
its state in its own folder (default state/story/drift, or drift-no-change), emptied first.
"""

from __future__ import annotations

import argparse
import contextlib
import datetime as dt
import os
import shutil
import signal
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from pipeline import paths
from pipeline.cli.outputs import write_json

SITE = "virtual-office"
START = dt.date(2025, 6, 1)
CHANGE = dt.date(2025, 7, 1)  # the first heat-lamp day (the paper's case)
FIRST_FIT = {"train_days": 18, "val_days": 4, "test_days": 4}  # June's 30 days
SENSORS = ("landing_sensor", "residual_drift_sensor")
RETRAIN_JOBS = ("retrain_job", "model_retrain_job")


def add_parser(sub: Any) -> None:
    story = sub.add_parser("story", help="the paper's stories end to end, run by Dagster's daemon")
    stories = story.add_subparsers(dest="story_command", required=True, metavar="STORY")
    d = stories.add_parser(
        "drift",
        help="an undeclared regime change found from the residuals; the site retrains itself",
    )
    d.add_argument(
        "--days-after",
        type=int,
        default=23,
        help="days simulated after June, each landing as its own batch (default 23; the "
        "retrain needs the story's 21 days of [drift] min_regime_days plus one)",
    )
    d.add_argument(
        "--no-change",
        action="store_true",
        help="the same story with no change of gains: no retrain may be requested",
    )
    d.add_argument(
        "--restart-after",
        type=int,
        metavar="K",
        help="stop the daemon (SIGTERM) right after the K-th daily batch lands, then start it",
    )
    d.add_argument(
        "--interval",
        type=int,
        default=10,
        help="seconds between the sensors' evaluations (THERMOPILOT_SENSOR_INTERVAL_S; "
        "default 10, the UI's 60 would make a day's batch take minutes)",
    )
    d.add_argument(
        "--timeout", type=float, default=90.0, help="minutes the story may take (default 90)"
    )
    d.add_argument(
        "--state",
        type=Path,
        help="the story's own folder, emptied first (default state/story/drift[-no-change])",
    )
    d.add_argument("--json", type=Path, metavar="PATH", help="write what it measured as JSON")
    d.add_argument(
        "--page", type=Path, metavar="PATH", help="write the timeline as Markdown (plot beside it)"
    )
    d.set_defaults(func=run_drift)


def _check(args: argparse.Namespace) -> None:
    from pipeline.cli import UsageError

    if not 1 <= args.days_after <= 60:
        raise UsageError(f"--days-after must be 1 to 60, got {args.days_after}")
    if args.restart_after is not None and not 1 <= args.restart_after <= args.days_after:
        raise UsageError(
            f"--restart-after must be 1 to --days-after ({args.days_after}), got "
            f"{args.restart_after}"
        )
    if not 5 <= args.interval <= 600:
        raise UsageError(f"--interval must be 5 to 600 seconds, got {args.interval}")
    if args.timeout <= 0:
        raise UsageError(f"--timeout must be positive, got {args.timeout}")


def _interrupt(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt(f"signal {signum}")


class Clock:
    """Seconds since the story began, and its printed lines."""

    def __init__(self, timeout_min: float) -> None:
        self.t0 = time.time()
        self.deadline = time.monotonic() + timeout_min * 60

    def at(self, when: float | None = None) -> float:
        return round((when if when is not None else time.time()) - self.t0, 1)

    def say(self, line: str) -> None:
        print(f"[{self.at():6.0f} s] {line}", flush=True)

    def left(self) -> float:
        return self.deadline - time.monotonic()


def _wait_until(clock: Clock, done: Any, what: str, every_s: float = 2.0) -> Any:
    """Poll `done()` until it returns something truthy; a TimeoutError past the story's end."""
    while True:
        got = done()
        if got:
            return got
        if clock.left() <= 0:
            raise TimeoutError(f"the story's time is up, waiting for {what}")
        time.sleep(every_s)


def _runs(inst: Any) -> list[Any]:
    return sorted(inst.get_run_records(), key=lambda r: r.create_timestamp.timestamp())


def _trigger(tags: dict[str, str]) -> str:
    if "dagster/sensor_name" in tags:
        return f"sensor {tags['dagster/sensor_name']}"
    if "dagster/schedule_name" in tags:
        return f"schedule {tags['dagster/schedule_name']}"
    return tags.get("thermopilot/trigger", "a human")


def _ingests_of(records: list[Any], name: str) -> list[Any]:
    """The landing sensor's runs among `records` that ingested export `name`."""
    return [
        r
        for r in records
        if r.dagster_run.tags.get("dagster/sensor_name") == "landing_sensor"
        and name in r.dagster_run.tags.get("thermopilot/changed", "").split(",")
    ]


def _ingested(inst: Any, name: str) -> Any:
    """A poll: the ingest runs of export `name` once there is one and all have finished."""

    def done() -> list[Any] | None:
        runs = _ingests_of(_runs(inst), name)
        return runs if runs and all(map(_terminal, runs)) else None

    return done


def _row(at_s: float, name: str, detail: str) -> dict[str, Any]:
    """One line of the timeline."""
    return {"at_s": at_s, "event": name, "detail": detail}


def _terminal(record: Any) -> bool:
    from pipeline.cli.dagster_runs import TERMINAL

    return record.dagster_run.status.value in TERMINAL


def _land(batch: Any, landing: Path) -> None:
    """Into the landing folder whole: written beside it, then renamed (a sensor tick never
    sees half a file)."""
    tmp = landing.parent / f".{batch.path.name}.part"
    shutil.copyfile(batch.path, tmp)
    os.replace(tmp, landing / batch.path.name)


def run_drift(args: argparse.Namespace) -> int:
    _check(args)
    signal.signal(signal.SIGTERM, _interrupt)
    default = "drift-no-change" if args.no_change else "drift"
    state = (args.state or paths.state_dir() / "story" / default).resolve()
    if state == paths.state_dir().resolve():
        from pipeline.cli import UsageError

        raise UsageError(f"--state {state}: the story empties its folder; give it its own")
    with _one_story_at(state):
        return _run_drift(args, state)


@contextlib.contextmanager
def _one_story_at(state: Path) -> Iterator[None]:
    """A second story on the same folder would empty it under the first: refused in one line
    (an flock beside the folder, released when the process ends, however it ends)."""
    import fcntl

    from pipeline.cli import UsageError

    state.parent.mkdir(parents=True, exist_ok=True)
    lock = state.parent / f".{state.name}.lock"
    with open(lock, "w") as f:
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise UsageError(
                f"--state {state}: another story is running there (lock {lock})"
            ) from None
        yield


def _run_drift(args: argparse.Namespace, state: Path) -> int:
    if state.exists():
        shutil.rmtree(state)
    state.mkdir(parents=True)
    env = _environment(state, args.interval)
    os.environ.update(env)
    for k in ("THERMOPILOT_SITE", "THERMOPILOT_DUCKDB", "MLFLOW_TRACKING_URI"):
        os.environ.pop(k, None)
    clock = Clock(args.timeout)
    from pipeline.cli.dagster_runs import cancel_unfinished
    from pipeline.cli.state_runs import instance

    inst = instance()
    try:
        result = _story(args, state, dict(os.environ), clock, inst)
    except BaseException:
        cancel_unfinished(
            inst, {r.dagster_run.run_id[:8]: r.dagster_run.run_id for r in _runs(inst)}
        )
        raise
    _report(result, args)
    return 0 if all(held for _, held, _ in result.verdicts()) else 1


def _environment(state: Path, interval: int) -> dict[str, str]:
    """The story's own instance, state, site folder and sensor interval."""
    from pipeline.deploy.drift_story import story_site_text
    from pipeline.site import catalog

    home = state / "dagster_home"
    home.mkdir()
    shutil.copyfile(paths.PROJECT_ROOT / "config" / "dagster.yaml", home / "dagster.yaml")
    sites = state / "sites"
    sites.mkdir()
    base = catalog.default_site_file().read_text(encoding="utf-8")
    (sites / "virtual_office.toml").write_text(story_site_text(base), encoding="utf-8")
    return {
        "THERMOPILOT_STATE": str(state),
        "DAGSTER_HOME": str(home),
        "THERMOPILOT_SITES_DIR": str(sites),
        "THERMOPILOT_SENSOR_INTERVAL_S": str(interval),
    }


def _story(
    args: argparse.Namespace, state: Path, env: dict[str, str], clock: Clock, inst: Any
) -> Any:
    from pipeline.cli.dagster_runs import dagster_cli, start_daemon, stop_daemon
    from pipeline.defs.partitions import register_sites
    from pipeline.deploy.drift_story import StoryResult, daily_batches
    from pipeline.site.config import load_site
    from pipeline.tracking import configure_mlflow
    from pipeline.virtual_site.simulate import simulate_site

    change = None if args.no_change else CHANGE
    days = (CHANGE - START).days + args.days_after
    clock.say(
        f"simulating the virtual office {START} + {days} days "
        + (f"(gains change on {change}, undeclared)" if change else "(no change of gains)")
    )
    sim = simulate_site(
        days=days, start=START, regime_change=change, out_dir=state / "simulated", seed=0
    )
    batches = daily_batches(list(sim.files), CHANGE, state / "exports")
    site_file = state / "sites" / "virtual_office.toml"
    settings = load_site(site_file).drift.model_dump() | {"sensor_interval_s": args.interval}
    if change and args.days_after <= settings["min_regime_days"]:
        clock.say(
            f"note: {args.days_after} day(s) after the change; a retrain needs more than "
            f"[drift] min_regime_days = {settings['min_regime_days']}, so none can be requested"
        )
    result = StoryResult(change=change.isoformat() if change else None, settings=settings)
    landing = paths.site_landing_dir(SITE)
    landing.mkdir(parents=True, exist_ok=True)
    register_sites(inst, [SITE])
    configure_mlflow()  # the store exists before runs open it at once
    log = state / "dagster-daemon.log"
    events = result.events
    old = None

    def event(when: float | None, name: str, detail: str) -> None:
        events.append(_row(clock.at(when), name, detail))
        clock.say(f"{name}: {detail}")

    daemon = start_daemon(env, log)
    try:
        dagster_cli(["sensor", "start", "landing_sensor"], env)
        dagster_cli(["schedule", "stop", "weekly_retrain"], env)  # the sensors alone decide
        event(
            None,
            "daemon started",
            f"landing and drift sensors every {args.interval} s; log "
            f"{log.relative_to(paths.PROJECT_ROOT) if log.is_relative_to(paths.PROJECT_ROOT) else log}",
        )
        for i, batch in enumerate(batches):
            _land(batch, landing)
            event(None, "batch landed", f"{batch.path.name} ({batch.label})")
            if args.restart_after is not None and i == args.restart_after:
                t_stop = time.time()
                stop_daemon(daemon)
                event(None, "daemon stopped", "SIGTERM, right after the batch landed")
                time.sleep(args.interval)
                daemon = start_daemon(env, log)
                result.restart = {
                    "after": f"batch {i} ({batch.label})",
                    "down_s": time.time() - t_stop,
                }
                event(None, "daemon started again", f"down {result.restart['down_s']:.0f} s")
            runs = _wait_until(
                clock, _ingested(inst, batch.path.name), f"the ingest of {batch.path.name}"
            )
            for r in runs:
                event(
                    r.end_time,
                    "ingested",
                    f"{batch.path.name} by run {r.dagster_run.run_id[:8]} "
                    f"({_trigger(r.dagster_run.tags)}, {r.dagster_run.status.value})",
                )
            if i == 0:
                old = _first_model(clock, inst, env, event)
                result.old_version = old.version
        # the last residuals reach the drift sensor, and any retrain it asked for ends
        time.sleep(2 * args.interval + 10)
        _wait_until(
            clock, lambda: all(map(_terminal, _runs(inst))), "the last runs to finish", every_s=5.0
        )
    finally:
        stop_daemon(daemon)
    event(None, "daemon stopped", "the story is over")
    if old is None:
        raise RuntimeError("no first model: the story ended before its first batch")
    _measure(result, inst, batches, old, clock)
    result.wall_seconds = clock.at()
    events.sort(key=lambda e: e["at_s"])
    return result


def _first_model(clock: Clock, inst: Any, env: dict[str, str], event: Any) -> Any:
    """The person's one run: the zone model on June, which must come out `production`."""
    import dagster as dg
    import mlflow

    from pipeline.cli.dagster_runs import launch, wait
    from pipeline.defs.io_manager import JsonIOManager
    from pipeline.deploy import registry

    rid = launch(
        "model_retrain_job",
        SITE,
        {"ops": {"regime_windows": {"config": FIRST_FIT}}},
        env,
        tags={"thermopilot/trigger": "a human (thermopilot story)"},
    )
    event(None, "first model requested", f"model_retrain_job run {rid[:8]} on June ({FIRST_FIT})")
    wait(inst, {"first model": rid}, clock.left())
    rec = inst.get_run_record_by_id(rid)
    if rec.dagster_run.status.value != "SUCCESS":
        raise RuntimeError(f"the first model's run {rid} ended {rec.dagster_run.status.value}")
    ref = JsonIOManager().value(dg.AssetKey("pimodnn_model"), SITE)
    aliases = registry.aliases(mlflow, f"{SITE}-pimodnn")
    if aliases.get("production") != ref.version:
        raise RuntimeError(f"the first model (version {ref.version}) is not production: {aliases}")
    event(rec.end_time, "first model", f"version {ref.version}, production")
    return ref


def _measure(result: Any, inst: Any, batches: list[Any], old: Any, clock: Clock) -> None:
    """Read what happened back from the instance: runs, residuals, observations, models."""
    import dagster as dg

    from pipeline.cli.dagster_runs import run_times
    from pipeline.defs.drift import NO_CHANGEPOINT
    from pipeline.defs.io_manager import JsonIOManager

    records = _runs(inst)
    # GATED: failed only on a blocking check (a model under its bar), not an error
    times = {r.dagster_run.run_id: run_times(inst, r.dagster_run.run_id) for r in records}
    for r in records:
        tags = r.dagster_run.tags
        what = tags.get("thermopilot/changed", "") or (
            f"from {tags['thermopilot/boundary']}" if "thermopilot/boundary" in tags else ""
        )
        t = times[r.dagster_run.run_id]
        result.runs.append(
            {
                "run_id": r.dagster_run.run_id,
                "job": r.dagster_run.job_name,
                "trigger": _trigger(tags),
                "status": t["outcome"],
                "seconds": t["seconds"],
                "what": what,
            }
        )
    result.ingest_runs_per_batch = {
        b.path.name: len(_ingests_of(records, b.path.name)) for b in batches
    }
    retrains = [
        r
        for r in records
        if r.dagster_run.job_name in RETRAIN_JOBS
        and r.dagster_run.tags.get("dagster/sensor_name") == "residual_drift_sensor"
    ]
    result.retrain_runs = len(retrains)
    for r in retrains:
        rid, b = r.dagster_run.run_id, r.dagster_run.tags.get("thermopilot/boundary")
        result.boundary = result.boundary or b
        requested = clock.at(r.create_timestamp.timestamp())
        result.retrain_requested_after_s = result.retrain_requested_after_s or requested
        result.events.append(
            _row(
                requested,
                "retrain requested",
                f"{r.dagster_run.job_name} run {rid[:8]} from {b} (sensor residual_drift_sensor)",
            )
        )
        if r.end_time:
            result.events.append(
                _row(
                    clock.at(r.end_time),
                    "retrain finished",
                    f"run {rid[:8]} {times[rid]['outcome']}",
                )
            )
    key = dg.AssetKey("model_residuals")
    mats = inst.fetch_materializations(
        dg.AssetRecordsFilter(asset_key=key, asset_partitions=[SITE]), limit=1000
    ).records
    for rec in sorted(mats, key=lambda m: m.storage_id):
        md = {k: v.value for k, v in rec.asset_materialization.metadata.items()}
        daily = md.get("daily") or []
        if md.get("model_version") == old.version and daily:  # the old model's latest days
            result.residuals = daily
            cp = md.get("changepoint_boundary")
            result.changepoint = None if cp in (None, NO_CHANGEPOINT) else str(cp)
        last = daily[-1] if daily else {}
        result.events.append(
            _row(
                clock.at(rec.timestamp),
                "residuals",
                f"model {md.get('model_version')}: {last.get('date', '-')} ratio "
                f"{last.get('ratio', '-')}, streak {md.get('streak_days')} of "
                f"{md.get('days_required')}, boundary {md.get('suggested_boundary')}",
            )
        )
    obs = inst.fetch_observations(
        dg.AssetRecordsFilter(asset_key=key, asset_partitions=[SITE]), limit=100
    ).records
    for rec in obs:
        md = {k: v.value for k, v in rec.asset_observation.metadata.items()}
        result.events.append(
            _row(
                clock.at(rec.timestamp),
                "boundary observed",
                f"{md.get('suggested_boundary')} ({md.get('source')})",
            )
        )
    io = JsonIOManager()
    new = io.value(dg.AssetKey("pimodnn_model"), SITE)
    if new.version != old.version:
        import mlflow

        from pipeline.deploy import registry

        result.new_version = new.version
        result.production = registry.aliases(mlflow, f"{SITE}-pimodnn").get("production")
        result.old_mae_c, result.new_mae_c = _test_mae(io, [old, new])
        result.events.append(
            _row(
                clock.at(),
                "new model version",
                f"{new.version} (production: {result.production}); on the new regime's test "
                f"days MAE {result.new_mae_c:.3f} °C against the old model's "
                f"{result.old_mae_c:.3f} °C",
            )
        )


def _test_mae(io: Any, refs: list[Any]) -> list[float]:
    """Each model's rolling 24 h MAE on the retrain's test span (the new regime's last days)."""
    import dagster as dg

    from pipeline.consistency.evaluate import evaluate_full
    from pipeline.defs.handoff import clean_frame
    from pipeline.modnn.io import load_bundle

    spans = io.value(dg.AssetKey("regime_windows"), SITE).spans
    clean = clean_frame(io.value(dg.AssetKey("clean_15min"), SITE))

    def mae(ref: Any) -> float:
        ev = evaluate_full(load_bundle(ref.bundle_dir), clean, spans, jacobian=False)
        return round(float(ev.metrics["mae_c"]), 4)

    return [mae(r) for r in refs]


def _report(result: Any, args: argparse.Namespace) -> None:
    from pipeline.deploy.drift_story import timeline_markdown, timeline_png

    print("\n== ThermoPilot drift story ==")
    for promise, held, figure in result.verdicts():
        print(f"  {'held' if held else 'FAILED':<6}  {promise}: {figure}")
    print("  runs:")
    for r in result.runs:
        print(
            f"    {r['run_id'][:8]}  {r['job']:<18} {r['trigger']:<34} {r['status']:<8} {r['what']}"
        )
    print(f"  wall time: {result.wall_seconds / 60:.1f} min")
    if args.json:
        write_json(args.json, result.to_dict())
    if args.page:
        png = args.page.with_suffix(".png")
        args.page.parent.mkdir(parents=True, exist_ok=True)
        png.write_bytes(timeline_png(result))
        title = "# The drift story" + (": no change, no retrain" if args.no_change else "")
        root = f"{paths.PROJECT_ROOT}/"
        flags = " ".join(a.replace(root, "") for a in sys.argv[2:]) or "drift"
        header = (
            f"{title}\n\nWritten by `thermopilot story {flags}` on "
            f"{dt.date.today().isoformat()} ({os.cpu_count()} cores); every figure below is "
            "what that run read back from its Dagster instance."
        )
        args.page.write_text(timeline_markdown(result, png.name, header), encoding="utf-8")
        print(f"  page: {args.page} (plot {png})")
