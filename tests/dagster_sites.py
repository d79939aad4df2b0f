"""Dagster instances for tests: sites are dynamic partitions, so an instance must know them."""

from __future__ import annotations

import dagster as dg

from pipeline.defs.partitions import register_sites


def instance_with_sites(
    *sites: str, instance: dg.DagsterInstance | None = None
) -> dg.DagsterInstance:
    """An ephemeral instance (or `instance`) that knows `sites` as partitions."""
    inst = instance or dg.DagsterInstance.ephemeral()
    register_sites(inst, list(sites))
    return inst
