"""The assets of linesight's main job.

Daily assets (one partition per UTC capture day, every station of the day) and what each
is made from::

    capture_manifest       <- the archive
    ground_truth           <- the archive (labels/)
    inspection_results     <- capture_manifest
    records_and_decisions  <- inspection_results
    evaluation             <- capture_manifest, ground_truth, records_and_decisions
    version_changes        <- records_and_decisions (+ the warehouse's other versions)
    retraining_selection   <- capture_manifest, ground_truth, records_and_decisions,
                              version_changes (+ all labels in the warehouse)

All-days assets (unpartitioned; they read the latest version of each day and station from
the warehouse)::

    spc_charts             <- records_and_decisions
    precision_recall       <- evaluation
    traceability           <- evaluation, records_and_decisions, capture_manifest
    dashboards             <- spc_charts, precision_recall, traceability, retraining_selection

Each asset is a thin typed function: the work is in :mod:`pipelines.stages`,
:mod:`pipelines.analytics` and the packages they call; storage is the IO managers'
(:mod:`pipelines.io_managers`).
"""

from datetime import UTC, datetime

import dagster as dg
import pandas as pd

from inspection.selection import SelectionRules, SelectionWeights
from linesight import __version__
from linesight.inspectors import format_timestamp
from linesight.runner import inspect_refs
from pipelines import analytics, stages
from pipelines.partitions import daily_partitions, partition_inspected_at
from pipelines.resources import ArchiveResource, InspectionResource, WarehouseResource
from pipelines.values import (
    DayEvaluation,
    DayInspection,
    DayLabels,
    DayManifest,
    DayRecords,
    DaySelection,
    PrecisionRecall,
    Site,
    SpcCharts,
)
from warehouse import InspectionVersion, Run

__all__ = [
    "ALL_DAYS_ASSETS",
    "DAILY_ASSETS",
    "DashboardConfig",
    "SelectionConfig",
    "capture_manifest",
    "dashboards",
    "evaluation",
    "ground_truth",
    "inspection_results",
    "precision_recall",
    "records_and_decisions",
    "retraining_selection",
    "spc_charts",
    "traceability",
    "version_changes",
]

DAILY = "daily"
ALL_DAYS = "all_days"


def _now() -> datetime:
    """The pipeline is an I/O edge: it may read the clock (run bookkeeping only)."""
    return datetime.now(UTC)


# --------------------------------------------------------------------------- daily


@dg.asset(partitions_def=daily_partitions, group_name=DAILY, kinds={"python"})
def capture_manifest(context: dg.AssetExecutionContext, archive: ArchiveResource) -> DayManifest:
    """Every capture folder of the day, complete or not, with its files and validity."""
    return stages.build_manifest(archive.open(), context.partition_key)


@dg.asset(partitions_def=daily_partitions, group_name=DAILY, kinds={"python"})
def ground_truth(context: dg.AssetExecutionContext, archive: ArchiveResource) -> DayLabels:
    """Ground-truth labels of the day's captures, where people (or the simulator) made them."""
    return stages.day_labels(archive.open(), context.partition_key)


@dg.asset(partitions_def=daily_partitions, group_name=DAILY, kinds={"python"})
def inspection_results(
    context: dg.AssetExecutionContext,
    capture_manifest: DayManifest,
    archive: ArchiveResource,
    inspection: InspectionResource,
) -> DayInspection:
    """Every capture of the manifest inspected with the inspection in use, in parallel on all cores."""
    day, arch, settings = context.partition_key, archive.open(), inspection.settings()
    folders = set(capture_manifest.captures["folder"])
    refs = [r for r in arch.capture_refs(days=[day]) if r.path in folders]
    inspected_at = partition_inspected_at(day)
    started = _now()
    ctx = inspection.context(inspected_at, settings)
    workers = inspection.workers_for(len(refs))
    outcomes = tuple(inspect_refs(arch, refs, ctx, jobs=workers))
    complete = set(capture_manifest.complete()["folder"])
    failed = any(o.error is not None and o.path in complete for o in outcomes)
    stations = stages.station_kinds(arch, capture_manifest.stations())
    return DayInspection(
        day=day,
        inspected_at=format_timestamp(inspected_at),
        run=Run(context.run.run_id, started, _now(), "partial" if failed else "succeeded"),
        outcomes=outcomes,
        stations=stations,
        model_versions={
            k: inspection.expected_model_version(k, settings) for k in set(stations.values())
        },
        config_hash=inspection.config_hash(settings),
        workers=workers,
    )


@dg.asset(partitions_def=daily_partitions, group_name=DAILY, kinds={"python", "duckdb"})
def records_and_decisions(
    context: dg.AssetExecutionContext, inspection_results: DayInspection
) -> DayRecords:
    """records-v1 defect records, decisions and capture errors, one warehouse slice per station."""
    r = inspection_results

    def version_for(kind: str, model_version: str | None) -> InspectionVersion:
        return InspectionVersion(
            model_version or r.model_versions[kind], r.config_hash, __version__
        )

    return stages.day_records(r.day, r.run, r.outcomes, r.stations, version_for)


