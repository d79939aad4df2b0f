"""`thermopilot serve` against the virtual BMS, both real processes on loopback (bacpypes3 on
UDP, EnergyPlus behind the device): the loop matches the in-process loop, and each fault
ends as the rules say. Every wait is bounded; every port is one nobody held."""

from __future__ import annotations

import asyncio
import datetime as dt
import os
import signal
import subprocess
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from pipeline.bms.client import BacnetClient, ReadFailure
from pipeline.bms.serve import flagged, number
from pipeline.services.ports import free_udp_port
from pipeline.site.config import SiteFileError, load_site
from tests.bacnet_bench import (
    SITE_FILE,
    decisions,
    on_wire,
    run_serve,
    site_file,
    start_bms,
    start_serve,
    steps_logged,
    wait_for,
)
from tests.control_fixtures import small_bundle
from tests.processes import stop_group

START = dt.date(2025, 8, 7)
FAST = {"poll_s": 0.02, "timeout_s": 0.1}  # the serve side at a 0.1-1 s step


@pytest.fixture(scope="module")
def bundle(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return small_bundle(tmp_path_factory.mktemp("bacnet") / "current")


def priority_arrays(port: int) -> dict[str, list[float | None]]:
    async def read(client: BacnetClient, device: str) -> dict[str, list[float | None]]:
        return {
            obj: await client.priority_array(device, obj)
            for obj in ("analog-value,1", "analog-value,2", "analog-value,3")
        }

    return on_wire(port, read)


# ---- the site file's [bacnet] table ------------------------------------------------------


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (
            ('device_address = "127.0.0.1:47808"', 'device_address = "localhost"'),
            "bacnet.device_address",
        ),
        (("commands.supply_temp     = ", "# "), "bacnet: commands: missing command(s) supply_temp"),
        (
            (
                '{ object = "analog-value,3", unit = "degF" }',
                '{ object = "analog-value,3", unit = "cfm" }',
            ),
            "commands.supply_temp.unit: 'cfm' is a airflow unit, but supply_temp is a temperature",
        ),
        (
            (
                '{ object = "analog-value,2", unit = "cfm" }',
                '{ object = "analog-value,1", unit = "cfm" }',
            ),
            "analog-value,1 is mapped twice",
        ),
        (
            ('{ object = "analog-input,4"', '{ object = "analog input 4"'),
            "bacnet.points.occupancy.object",
        ),
        (
            (
                'commands.supply_airflow  = { object = "analog-value,1", unit = "cfm" }',
                'commands.supply_airflow  = { object = "analog-value,1", unit = "cfm", priority = 17 }',
            ),
            "bacnet.commands.supply_airflow.priority",
        ),
    ],
)
def test_a_bad_bacnet_table_is_one_line_naming_the_key(
    tmp_path: Path, edit: tuple[str, str], message: str
) -> None:
    text = SITE_FILE.read_text(encoding="utf-8")
    assert edit[0] in text
    path = tmp_path / "site.toml"
    path.write_text(text.replace(edit[0], edit[1], 1), encoding="utf-8")
    with pytest.raises(SiteFileError) as e:
        load_site(path)
    assert str(e.value).startswith(f"{path}: ") and message in str(e.value)
    assert "\n" not in str(e.value)


# ---- the closed loop over BACnet ---------------------------------------------------------


@pytest.fixture(scope="module")
def loop_over_bacnet(bundle: Path, tmp_path_factory: pytest.TempPathFactory):
    """One day of the virtual site supervised over BACnet at 0.25 s a step, serve stopped with
    SIGTERM once the device has run its last step."""
    folder = tmp_path_factory.mktemp("loop")
    port = free_udp_port()
    site = site_file(folder, port, **FAST)
    bms = start_bms(folder, site, port, 0.25, "--wait-for-supervisor", "60", "--start", str(START))
    serve = start_serve(folder, bundle, site, "--quiet")
    try:
        summary = bms.wait(timeout_s=240)
    finally:
        stop_group(serve)
        stop_group(bms.proc)
    return folder, bms, summary, serve.returncode


