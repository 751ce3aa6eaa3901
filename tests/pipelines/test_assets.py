"""Assets called as plain functions on tiny inputs (no Dagster run)."""

from pathlib import Path

import dagster as dg
import pandas as pd
import pytest

from inspection.records import Decision, PaintObservation, PaintRecord, assign_record_ids
from linesight.inspectors import CaptureOutcome
from pipelines import stages
from pipelines.assets import (
    capture_manifest,
    evaluation,
    ground_truth,
    records_and_decisions,
    spc_charts,
    traceability,
)
from pipelines.io_managers import store_in_warehouse, write_selection_manifest
from pipelines.resources import ArchiveResource, WarehouseResource
from pipelines.values import DayInspection, DaySelection, StationSlice
from warehouse import InspectionVersion, Run, Warehouse

DAY = "2026-12-01"
INSPECTED_AT = "2026-12-02T01:00:00Z"
RUN = Run("run-1", "2026-12-02T01:00:00Z", "2026-12-02T01:05:00Z")


def _ctx(day: str = DAY):
    return dg.build_asset_context(partition_key=day)


def _record(
    capture_id, part_id, *, station="paint-01", model="m1", segment=1, xy=(16.0, 12.0), area=0.5
):
    rec = PaintRecord(
        record_id="",
        capture_id=capture_id,
        part_id=part_id,
        station_id=station,
        class_="surface_defect",
        confidence=0.9,
        model_version=model,
        inspected_at=INSPECTED_AT,
        part_uv_mm=(xy[0] / 10, xy[1] / 10),
        area_mm2=area,
        observations=(PaintObservation(segment, xy, (14, 10, 18, 14), 12),),
    )
    return assign_record_ids([rec])[0].to_json()


def _decided(capture_id, part_id, records, *, station="paint-01", model="m1", day=DAY):
    nok = "NOK" if records else "OK"
    decision = Decision(capture_id, part_id, station, nok, len(records), (), model, 0.1).to_json()
    return CaptureOutcome(
        capture_id=capture_id,
        path=f"captures/{day}/{station}/{capture_id}",
        day=day,
        station_id=station,
        kind="deflectometry",
        records=records,
        decision=decision,
    )


def _failed(capture_id, station="paint-01", day=DAY, kind="deflectometry"):
    return CaptureOutcome(
        capture_id=capture_id,
        path=f"captures/{day}/{station}/{capture_id}",
        day=day,
        station_id=station,
        kind=kind,
        error="capture.json: is missing",
    )


def _inspection(outcomes, stations):
    return DayInspection(
        day=DAY,
        inspected_at=INSPECTED_AT,
        run=RUN,
        outcomes=tuple(outcomes),
        stations=stations,
        model_versions={"deflectometry": "m1", "dual_view_weld": "w-expected"},
        config_hash="cfg1",
        workers=1,
    )


# --------------------------------------------------------------------------- manifest, labels


def test_capture_manifest_lists_every_folder_with_its_validity(paint_archive):
    pending = paint_archive.paint_capture(day=DAY, time="10:00:00", complete=False)
    broken = paint_archive.paint_capture(day=DAY, time="11:00:00")
    (broken / "seg01" / "p3.png").unlink()
    archive = ArchiveResource(root=str(paint_archive.root))
    m = capture_manifest(_ctx(), archive=archive)
    rows = m.captures.set_index("folder")
    assert len(rows) == 4 and m.stations() == ["paint-01"]
    assert rows["complete"].sum() == 3 and rows["valid"].sum() == 2
    pending_row = rows.loc[pending.relative_to(paint_archive.root).as_posix()]
    assert not pending_row["complete"] and "capture.json" in pending_row["error"]
    broken_row = rows.loc[broken.relative_to(paint_archive.root).as_posix()]
    assert broken_row["complete"] and not broken_row["valid"] and "p3.png" in broken_row["error"]
    assert broken_row["part_id"]  # capture.json was readable: the part is known
    files = rows.iloc[0]["files"]
    assert {
        "path": "capture.json",
        "size_bytes": (paint_archive.captures[0] / "capture.json").stat().st_size,
    } in files
    assert len(capture_manifest(_ctx("2026-12-05"), archive=archive).captures) == 0


def test_ground_truth_keeps_labels_and_reports_invalid_ones(paint_archive):
    second = paint_archive.captures[1]
    label = paint_archive.paint_labels(second)
    label.write_text("{not json")
    got = ground_truth(_ctx(), archive=ArchiveResource(root=str(paint_archive.root)))
    station = got.stations["paint-01"]
    assert [lab.capture_id for lab in station.labels] == [paint_archive.captures[0].name]
    assert len(station.problems) == 1 and "labels.json" in station.problems[0]["error"]
    assert got.labelled_ids() == {paint_archive.captures[0].name}


