"""Schema validation: wrong columns, types and values give clear, specific errors."""

from __future__ import annotations

import math

import pandas as pd
import pyarrow as pa
import pytest

from warehouse import GROUPS, TABLES, SchemaError
from warehouse.schema import describe_tables, duckdb_type, to_table, validate_table


def _write(wh, make, v1, records=None, decisions=None, errors=(), station="paint-01"):
    records = [make.paint("BMP-1-1", (1.0, 2.0))] if records is None else records
    decisions = [make.decision("BMP-1-1", "NOK", 1)] if decisions is None else decisions
    return wh.write_inspection_slice(
        "2026-12-01", station, v1, make.run(), records, decisions, errors
    )


def test_every_table_is_in_exactly_one_group():
    grouped = [t for g in GROUPS.values() for t in g.tables]
    assert sorted(grouped) == sorted(TABLES)
    assert len(grouped) == len(set(grouped))


def test_unknown_and_missing_columns_are_named():
    with pytest.raises(SchemaError, match=r"errors: unknown column\(s\) \['message'\]"):
        to_table("errors", [{"capture_id": "a", "path": "p", "message": "x"}])
    with pytest.raises(SchemaError, match=r"missing required column\(s\) \['path'\]"):
        to_table("errors", pd.DataFrame({"capture_id": ["a"], "error": ["x"], "run_id": ["r"]}))


def test_wrong_type_names_table_column_and_type():
    frame = pd.DataFrame({"capture_id": ["a"], "segment": ["three"], "outcome": ["TP"]})
    with pytest.raises(
        SchemaError, match=r"eval_paint_matches.segment: values cannot be stored as int64"
    ):
        to_table("eval_paint_matches", frame)


def test_naive_timestamps_are_refused():
    row = {
        "run_id": "r",
        "model_version": "m",
        "config_hash": "c",
        "code_version": "x",
        "started_at": "2026-12-02T00:00:00",
        "status": "succeeded",
        "n_decisions": 0,
        "n_records": 0,
        "n_errors": 0,
    }
    with pytest.raises(SchemaError, match=r"runs.started_at: .*no time zone"):
        to_table("runs", [row])


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda r: r.update({"class": "dent"}), r"records.class: value\(s\) \['dent'\] not in"),
        (
            lambda r: r.update({"part_uv_mm": [1.0, 2.0, 3.0]}),
            r"records.part_uv_mm: each entry needs exactly 2",
        ),
        (
            lambda r: r.update({"confidence": math.nan}),
            r"records.confidence: .*null value|records.confidence: values must be finite",
        ),
        (
            lambda r: r.update({"confidence": math.inf}),
            r"records.confidence: values must be finite",
        ),
        (lambda r: r.update({"area_mm2": -1.0}), r"records.area_mm2: values must not be negative"),
        (
            lambda r: r["observations"][0].update({"bbox_px": [1, 2, 3]}),
            r"observations\[\].bbox_px: each entry needs exactly 4",
        ),
        (lambda r: r.update({"station_id": "paint-02"}), r"records.station_id: must be 'paint-01'"),
        (
            lambda r: r.update({"model_version": "other"}),
            r"records.model_version: must be 'model-a'",
        ),
        (
            lambda r: r.update({"capture_id": "BMP-9-9"}),
            r"records.capture_id: \['BMP-9-9'\] have no decision",
        ),
    ],
)
def test_bad_record_values_are_specific(wh, make, v1, change, message):
    rec = make.paint("BMP-1-1", (1.0, 2.0))
    change(rec)
    with pytest.raises(SchemaError, match=message):
        _write(wh, make, v1, records=[rec])
    assert wh.slices().empty  # nothing was written


def test_weld_rules(wh, make, v1):
    rec = make.weld("MOD-1-1", ((0.0, 0.0, 0.0), (1.0, 0.0, 0.0)))
    dec = [make.decision("MOD-1-1", "NOK", 1, station="weld-01")]
    short = {**rec, "uncertainty": {"sigma_mm": [0.1], "bound95_mm": 1.0}}
    with pytest.raises(
        SchemaError, match="records.sigma_mm: needs one entry per entry of polyline_mm"
    ):
        _write(wh, make, v1, records=[short], decisions=dec, station="weld-01")
    bad_src = {**rec, "point_source": ["triangulated", "guessed"]}
    with pytest.raises(SchemaError, match=r"point_source\[\]: value\(s\) \['guessed'\]"):
        _write(wh, make, v1, records=[bad_src], decisions=dec, station="weld-01")
    flat = {**rec, "polyline_mm": [[0.0, 0.0], [1.0, 0.0]]}
    with pytest.raises(SchemaError, match=r"polyline_mm\[\]: each vertex needs exactly 3"):
        _write(wh, make, v1, records=[flat], decisions=dec, station="weld-01")


