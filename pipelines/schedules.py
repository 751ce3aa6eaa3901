"""The nightly re-inspection: yesterday's partition at 01:00 UTC, every night."""

from __future__ import annotations

import dagster as dg

from pipelines.jobs import main_job
from pipelines.partitions import NIGHTLY_HOUR_UTC

__all__ = ["nightly_reinspection"]

nightly_reinspection = dg.build_schedule_from_partitioned_job(
    main_job,
    name="nightly_reinspection",
    description="Materialise yesterday's partition (UTC) with the inspection in use, at 01:00 UTC.",
    hour_of_day=NIGHTLY_HOUR_UTC,
    minute_of_hour=0,
)
