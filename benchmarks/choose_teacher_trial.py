"""Choose `[control] teacher_trial_share` on the train days, never the test days.

The teacher is the model's best rules setting that passes a site trial on the validation days
with at most `share` of the comfort bar (control/site_trial.py). Which share? For each
building this runs the model's ranking (the teacher search on the held-out episodes), the
trial of every setting above the hand rules on the validation days, and, for each share, the
teacher it picks on the site's train days: its electric saving against Guideline 36 with its
economizer and its violation there. The train days saw neither the search nor the trial, so
they tell what the trial's margin buys on days it did not see.

    .venv/bin/python benchmarks/choose_teacher_trial.py [--sites FILE@STATE,...]
        [--shares 1,0.75,0.5,0.25] [--json PATH] [--no-page]

Default sites: the demo's office (state/) and the fleet's first three buildings
(state/bench_fleet_control, after bench_fleet_control.py). The choice: the largest share at
which every building keeps the comfort rule on its train days, and at which a teacher right
at the trial's limit would keep it on days as much warmer than the trial's as the train days
were for any teacher picked (the largest train/trial violation ratio).
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

from train_days import handoff, publish, saving

from pipeline.control.build import env_source
from pipeline.control.closed_loop import baselines, first_local_midnight, kpis, run_on_site
from pipeline.control.evaluation import fleet_plan, plan_for
from pipeline.control.sac import SacConfig
from pipeline.control.site_trial import SiteTrial, validation_days
from pipeline.control.teacher import choose_teacher, moved
from pipeline.defs.handoff import clean_frame
from pipeline.defs.virtual_site import fleet_spec
from pipeline.hvac.prior_policy import PriorSettings
from pipeline.site.config import load_site

ROOT = Path(__file__).resolve().parents[1]
FLEET = ROOT / "state" / "bench_fleet_control"
SITES = ",".join(
    [f"sites/virtual_office.toml@{ROOT / 'state'}"]
    + [
        f"{FLEET}/fleet/sites/fleet-0{i}-{c}.toml@{FLEET}"
        for i, c in ((1, "dulles"), (2, "tampa"), (3, "chicago"))
    ]
)


def building(site_file: str, state: str, shares: list[float]) -> dict[str, Any]:
    os.environ["THERMOPILOT_STATE"] = state
    site = load_site(site_file)
    name = site.site.name
    rw = handoff("regime_windows", name)
    clean = clean_frame(handoff("clean_15min", name))
    source, _ = env_source(clean, rw.spans, site, handoff("pimodnn_ensemble", name), SacConfig())
    plan = fleet_plan(plan_for(rw, site, 1, "dulles"), fleet_spec(Path(site_file).resolve(), name))
    val = validation_days(plan, rw.spans, site.site.timezone)
    assert val is not None, f"{name}: no whole validation day"
    start = first_local_midnight(rw.spans.train.start_ts, site.site.timezone)
    train = replace(plan, start=start, days=(val.start - start).days)
    limit = site.control.max_violation_ch_per_day
    ranked = choose_teacher(source).table  # the model's order, no trial
    trial = SiteTrial(site, val, limit)
    for row in ranked:  # every setting the model ranks above the hand rules, and the rules
        got = trial(replace(PriorSettings(), **{k: row[k] for k in _hand()}))
        row["trial_violation_ch_per_day"] = round(got["violation_ch_per_day"], 4)
        if _is_hand(row):
            break
    base = kpis(run_on_site(baselines(site)["baseline"], site, train), site)
    out: dict[str, Any] = {"site": name, "train_days": f"{train.dates[0]}..{train.dates[-1]}"}
    out["shares"] = []
    for share in shares:
        pick = next(
            r
            for r in ranked
            if r.get("trial_violation_ch_per_day", float("inf")) <= share * limit or _is_hand(r)
        )
        s = replace(PriorSettings(), **{k: pick[k] for k in _hand()})
        k = SiteTrial(site, train, 0.0)(s)
        out["shares"].append(
            {
                "share": share,
                "teacher": {k2: pick[k2] for k2 in _hand()},
                "val_violation_ch_per_day": pick["trial_violation_ch_per_day"],
                "train_saving_fraction": saving(k["electric_kwh"], base["electric_kwh"]),
                "train_violation_ch_per_day": round(k["violation_ch_per_day"], 4),
                "comfort_rule_held": k["violation_ch_per_day"]
                <= max(limit, base["comfort_violation_ch_per_day"]),
            }
        )
    return out


def _hand() -> dict[str, float]:
    return moved(PriorSettings())


def _is_hand(row: dict[str, Any]) -> bool:
    return all(row[k] == v for k, v in _hand().items())


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sites", default=SITES, help="FILE@STATE,... (default: office and fleet)")
    ap.add_argument("--shares", default="1,0.75,0.5,0.25")
    ap.add_argument("--json", type=Path)
    ap.add_argument("--no-page", action="store_true", help="do not rewrite the docs page")
    args = ap.parse_args()
    shares = [float(s) for s in args.shares.split(",")]
    t0 = time.perf_counter()
    rows = []
    for pair in args.sites.split(","):
        site_file, state = pair.split("@")
        rows.append(building(site_file, state, shares))
        print(f"{rows[-1]['site']}: done ({time.perf_counter() - t0:.0f} s)", flush=True)
    summary = []
    for i, share in enumerate(shares):
        at = [r["shares"][i] for r in rows]
        summary.append(
            {
                "share": share,
                "every_site_holds": all(a["comfort_rule_held"] for a in at),
                "mean_train_saving": round(
                    statistics.fmean(a["train_saving_fraction"] for a in at), 4
                ),
            }
        )
    # how much warmer days the trial did not see can be: the train days' violation over the
    # validation days' (the trial's), for every teacher a share picked (a trial of under 0.01
    # says too little to divide by)
    ratios = [
        a["train_violation_ch_per_day"] / a["val_violation_ch_per_day"]
        for r in rows
        for a in r["shares"]
        if a["val_violation_ch_per_day"] >= 0.01
    ]
    unseen = round(max(ratios), 3)
    # a teacher right at the trial's limit must still keep the bar on such days
    ok = [s for s in summary if s["every_site_holds"] and s["share"] * unseen <= 1.0]
    chosen = max(ok, key=lambda s: (s["share"], s["mean_train_saving"]))["share"] if ok else None
    lines = [
        "Per building and share: the teacher the trial picks (margin K, prestart h, coast min), "
        "its violation on the validation days (the trial's), and on the train days its "
        "electric saving against G36 with its economizer and its violation.",
        "",
        "| building | share | teacher | validation violation | train saving | train violation |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for r in rows:
        for a in r["shares"]:
            t = a["teacher"]
            held = "" if a["comfort_rule_held"] else " (over the bar)"
            lines.append(
                f"| {r['site']} | {a['share']:g} | {t['cool_margin_k']:g} / "
                f"{t['prestart_hours']:g} / {t['coast_minutes']:g} | "
                f"{a['val_violation_ch_per_day']:.3f} | {a['train_saving_fraction']:.1%} | "
                f"{a['train_violation_ch_per_day']:.3f}{held} |"
            )
    lines += [
        "",
        f"On the train days a teacher's violation was up to {unseen:g} x its trial's: a share "
        f"keeps the bar on such days at most up to 1/{unseen:g} = {1 / unseen:.2f}.",
        "",
        "| share | every building within the bar on its train days | share x ratio | "
        "mean train saving |",
        "| --- | --- | --- | --- |",
    ]
    lines += [
        f"| {s['share']:g}{' (chosen)' if s['share'] == chosen else ''} | "
        f"{'yes' if s['every_site_holds'] else 'no'} | {s['share'] * unseen:.2f} | "
        f"{s['mean_train_saving']:.1%} |"
        for s in summary
    ]
    print("\n".join(lines))
    out = {"sites": rows, "summary": summary, "unseen_ratio": unseen, "chosen": chosen}
    publish(
        args,
        out,
        "choose_teacher_trial",
        "The teacher's site trial: how much of the comfort bar, chosen on the train days",
        {"chosen": chosen, "seconds": round(time.perf_counter() - t0, 1)},
        lines,
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
