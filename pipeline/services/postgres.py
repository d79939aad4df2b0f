"""Real servers the fleet runs on: a PostgreSQL cluster (the machine's initdb / pg_ctl /
postgres, or Debian's /usr/lib/postgresql/<version>/bin) and `mlflow server` with its
tracking and registry store on it. No Dagster here: the cluster and the MLflow server are
services, config/dagster-postgres.yaml points Dagster at them.

    server = start_pg_server()                       # a throw-away cluster (tests)
    server = start_pg_server(root=state / "postgres", keep=True)   # a kept one (fleet demo)
    url = server.create_database("mlflow", reuse=True)
    mlflow = start_mlflow_server(url, workdir)       # returns once /health answers

As root the cluster runs as the `postgres` user (Debian's package makes it) or `nobody`:
PostgreSQL refuses to run as root.
"""

from __future__ import annotations

import contextlib
import os
import pwd
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pipeline.paths import PROJECT_ROOT
from pipeline.services import ports

DAGSTER_PG_CONFIG = PROJECT_ROOT / "config" / "dagster-postgres.yaml"
SQLITE_CONFIG = PROJECT_ROOT / "config" / "dagster.yaml"
PG_TOOLS = ("initdb", "pg_ctl", "postgres")
# the environment config/dagster-postgres.yaml reads (its defaults are these, set by the
# Makefile's fleet-demo; a test sets them from its server)
PG_ENV_DEFAULTS = {
    "THERMOPILOT_PG_HOST": "127.0.0.1",
    "THERMOPILOT_PG_PORT": "5432",
    "THERMOPILOT_PG_USER": "postgres",
    "THERMOPILOT_PG_PASSWORD": "",
    "THERMOPILOT_PG_DAGSTER_DB": "dagster",
}


class PgUnavailable(RuntimeError):
    """PostgreSQL's server programs are not on this machine (the reason says what is missing)."""


def find_pg_bin() -> Path:
    """The folder with initdb, pg_ctl and postgres; PgUnavailable naming what is missing."""
    found = [shutil.which(t) for t in PG_TOOLS]
    if all(found):
        return Path(os.path.realpath(str(found[0]))).parent
    for version_dir in sorted(Path("/usr/lib/postgresql").glob("*/bin"), reverse=True):
        if all((version_dir / t).exists() for t in PG_TOOLS):
            return version_dir
    missing = [t for t, f in zip(PG_TOOLS, found, strict=True) if not f]
    raise PgUnavailable(
        f"PostgreSQL server programs not found ({', '.join(missing)} not on PATH, no "
        "/usr/lib/postgresql/*/bin): install Debian's `postgresql` (.ci/run does)"
    )


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _run_as() -> str | None:
    """The user the cluster runs as: None (ourselves) unless we are root."""
    if os.geteuid() != 0:
        return None
    for name in ("postgres", "nobody"):
        with contextlib.suppress(KeyError):
            pwd.getpwnam(name)
            return name
    raise PgUnavailable("running as root and neither user 'postgres' nor 'nobody' exists")


