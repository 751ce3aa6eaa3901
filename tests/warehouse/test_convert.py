"""records-v1 / labels.json round trips through the warehouse, and the row helpers."""

from __future__ import annotations

import json
from datetime import UTC, datetime

import numpy as np
import pyarrow as pa
import pytest

from inspection.io.models import PaintCapture, PaintLabels, WeldLabels
from warehouse import capture_row
from warehouse.convert import format_timestamp, record_locations, record_rows
from warehouse.schema import SchemaError, to_table


def _slice(make):
    paint = [
        make.paint("BMP-1-1", (412.0, 88.5), segments=(3, 4)),
        make.paint("BMP-1-1", (10.25, -0.0)),
        make.paint("BMP-2-1", (1.0, 2.0), segments=()),
    ]
    decisions = [
        make.decision("BMP-1-1", "NOK", 2, processing_s=1.84),
        make.decision("BMP-2-1", "NOK", 1),
        make.decision("BMP-3-1", "OK", 0),
    ]
    return paint, decisions


def test_paint_records_round_trip_exactly(wh, make, v1):
    records, decisions = _slice(make)
    errors = [
        {
            "capture_id": "BMP-4-1",
            "path": "captures/2026-12-01/paint-01/BMP-4-1",
            "error": "no capture.json",
        }
    ]
    wh.write_inspection_slice("2026-12-01", "paint-01", v1, make.run(), records, decisions, errors)
    assert wh.read_records() == records
    assert wh.read_decisions() == decisions
    assert wh.read_errors() == errors
    # same keys in the same order: byte-identical JSON lines
    assert [json.dumps(r) for r in wh.read_records()] == [json.dumps(r) for r in records]


def test_weld_records_round_trip_exactly(wh, make, v1):
    records = [
        make.weld("MOD-1-1", ((12.0, 4.0, 110.0), (12.0, 0.1, 106.0))),
        make.weld("MOD-1-1", ((1.0, 2.0, 3.0),) * 3, class_="missing_weld"),
    ]
    decisions = [make.decision("MOD-1-1", "NOK", 2, station="weld-01")]
    wh.write_inspection_slice("2026-12-01", "weld-01", v1, make.run(), records, decisions)
    assert [json.dumps(r) for r in wh.read_records()] == [json.dumps(r) for r in records]


def test_mixed_kinds_in_one_read_keep_their_own_fields(wh, make, v1):
    wh.write_inspection_slice(
        "2026-12-01",
        "paint-01",
        v1,
        make.run(),
        [make.paint("BMP-1-1", (1.0, 1.0))],
        [make.decision("BMP-1-1", "NOK", 1)],
    )
    wh.write_inspection_slice(
        "2026-12-01",
        "weld-01",
        v1,
        make.run(),
        [make.weld("MOD-1-1", ((0.0, 0.0, 0.0), (1.0, 0.0, 0.0)))],
        [make.decision("MOD-1-1", "NOK", 1, station="weld-01")],
    )
    got = {r["kind"]: set(r) for r in wh.read_records()}
    assert "observations" in got["deflectometry"] and "polyline_mm" not in got["deflectometry"]
    assert "uncertainty" in got["dual_view_weld"] and "part_uv_mm" not in got["dual_view_weld"]


def test_timestamps_come_back_in_records_v1_form():
    assert format_timestamp(datetime(2026, 12, 2, 1, 0, tzinfo=UTC)) == "2026-12-02T01:00:00Z"
    assert (
        format_timestamp(datetime(2026, 12, 2, 1, 0, 0, 500000, tzinfo=UTC))
        == "2026-12-02T01:00:00.500000Z"
    )
    t = to_table(
        "runs",
        [
            {
                "run_id": "r",
                "model_version": "m",
                "config_hash": "c",
                "code_version": "x",
                "started_at": "2026-12-02T02:00:00+01:00",
                "status": "succeeded",
                "n_decisions": 0,
                "n_records": 0,
                "n_errors": 0,
            }
        ],
    )
    assert format_timestamp(t.column("started_at")[0].as_py()) == "2026-12-02T01:00:00Z"


def test_locations_are_uv_or_mean_vertex(make):
    rows = record_rows(
        [
            make.paint("BMP-1-1", (412.0, 88.5)),
            make.weld("MOD-1-1", ((0.0, 0.0, 0.0), (2.0, 4.0, 6.0), (4.0, 2.0, 0.0))),
        ]
    )
    fill = {
        "run_id": lambda t: pa.array(["r"] * t.num_rows),
        "location_mm": lambda t: pa.nulls(t.num_rows, pa.list_(pa.float64())),
    }
    table = to_table("records", rows, fill=fill)
    loc = np.array(record_locations(table).to_pylist())
    np.testing.assert_allclose(loc, [[412.0, 88.5, 0.0], [2.0, 2.0, 2.0]])