def test_the_loop_over_bacnet_matches_the_in_process_loop(loop_over_bacnet, bundle) -> None:
    from pipeline.bms.bundle_loop import BundleController
    from pipeline.deploy.runtime import load_controller
    from pipeline.virtual_site.gains import GainsConfig, OfficeGains
    from pipeline.virtual_site.report import site_report
    from pipeline.virtual_site.simulate import run_closed_loop

    folder, bms, summary, serve_rc = loop_over_bacnet
    assert serve_rc == 0
    site = load_site(SITE_FILE)
    # the peer rounds readings and commands to float32, as BACnet's REAL does: the loops then
    # differ by the network alone (a barely trained policy near the comfort guard's band turns
    # a float32 rounding into another decision; the bench reports the plain peer too)
    truth = run_closed_loop(
        BundleController(load_controller(bundle), wire_precision=True),
        start=START,
        days=1,
        weather="dulles",
        gains=OfficeGains(GainsConfig(regime_change=dt.date(2025, 7, 1)), seed=0),
        comfort=site.comfort,
        limits=site.actuators,
    )
    peer = site_report(truth, tariff=site.tariff)
    wire = summary["kpis"]
    # every step was the supervisor's (priority 13), none the BMS's own
    assert summary["supervised_steps"] == dict.fromkeys(
        ("supply_airflow", "outdoor_airflow", "supply_temp"), 96
    )
    for key in ("electric_kwh", "coil_energy_kwh"):
        assert wire[key] == pytest.approx(peer[key], rel=0.02), key
    # 0.01 degC*h/day absolute: the in-process violation can be 0, where 2 % means nothing
    assert wire["comfort_violation_ch_per_day"] == pytest.approx(
        peer["comfort_violation_ch_per_day"], rel=0.02, abs=0.01
    )
    # and step by step, the same zone and the same commands
    wire_truth = bms.truth()
    for col in ("zone_temp_c", "supply_airflow_m3s", "outdoor_airflow_m3s", "supply_temp_c"):
        assert np.abs(wire_truth[col] - truth[col]).max() < 1e-4, col
    log = decisions(folder)
    steps = log[log["event"] == "step"]
    assert len(steps) == 96 and steps["wrote"].all()
    assert set(log["event"]) >= {"step", "relinquish", "stop"}


def test_the_decision_log_lands_as_trends_and_is_ingested(
    loop_over_bacnet, tmp_path, monkeypatch
) -> None:
    import json

    import dagster as dg

    from pipeline.defs.drift import landing_sensor
    from pipeline.defs.partitions import register_sites

    folder, *_ = loop_over_bacnet
    # the landing sensor sees the export and asks for an ingest run of the site
    monkeypatch.setenv("THERMOPILOT_STATE", str(folder / "state"))
    with dg.instance_for_test() as instance:
        register_sites(instance, ["virtual-office"])
        (request,) = landing_sensor(dg.build_sensor_context(instance=instance)).run_requests
        assert request.partition_key == "virtual-office"
    landing = folder / "state" / "landing" / "virtual-office"
    (export,) = sorted(landing.glob("serve_virtual-office_*.csv"))
    lines = export.read_text().splitlines()
    assert lines[0] == "timestamp,point,value"
    # 96 steps x 7 points (4 read, 3 commands in force); the site maps no mixed_temp here
    assert len(lines) - 1 == 96 * 7
    out = tmp_path / "ingest.json"
    run = subprocess.run(
        [
            str(Path(os.sys.executable).with_name("thermopilot")),
            "ingest",
            "--site",
            str(SITE_FILE),
            str(export),
            "--json",
            str(out),
        ],
        capture_output=True,
        text=True,
        env={**os.environ, "THERMOPILOT_STATE": str(tmp_path / "state")},
        timeout=120,
    )
    assert run.returncode == 0, run.stderr
    (f,) = json.loads(out.read_text())["files"]
    assert f["rows_in"] == len(lines) - 1  # the file's own count, not the code's
    assert f["rows_kept"] + f["rows_quarantined"] == f["rows_in"]
    assert f["rows_kept"] == len(lines) - 1


# ---- faults ------------------------------------------------------------------------------


