"""Sites are partitions of the whole graph: one code location serves a fleet.

Dynamic, not static: a site file added to the folder becomes a partition without a code
change or a reload (the `site_files_sensor` adds it; the CLI adds the site it runs), and a
test or a fleet demo registers its own sites in its own instance. The partition key is the
site's `[site] name`, which also names its warehouse file, state folders and registry models.
"""

from __future__ import annotations

import dagster as dg

from pipeline.defs.site_resource import SiteResource

SITES = dg.DynamicPartitionsDefinition(name="sites")

# op tags the executors limit within a run (config/executors/multiprocess.yaml): one step at a
# time writes the site's warehouse, one heavy step (EnergyPlus, training, SAC) at a time
WAREHOUSE_OP = {"thermopilot/warehouse": "1"}
HEAVY_OP = {"thermopilot/heavy": "1"}


def register_sites(instance: dg.DagsterInstance, names: list[str]) -> list[str]:
    """Add the sites the instance does not know yet; return those added."""
    known = set(instance.get_dynamic_partitions(SITES.name or "sites"))
    new = [n for n in names if n not in known]
    if new:
        instance.add_dynamic_partitions(SITES.name or "sites", new)
    return new


# Off by default: opening the UI must not change the instance. On, it makes every file in
# sites/ a partition at start-up (a demo state then shows sites it never ran as "missing").
# The commands register the site they run; turn the sensor on to follow a folder of sites.
@dg.sensor(minimum_interval_seconds=60, default_status=dg.DefaultSensorStatus.STOPPED)
def site_files_sensor(context: dg.SensorEvaluationContext) -> dg.SensorResult:
    """Keep the partition set equal to the site files: new files become partitions. A site
    whose file went away keeps its partition (and its history); the tick says so."""
    files = SiteResource().files()
    known = set(context.instance.get_dynamic_partitions("sites"))
    new = sorted(set(files) - known)
    gone = sorted(known - set(files))
    note = f"sites without a site file any more (kept): {', '.join(gone)}" if gone else None
    if not new:
        return dg.SensorResult(skip_reason=note or f"{len(files)} site(s), none new")
    context.log.info(f"new site partitions: {', '.join(new)}" + (f"; {note}" if note else ""))
    return dg.SensorResult(dynamic_partitions_requests=[SITES.build_add_request(new)])
