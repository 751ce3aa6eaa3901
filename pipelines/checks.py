"""Asset checks: no capture lost, records valid, precision / recall above their floors.

The two daily checks are partitioned like their asset (a check must look at the partition
just materialised, not at all of them). Partitioned checks are a Dagster preview feature
(1.13); its warning is silenced here, where the choice is made, and nowhere else.
"""

import math
import warnings

import dagster as dg

from linesight.inspectors import format_timestamp
from pipelines import stages
from pipelines.assets import precision_recall, records_and_decisions
from pipelines.partitions import daily_partitions, partition_inspected_at
from pipelines.resources import QualityFloors, WarehouseResource
from pipelines.values import DayManifest, DayRecords, PrecisionRecall

__all__ = ["ASSET_CHECKS", "no_capture_lost", "records_valid", "scores_above_floors"]

with warnings.catch_warnings():
    warnings.filterwarnings("ignore", category=dg.PreviewWarning)

    @dg.asset_check(
        asset=records_and_decisions,
        additional_ins={"capture_manifest": dg.AssetIn("capture_manifest")},
        partitions_def=daily_partitions,
        blocking=True,
    )
    def no_capture_lost(
        context: dg.AssetCheckExecutionContext,
        records_and_decisions: DayRecords,
        capture_manifest: DayManifest,
        warehouse: WarehouseResource,
    ) -> dg.AssetCheckResult:
        """Every capture folder of the day is stored as decided or as an error (none lost)."""
        wh, day = warehouse.open(), records_and_decisions.day
        decided, errors = [], []
        for st, s in records_and_decisions.slices.items():
            keys = {"day": day, "station": st, "version": s.version}
            decided += [d["capture_id"] for d in wh.read_decisions(**keys)]
            errors += [e["capture_id"] for e in wh.read_errors(**keys)]
        lost = stages.lost_captures(capture_manifest, decided, errors)
        return dg.AssetCheckResult(
            passed=not lost,
            metadata={
                "captures": len(capture_manifest.captures),
                "decided": len(decided),
                "errors": len(errors),
                "lost": dg.MetadataValue.json(lost[:50]),
            },
            description=f"{len(lost)} capture folder(s) neither decided nor reported"
            if lost
            else None,
        )

    @dg.asset_check(asset=records_and_decisions, partitions_def=daily_partitions, blocking=True)
    def records_valid(
        context: dg.AssetCheckExecutionContext,
        records_and_decisions: DayRecords,
        warehouse: WarehouseResource,
    ) -> dg.AssetCheckResult:
        """Records and decisions validate against records-v1 and read back from the warehouse unchanged."""
        wh, day = warehouse.open(), records_and_decisions.day
        inspected_at = format_timestamp(partition_inspected_at(day))
        problems: list[str] = []
        for st, s in records_and_decisions.slices.items():
            problems += stages.records_v1_problems(s, inspected_at)
            stored = wh.read_records(day=day, station=st, version=s.version)
            if sorted(stored, key=lambda r: r["record_id"]) != sorted(
                s.records, key=lambda r: r["record_id"]
            ):
                problems.append(f"station {st}: records read back from the warehouse differ")
        return dg.AssetCheckResult(
            passed=not problems,
            metadata={"problems": dg.MetadataValue.json(problems[:50])},
            description="; ".join(problems[:3]) or None,
        )


@dg.asset_check(asset=precision_recall)
def scores_above_floors(
    precision_recall: PrecisionRecall, quality_floors: QualityFloors
) -> dg.AssetCheckResult:
    """Pooled paint recall and precision per station are at least the configured floors (where labels exist)."""
    below = []
    scored = {}
    for row in precision_recall.pooled.itertuples(index=False):
        scored[row.station] = {"recall": _na(row.recall), "precision": _na(row.precision)}
        if not math.isnan(row.recall) and row.recall < quality_floors.min_recall:
            below.append(f"{row.station}: recall {row.recall:.2f} < {quality_floors.min_recall:g}")
        if not math.isnan(row.precision) and row.precision < quality_floors.min_precision:
            below.append(
                f"{row.station}: precision {row.precision:.2f} < {quality_floors.min_precision:g}"
            )
    return dg.AssetCheckResult(
        passed=not below,
        metadata={
            "scores": dg.MetadataValue.json(scored),
            "below": dg.MetadataValue.json(below),
            "min_recall": quality_floors.min_recall,
            "min_precision": quality_floors.min_precision,
        },
        description="; ".join(below) or ("no labelled paint station yet" if not scored else None),
    )


def _na(v: float) -> float | None:
    return None if math.isnan(v) else float(v)


ASSET_CHECKS = [no_capture_lost, records_valid, scores_above_floors]
