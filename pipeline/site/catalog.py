"""The sites of a fleet: every site file in a folder, by its `[site] name`.

A site's name is its identity everywhere (partition key, warehouse file, state folders,
registry model names), so two files that claim the same name are an error naming both.
"""

from __future__ import annotations

import os
from pathlib import Path

from pipeline.site.config import SiteFileError, load_site

DEFAULT_SITES_DIR = Path(__file__).resolve().parents[2] / "sites"  # the project's sites/
DEFAULT_SITE_FILE = DEFAULT_SITES_DIR / "virtual_office.toml"


def sites_dir() -> Path:
    """The folder of site files: THERMOPILOT_SITES_DIR, default the project's `sites/`."""
    return Path(os.environ.get("THERMOPILOT_SITES_DIR", DEFAULT_SITES_DIR))


def site_files(folder: str | Path | None = None) -> dict[str, Path]:
    """Site name -> site file, for every `*.toml` in `folder` (sorted by name)."""
    root = Path(folder) if folder is not None else sites_dir()
    if not root.is_dir():
        raise SiteFileError(f"{root}: not a folder of site files")
    found: dict[str, Path] = {}
    for path in sorted(root.glob("*.toml")):
        name = load_site(path).site.name
        if name in found:
            raise SiteFileError(f"{path}: [site] name {name!r} is also the name in {found[name]}")
        found[name] = path
    return dict(sorted(found.items()))


def default_site_file() -> Path:
    """The one site a command works on when none is named: THERMOPILOT_SITE, else the
    virtual office."""
    return Path(os.environ.get("THERMOPILOT_SITE", DEFAULT_SITE_FILE))
