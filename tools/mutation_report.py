"""The score of `make mutation`, per module: killed (a test failed, or the mutant hung past
mutmut's timeout) over the non-equivalent mutants, and the survivors by name.

Mutants that change no behaviour are listed, with the reason, in tools/mutation_equivalent.txt
(`<mutant name>  # why`); they leave the denominator. Reads `mutmut results --all true`.
Usage: python tools/mutation_report.py [--json PATH] [--min SCORE]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
EQUIVALENT = ROOT / "tools" / "mutation_equivalent.txt"
KILLED = {"killed", "timeout"}
# the modules the issue holds to 90 %: the gate, the shield, the report and the reward
HELD = ("deploy.gate", "consistency.gate", "deploy.runtime", "virtual_site.report", "reward")


def equivalent() -> dict[str, str]:
    out = {}
    if EQUIVALENT.is_file():
        for line in EQUIVALENT.read_text().splitlines():
            name, _, why = line.partition("#")
            if name.strip():
                out[name.strip()] = why.strip()
    return out


def results() -> dict[str, str]:
    mutmut = Path(sys.executable).with_name("mutmut")
    text = subprocess.run(
        [str(mutmut), "results", "--all", "true"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    out = {}
    for line in text.splitlines():
        name, sep, status = line.strip().rpartition(": ")
        if sep:
            out[name] = status
    return out


def module_of(mutant: str) -> str:
    # pipeline.deploy.gate.x_decide__mutmut_3 -> deploy.gate
    parts = mutant.split(".")
    i = next(k for k, p in enumerate(parts) if p.startswith("x"))
    return ".".join(parts[1:i])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", type=Path)
    ap.add_argument("--min", type=float, default=0.9, help="the bar for the held modules")
    args = ap.parse_args(argv)
    eq, got = equivalent(), results()
    if not got:
        print("no mutmut results: run `make mutation` first", file=sys.stderr)
        return 2
    by_module: dict[str, dict[str, list[str]]] = defaultdict(lambda: defaultdict(list))
    for name, status in sorted(got.items()):
        status = "equivalent" if name in eq else status
        by_module[module_of(name)][status].append(name)
    rows, below = [], []
    print(
        f"{'module':<24} {'mutants':>7} {'checked':>7} {'equiv':>5} {'killed':>6} "
        f"{'survived':>8} {'no test':>7} {'score':>6}"
    )
    for mod, st in sorted(by_module.items()):
        total = sum(len(v) for v in st.values())
        killed = sum(len(st[s]) for s in KILLED)
        # a run stopped early leaves mutants "not checked": they count for nothing either way
        counted = total - len(st["equivalent"]) - len(st["not checked"])
        score = killed / counted if counted else 1.0
        rows.append(
            {
                "module": mod,
                "mutants": total,
                "checked": counted,
                "equivalent": len(st["equivalent"]),
                "killed": killed,
                "survived": st["survived"],
                "no_tests": st["no tests"],
                "other": {
                    s: len(v)
                    for s, v in st.items()
                    if s not in KILLED | {"survived", "no tests", "equivalent", "not checked"}
                },
                "score": round(score, 4),
            }
        )
        print(
            f"{mod:<24} {total:>7} {counted:>7} {len(st['equivalent']):>5} {killed:>6} "
            f"{len(st['survived']):>8} {len(st['no tests']):>7} {score:>6.1%}"
        )
        if any(mod.endswith(h) for h in HELD) and score < args.min:
            below.append(mod)
    for r in rows:
        for name in r["survived"] + r["no_tests"]:
            print(f"  not killed: {name} ({'survived' if name in r['survived'] else 'no tests'})")
    if args.json:
        args.json.write_text(json.dumps({"modules": rows}, indent=2))
    if below:
        print(f"below {args.min:.0%}: {', '.join(below)}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
