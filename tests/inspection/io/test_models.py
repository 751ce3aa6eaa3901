"""The archive-v1 pydantic models (inspection.io.models): structure checks only."""

from __future__ import annotations

import copy
import math

import pytest
from pydantic import ValidationError

from inspection.io.models import (
    CadInfo,
    Calibration,
    PaintCapture,
    WeldCapture,
    WeldLabels,
    model_schemas,
    safe_relative_path,
)

PAINT = {
    "schema": "linesight.capture/1",
    "kind": "deflectometry",
    "capture_id": "BMP-1",
    "part_id": "BMP",
    "station_id": "paint-01",
    "captured_at": "2026-12-01T08:15:02Z",
    "pattern": {"axis": "x", "phase_shifts_rad": [0.0, 2.0, 4.0]},
    "segments": [
        {
            "segment": 1,
            "images": ["a.png", "b.png", "c.png"],
            "pixel_to_part_mm": [[1, 0, 0], [0, 1, 0]],
        }
    ],
}
CAMERA = {
    "image_size": [32, 24],
    "K": [[40, 0, 16], [0, 40, 12], [0, 0, 1]],
    "dist": [0, 0, 0, 0, 0],
    "R": [[1, 0, 0], [0, 1, 0], [0, 0, 1]],
    "t": [0, 0, 300],
}


def paint(**changes):
    d = copy.deepcopy(PAINT)
    d.update(changes)
    return d


def errors(model, data):
    with pytest.raises(ValidationError) as exc:
        model.model_validate(data)
    return [(e["loc"], e["msg"]) for e in exc.value.errors()]


@pytest.mark.parametrize("path", ["a.png", "seg01/p1.png", "./x/y.png"])
def test_safe_relative_path_accepts_relative_paths(path):
    assert safe_relative_path(path) == path


@pytest.mark.parametrize(
    ("path", "reason"),
    [
        ("", "non-empty"),
        ("../a.png", "leaves its folder"),
        ("seg/../../a.png", "leaves its folder"),
        ("..\\a.png", "leaves its folder"),
        ("/etc/passwd", "is absolute"),
        ("C:\\img.png", "is absolute"),
        ("a\x00.png", "NUL"),
    ],
)
def test_safe_relative_path_rejects_escapes(path, reason):
    with pytest.raises(ValueError, match=reason):
        safe_relative_path(path)


def test_valid_paint_capture_and_unknown_fields_are_ignored():
    cap = PaintCapture.model_validate(paint(extra_field={"x": 1}, firmware="3.1"))
    assert cap.captured_at.utcoffset().total_seconds() == 0
    assert cap.pattern.phase_shifts_rad == [0.0, 2.0, 4.0]


def test_paint_needs_three_shifts_and_one_image_per_shift():
    two = paint(pattern={"axis": "x", "phase_shifts_rad": [0.0, 1.0]})
    two["segments"][0]["images"] = ["a.png", "b.png"]
    assert any("at least 3 phase shifts, got 2" in m for _, m in errors(PaintCapture, two))
    short = paint()
    short["segments"][0]["images"] = ["a.png", "b.png"]
    assert any(
        "has 2 images but the pattern has 3 phase shifts" in m
        for _, m in errors(PaintCapture, short)
    )


@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
def test_numbers_must_be_finite(value):
    d = paint()
    d["segments"][0]["pixel_to_part_mm"][0][1] = value
    locs = errors(PaintCapture, d)
    assert locs[0][0] == ("segments", 0, "pixel_to_part_mm", 0, 1)
    assert "not a finite number" in locs[0][1]


@pytest.mark.parametrize(
    "stamp", [1764576902, 1764576902.5, True, "2026-12-01T08:15:02", "2026-12-01"]
)
def test_timestamps_must_be_iso_text_with_a_time_zone(stamp):
    (loc, msg), *_ = errors(PaintCapture, paint(captured_at=stamp))
    assert loc == ("captured_at",)
    assert "ISO 8601" in msg or "time zone" in msg or "datetime" in msg


def test_offsets_are_converted_to_utc():
    cap = PaintCapture.model_validate(paint(captured_at="2026-12-01T01:30:00+02:00"))
    assert cap.captured_at.isoformat() == "2026-11-30T23:30:00+00:00"


def test_weld_capture_needs_cad_id_and_distinct_cameras():
    weld = {
        "schema": "linesight.capture/1",
        "kind": "dual_view_weld",
        "capture_id": "M-1",
        "part_id": "M",
        "station_id": "weld-01",
        "captured_at": "2026-12-01T10:12:33Z",
        "part": {"family": "battery_module"},
        "calibration_id": "c",
        "views": [{"camera": "top", "image": "top.png"}],
    }
    assert any("cad_id is required" in m for _, m in errors(WeldCapture, weld))
    weld["part"]["cad_id"] = "box"
    weld["views"].append({"camera": "top", "image": "t2.png"})
    assert any("listed twice" in m for _, m in errors(WeldCapture, weld))


@pytest.mark.parametrize(
    ("field", "value", "loc"),
    [
        ("K", [[1, 0, 0], [0, 1, 0]], ("cameras", "top", "K")),
        ("t", [0, 0], ("cameras", "top", "t")),
        ("dist", [0, 0, 0, 0], ("cameras", "top", "dist")),
        ("R", [[1, 0], [0, 1], [0, 0]], ("cameras", "top", "R", 0)),
        ("image_size", [0, 24], ("cameras", "top", "image_size")),
    ],
)
def test_calibration_shapes(field, value, loc):
    cam = dict(CAMERA, **{field: value})
    data = {
        "schema": "linesight.calibration/1",
        "calibration_id": "c",
        "station_id": "w",
        "cameras": {"top": cam},
    }
    assert errors(Calibration, data)[0][0] == loc


def test_cad_face_indices_in_range():
    data = {
        "schema": "linesight.cad/1",
        "cad_id": "b",
        "face_names": ["top", "side"],
        "triangle_face": [0, 1, 2],
    }
    assert any("outside 0..1" in m for _, m in errors(CadInfo, data))


def test_label_mask_paths_stay_inside():
    data = {"schema": "linesight.labels/1", "capture_id": "M-1", "masks": {"top": "../m.png"}}
    assert errors(WeldLabels, data)[0][0] == ("masks", "top")


def test_every_archive_file_has_a_json_schema():
    schemas = model_schemas()
    assert {"capture-deflectometry", "capture-dual_view_weld", "calibration", "cad"} <= set(schemas)
    assert "schema" in schemas["capture-deflectometry"]["properties"]  # by alias