@dataclass
class PgServer:
    """A running cluster: trust authentication, listening on 127.0.0.1:port and a unix socket
    in its own folder."""

    bin_dir: Path
    root: Path  # holds data/, the socket and the log; removed by stop()
    port: int
    user: str = "postgres"  # the database superuser
    host: str = "127.0.0.1"
    os_user: str | None = None
    databases: list[str] = field(default_factory=list)
    seconds_to_start: float = 0.0
    keep: bool = False  # stop() leaves the data folder (a cluster the next run starts again)

    @property
    def data_dir(self) -> Path:
        return self.root / "data"

    @property
    def log_file(self) -> Path:
        return self.root / "postgres.log"

    def url(self, db: str = "postgres") -> str:
        """SQLAlchemy / MLflow URL of a database (psycopg2: SQLAlchemy 2.1 would take
        psycopg 3 for a bare postgresql://)."""
        return f"postgresql+psycopg2://{self.user}@{self.host}:{self.port}/{db}"

    def connect(self, db: str = "postgres") -> Any:
        import psycopg2

        conn = psycopg2.connect(host=self.host, port=self.port, user=self.user, dbname=db)
        conn.autocommit = True
        return conn

    def query(self, db: str, sql: str, params: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
        conn = self.connect(db)
        try:
            with conn.cursor() as cur:
                cur.execute(sql, params)
                return list(cur.fetchall()) if cur.description else []
        finally:
            conn.close()

    def create_database(self, name: str, reuse: bool = False) -> str:
        """CREATE DATABASE name (dropped first if it exists, or kept with `reuse`); return its
        URL."""
        conn = self.connect()
        try:
            with conn.cursor() as cur:
                cur.execute("select 1 from pg_database where datname = %s", (name,))
                exists = cur.fetchone() is not None
                if exists and not reuse:
                    cur.execute(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')
                if not (exists and reuse):
                    cur.execute(f'CREATE DATABASE "{name}"')
        finally:
            conn.close()
        if name not in self.databases:
            self.databases.append(name)
        return self.url(name)

    def env(self, dagster_db: str = "dagster") -> dict[str, str]:
        """The variables config/dagster-postgres.yaml reads, pointing at this server."""
        return {
            "THERMOPILOT_PG_HOST": self.host,
            "THERMOPILOT_PG_PORT": str(self.port),
            "THERMOPILOT_PG_USER": self.user,
            "THERMOPILOT_PG_PASSWORD": "",
            "THERMOPILOT_PG_DAGSTER_DB": dagster_db,
        }

    def _pg_ctl(self, *args: str, check: bool = True) -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            [str(self.bin_dir / "pg_ctl"), "-D", str(self.data_dir), *args],
            user=self.os_user,
            capture_output=True,
            text=True,
            check=check,
            timeout=120,
        )

    def stop(self) -> None:
        """Stop the cluster (fast shutdown) and remove its folder, unless it is kept."""
        if self.data_dir.exists():
            self._pg_ctl("stop", "-m", "fast", "-w", check=False)
        if not self.keep:
            shutil.rmtree(self.root, ignore_errors=True)


def start_pg_server(
    port: int | None = None, *, tries: int = 3, root: Path | None = None, keep: bool = False
) -> PgServer:
    """Start a cluster on `port` (a free one by default): initdb'd in a new temp folder, or
    in `root` (initdb'd there the first time; `keep` leaves it for the next start). A temp
    folder is outside pytest's tmp_path: as root the cluster runs as another user, who must
    own and reach it."""
    bin_dir = find_pg_bin()
    os_user = _run_as()
    t0 = time.perf_counter()
    if root is None:
        root = Path(tempfile.mkdtemp(prefix="thermopilot-pg-"))
    root.mkdir(parents=True, exist_ok=True)
    if os_user is not None:
        pw = pwd.getpwnam(os_user)
        os.chown(root, pw.pw_uid, pw.pw_gid)
    server = PgServer(bin_dir=bin_dir, root=root, port=0, os_user=os_user, keep=keep)
    if (server.data_dir / "PG_VERSION").exists():
        return _start(server, port, tries, t0)
    init = subprocess.run(
        [
            str(bin_dir / "initdb"),
            "-D",
            str(server.data_dir),
            "-U",
            server.user,
            "--auth=trust",
            "--encoding=UTF8",
            "--no-locale",
            "--no-sync",
        ],
        user=os_user,
        capture_output=True,
        text=True,
        timeout=180,
    )
    if init.returncode != 0:
        if not keep:
            shutil.rmtree(root, ignore_errors=True)
        raise RuntimeError(f"initdb failed:\n{init.stdout}\n{init.stderr}")
    return _start(server, port, tries, t0)


def _start(server: PgServer, port: int | None, tries: int, t0: float) -> PgServer:
    root, last = server.root, ""
    if port is not None:  # a fixed port: nothing else may hold it
        ports.require_free(port, "PostgreSQL", "THERMOPILOT_PG_PORT", server.host)
    for _ in range(tries):
        server.port = port or free_port()
        opts = (
            f"-c listen_addresses={server.host} -c port={server.port} "
            f"-c unix_socket_directories={root} -c fsync=off -c synchronous_commit=off "
            "-c full_page_writes=off -c max_connections=100 -c shared_buffers=32MB"
        )
        started = server._pg_ctl(
            "start", "-w", "-t", "60", "-l", str(server.log_file), "-o", opts, check=False
        )
        if started.returncode == 0:
            server.seconds_to_start = round(time.perf_counter() - t0, 2)
            return server
        last = started.stdout + started.stderr
        if server.log_file.exists():
            last += server.log_file.read_text(errors="replace")[-2000:]
        if port is not None:
            break
    if not server.keep:
        shutil.rmtree(root, ignore_errors=True)
    raise RuntimeError(f"postgres did not start:\n{last}")


@dataclass
class MlflowServer:
    process: subprocess.Popen[bytes]
    url: str
    backend_store_uri: str
    artifact_root: Path
    log_file: Path
    seconds_to_start: float = 0.0

    def stop(self) -> None:
        if self.process.poll() is None:
            # the server runs its workers in its own process group: stop them all
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self.process.pid, signal.SIGTERM)
            try:
                self.process.wait(timeout=20)
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(self.process.pid, signal.SIGKILL)
                self.process.wait(timeout=10)


