"""A year of the virtual site at 15-minute steps (EnergyPlus + baseline + excitation).

Run: python benchmarks/bench_virtual_site_year.py [--weather NAME] [--with-trends]
Prints the seconds of the closed-loop simulation (target: under 60 s) and, with
--with-trends, of writing the year's trend logs.
"""

from __future__ import annotations

import argparse
import datetime as dt
import tempfile
import time

import docs_page

from pipeline.hvac.baseline import Excitation, Guideline36Baseline
from pipeline.virtual_site.gains import GainsConfig, OfficeGains
from pipeline.virtual_site.simulate import run_closed_loop, simulate_site
from pipeline.virtual_site.trendlog import TrendLogSettings


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--weather", default="dulles")
    ap.add_argument("--with-trends", action="store_true", help="also time the trend writer")
    args = ap.parse_args()
    start = dt.date(2025, 1, 1)
    t0 = time.perf_counter()
    truth = run_closed_loop(
        Guideline36Baseline(),
        start=start,
        days=365,
        weather=args.weather,
        gains=OfficeGains(GainsConfig(regime_change=dt.date(2025, 7, 1))),
        excitation=Excitation(seed=1),
    )
    seconds = time.perf_counter() - t0
    print(
        f"year of 15-minute simulation: {len(truth)} steps in {seconds:.1f} s "
        f"({seconds / len(truth) * 1e6:.0f} us/step) -- target < 60 s"
    )
    page: dict[str, object] = {
        "steps": len(truth),
        "seconds": round(seconds, 2),
        "us_per_step": round(seconds / len(truth) * 1e6),
    }
    if args.with_trends:
        with tempfile.TemporaryDirectory() as out:
            t1 = time.perf_counter()
            result = simulate_site(
                days=365,
                weather=args.weather,
                start=start,
                out_dir=out,
                trend_settings=TrendLogSettings(seed=2),
            )
            total = time.perf_counter() - t1
        print(
            f"simulate_site (year, with trend logs): {total:.1f} s, {result.rows} rows, "
            f"{result.seconds}"
        )
        page["with_trend_logs_s"] = round(total, 1)
    docs_page.write("bench_virtual_site_year", "A year of the EnergyPlus virtual site", page)


if __name__ == "__main__":
    main()