# --------------------------------------------------------------------------- records


def test_records_and_decisions_make_one_slice_per_station_with_its_version():
    a = _record("A", "PA")
    outcomes = [
        _decided("A", "PA", [a]),
        _decided("B", "PB", []),
        _failed("C"),
        _failed("W1", station="weld-01", kind="dual_view_weld"),
    ]
    stations = {"paint-01": "deflectometry", "weld-01": "dual_view_weld"}
    got = records_and_decisions(_ctx(), inspection_results=_inspection(outcomes, stations))
    paint, weld = got.slices["paint-01"], got.slices["weld-01"]
    assert paint.records == (a,) and [d["capture_id"] for d in paint.decisions] == ["A", "B"]
    assert [e["capture_id"] for e in paint.errors] == ["C"]
    assert paint.version == InspectionVersion("m1", "cfg1", "0.1.0")
    # every weld capture failed: the version is named by the expected model version
    assert weld.version.model_version == "w-expected" and weld.decisions == ()
    assert got.run == RUN


def test_a_repeated_capture_id_becomes_an_error():
    outcomes = [_decided("A", "PA", []), _decided("A", "PA", [])]
    outcomes[1].path = "captures/2026-12-01/paint-01/A-copy"
    got = records_and_decisions(
        _ctx(), inspection_results=_inspection(outcomes, {"paint-01": "deflectometry"})
    )
    s = got.slices["paint-01"]
    assert len(s.decisions) == 1
    assert "is not unique" in s.errors[0]["error"] and s.errors[0]["path"].endswith("A-copy")


def test_mixed_model_versions_in_one_station_are_refused():
    outcomes = [_decided("A", "PA", [], model="m1"), _decided("B", "PB", [], model="m2")]
    with pytest.raises(ValueError, match=r"station paint-01 on 2026-12-01: .*\['m1', 'm2'\]"):
        records_and_decisions(
            _ctx(), inspection_results=_inspection(outcomes, {"paint-01": "deflectometry"})
        )


def test_records_v1_problems_name_each_violation():
    good = _record("A", "PA")
    s = StationSlice(
        "paint-01",
        "deflectometry",
        InspectionVersion("m1", "c", "0.1.0"),
        (good,),
        (_decided("A", "PA", [good]).decision,),
        (),
    )
    assert stages.records_v1_problems(s, INSPECTED_AT) == []
    bad = {**good, "confidence": 1.5, "inspected_at": "2026-12-01T08:00:00Z", "part_id": "PX"}
    s2 = StationSlice(
        "paint-01", "deflectometry", s.version, (bad,), (_decided("A", "PA", []).decision,), ()
    )
    problems = "\n".join(stages.records_v1_problems(s2, INSPECTED_AT))
    assert "confidence 1.5 is not in [0, 1]" in problems
    assert "is not the partition's '2026-12-02T01:00:00Z'" in problems
    assert "part_id 'PX' differs from its decision's 'PA'" in problems
    assert "n_defects 0 but 1 record(s)" in problems
    s3 = StationSlice(
        "paint-01", "deflectometry", s.version, ({**good, "extra": 1},), s.decisions, ()
    )
    assert "unknown field(s) ['extra']" in "\n".join(stages.records_v1_problems(s3, INSPECTED_AT))


def test_lost_captures_known_answer(paint_archive):
    pending = paint_archive.paint_capture(day=DAY, time="10:00:00", complete=False)
    manifest = stages.build_manifest(ArchiveResource(root=str(paint_archive.root)).open(), DAY)
    first, second = (p.name for p in paint_archive.captures[:2])
    rel = lambda p: p.relative_to(paint_archive.root).as_posix()  # noqa: E731
    assert stages.lost_captures(manifest, [first, second], [pending.name]) == []
    assert stages.lost_captures(manifest, [first], [pending.name]) == [
        rel(paint_archive.captures[1])
    ]
    assert stages.lost_captures(manifest, [first, second], []) == [rel(pending)]


# --------------------------------------------------------------------------- evaluation


def test_evaluation_scores_a_matching_record_as_traced(paint_archive):
    archive = ArchiveResource(root=str(paint_archive.root))
    first, second = paint_archive.captures[0].name, paint_archive.captures[1].name
    part = (
        capture_manifest(_ctx(), archive=archive)
        .captures.set_index("capture_id")
        .loc[first, "part_id"]
    )
    rec = _record(first, part)  # at the label's centroid, segment 1
    rd = records_and_decisions(
        _ctx(),
        inspection_results=_inspection(
            [_decided(first, part, [rec]), _decided(second, "P2", [])],
            {"paint-01": "deflectometry"},
        ),
    )
    got = evaluation(
        _ctx(),
        capture_manifest=capture_manifest(_ctx(), archive=archive),
        ground_truth=ground_truth(_ctx(), archive=archive),
        records_and_decisions=rd,
        archive=archive,
    )
    e = got.stations["paint-01"]
    row = e.captures.set_index("capture_id").loc[first]
    assert row["truth_nok"] and row["decision"] == "NOK" and row["traced"]
    assert row["colour"] == "black" and list(row["segments"]) == [1, 2]
    assert e.paint_matches["outcome"].tolist() == ["TP"]
    assert e.summary["traceability"]["coverage"] == 1.0
    assert len(e.captures) == 1  # only labelled captures are evaluated