def test_a_silent_device_is_relinquished_and_the_bms_takes_over(bundle, tmp_path) -> None:
    step_s, silent_from, silent_for, k = 0.15, 40, 12, 3
    port = free_udp_port()
    site = site_file(tmp_path, port, failed_reads=k, **FAST)
    bms = start_bms(
        tmp_path,
        site,
        port,
        step_s,
        "--wait-for-supervisor",
        "60",
        "--fault",
        f"silent:{silent_from}:{silent_for}",
        "--watchdog-steps",
        "2",
    )
    serve = start_serve(tmp_path, bundle, site, "--quiet")
    try:
        wait_for(lambda: steps_logged(tmp_path) >= silent_from + silent_for + 8, 120, "serve")
    finally:
        stop_group(serve)
        bms.stop()
    log = decisions(tmp_path)
    failed = log[log["event"] == "read_failed"]
    gone = log[
        (log["event"] == "relinquish") & log["reasons"].fillna("").str.contains("failed reads")
    ]
    assert len(gone) == 1 and len(failed) >= k
    # relinquished within K polls of the first failure, so within K steps
    first_failure = failed["wall_utc"].iloc[0]
    assert (gone["wall_utc"].iloc[0] - first_failure).total_seconds() <= k * step_s + 0.5
    assert log["event"].eq("resume").any()  # and it came back when the device did
    truth = bms.truth()
    quiet = truth.iloc[silent_from + 2 : silent_from + silent_for]  # after the watchdog
    assert (quiet["supply_airflow_priority"] == 16).all()  # the BMS's own G36 in charge
    before = truth.iloc[10:silent_from]
    assert (before["supply_airflow_priority"] == 13).all()
    after = truth.iloc[silent_from + silent_for + 2 : silent_from + silent_for + 6]
    assert (after["supply_airflow_priority"] == 13).all()  # the supervisor is back
    # the site stays in comfort under its own sequence
    violation = np.maximum(quiet["low_c"] - quiet["zone_temp_c"], 0) + np.maximum(
        quiet["zone_temp_c"] - quiet["high_c"], 0
    )
    assert violation.max() <= 0.2


def test_a_garbage_out_of_range_or_flagged_point_falls_back_for_that_step(bundle, tmp_path) -> None:
    port = free_udp_port()
    site = site_file(tmp_path, port, **FAST)
    bms = start_bms(
        tmp_path,
        site,
        port,
        0.15,
        "--wait-for-supervisor",
        "60",
        "--fault",
        "garbage:5:1:zone_temp",
        "--fault",
        "range:8:1:outdoor_temp",
        "--fault",
        "flag:10:1:solar",
    )
    try:
        run = run_serve(tmp_path, bundle, site, "--steps", "12", "--quiet")
    finally:
        bms.stop()
    assert run.returncode == 0, run.stderr
    steps = decisions(tmp_path).query("event == 'step'").reset_index(drop=True)
    assert len(steps) == 12
    minutes = (steps["device_time"] - steps["device_time"].iloc[0]).dt.total_seconds() / 60
    assert list(minutes) == [15.0 * i for i in range(12)]  # one decision per step, none missed
    fell = steps[steps["decided_by"] == "fallback"]
    assert list(fell.index) == [5, 8, 10]
    assert "zone_temp: not finite" in fell.loc[5, "reasons"]
    assert "outdoor_temp: 176 degF outside the plausible range" in fell.loc[8, "reasons"]
    # a plausible value the BMS itself flags as faulty is no reading either
    assert "solar: the device flags it fault" in fell.loc[10, "reasons"]
    assert steps.drop(index=[5, 8, 10])["decided_by"].isin(["policy", "comfort_guard"]).all()
    assert steps["wrote"].all()  # a one-step fallback is written (the shield's G36)