def start_mlflow_server(
    backend_store_uri: str, workdir: Path, *, timeout_s: float = 120.0, port: int | None = None
) -> MlflowServer:
    """`mlflow server --backend-store-uri URI --default-artifact-root workdir/artifacts` on
    127.0.0.1 and a free port (one worker); returns once /health answers. It runs in
    `workdir` (nothing lands in the project)."""
    workdir.mkdir(parents=True, exist_ok=True)
    artifacts = workdir / "artifacts"
    artifacts.mkdir(exist_ok=True)
    if port is not None:  # a fixed port: nothing else may hold it
        ports.require_free(port, "mlflow server", "THERMOPILOT_MLFLOW_PORT")
    port = port or free_port()
    log = workdir / "mlflow-server.log"
    mlflow_bin = Path(sys.executable).parent / "mlflow"
    cmd = [
        str(mlflow_bin),
        "server",
        "--backend-store-uri",
        backend_store_uri,
        "--default-artifact-root",
        artifacts.as_uri(),
        "--host",
        "127.0.0.1",
        "--port",
        str(port),
        "--workers",
        "1",
    ]
    t0 = time.perf_counter()
    with log.open("wb") as out:
        proc = subprocess.Popen(
            cmd, cwd=workdir, stdout=out, stderr=subprocess.STDOUT, start_new_session=True
        )
    server = MlflowServer(proc, f"http://127.0.0.1:{port}", backend_store_uri, artifacts, log)
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(
                f"mlflow server exited with {proc.returncode}:\n"
                + log.read_text(errors="replace")[-3000:]
            )
        try:
            with urllib.request.urlopen(f"{server.url}/health", timeout=2) as r:
                if r.status == 200 and ports.owned_by(port, proc.pid):
                    server.seconds_to_start = round(time.perf_counter() - t0, 2)
                    return server
                if r.status == 200:  # someone else answers on our port
                    server.stop()
                    raise ports.PortInUse(
                        f"port {port} (mlflow server) is answered by {ports.holder(port)}, "
                        "not the server just started"
                    )
        except OSError:
            pass
        time.sleep(0.5)
    server.stop()
    raise RuntimeError(
        f"mlflow server did not answer in {timeout_s:.0f} s:\n"
        + log.read_text(errors="replace")[-3000:]
    )


OPTUNA_DB = "optuna"  # the tuning studies' database on the fleet's server (Dagster has its own)


def optuna_database_url(db: str = OPTUNA_DB) -> str:
    """The SQLAlchemy URL of the tuning studies' database on the server the Dagster instance
    uses (config/dagster-postgres.yaml's THERMOPILOT_PG_* variables), created if missing. Its
    own database: Optuna's tables (and its alembic_version) would clash with Dagster's."""
    import psycopg2

    env = {k: os.environ.get(k, v) for k, v in PG_ENV_DEFAULTS.items()}
    host, port = env["THERMOPILOT_PG_HOST"], int(env["THERMOPILOT_PG_PORT"])
    user, password = env["THERMOPILOT_PG_USER"], env["THERMOPILOT_PG_PASSWORD"]
    conn = psycopg2.connect(
        host=host, port=port, user=user, password=password or None, dbname="postgres"
    )
    conn.autocommit = True
    try:
        with conn.cursor() as cur:
            cur.execute("select 1 from pg_database where datname = %s", (db,))
            if cur.fetchone() is None:
                # another worker may create it first
                with contextlib.suppress(psycopg2.errors.DuplicateDatabase):
                    cur.execute(f'CREATE DATABASE "{db}"')
    finally:
        conn.close()
    auth = f"{user}:{password}" if password else user
    return f"postgresql+psycopg2://{auth}@{host}:{port}/{db}"
