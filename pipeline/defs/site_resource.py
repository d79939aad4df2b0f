"""Which site the code location works on: a site file, chosen by env var or run config."""

import os

import dagster as dg

from pipeline.paths import PROJECT_ROOT
from pipeline.site.config import SiteConfig, load_site

DEFAULT_SITE_FILE = PROJECT_ROOT / "sites" / "virtual_office.toml"


class SiteResource(dg.ConfigurableResource):
    """The site file; THERMOPILOT_SITE points the code location at another site."""

    site_file: str = os.environ.get("THERMOPILOT_SITE", str(DEFAULT_SITE_FILE))

    def load(self) -> SiteConfig:
        return load_site(self.site_file)