def test_kind_columns_must_match_the_kind():
    rows = [
        {
            "record_id": "d-1",
            "capture_id": "c",
            "part_id": "p",
            "station_id": "s",
            "kind": "deflectometry",
            "class": "surface_defect",
            "confidence": 0.5,
            "model_version": "m",
            "inspected_at": "2026-12-02T00:00:00Z",
            "run_id": "r",
            "location_mm": [0.0, 0.0, 0.0],
            "part_uv_mm": [0.0, 0.0],
            "area_mm2": 1.0,
            "observations": [],
            "length_mm": 3.0,
        }
    ]
    with pytest.raises(SchemaError, match="records.length_mm: belongs to another kind"):
        validate_table("records", to_table("records", rows))
    rows[0].pop("length_mm")
    rows[0]["observations"] = None
    with pytest.raises(
        SchemaError, match="records.observations: required for kind 'deflectometry'"
    ):
        validate_table("records", to_table("records", rows))


def test_duplicates_and_cross_table_rules(wh, make, v1):
    rec = make.paint("BMP-1-1", (1.0, 2.0))
    with pytest.raises(SchemaError, match=r"records: 1 duplicate key\(s\) \['record_id'\]"):
        _write(wh, make, v1, records=[rec, rec])
    err = [{"capture_id": "BMP-1-1", "path": "captures/x", "error": "bad png"}]
    with pytest.raises(SchemaError, match="also has a decision"):
        _write(wh, make, v1, errors=err)
    with pytest.raises(SchemaError, match=r"decisions.decision: value\(s\) \['MAYBE'\]"):
        _write(
            wh, make, v1, decisions=[{**make.decision("BMP-1-1", "NOK", 1), "decision": "MAYBE"}]
        )


def test_bad_slice_keys_are_refused(wh, make, v1):
    with pytest.raises(ValueError, match="station id 'paint/01' cannot name a partition folder"):
        _write(wh, make, v1, station="paint/01")
    with pytest.raises(ValueError, match="day must be a date or 'YYYY-MM-DD'"):
        wh.write_captures("2026-13-01", "paint-01", [])
    with pytest.raises(ValueError, match="12-hex short hash"):
        wh.write_spc("paint-01", "not-a-hash", "p", [])
    with pytest.raises(ValueError, match="chart name 'P CHART'"):
        wh.write_spc("paint-01", v1, "P CHART", [])


def test_evaluation_needs_its_inspection_slice_and_known_captures(wh, make, v1):
    cap = {
        "capture_id": "BMP-1-1",
        "part_id": "BMP-1",
        "kind": "deflectometry",
        "colour": "red",
        "segments": [3],
        "n_truth": 1,
        "truth_nok": True,
        "decision": "NOK",
        "traced": True,
    }
    with pytest.raises(SchemaError, match="has no inspection slice"):
        wh.write_evaluation("2026-12-01", "paint-01", v1, captures=[cap])
    _write(wh, make, v1)
    match = {"capture_id": "BMP-7-1", "segment": 3, "outcome": "FN", "defect_id": "d1"}
    with pytest.raises(
        SchemaError, match=r"eval_paint_matches.capture_id: \['BMP-7-1'\] are not in eval_captures"
    ):
        wh.write_evaluation("2026-12-01", "paint-01", v1, captures=[cap], paint_matches=[match])


def test_captures_must_lie_on_their_day(wh):
    row = {
        "capture_id": "BMP-1-1",
        "station_id": "paint-01",
        "captured_at": "2026-12-02T00:00:01Z",
        "folder": "captures/2026-12-01/paint-01/BMP-1-1",
        "files": [],
        "complete": True,
        "valid": True,
    }
    with pytest.raises(SchemaError, match=r"captured_at of row\(s\) \[0\] is not on 2026-12-01"):
        wh.write_captures("2026-12-01", "paint-01", [row])


def test_duckdb_types_and_docs_cover_every_column():
    assert duckdb_type(TABLES["records"].schema.field("observations").type) == (
        'STRUCT("segment" BIGINT, "centroid_px" DOUBLE[], "bbox_px" BIGINT[], "area_px" BIGINT)[]'
    )
    assert duckdb_type(pa.list_(pa.list_(pa.float64()))) == "DOUBLE[][]"
    text = describe_tables()
    for name, spec in TABLES.items():
        assert f"#### `{name}`" in text
        for f in spec.schema:
            assert f.metadata and f.metadata[b"doc"], f"{name}.{f.name} has no description"