@dg.asset(partitions_def=daily_partitions, group_name=DAILY, kinds={"python", "duckdb"})
def evaluation(
    context: dg.AssetExecutionContext,
    capture_manifest: DayManifest,
    ground_truth: DayLabels,
    records_and_decisions: DayRecords,
    archive: ArchiveResource,
) -> DayEvaluation:
    """The day's inspection scored against the labels (metrics-v1), where labels exist."""
    truth_mask = stages.truth_mask_reader(archive.open(), context.partition_key)
    stations = {
        st: stages.evaluate_station(
            labels,
            capture_manifest,
            records_and_decisions.slices[st],
            records_and_decisions.masks,
            truth_mask,
        )
        for st, labels in ground_truth.stations.items()
        if labels.labels and st in records_and_decisions.slices
    }
    return DayEvaluation(day=context.partition_key, stations=stations)


@dg.asset(partitions_def=daily_partitions, group_name=DAILY, kinds={"python", "duckdb"})
def version_changes(
    context: dg.AssetExecutionContext,
    records_and_decisions: DayRecords,
    warehouse: WarehouseResource,
) -> pd.DataFrame:
    """What changed on the day from each station's previous inspection version to the current."""
    frame = stages.version_changes(
        warehouse.open(), context.partition_key, records_and_decisions.versions()
    )
    context.add_output_metadata(
        {"changes": len(frame), **frame["change"].value_counts().astype(int).to_dict()}
    )
    return frame


class SelectionConfig(dg.Config):
    """Retraining data selection: the labelling budget and how reasons are weighed."""

    budget: int = 20
    """Most captures of the day to propose for labelling."""
    detection_threshold: float = 0.5
    confidence_band: float = 0.2
    margin_band: float = 0.25
    weight_low_confidence: float = 1.0
    weight_version_disagreement: float = 1.0
    weight_near_threshold: float = 1.0
    weight_under_represented: float = 0.5
    one_per_part: bool = True

    def rules(self) -> SelectionRules:
        return SelectionRules(
            detection_threshold=self.detection_threshold,
            confidence_band=self.confidence_band,
            margin_band=self.margin_band,
            weights=SelectionWeights(
                low_confidence=self.weight_low_confidence,
                version_disagreement=self.weight_version_disagreement,
                near_threshold=self.weight_near_threshold,
                under_represented=self.weight_under_represented,
            ),
            one_per_part=self.one_per_part,
        )


@dg.asset(partitions_def=daily_partitions, group_name=DAILY, kinds={"python", "parquet"})
def retraining_selection(
    context: dg.AssetExecutionContext,
    config: SelectionConfig,
    capture_manifest: DayManifest,
    ground_truth: DayLabels,
    records_and_decisions: DayRecords,
    version_changes: pd.DataFrame,
    archive: ArchiveResource,
    warehouse: WarehouseResource,
    inspection: InspectionResource,
) -> DaySelection:
    """The day's captures most worth labelling next, each with its reasons (Parquet/CSV manifest)."""
    manifest = stages.select_day(
        archive.open(),
        capture_manifest,
        records_and_decisions,
        ground_truth,
        version_changes,
        stages.label_counts(warehouse.open()),
        inspection.settings().acceptance,
        budget=config.budget,
        rules=config.rules(),
    )
    return DaySelection(
        context.partition_key, config.budget, manifest, records_and_decisions.versions()
    )


DAILY_ASSETS = [
    capture_manifest,
    ground_truth,
    inspection_results,
    records_and_decisions,
    evaluation,
    version_changes,
    retraining_selection,
]


# --------------------------------------------------------------------------- all days


@dg.asset(deps=[records_and_decisions], group_name=ALL_DAYS, kinds={"python", "duckdb"})
def spc_charts(warehouse: WarehouseResource) -> SpcCharts:
    """p and u control charts per station over all days (latest version of each day)."""
    return analytics.spc_charts(warehouse.open())


@dg.asset(deps=[evaluation], group_name=ALL_DAYS, kinds={"python", "duckdb"})
def precision_recall(warehouse: WarehouseResource) -> PrecisionRecall:
    """Paint precision / recall / F per segment and per colour, per station, over all days."""
    return analytics.precision_recall(warehouse.open())


@dg.asset(
    deps=[evaluation, records_and_decisions, capture_manifest],
    group_name=ALL_DAYS,
    kinds={"python", "duckdb"},
)
def traceability(warehouse: WarehouseResource) -> pd.DataFrame:
    """Per day and station: traceability coverage, re-inspection rate and record lineage."""
    return analytics.traceability_trend(warehouse.open())


class DashboardConfig(dg.Config):
    """Takt per station kind (s) for the processing-time page."""

    paint_takt_s: float = analytics.DEFAULT_TAKT_S["deflectometry"]
    weld_takt_s: float = analytics.DEFAULT_TAKT_S["dual_view_weld"]


@dg.asset(
    deps=[retraining_selection],
    group_name=ALL_DAYS,
    io_manager_key="site_io_manager",
    kinds={"plotly", "html"},
)
def dashboards(
    config: DashboardConfig,
    spc_charts: SpcCharts,
    precision_recall: PrecisionRecall,
    traceability: pd.DataFrame,
    warehouse: WarehouseResource,
    archive: ArchiveResource,
) -> Site:
    """The plant dashboards (SPC, scores, traceability, takt, defect maps, weld 3-D), as a site."""
    wh = warehouse.open()
    takt = {"deflectometry": config.paint_takt_s, "dual_view_weld": config.weld_takt_s}
    data = analytics.dashboard_data(
        wh, archive.open(), spc_charts, precision_recall, traceability, takt_s=takt
    )
    return analytics.dashboard_site(wh, data, generated_at=_now())


ALL_DAYS_ASSETS = [spc_charts, precision_recall, traceability, dashboards]