def test_sigterm_relinquishes_every_command_and_a_second_serve_is_refused(bundle, tmp_path) -> None:
    port = free_udp_port()
    site = site_file(tmp_path, port, **FAST)
    bms = start_bms(tmp_path, site, port, 0.3)
    serve = start_serve(tmp_path, bundle, site, "--quiet")
    try:
        wait_for(lambda: steps_logged(tmp_path) >= 3, 120, "three steps")
        held = priority_arrays(port)
        assert all(slots[12] is not None for slots in held.values())  # ours, at 13
        second = run_serve(tmp_path, bundle, site, "--steps", "1")
        assert second.returncode == 2
        (line,) = second.stderr.strip().splitlines()
        assert line.startswith("thermopilot serve: error: another thermopilot serve (pid ")
        assert f"supervises device 1001 at 127.0.0.1:{port}" in line
        os.killpg(serve.pid, signal.SIGTERM)
        assert serve.wait(timeout=30) == 0
        after = priority_arrays(port)
    finally:
        stop_group(serve)
        bms.stop()
    assert all(slots[12] is None for slots in after.values())  # relinquished at 13
    assert all(slots[15] is not None for slots in after.values())  # the BMS's G36 at 16
    log = decisions(tmp_path)
    last = log[log["event"] == "relinquish"].iloc[-1]
    assert "shutdown: stopped by SIGTERM or Ctrl-C" in last["reasons"] and last["wrote"]


def test_a_restart_never_writes_a_step_twice_and_a_dry_run_writes_nothing(bundle, tmp_path) -> None:
    port = free_udp_port()
    site = site_file(tmp_path, port, **FAST)
    bms = start_bms(tmp_path, site, port, 15.0)  # long steps: the restart lands in the same one
    try:
        first = run_serve(tmp_path, bundle, site, "--steps", "1", "--quiet")
        second = run_serve(tmp_path, bundle, site, "--steps", "1", "--quiet")
        dry = run_serve(
            tmp_path,
            bundle,
            site,
            "--steps",
            "1",
            "--dry-run",
            "--log",
            str(tmp_path / "dry.duckdb"),
        )
    finally:
        bms.stop()
    assert (first.returncode, second.returncode, dry.returncode) == (0, 0, 0), second.stderr
    log = decisions(tmp_path)
    steps = log[log["event"] == "step"]
    assert len(steps) == 2 and steps["device_time"].is_unique
    assert log["event"].eq("skip").sum() == 1  # the second run found its step decided
    writes = bms.writes()
    commands = writes[(writes["priority"] == 13) & writes["value"].notna()]
    assert len(commands) == 6  # 3 commands x 2 steps
    assert commands.groupby(["step", "object"]).size().max() == 1  # never the same step twice
    # the dry run decided a step and wrote nothing: every write the device saw is accounted
    # for by the two real runs (3 commands + heartbeat each, and 3 NULLs at each shutdown)
    assert len(writes) == 2 * (4 + 3)
    assert "dry run: nothing written" in dry.stdout


# ---- refusals ----------------------------------------------------------------------------


def test_a_bundle_that_cannot_load_is_refused_and_relinquishes(bundle, tmp_path) -> None:
    import shutil

    broken = tmp_path / "broken"
    shutil.copytree(bundle, broken)
    (broken / "bundle.json").write_text("{}")
    port = free_udp_port()
    site = site_file(tmp_path, port, **FAST)
    bms = start_bms(tmp_path, site, port, 1.0)
    try:
        run = run_serve(tmp_path, broken, site)
    finally:
        bms.stop()
    assert run.returncode == 2
    (line,) = run.stderr.strip().splitlines()
    assert line.startswith("thermopilot serve: error: ") and "checksum mismatch" in line
    writes = bms.writes()
    assert len(writes) == 3 and writes["value"].isna().all() and (writes["priority"] == 13).all()


def test_a_unit_the_device_contradicts_is_refused_before_any_write(bundle, tmp_path) -> None:
    port = free_udp_port()
    site = site_file(tmp_path, port, **FAST)
    bms = start_bms(tmp_path, site, port, 1.0)
    wrong = tmp_path / "wrong.toml"
    wrong.write_text(
        site.read_text().replace(
            'points.zone_temp    = { object = "analog-input,1", unit = "degF" }',
            'points.zone_temp    = { object = "analog-input,1", unit = "degC" }',
        )
    )
    try:
        run = run_serve(tmp_path, bundle, wrong, "--steps", "1")
    finally:
        bms.stop()
    assert run.returncode == 2
    (line,) = run.stderr.strip().splitlines()
    assert "[bacnet] points.zone_temp.unit is 'degC', but analog-input,1 on the device" in line
    writes = bms.writes()
    assert writes["value"].notna().sum() == 0  # nothing commanded (only the shutdown NULLs)


