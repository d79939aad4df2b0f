"""The IO manager that carries values between assets: JSON files keyed by asset key and partition.

Assets return typed hand-off values (spans, a clean-table reference, a model reference, a
report) instead of writing files that the next asset finds by itself; downstream assets and
checks take them as arguments. A re-run of one asset from the UI loads exactly what its
upstream last materialised here.

A value is stored as `{"type": "module:Class", "value": ...}`: plain JSON as it is, and any
object with `to_dict()` plus a `from_dict()` classmethod rebuilt as its class on load. No pickle:
the files are readable and safe to load. The path comes from the asset key and partition, as in
Dagster's `project_fully_featured` parquet IO manager:
`<base>/<key path>/<partition or "__all__">.json`.
"""

from __future__ import annotations

import importlib
import json
from pathlib import Path
from typing import Any

import dagster as dg

from pipeline import paths

UNPARTITIONED = "__all__"


def encode(value: Any) -> dict[str, Any]:
    if hasattr(value, "to_dict") and hasattr(type(value), "from_dict"):
        cls = type(value)
        return {"type": f"{cls.__module__}:{cls.__qualname__}", "value": value.to_dict()}
    return {"type": "json", "value": value}


def decode(doc: dict[str, Any]) -> Any:
    kind = doc["type"]
    if kind == "json":
        return doc["value"]
    module, _, name = kind.partition(":")
    if not module.startswith("pipeline."):  # only our own hand-off types are rebuilt
        raise ValueError(f"refusing to rebuild a value of foreign type {kind!r}")
    cls = getattr(importlib.import_module(module), name)
    return cls.from_dict(doc["value"])


class JsonIOManager(dg.ConfigurableIOManager):
    """Hand-off values as JSON under `base_dir` (default: `state/assets/`)."""

    base_dir: str = ""

    def _root(self) -> Path:
        return Path(self.base_dir) if self.base_dir else paths.state_dir() / "assets"

    def _path(self, key: dg.AssetKey, partition: str | None) -> Path:
        return self._root().joinpath(*key.path) / f"{partition or UNPARTITIONED}.json"

    def _output_path(self, context: dg.OutputContext) -> Path:
        partition = context.partition_key if context.has_partition_key else None
        return self._path(context.asset_key, partition)

    def handle_output(self, context: dg.OutputContext, obj: Any) -> None:
        if obj is None:  # an asset that returns nothing hands nothing over
            return
        path = self._output_path(context)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".tmp")
        tmp.write_text(json.dumps(encode(obj), indent=2, default=str))
        tmp.replace(path)  # a reader never sees half a file
        context.add_output_metadata({"handoff": dg.MetadataValue.path(str(path))})

    def has(self, key: dg.AssetKey, partition: str | None = None) -> bool:
        return self._path(key, partition).exists()

    def value(self, key: dg.AssetKey, partition: str | None = None) -> Any:
        """What `key` last handed on, outside a run (the CLI reads results this way)."""
        return decode(json.loads(self._path(key, partition).read_text()))

    @staticmethod
    def _input_partition(context: dg.InputContext) -> str | None:
        """The upstream partition to load: the run's own site (an asset check, run as its own
        step, is handed every partition of its asset, but checks this run's), else the one
        partition the mapping names."""
        if not context.has_asset_partitions:
            return None
        if context.has_partition_key:
            return context.partition_key
        keys = context.asset_partition_keys
        if len(keys) != 1:
            raise dg.Failure(
                f"{context.asset_key.to_user_string()}: expected one partition to load, "
                f"got {len(keys)}"
            )
        return keys[0]

    def load_input(self, context: dg.InputContext) -> Any:
        upstream = context.upstream_output
        key = context.asset_key
        partition = self._input_partition(context)
        path = self._path(key, partition)
        if not path.exists():
            where = f" partition {partition!r}" if partition else ""
            raise dg.Failure(
                f"{key.to_user_string()}{where} has no materialised value at {path}: "
                f"materialise it first"
                + (f" (needed by {upstream.name})" if upstream is not None else "")
            )
        return decode(json.loads(path.read_text()))
