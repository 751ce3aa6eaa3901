"""The pipeline's partitions, defined once: one partition per UTC capture day.

archive-v1 files every capture under ``captures/<YYYY-MM-DD>/`` by the UTC date of its
``captured_at``: that day is the partition key. A partition holds every station of the
day; stations are not a second partition dimension because they come from the archive
(a new station needs no code change and no new partitions), the warehouse slices each
day by station anyway, and inspection of a day spreads over all cores across stations.

``FIRST_DAY`` is the first partition. Partitions end at the last complete UTC day
(``end_offset=0``): the nightly schedule (01:00 UTC) materialises yesterday. To run over
an archive that starts earlier, change ``FIRST_DAY`` (partition keys before it do not
exist for Dagster).
"""

from __future__ import annotations

from datetime import UTC, date, datetime, time, timedelta

import dagster as dg

__all__ = [
    "FIRST_DAY",
    "NIGHTLY_HOUR_UTC",
    "daily_partitions",
    "partition_inspected_at",
]

FIRST_DAY = "2026-12-01"
"""First capture day of the line (the simulator's default start, archive-v1's examples)."""

NIGHTLY_HOUR_UTC = 1
"""Hour (UTC) of the nightly re-inspection of yesterday's partition."""

daily_partitions = dg.DailyPartitionsDefinition(start_date=FIRST_DAY, timezone="UTC")
"""One partition per UTC capture day, from :data:`FIRST_DAY` to yesterday."""


def partition_inspected_at(day: str) -> datetime:
    """The ``inspected_at`` written into every record of a day's partition.

    The nightly run's scheduled time for that day (the next day at 01:00 UTC), whichever
    run materialises the partition (schedule, sensor, backfill, by hand): re-materialising
    a partition with the same inspection version gives identical records (records-v1).

    Parameters
    ----------
    day : str
        Partition key, ``YYYY-MM-DD``.
    """
    try:
        d = date.fromisoformat(day)
    except (TypeError, ValueError):
        raise ValueError(f"partition key must be a day 'YYYY-MM-DD', got {day!r}") from None
    return datetime.combine(d + timedelta(days=1), time(NIGHTLY_HOUR_UTC), tzinfo=UTC)