def test_the_virtual_bms_alone_is_guideline_36_with_its_economizer(tmp_path) -> None:
    """With nobody supervising, the device's plant runs its own G36 at priority 16: the same
    KPIs as the in-process baseline of record on the same day."""
    from pipeline.hvac.baseline import BaselineSettings, Guideline36Baseline
    from pipeline.virtual_site.gains import GainsConfig, OfficeGains
    from pipeline.virtual_site.report import site_report
    from pipeline.virtual_site.simulate import run_closed_loop

    port = free_udp_port()
    site_path = site_file(tmp_path, port)
    summary = start_bms(tmp_path, site_path, port, 0.01).wait(timeout_s=120)
    site = load_site(SITE_FILE)
    truth = run_closed_loop(
        Guideline36Baseline(
            BaselineSettings(comfort=site.comfort, limits=site.actuators, economizer=True)
        ),
        start=dt.date(2025, 8, 7),
        days=1,
        gains=OfficeGains(GainsConfig(regime_change=dt.date(2025, 7, 1)), seed=0),
        comfort=site.comfort,
        limits=site.actuators,
    )
    peer = site_report(truth, tariff=site.tariff)
    assert summary["supervised_steps"]["supply_airflow"] == 0
    for key in ("electric_kwh", "coil_energy_kwh", "comfort_violation_ch_per_day"):
        assert summary["kpis"][key] == pytest.approx(peer[key], rel=1e-3, abs=1e-3), key
    assert isinstance(pd.read_parquet(tmp_path / "bms" / "truth.parquet"), pd.DataFrame)


def test_the_served_site_sensor_shows_the_heartbeat_and_the_policy_share(
    loop_over_bacnet, monkeypatch
) -> None:
    import json

    import dagster as dg

    from pipeline.defs.partitions import register_sites
    from pipeline.defs.served import served_site_sensor

    folder, *_ = loop_over_bacnet
    monkeypatch.setenv("THERMOPILOT_STATE", str(folder / "state"))
    steps = decisions(folder).query("event == 'step'")
    with dg.instance_for_test() as instance:
        register_sites(instance, ["virtual-office"])
        first = served_site_sensor(dg.build_sensor_context(instance=instance))
        (obs,) = first.asset_events
        md = {k: v.value for k, v in obs.metadata.items()}
        assert obs.asset_key == dg.AssetKey("deployable_controller")
        assert obs.partition == "virtual-office"
        assert md["steps"] == len(steps) == 96
        assert md["policy_share"] == pytest.approx(
            (steps["decided_by"] == "policy").mean(), abs=1e-4
        )
        assert json.loads(md["decided_by"]) == steps["decided_by"].value_counts().to_dict()
        assert md["last_heartbeat"] == float(steps["heartbeat"].iloc[-1]) == 96.0
        assert md["state"] == "stopped" and md["heartbeat_stale"] is False
        again = served_site_sensor(dg.build_sensor_context(instance=instance, cursor=first.cursor))
        assert again.asset_events == []  # nothing new: nothing recorded twice


def test_a_device_without_read_property_multiple_is_read_point_by_point(bundle, tmp_path) -> None:
    port = free_udp_port()
    site = site_file(tmp_path, port, **FAST)
    bms = start_bms(tmp_path, site, port, 0.3, "--wait-for-supervisor", "60", "--no-read-multiple")
    try:
        run = run_serve(tmp_path, bundle, site, "--steps", "4", "--quiet")
    finally:
        bms.stop()
    assert run.returncode == 0, run.stderr
    steps = decisions(tmp_path).query("event == 'step'")
    assert len(steps) == 4 and steps["wrote"].all()
    assert steps["decided_by"].isin(["policy", "comfort_guard"]).all()
    assert steps["zone_temp_c"].notna().all()
    assert (bms.truth()["supply_airflow_priority"].iloc[:3] == 13).all()


