"""Asset checks: they pass on a whole day and fail, naming the problem, when it is not."""

import math

import dagster as dg
import pandas as pd
import pytest

from inspection.io.archive import Archive
from inspection.records import PaintObservation, PaintRecord, assign_record_ids
from linesight.inspectors import InspectionContext
from linesight.runner import inspect_refs
from pipelines.checks import no_capture_lost, records_valid, scores_above_floors
from pipelines.io_managers import store_in_warehouse
from pipelines.partitions import partition_inspected_at
from pipelines.resources import QualityFloors, WarehouseResource
from pipelines.stages import build_manifest, day_records
from pipelines.values import DayRecords, PrecisionRecall
from warehouse import InspectionVersion, Run, Warehouse

DAY = "2026-12-01"
RUN = Run("run-1", "2026-12-02T01:00:00Z", "2026-12-02T01:05:00Z")


@pytest.fixture
def day(paint_archive, tmp_path):
    """The paint fixture archive's first day inspected with the real inspector and stored."""
    arch = Archive(paint_archive.root)
    manifest = build_manifest(arch, DAY)
    ctx = InspectionContext(inspected_at=partition_inspected_at(DAY))
    outcomes = list(inspect_refs(arch, list(arch.capture_refs(days=[DAY])), ctx, jobs=1))
    records = day_records(
        DAY,
        RUN,
        outcomes,
        {"paint-01": "deflectometry"},
        lambda kind, mv: InspectionVersion(mv or "none", "cfg", "0.1.0"),
    )
    wh = WarehouseResource(root=str(tmp_path / "wh"))
    store_in_warehouse(wh.open(), records)
    return manifest, records, wh


def _check(check, **inputs):
    return check(dg.build_asset_check_context(), **inputs)


def test_no_capture_lost_passes_on_a_whole_day(day):
    manifest, records, wh = day
    result = _check(
        no_capture_lost, records_and_decisions=records, capture_manifest=manifest, warehouse=wh
    )
    assert result.passed and result.metadata["decided"].value == 2


def test_no_capture_lost_fails_when_a_capture_is_missing_from_the_warehouse(day):
    manifest, records, wh = day
    s = records.slices["paint-01"]
    lost = s.decisions[-1]["capture_id"]
    keep = tuple(d for d in s.decisions if d["capture_id"] != lost)
    shrunk = type(s)(
        s.station_id,
        s.kind,
        s.version,
        tuple(r for r in s.records if r["capture_id"] != lost),
        keep,
        s.errors,
    )
    store_in_warehouse(wh.open(), DayRecords(DAY, RUN, {"paint-01": shrunk}))
    result = _check(
        no_capture_lost, records_and_decisions=records, capture_manifest=manifest, warehouse=wh
    )
    assert not result.passed
    assert result.metadata["lost"].value == [f"captures/{DAY}/paint-01/{lost}"]
    assert "1 capture folder(s) neither decided nor reported" in result.description


def test_records_valid_passes_and_fails_when_the_stored_records_differ(day):
    manifest, records, wh = day
    assert _check(records_valid, records_and_decisions=records, warehouse=wh).passed
    s = records.slices["paint-01"]
    d = s.decisions[0]
    extra = PaintRecord(
        "",
        d["capture_id"],
        d["part_id"],
        "paint-01",
        "surface_defect",
        0.9,
        d["model_version"],
        "2026-12-02T01:00:00Z",
        (1.0, 2.0),
        0.5,
        (PaintObservation(1, (3.0, 4.0), (2, 3, 4, 5), 9),),
    )
    stored = [*s.records, assign_record_ids([extra])[0].to_json()]
    Warehouse(wh.root).write_inspection_slice(
        DAY, "paint-01", s.version, RUN, stored, list(s.decisions)
    )
    result = _check(records_valid, records_and_decisions=records, warehouse=wh)
    assert not result.passed
    assert result.metadata["problems"].value == [
        "station paint-01: records read back from the warehouse differ"
    ]


def test_records_valid_fails_on_a_records_v1_violation(day):
    manifest, records, wh = day
    s = records.slices["paint-01"]
    bad = DayRecords(
        DAY,
        RUN,
        {
            "paint-01": type(s)(
                s.station_id,
                s.kind,
                s.version,
                s.records,
                tuple({**d, "n_defects": d["n_defects"] + 1} for d in s.decisions),
                s.errors,
            )
        },
    )
    result = _check(records_valid, records_and_decisions=bad, warehouse=wh)
    assert not result.passed and "n_defects" in result.description


def _pr(recall, precision):
    pooled = pd.DataFrame(
        {
            "station": ["paint-01"],
            "tp": [1],
            "fp": [1],
            "fn": [1],
            "recall": [recall],
            "precision": [precision],
        }
    )
    return PrecisionRecall({}, {}, pd.DataFrame(), pooled)


@pytest.mark.parametrize(
    "recall, precision, passed, text",
    [
        (0.9, 0.8, True, None),
        (0.4, 0.8, False, "paint-01: recall 0.40 < 0.5"),
        (0.9, 0.3, False, "paint-01: precision 0.30 < 0.5"),
        (math.nan, math.nan, True, None),  # no labels: NA is not below a floor
    ],
)
def test_scores_above_floors(recall, precision, passed, text):
    result = scores_above_floors(
        precision_recall=_pr(recall, precision),
        quality_floors=QualityFloors(min_recall=0.5, min_precision=0.5),
    )
    assert result.passed is passed
    if text:
        assert text in result.description


def test_scores_above_floors_without_a_labelled_station():
    empty = PrecisionRecall(
        {},
        {},
        pd.DataFrame(),
        pd.DataFrame(columns=["station", "tp", "fp", "fn", "recall", "precision"]),
    )
    result = scores_above_floors(precision_recall=empty, quality_floors=QualityFloors())
    assert result.passed and result.description == "no labelled paint station yet"
