"""Does requirements.lock still hold what pyproject.toml asks for?

Run before anything is installed (with the interpreter that creates the venv), so a pin edited
in pyproject.toml without `make lock` stops `make demo` / `make test` at once, with one line
naming the package, instead of installing yesterday's set. Exit 0 when every requirement of
`[project] dependencies` and the `dev` extra is in the lock at a version it accepts; else one
line per disagreement on stderr and exit 1.

The lock itself is written by pip-tools' `pip-compile` (`make lock`); this only reads it.
"""

from __future__ import annotations

import re
import sys
import tomllib
from pathlib import Path

try:  # packaging is in the venv; before it exists, the copy that pip vendors does the same
    from packaging.requirements import Requirement
    from packaging.utils import canonicalize_name
    from packaging.version import Version
except ImportError:  # pragma: no cover - depends on where it runs
    from pip._vendor.packaging.requirements import Requirement  # type: ignore[no-redef]
    from pip._vendor.packaging.utils import canonicalize_name  # type: ignore[no-redef]
    from pip._vendor.packaging.version import Version  # type: ignore[no-redef]

PIN = re.compile(r"^([A-Za-z0-9][A-Za-z0-9._-]*)==([^\s\\;]+)")


def locked_versions(lock: Path) -> dict[str, str]:
    """Every `name==version` line of a pip-compile lock (hash lines and comments skipped)."""
    pins: dict[str, str] = {}
    for line in lock.read_text(encoding="utf-8").splitlines():
        m = PIN.match(line)
        if m:
            pins[canonicalize_name(m.group(1))] = m.group(2)
    return pins


def wanted(pyproject: Path) -> list[Requirement]:
    project = tomllib.loads(pyproject.read_text(encoding="utf-8"))["project"]
    texts = list(project.get("dependencies", []))
    texts += project.get("optional-dependencies", {}).get("dev", [])
    return [Requirement(t) for t in texts]


def disagreements(pyproject: Path, lock: Path) -> list[str]:
    pins = locked_versions(lock)
    out = []
    for req in wanted(pyproject):
        if req.marker is not None and not req.marker.evaluate():
            continue
        name = canonicalize_name(req.name)
        have = pins.get(name)
        if have is None:
            out.append(
                f"{lock.name}: {req.name} is in {pyproject.name} but not locked: run make lock"
            )
        elif not req.specifier.contains(Version(have), prereleases=True):
            out.append(
                f"{lock.name}: {req.name} is locked at {have}, but {pyproject.name} asks for "
                f"{req.specifier}: run make lock"
            )
    return out


def main(argv: list[str]) -> int:
    root = Path(argv[1]) if len(argv) > 1 else Path(__file__).resolve().parents[1]
    pyproject, lock = root / "pyproject.toml", root / "requirements.lock"
    if not lock.is_file():
        print(f"{lock}: missing: run make lock", file=sys.stderr)
        return 1
    problems = disagreements(pyproject, lock)
    for p in problems:
        print(p, file=sys.stderr)
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