def test_when_daylight_saving_ends_every_step_is_still_decided(bundle, tmp_path) -> None:
    """On 2025-11-02 the device's local clock goes from 01:45 back to 01:00: the steps of the
    repeated hour are new steps, not ones already decided."""
    port = free_udp_port()
    site = site_file(tmp_path, port, **FAST)
    bms = start_bms(
        tmp_path, site, port, 0.2, "--wait-for-supervisor", "60", "--start", "2025-11-02"
    )
    try:
        run = run_serve(tmp_path, bundle, site, "--steps", "10", "--quiet")
    finally:
        bms.stop()
    assert run.returncode == 0, run.stderr
    log = decisions(tmp_path)
    times = [t.strftime("%H:%M") for t in log.query("event == 'step'")["device_time"]]
    assert times == [
        "01:00",
        "01:15",
        "01:30",
        "01:45",
        "01:00",
        "01:15",
        "01:30",
        "01:45",
        "02:00",
        "02:15",
    ]
    assert log["event"].eq("clock_back").sum() == 1
    assert (bms.truth()["supply_airflow_priority"].iloc[:9] == 13).all()


def test_a_long_fallback_is_relinquished_until_the_policy_decides_again(bundle, tmp_path) -> None:
    """zone_temp reads NaN for 8 steps (2 h): the shield falls back; past fallback_minutes
    (30) serve relinquishes, the BMS's own G36 runs, and when the point is good again the
    policy's commands are written again."""
    port = free_udp_port()
    site = site_file(tmp_path, port, fallback_minutes=30, **FAST)
    bms = start_bms(
        tmp_path, site, port, 0.2, "--wait-for-supervisor", "60", "--fault", "garbage:4:8:zone_temp"
    )
    try:
        run = run_serve(tmp_path, bundle, site, "--steps", "16", "--quiet")
    finally:
        bms.stop()
    assert run.returncode == 0, run.stderr
    log = decisions(tmp_path)
    steps = log.query("event == 'step'").reset_index(drop=True)
    assert list(steps.index[steps["decided_by"] == "fallback"]) == list(range(4, 12))
    # 15 and 30 min of fallback are written; at 45 min (the third step) it relinquishes
    assert list(steps["wrote"].iloc[4:12]) == [True, True] + [False] * 6
    gone = log[(log["event"] == "relinquish") & log["reasons"].fillna("").str.contains("fallen")]
    assert len(gone) == 1 and "45 min" in gone["reasons"].iloc[0]
    assert steps["wrote"].iloc[12:].all()  # the policy again, written again
    who = bms.truth()["supply_airflow_priority"]
    assert (who.iloc[7:12] == 16).all() and (who.iloc[12:15] == 13).all()


def test_a_command_outside_the_bundles_bounds_is_never_written(bundle, tmp_path) -> None:
    """A bundle that went wrong (its supply airflow 10 m3/s, beyond the 0.28 of its bounds):
    serve writes none of that step's commands and relinquishes instead."""
    from pipeline.bms.decision_log import DecisionLog
    from pipeline.bms.serve import ServeOptions, Supervisor
    from pipeline.deploy.runtime import load_controller

    class Broken:
        def __init__(self) -> None:
            self.inner = load_controller(bundle)
            self.units, self.limits = self.inner.units, self.inner.limits

        def act(self, obs, now=None):  # type: ignore[no-untyped-def]
            return self.inner.act(obs, now=now) | {"supply_airflow_m3s": 10.0}

    port = free_udp_port()
    site_path = site_file(tmp_path, port, **FAST)
    bms = start_bms(tmp_path, site_path, port, 0.2)

    async def serve_two_steps() -> dict:
        client = BacnetClient(f"127.0.0.1:{free_udp_port()}", timeout_s=1.0)
        await client.start()
        log = DecisionLog(tmp_path / "log.duckdb")
        try:
            sup = Supervisor(load_site(site_path), Broken(), client, log, ServeOptions(steps=2))
            return await sup.run(asyncio.Event())
        finally:
            log.close()
            client.close()

    try:
        summary = asyncio.run(serve_two_steps())
    finally:
        bms.stop()
    assert summary["steps"] == 2
    writes = bms.writes()
    assert writes["value"].notna().sum() == 0  # not one command, not even the good two
    assert (writes["priority"] == 13).all() and len(writes) >= 3  # the NULLs
    import duckdb

    with duckdb.connect(str(tmp_path / "log.duckdb"), read_only=True) as con:
        reasons = [
            r for (r,) in con.execute("SELECT reasons FROM decisions WHERE event='step'").fetchall()
        ]
    assert all("outside the bundle's bounds: supply airflow 10 m3/s" in r for r in reasons)


