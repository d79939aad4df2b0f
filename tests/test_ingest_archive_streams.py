"""The archive is crash-safe and every input is read once (issue 22, families 1-3):

- a snapshot is written under a temporary name and renamed into the archive only when it is
  complete; a damaged archived copy is never derived again (its bytes must hash to the
  recorded sha256) and is restored when the original is given again;
- pipes and process substitutions are read as streams; devices, a FIFO with no writer and
  binary data end at once with one line (exit 2), never a hang;
- a mapped column named twice in the header is refused with one line naming it; a header
  longer than 64 KiB is read whole.
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import duckdb
import pytest

from pipeline import paths
from pipeline.trends import source
from tests.trend_files import run_cli, wide_frame, wide_site, write_wide

WHERE = "thermopilot ingest: error: "


def _ingest(tmp: Path, *files: str, extra: list[str] | None = None):
    out = tmp / "summary.json"
    rc, _, err = run_cli(
        "ingest", "--site", str(wide_site(tmp)), *files, "--json", str(out), *(extra or [])
    )
    return rc, (json.loads(out.read_text()) if rc == 0 else None), err


def _archived(state: Path) -> list[Path]:
    return sorted(p for p in (state / "raw" / "test-wide").iterdir() if p.is_file())


def _recorded(state: Path) -> dict[str, str]:
    with duckdb.connect(str(paths.warehouse_path("test-wide")), read_only=True) as con:
        return dict(con.execute("select archived_path, sha256 from raw_files").fetchall())


def test_the_archive_holds_exactly_the_bytes_that_were_hashed(tmp_path, isolated_state) -> None:
    csv = write_wide(tmp_path, wide_frame(periods=20))
    rc, summary, err = _ingest(tmp_path, str(csv))
    assert rc == 0, err
    (archived,) = _archived(isolated_state)
    assert _recorded(isolated_state) == {
        str(archived): hashlib.sha256(csv.read_bytes()).hexdigest()
    }
    assert archived.read_bytes() == csv.read_bytes()
    assert not list(archived.parent.glob(".part-*"))  # no snapshot left behind


def test_a_damaged_archive_is_refused_then_restored_from_the_original(
    tmp_path, isolated_state
) -> None:
    """The old failure: a copy cut short under the full name was trusted, and a later
    --reprocess silently read part of the file."""
    csv = write_wide(tmp_path, wide_frame(periods=20))
    assert _ingest(tmp_path, str(csv))[0] == 0
    (archived,) = _archived(isolated_state)
    archived.write_bytes(csv.read_bytes()[:300])  # as a kill -9 mid-copy left it
    other = write_wide(tmp_path, wide_frame(start="2024-06-05 00:00", periods=4), name="b.csv")
    rc, _, err = _ingest(tmp_path, str(other), extra=["--reprocess"])
    assert rc == 2 and len(err) == 1
    assert "does not hash to the sha256 recorded at ingest" in err[0] and str(archived) in err[0]
    # the original given again: the archive is restored, and re-derivation reads all of it
    rc, summary, err = _ingest(tmp_path, str(csv), extra=["--reprocess"])
    assert rc == 0, err
    assert archived.read_bytes() == csv.read_bytes()
    assert summary["files"][0]["rows_in"] == 20


def test_a_snapshot_of_a_dead_process_is_removed(tmp_path, isolated_state) -> None:
    archive = paths.raw_archive_dir("test-wide")
    dead = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True
    )
    stale = archive / f"{source.PART_PREFIX}{dead.stdout.strip()}-abc"
    stale.write_bytes(b"half a file")
    mine = archive / f"{source.PART_PREFIX}{os.getpid()}-xyz"  # a live process's: kept
    mine.write_bytes(b"being written")
    assert _ingest(tmp_path, str(write_wide(tmp_path, wide_frame(periods=4))))[0] == 0
    assert not stale.exists() and mine.exists()


def _cli(
    *args: str, stdin: str | None = None, timeout: float = 10.0
) -> subprocess.CompletedProcess:
    exe = Path(sys.executable).with_name("thermopilot")
    return subprocess.run(
        ["bash", "-c", f"{exe} {' '.join(args)}"],
        capture_output=True,
        text=True,
        timeout=timeout,
        env=os.environ.copy(),
    )


def test_a_process_substitution_is_read_as_a_stream(tmp_path, isolated_state) -> None:
    csv = write_wide(tmp_path, wide_frame(periods=12))
    out = tmp_path / "s.json"
    done = _cli("ingest", "--site", str(wide_site(tmp_path)), f"<(cat {csv})", "--json", str(out))
    assert done.returncode == 0, done.stderr
    summary = json.loads(out.read_text())
    assert summary["files"][0]["rows_in"] == 12
    (archived,) = _archived(isolated_state)
    assert archived.read_bytes() == csv.read_bytes()


@pytest.mark.parametrize("kind", ["dev_zero", "dev_urandom", "link_to_dev_zero", "fifo", "socket"])
def test_devices_fifos_and_binary_data_end_at_once_with_one_line(tmp_path, kind) -> None:
    site = str(wide_site(tmp_path))
    if kind == "dev_zero":
        target, expect = "/dev/zero", "is a device, not a file or a stream"
    elif kind == "dev_urandom":
        target, expect = "/dev/urandom", "is a device, not a file or a stream"
    elif kind == "link_to_dev_zero":
        (tmp_path / "export.csv").symlink_to("/dev/zero")
        target, expect = str(tmp_path / "export.csv"), "is a device"
    elif kind == "fifo":
        os.mkfifo(tmp_path / "pipe.csv")  # nobody writes to it
        target, expect = str(tmp_path / "pipe.csv"), "file is empty"
    else:
        import socket

        sock = socket.socket(socket.AF_UNIX)
        sock.bind(str(tmp_path / "s.sock"))
        target, expect = str(tmp_path / "s.sock"), "is a socket or special file"
    t0 = time.monotonic()
    done = _cli("ingest", "--site", site, target)
    assert time.monotonic() - t0 < 10
    err = done.stderr.strip().splitlines()
    assert done.returncode == 2 and len(err) == 1 and expect in err[0], done.stderr


def test_binary_data_in_a_text_export_is_refused(tmp_path) -> None:
    p = tmp_path / "utf16.csv"
    p.write_text("Time,ZN-T\n06/03/2024 00:00,71.0\n", encoding="utf-16")
    rc, _, err = _ingest(tmp_path, str(p))
    assert rc == 2 and len(err) == 1 and "holds NUL bytes" in err[0] and "UTF-16" in err[0]


def test_a_stream_over_the_size_limit_is_refused(tmp_path) -> None:
    site = wide_site(tmp_path, extra_trends="max_file_mb = 0.001")
    big = write_wide(tmp_path, wide_frame(periods=200))
    rc, _, err = run_cli("ingest", "--site", str(site), str(big))
    assert rc == 2 and len(err) == 1 and "larger than the limit of 0.001 MiB" in err[0]


def test_a_mapped_column_named_twice_is_ambiguous(tmp_path) -> None:
    p = write_wide(tmp_path, wide_frame(periods=4))
    lines = p.read_text().splitlines()
    head = lines[0].split(",")
    lines[0] = ",".join([*head[:1], "OA-T", *head[1:]])  # OA-T twice, first column 2
    lines[1:] = [ln.split(",", 1)[0] + ",99," + ln.split(",", 1)[1] for ln in lines[1:]]
    p.write_text("\n".join(lines) + "\n")
    rc, _, err = _ingest(tmp_path, str(p))
    assert rc == 2 and len(err) == 1
    assert "column 'OA-T' appears 2 times in the header (columns 2, " in err[0]


def test_a_header_longer_than_64_kib_is_read_whole(tmp_path) -> None:
    import pandas as pd

    names = [f"UNMAPPED-POINT-WITH-A-LONG-BMS-NAME-{i:05d}-XXXXXXXXXXXXXXXXXX" for i in range(1200)]
    extra = pd.DataFrame("1", index=range(6), columns=names)  # a ~70 KiB header
    df = pd.concat([extra, wide_frame(periods=6)], axis=1)  # the time column far along
    p = write_wide(tmp_path, df)
    assert len(p.read_text().splitlines()[0]) > 1 << 16
    rc, summary, err = _ingest(tmp_path, str(p))
    assert rc == 0, err
    assert summary["files"][0]["rows_in"] == 6


def test_an_export_of_3000_columns_is_ingested(tmp_path) -> None:
    """It failed with DuckDB's "Out of Memory" at the 256 MB working limit."""
    import pandas as pd

    extra = pd.DataFrame("1.0", index=range(6), columns=[f"P{i}" for i in range(3000)])
    df = pd.concat([wide_frame(periods=6), extra], axis=1)
    p = tmp_path / "wide3000.csv"
    df.to_csv(p, index=False)
    rc, summary, err = _ingest(tmp_path, str(p))
    assert rc == 0, err
    assert summary["files"][0]["rows_in"] == 6 and summary["files"][0]["rows_kept"] == 6
