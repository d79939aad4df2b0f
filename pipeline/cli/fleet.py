"""`thermopilot fleet demo [--sites N] [--profile quick|full] [--json PATH]`: N virtual
buildings in different climates through the whole chain, each site a partition, run by
Dagster's own machinery.

The command writes the fleet's site files (state/fleet/sites/, with fleet.json), registers
them as partitions, starts the Dagster daemon and queues one `fleet_job` run per site with
`dagster job launch`. The instance's run queue (config/dagster.yaml: two runs at a time, one
per site) starts them, each on the multiprocess executor; then `fleet_summary_job` puts the
sites side by side. The Dagster UI (`make ui`) shows the same instance afterwards.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from pipeline import paths
from pipeline.cli import seed
from pipeline.cli.dagster_runs import cancel_unfinished, daemon, launch, run_times, wait
from pipeline.cli.outputs import write_json

# A fleet demo that fits a 2-core machine: shorter simulation, spans and SAC run than the
# single-site demo (`full` keeps the demo's defaults).
PROFILES: dict[str, dict[str, Any]] = {
    "quick": {
        "virtual_site_trends": {"config": {"days": 75, "start": "2025-05-20"}},
        "regime_windows": {"config": {"train_days": 20, "val_days": 5, "test_days": 7}},
        "pimodnn_tuning": {"config": {"trials": 6}},
        # two runs share the two cores: one torch thread each (two each thrash)
        "sac_agent": {"config": {"timesteps": 120_000, "threads": 1}},
        "controller_evaluation": {"config": {"days": 7}},
    },
    "full": {"sac_agent": {"config": {"threads": 1}}},
    # test-sized, every asset runs (the site files open the accuracy and comfort gates)
    "smoke": {
        "virtual_site_trends": {"config": {"days": 16, "start": "2025-06-24"}},
        "regime_windows": {"config": {"train_days": 5, "val_days": 2, "test_days": 2}},
        "pimodnn_tuning": {"config": {"trials": 2, "epochs": 3}},
        "pimodnn_model": {"config": {"epochs": 3}},
        "pimodnn_ensemble": {"config": {"members": 2}},
        "sac_agent": {
            "config": {
                "timesteps": 640,
                "num_envs": 4,
                "learning_starts": 128,
                "batch_size": 64,
                "hidden": 32,
                "ensemble": 2,
            }
        },
        "controller_evaluation": {"config": {"days": 1}},
        "deployable_controller": {"config": {"min_saving": -10.0}},
    },
}
OPEN_GATES = "\n[model]\nmae_threshold_c = 5.0\n\n[control]\nmax_violation_ch_per_day = 1000.0\n"


def add_parser(sub: Any) -> None:
    fleet = sub.add_parser("fleet", help="a fleet of sites as partitions of one graph")
    fleet_sub = fleet.add_subparsers(dest="fleet_command", required=True, metavar="SUBCOMMAND")
    p = fleet_sub.add_parser(
        "demo",
        help="N virtual buildings in different climates through the whole chain",
        description="Write N virtual sites, queue one fleet_job run per site on the Dagster "
        "instance (the daemon runs two at a time), then materialise fleet_summary.",
    )
    p.add_argument("--sites", type=int, default=3, metavar="N", help="buildings (default 3)")
    p.add_argument(
        "--profile",
        choices=sorted(PROFILES),
        default="quick",
        help="quick (default): 75 simulated days, 120k SAC steps, 7 evaluation days; "
        "full: the single-site demo's settings; smoke: test-sized, with the accuracy and "
        "comfort gates opened in the site files so every asset runs",
    )
    p.add_argument("--seed", type=seed, default=0, help="seed of the fleet's buildings")
    p.add_argument(
        "--timeout", type=float, default=120.0, metavar="MIN", help="give up after MIN minutes"
    )
    p.add_argument(
        "--backend",
        choices=("sqlite", "postgres"),
        default="sqlite",
        help="sqlite (default): Dagster and MLflow in state/; postgres: a PostgreSQL cluster "
        "in state/postgres (started, kept) holds Dagster's storage and, behind `mlflow "
        "server`, MLflow's",
    )
    p.add_argument("--json", type=Path, metavar="PATH", help="write the summary as JSON here")
    p.set_defaults(func=run)
    u = fleet_sub.add_parser(
        "ui",
        help="the Dagster UI and MLflow on the fleet demo's state (postgres backend: starts "
        "the cluster and `mlflow server` first)",
    )
    u.add_argument("--backend", choices=("sqlite", "postgres"), default="sqlite")
    u.add_argument("--host", default="127.0.0.1", help="Dagster UI host (default 127.0.0.1)")
    u.add_argument("--port", type=int, default=3000, help="Dagster UI port (default 3000)")
    u.set_defaults(func=run_ui)


def write_sites(n: int, seed: int, out: Path, extra_toml: str = "") -> list[Any]:
    """The fleet's site files and manifest (its trends come from virtual_site_trends);
    `extra_toml` is appended to every site file."""
    from pipeline.virtual_site.fleet import (
        FLEET_MANIFEST,
        SITES_FOLDER,
        fleet_specs,
        write_site_file,
    )

    specs = fleet_specs(n, seed)
    sites = [write_site_file(s, out / SITES_FOLDER) for s in specs]
    if extra_toml:
        from pipeline.site.config import load_site

        for f in sites:
            f.write_text(f.read_text(encoding="utf-8") + extra_toml, encoding="utf-8")
            load_site(f)
    manifest = {
        "days": None,  # simulated by the virtual_site_trends asset of each partition
        "start": None,
        "sites": [
            s.to_json() | {"site_file": str(f.relative_to(out))}
            for s, f in zip(specs, sites, strict=True)
        ],
    }
    (out / FLEET_MANIFEST).write_text(json.dumps(manifest, indent=2), encoding="utf-8")
    return specs


PG_PORT = int(os.environ.get("THERMOPILOT_PG_PORT", "54329"))
MLFLOW_PORT = int(os.environ.get("THERMOPILOT_MLFLOW_PORT", "5000"))


def check_ports(name: str) -> None:
    """The fixed ports the backend's servers take are free (PortInUse: one line naming the
    port and who holds it)."""
    from pipeline.services.ports import require_free

    if name == "postgres":
        require_free(PG_PORT, "the fleet's PostgreSQL", "THERMOPILOT_PG_PORT")
        require_free(MLFLOW_PORT, "the fleet's mlflow server", "THERMOPILOT_MLFLOW_PORT")


@contextlib.contextmanager
def backend(name: str, state: Path) -> Iterator[dict[str, str]]:
    """The environment of a backend while it serves: SQLite needs nothing; Postgres starts
    (or restarts) the kept cluster in state/postgres and `mlflow server` on it."""
    import shutil

    if name == "sqlite":
        home = Path(os.environ.get("DAGSTER_HOME") or state / "dagster_home")
        yield {"DAGSTER_HOME": str(home)}
        return
    from pipeline.services.postgres import (
        DAGSTER_PG_CONFIG,
        start_mlflow_server,
        start_pg_server,
    )

    server = start_pg_server(PG_PORT, root=state / "postgres", keep=True)
    mlflow = None
    try:
        server.create_database("dagster", reuse=True)
        mlflow_url = server.create_database("mlflow", reuse=True)
        mlflow = start_mlflow_server(mlflow_url, state / "mlflow_server", port=MLFLOW_PORT)
        home = state / "dagster_home_pg"
        home.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(DAGSTER_PG_CONFIG, home / "dagster.yaml")
        print(f"postgres on {server.host}:{server.port} ({server.data_dir}); mlflow {mlflow.url}")
        yield server.env("dagster") | {
            "DAGSTER_HOME": str(home),
            "MLFLOW_TRACKING_URI": mlflow.url,
        }
    finally:
        if mlflow is not None:
            mlflow.stop()
        server.stop()


def run_ui(args: argparse.Namespace) -> int:
    signal.signal(signal.SIGTERM, _interrupt)
    state = paths.state_dir()
    os.environ["THERMOPILOT_SITES_DIR"] = str(state / "fleet" / "sites")
    from pipeline.services.ports import require_free

    require_free(args.port, "Dagster UI", "--port", args.host)
    with backend(args.backend, state) as env:
        dagster = Path(sys.executable).with_name("dagster")
        cmd = [str(dagster), "dev", "-h", args.host, "-p", str(args.port)]
        print(f"Dagster UI http://{args.host}:{args.port} (Ctrl-C stops it)", flush=True)
        with contextlib.suppress(KeyboardInterrupt):
            subprocess.run(
                [*cmd, "-w", str(paths.PROJECT_ROOT / "workspace.yaml")],
                cwd=paths.PROJECT_ROOT,
                env=dict(os.environ) | env,
            )
    return 0


def run(args: argparse.Namespace) -> int:
    from pipeline.cli import UsageError

    if args.sites < 1:
        raise UsageError(f"--sites must be at least 1, got {args.sites}")
    check_ports(args.backend)  # before minutes of simulation, not after
    t0 = time.perf_counter()
    state = paths.state_dir()
    out = state / "fleet"
    print(f"writing {args.sites} virtual site(s) to {out}", flush=True)
    specs = write_sites(args.sites, args.seed, out, OPEN_GATES if args.profile == "smoke" else "")
    os.environ["THERMOPILOT_SITES_DIR"] = str(out / "sites")
    os.environ.pop("THERMOPILOT_SITE", None)  # the fleet's folder names the sites
    # SIGTERM as Ctrl-C: the servers, the daemon and the runs are stopped on the way out
    signal.signal(signal.SIGTERM, _interrupt)
    with backend(args.backend, state) as backend_env:
        os.environ.update(backend_env)
        return _run_fleet(args, specs, state, out, t0)


def _interrupt(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt(f"signal {signum}")


def _run_fleet(
    args: argparse.Namespace, specs: list[Any], state: Path, out: Path, t0: float
) -> int:
    import pandas as pd

    from pipeline.cli.state_runs import instance
    from pipeline.defs.partitions import register_sites
    from pipeline.tracking import configure_mlflow

    inst = instance()
    env = dict(os.environ) | {"THERMOPILOT_STATE": str(state)}
    names = [s.name for s in specs]
    register_sites(inst, names)
    # the MLflow store and experiment exist before two runs start at once: two processes
    # creating a fresh SQLite store race in its schema migration
    configure_mlflow()
    config = {"ops": PROFILES[args.profile]}
    log = out / "dagster-daemon.log"
    runs: dict[str, str] = {}
    with daemon(env, log):
        print(f"daemon started (log {log}); queueing {len(names)} fleet_job run(s)", flush=True)
        try:
            for name in names:
                runs[name] = launch("fleet_job", name, config, env)
            wait(inst, runs, args.timeout * 60)
            runs["fleet_summary"] = launch("fleet_summary_job", None, {}, env)
            wait(inst, {"fleet_summary": runs["fleet_summary"]}, 600)
        except BaseException:  # interrupted or timed out: leave no run behind
            cancel_unfinished(inst, runs)
            raise
    summary_run = runs.pop("fleet_summary")
    times = {name: run_times(inst, rid) for name, rid in runs.items()}
    starts = [t["start"] for t in times.values() if t["start"]]
    ends = [t["end"] for t in times.values() if t["end"]]
    table_csv = out / "fleet_summary.csv"
    table = pd.read_csv(table_csv) if table_csv.exists() else pd.DataFrame()
    result = {
        "profile": args.profile,
        "backend": args.backend,
        "sites": [s.to_json() for s in specs],
        "runs": times,
        "fleet_summary_run": run_times(inst, summary_run),
        "sites_wall_seconds": round(max(ends) - min(starts), 1) if starts and ends else None,
        "sum_of_site_run_seconds": round(sum(t["seconds"] or 0 for t in times.values()), 1),
        "wall_seconds": round(time.perf_counter() - t0, 1),
        "fleet_table": table.to_dict("records"),
        "where": {
            "site_files": str(out / "sites"),
            "fleet_summary": str(table_csv),
            "fleet_plot": str(out / "fleet_summary.png"),
            "warehouses": str(state / "warehouse"),
            "dagster_home": os.environ.get("DAGSTER_HOME", ""),
            "mlflow": os.environ.get("MLFLOW_TRACKING_URI") or str(paths.mlflow_dir()),
            "daemon_log": str(log),
        },
        # done: every site ran its chain; a site stopped by one of its gates is a result
        "success": all(t["outcome"] in {"SUCCESS", "GATED"} for t in times.values()),
    }
    _print(result, table)
    if args.json:
        write_json(args.json, result)
    if not result["success"]:
        failed = [k for k, t in times.items() if t["outcome"] not in {"SUCCESS", "GATED"}]
        print(f"thermopilot fleet demo: runs not green: {', '.join(failed)}", file=sys.stderr)
        return 1
    return 0


def _print(result: dict[str, Any], table: Any) -> None:
    print("\n== ThermoPilot fleet demo ==")
    for name, t in result["runs"].items():
        print(f"  {name:<24} {t['outcome']:<8} {t['seconds']} s  run {t['run_id']}")
        for step, message in t["failed_steps"].items():
            print(f"      {step}: {message[:150]}")
    print(
        f"  sites wall {result['sites_wall_seconds']} s for "
        f"{result['sum_of_site_run_seconds']} s of site runs; all in {result['wall_seconds']} s"
    )
    if len(table):
        print(table.to_string(index=False))
    print("  where:")
    for k, v in result["where"].items():
        print(f"    {k:<14} {v}")
    ui = "make fleet-ui" if result["backend"] == "postgres" else "thermopilot fleet ui"
    print(f"  look at it: `{ui}` (Dagster UI: Assets, partitions by site; fleet_summary)")