# --------------------------------------------------------------------------- all days


def _warehouse_with_days(root: Path, noks: list[tuple[int, int]]) -> WarehouseResource:
    """One paint slice per day, day k with n captures of which nok are NOK."""
    wh = Warehouse(root)
    for k, (n, nok) in enumerate(noks):
        day = f"2026-12-0{k + 1}"
        outcomes = [
            _decided(
                f"C{k}-{i}",
                f"P{k}-{i}",
                [_record(f"C{k}-{i}", f"P{k}-{i}")] if i < nok else [],
                day=day,
            )
            for i in range(n)
        ]
        inspection = DayInspection(
            day,
            INSPECTED_AT,
            Run(f"r{k}", "2026-12-09T01:00:00Z", "2026-12-09T01:01:00Z"),
            tuple(outcomes),
            {"paint-01": "deflectometry"},
            {"deflectometry": "m1"},
            "cfg1",
            1,
        )
        store_in_warehouse(wh, records_and_decisions(_ctx(day), inspection_results=inspection))
    return WarehouseResource(root=str(root))


def test_spc_charts_known_centre_lines(tmp_path):
    wh = _warehouse_with_days(tmp_path / "wh", [(4, 1), (5, 2), (3, 0)])
    got = spc_charts(warehouse=wh)
    charts = {c.chart: c for c in got.charts}
    assert set(charts) == {"p", "u"} and got.skipped == {}
    assert charts["p"].result["parameters"]["center"] == pytest.approx(3 / 12)
    assert charts["u"].result["parameters"]["center"] == pytest.approx(3 / 12)  # one record per NOK
    assert charts["p"].days == ("2026-12-01", "2026-12-02", "2026-12-03")
    points = charts["p"].points
    assert points["statistic"].tolist() == pytest.approx([0.25, 0.4, 0.0])
    assert points["point"].tolist() == [1, 2, 3] and (points["series"] == "all").all()


def test_spc_charts_skip_a_station_with_one_day(tmp_path):
    got = spc_charts(warehouse=_warehouse_with_days(tmp_path / "wh", [(4, 1)]))
    assert got.charts == ()
    assert "at least 2 points" in got.skipped["paint-01/p"]


def test_traceability_frame_has_the_dashboard_columns(tmp_path):
    frame = traceability(warehouse=_warehouse_with_days(tmp_path / "wh", [(4, 1), (2, 2)]))
    assert list(frame.columns[:5]) == [
        "day",
        "station_id",
        "traceability_coverage",
        "reinspection_rate",
        "lineage_complete_share",
    ]
    assert frame["reinspection_rate"].tolist() == pytest.approx([0.25, 1.0])
    assert frame["traceability_coverage"].isna().all()  # nothing labelled: NA


def test_selection_is_stored_as_slices_and_as_manifest_files(tmp_path):
    wh = Warehouse(tmp_path / "wh")
    manifest = pd.DataFrame(
        {
            "rank": [1],
            "capture_id": ["A"],
            "part_id": ["PA"],
            "station_id": ["paint-01"],
            "kind": ["deflectometry"],
            "day": [DAY],
            "folder": ["captures/x/A"],
            "images": [["captures/x/A/seg01/p1.png", "captures/x/A/seg01/p2.png"]],
            "score": [1.5],
            "reason_codes": [["low_confidence", "near_threshold"]],
            "reasons": [["low", "near"]],
            "archive_root": ["/archive"],
        }
    )
    v = InspectionVersion("m1", "c", "0.1.0")
    selection = DaySelection(DAY, 5, manifest, {"paint-01": v})
    assert store_in_warehouse(wh, selection) == {"selected": 1, "budget": 5}
    stored = wh.read("retraining_selection", day=DAY, version=v)
    assert stored[["capture_id", "reason", "score", "rank"]].values.tolist() == [
        ["A", "low; near", 1.5, 1]
    ]
    parquet, csv = write_selection_manifest(tmp_path / "sel", selection)
    assert pd.read_parquet(parquet)["images"][0].tolist() == manifest["images"][0]
    assert pd.read_csv(csv)["images"][0] == "captures/x/A/seg01/p1.png|captures/x/A/seg01/p2.png"