def test_record_rows_name_the_record_and_the_problem(make):
    rec = make.paint("BMP-1-1", (1.0, 1.0))
    bad = {**rec, "colour": "red"}
    with pytest.raises(
        SchemaError, match=r"records\[0\] \(record_id d-.*unknown field\(s\) \['colour'\]"
    ):
        record_rows([bad])
    missing = {k: v for k, v in rec.items() if k != "confidence"}
    with pytest.raises(SchemaError, match=r"missing field\(s\) \['confidence'\]"):
        record_rows([missing])
    with pytest.raises(SchemaError, match="schema must be 'linesight.defect/1'"):
        record_rows([{**rec, "schema": "linesight.defect/2"}])
    with pytest.raises(SchemaError, match="kind must be"):
        record_rows([{**rec, "kind": "xray"}])
    obs = dict(rec["observations"][0])
    del obs["area_px"]
    with pytest.raises(SchemaError, match=r"observations\[0\]: missing field\(s\) \['area_px'\]"):
        record_rows([{**rec, "observations": [obs]}])


def _paint_labels():
    return PaintLabels.model_validate(
        {
            "schema": "linesight.labels/1",
            "capture_id": "BMP-1-1",
            "defects": [
                {
                    "defect_id": "d1",
                    "type": "fisheye",
                    "part_uv_mm": [412.0, 88.5],
                    "size_mm": 2.4,
                    "seen_in": [
                        {
                            "segment": 3,
                            "centroid_px": [811.2, 402.7],
                            "bbox_px": [801, 392, 822, 414],
                        },
                        {"segment": 4, "centroid_px": [11.2, 402.7], "bbox_px": [1, 392, 22, 414]},
                    ],
                },
                {"defect_id": "d2", "part_uv_mm": [1.0, 2.0], "seen_in": []},
            ],
        }
    )


def test_labels_round_trip_as_the_archive_models_dump_them(wh):
    paint = [
        _paint_labels(),
        PaintLabels.model_validate({"schema": "linesight.labels/1", "capture_id": "BMP-2-1"}),
    ]
    weld = [
        WeldLabels.model_validate(
            {
                "schema": "linesight.labels/1",
                "capture_id": "MOD-1-1",
                "masks": {"top": "top_mask.png", "edge": "edge_mask.png"},
                "defects": [
                    {
                        "defect_id": "d1",
                        "class": "scratch",
                        "polyline_mm": [[12.0, 4.1, 110.0], [12.0, 0.0, 106.2]],
                        "cad_faces": ["busbar_1", "front"],
                    }
                ],
            }
        )
    ]
    wh.write_labels("2026-12-01", "paint-01", "deflectometry", paint)
    wh.write_labels(
        "2026-12-01", "weld-01", "dual_view_weld", [w.model_dump(by_alias=True) for w in weld]
    )
    assert wh.read_labels(station="paint-01") == [p.model_dump(by_alias=True) for p in paint]
    assert wh.read_labels(station="weld-01") == [w.model_dump(by_alias=True) for w in weld]


def test_labels_dicts_are_validated_with_the_archive_models(wh):
    bad = {
        "schema": "linesight.labels/1",
        "capture_id": "BMP-1-1",
        "defects": [{"defect_id": "d1"}],
    }
    with pytest.raises(
        SchemaError, match=r"labels\[0\] \(BMP-1-1\): not a valid deflectometry labels.json"
    ):
        wh.write_labels("2026-12-01", "paint-01", "deflectometry", [bad])
    with pytest.raises(SchemaError, match="expected WeldLabels"):
        wh.write_labels("2026-12-01", "weld-01", "dual_view_weld", [_paint_labels()])


def test_capture_row_from_a_paint_capture_model(wh):
    cap = PaintCapture.model_validate(
        {
            "schema": "linesight.capture/1",
            "kind": "deflectometry",
            "capture_id": "BMP-000123-081502",
            "part_id": "BMP-000123",
            "station_id": "paint-01",
            "captured_at": "2026-12-01T08:15:02Z",
            "part": {"family": "bumper", "model": "SUV-front", "colour": "white"},
            "pattern": {"axis": "x", "phase_shifts_rad": [0.0, 2.0, 4.0]},
            "segments": [
                {
                    "segment": s,
                    "images": ["a.png", "b.png", "c.png"],
                    "pixel_to_part_mm": [[0.1, 0, 0], [0, 0.1, 0]],
                }
                for s in (1, 2)
            ],
        }
    )
    folder = "captures/2026-12-01/paint-01/BMP-000123-081502"
    ok = capture_row(
        folder=folder, files=[("capture.json", 900), ("seg01/p1.png", 1000)], capture=cap
    )
    broken = capture_row(
        folder="captures/2026-12-01/paint-01/BMP-9",
        files=[{"path": "seg01/p1.png", "size_bytes": 10}],
        capture_id="BMP-9",
        station_id="paint-01",
        complete=False,
        error="capture.json is missing",
    )
    assert ok["segments"] == [1, 2] and ok["colour"] == "white" and ok["valid"]
    assert not broken["valid"] and broken["part_id"] is None
    wh.write_captures("2026-12-01", "paint-01", [ok, broken])
    got = wh.read("captures").set_index("capture_id")
    assert got.loc["BMP-000123-081502", "files"][1]["size_bytes"] == 1000
    assert got.loc["BMP-9", "error"] == "capture.json is missing"
    with pytest.raises(SchemaError, match="give capture_id and station_id"):
        capture_row(folder="x", files=[])
