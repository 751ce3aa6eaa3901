"""Jobs: the main job (every asset of a day's partition), and its two halves.

All run in one process (:data:`dagster.in_process_executor`): the inspection asset spreads
a partition over all cores itself, and one process per step would only add start-up time.

- ``linesight_main``: every asset and check; run for a day's partition it inspects that
  day and refreshes the all-days assets (SPC, scores, traceability, dashboards). The
  nightly schedule and the new-capture sensor run it.
- ``linesight_daily``: the daily assets only: what a backfill of a date range needs
  (e.g. with a new inspection version) before one run of ``linesight_all_days``.
- ``linesight_all_days``: the unpartitioned assets only.
"""

from __future__ import annotations

import dagster as dg

from pipelines.assets import ALL_DAYS_ASSETS, DAILY_ASSETS

__all__ = ["all_days_job", "daily_job", "main_job"]

main_job = dg.define_asset_job(
    "linesight_main",
    selection=dg.AssetSelection.all(),
    description="Inspect a day's captures and refresh every downstream table, chart and dashboard.",
    executor_def=dg.in_process_executor,
)

daily_job = dg.define_asset_job(
    "linesight_daily",
    selection=dg.AssetSelection.assets(*DAILY_ASSETS),
    description="The daily assets of one partition (backfills): manifest to retraining selection.",
    executor_def=dg.in_process_executor,
)

all_days_job = dg.define_asset_job(
    "linesight_all_days",
    selection=dg.AssetSelection.assets(*ALL_DAYS_ASSETS),
    description="SPC charts, precision / recall, traceability and dashboards over all days.",
    executor_def=dg.in_process_executor,
)
