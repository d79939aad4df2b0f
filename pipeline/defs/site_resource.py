"""Which site an asset works on: the site whose name is the run's partition key.

Sites are partitions of the whole graph (defs/partitions.py). The resource resolves a
partition key to its site file: the file of THERMOPILOT_SITE (or `site_file`) when its name
matches, else the file of that name in the sites folder (THERMOPILOT_SITES_DIR, `sites/`).
"""

from __future__ import annotations

import os
from pathlib import Path

import dagster as dg

from pipeline.site import catalog
from pipeline.site.config import SiteConfig, SiteFileError, load_site

DEFAULT_SITE_FILE = catalog.DEFAULT_SITE_FILE


class SiteResource(dg.ConfigurableResource):
    """`site_file`: one site file that answers for its own name before the folder is searched
    (default THERMOPILOT_SITE); `sites_dir`: the fleet's folder of site files."""

    site_file: str = os.environ.get("THERMOPILOT_SITE", "")
    sites_dir: str = os.environ.get("THERMOPILOT_SITES_DIR", "")

    def _folder(self) -> Path:
        return Path(self.sites_dir) if self.sites_dir else catalog.sites_dir()

    def files(self) -> dict[str, Path]:
        """Every site this code location knows: the sites folder, plus `site_file`."""
        found = catalog.site_files(self._folder()) if self._folder().is_dir() else {}
        if self.site_file:
            found[load_site(self.site_file).site.name] = Path(self.site_file)
        return dict(sorted(found.items()))

    def path(self, site: str) -> Path:
        if self.site_file and load_site(self.site_file).site.name == site:
            return Path(self.site_file)
        files = self.files()
        if site not in files:
            raise SiteFileError(
                f"{self._folder()}: no site file with [site] name {site!r} for this partition "
                f"(known: {', '.join(files) or 'none'})"
            )
        return files[site]

    def load(self, site: str) -> SiteConfig:
        """The site file of `site` (a partition key: the site's `[site] name`)."""
        try:
            return load_site(self.path(site))
        except SiteFileError as e:
            raise dg.Failure(str(e)) from e

    def default_site(self) -> str:
        """The site a command works on when none is named (THERMOPILOT_SITE, else the
        virtual office)."""
        return load_site(self.site_file or catalog.default_site_file()).site.name
