"""The sensor that notices new complete captures and runs their day's partition.

archive-v1: a capture is complete once its ``capture.json`` exists (stations write it
last), so the sensor looks at those files only; a folder still being written is not
seen until its ``capture.json`` appears.

Each tick, for every day folder that is a partition (``FIRST_DAY`` to yesterday; today's
captures wait for the partition to exist, i.e. for the nightly run), it takes the
*fingerprint* of the day's complete captures (a hash of their sorted folder paths) and
requests a run of ``linesight_main`` for the day when the fingerprint differs both from
what the cursor says was requested and from what the latest ``capture_manifest``
materialisation of the day recorded. So late captures of a day already inspected, an
archive copied in by hand, or a capture completed after the nightly run each start one
run; a day the schedule or a backfill has already covered starts none. The cursor is a
JSON object day -> fingerprint. At most :data:`MAX_RUNS_PER_TICK` runs are requested per
tick (the oldest days first); the rest follow on the next ticks.
"""

import json

import dagster as dg

from pipelines.assets import capture_manifest
from pipelines.jobs import main_job
from pipelines.partitions import FIRST_DAY, daily_partitions
from pipelines.resources import ArchiveResource
from pipelines.stages import complete_fingerprint

__all__ = ["MAX_RUNS_PER_TICK", "materialised_fingerprint", "new_captures_sensor"]

MAX_RUNS_PER_TICK = 10


def materialised_fingerprint(instance: dg.DagsterInstance, day: str) -> str | None:
    """The complete-capture fingerprint the latest ``capture_manifest`` of ``day`` recorded."""
    result = instance.fetch_materializations(
        dg.AssetRecordsFilter(asset_key=capture_manifest.key, asset_partitions=[day]), limit=1
    )
    if not result.records:
        return None
    materialization = result.records[0].asset_materialization
    value = materialization.metadata.get("complete_fingerprint") if materialization else None
    return None if value is None else str(value.value)


@dg.sensor(job=main_job, minimum_interval_seconds=60)
def new_captures_sensor(
    context: dg.SensorEvaluationContext, archive: ArchiveResource
) -> dg.SensorResult:
    """Runs a day's partition when complete captures appear that it has not inspected."""
    cursor: dict[str, str] = json.loads(context.cursor) if context.cursor else {}
    last = daily_partitions.get_last_partition_key()
    requests: list[dg.RunRequest] = []
    for day, folders in archive.complete_captures().items():
        if last is None or not FIRST_DAY <= day <= last or len(requests) >= MAX_RUNS_PER_TICK:
            continue
        fingerprint = complete_fingerprint(folders)
        if cursor.get(day) == fingerprint:
            continue
        cursor[day] = fingerprint
        if materialised_fingerprint(context.instance, day) == fingerprint:
            continue
        requests.append(dg.RunRequest(partition_key=day, run_key=f"{day}:{fingerprint}"))
    return dg.SensorResult(
        run_requests=requests,
        cursor=json.dumps(cursor, sort_keys=True),
        skip_reason=None if requests else "no new complete captures",
    )