@pytest.mark.parametrize(
    ("flags", "said"),
    [
        ([0, 0, 0, 0], ""),
        ([1, 0, 1, 0], ""),
        ([0, 1, 0, 0], "fault"),
        ([0, 0, 0, 1], "out-of-service"),
        ([0, 1, 0, 1], "fault and out-of-service"),
        (None, ""),
        (ReadFailure("unknown-property"), ""),
    ],
)
def test_only_fault_and_out_of_service_make_a_reading_untrustworthy(flags, said) -> None:
    """In alarm and overridden are states of a good reading; a device without status flags
    cannot be checked, and is not refused for it."""
    assert flagged(flags) == said


@pytest.mark.parametrize("answer", ["74.2", None, True, [74.2]])
def test_an_answer_that_is_not_a_number_is_no_reading(answer) -> None:
    got = number(answer)
    assert isinstance(got, ReadFailure) and got.reason.startswith("not a number")


def test_a_held_port_and_a_site_without_bacnet_are_one_line_each(bundle, tmp_path) -> None:
    import socket

    from tests.bacnet_bench import CLI

    port = free_udp_port()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as holder:
        holder.bind(("127.0.0.1", port))
        clash = subprocess.run(
            [*CLI, "site", "serve-bacnet", "--address", f"127.0.0.1:{port}", "--days", "1"],
            capture_output=True,
            text=True,
            timeout=60,
        )
    assert clash.returncode == 2
    (line,) = clash.stderr.strip().splitlines()
    assert line.startswith(
        f"thermopilot site: error: UDP port {port} on 127.0.0.1 (the virtual BMS)"
    )
    assert f"pid {os.getpid()}" in line  # the holder, named
    plain = tmp_path / "plain.toml"
    text = SITE_FILE.read_text()
    plain.write_text(text[: text.index("# `thermopilot serve` on the wire")])
    run = run_serve(tmp_path, bundle, plain, "--steps", "1")
    assert run.returncode == 2
    (line,) = run.stderr.strip().splitlines()
    assert line == (
        f"thermopilot serve: error: {plain}: no [bacnet] table: name the device, its points "
        "and its commands (docs/serve.md)"
    )


def test_a_restart_after_a_crash_mid_write_does_not_write_that_step_again(bundle, tmp_path) -> None:
    """serve logs its intent before the writes go out. A serve killed between the two (its
    `writing` row is the last, for the step in course) leaves that step to the commands it may
    have written; the restart writes from the next step on."""
    from pipeline.bms.client import device_time
    from pipeline.bms.decision_log import DecisionLog
    from pipeline.bms.serve import slot_of

    port = free_udp_port()
    site = site_file(tmp_path, port, **FAST)
    bms = start_bms(tmp_path, site, port, 8.0)

    async def clock(client: BacnetClient, device: str) -> dt.datetime:
        d, t = await client.read_many(
            device, [("device,1001", "local-date"), ("device,1001", "local-time")]
        )
        return device_time(d, t)

    try:
        now = on_wire(port, clock)
        log = DecisionLog(tmp_path / "state" / "serve" / "virtual-office" / "decisions.duckdb")
        log.append(
            {
                "run_id": "crashed",
                "wall_utc": dt.datetime.now(dt.UTC),
                "event": "writing",
                "device_time": slot_of(now),
                "heartbeat": 7.0,
            }
        )
        log.close()
        run = run_serve(tmp_path, bundle, site, "--steps", "1", "--quiet")
    finally:
        bms.stop()
    assert run.returncode == 0, run.stderr
    events = decisions(tmp_path)
    assert events["event"].eq("skip").sum() == 1
    step = events[events["event"] == "step"].iloc[0]
    assert step["device_time"] == slot_of(now) + dt.timedelta(minutes=15) and step["heartbeat"] == 8
    writes = bms.writes()
    values = writes[writes["value"].notna() & (writes["object"] != "supervisor-heartbeat")]
    assert len(values) == 3 and (values["step"] == 1).all()  # none in the step of the crash
