"""Acceptance rules (records-v1 "Decision" defaults)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from inspection.decisions import (
    AcceptanceRules,
    Seam,
    decide_paint,
    decide_weld,
    equivalent_diameter_mm,
    nearest_seam,
)
from inspection.records import PaintRecord, WeldRecord


def paint(area_mm2: float, uv=(10.0, 20.0)) -> PaintRecord:
    return PaintRecord(
        record_id="",
        capture_id="c",
        part_id="p",
        station_id="s",
        class_="surface_defect",
        confidence=0.9,
        model_version="m",
        inspected_at="2026-12-01T00:00:00Z",
        part_uv_mm=uv,
        area_mm2=area_mm2,
    )


def weld(cls: str, pts) -> WeldRecord:
    pts = tuple(tuple(map(float, p)) for p in pts)
    length = float(np.linalg.norm(np.diff(np.asarray(pts), axis=0), axis=1).sum())
    return WeldRecord(
        record_id="",
        capture_id="c",
        part_id="p",
        station_id="s",
        class_=cls,
        confidence=1.0,
        model_version="m",
        inspected_at="2026-12-01T00:00:00Z",
        polyline_mm=pts,
        length_mm=length,
        sigma_mm=(0.1,) * len(pts),
        point_source=("triangulated",) * len(pts),
    )


SEAMS = [
    Seam("S1", np.array([[0.0, 0.0, 0.0], [100.0, 0.0, 0.0]])),
    Seam("S2", np.array([[0.0, 50.0, 0.0], [200.0, 50.0, 0.0]])),
]


def test_equivalent_diameter():
    assert equivalent_diameter_mm(math.pi) == pytest.approx(2.0)
    assert equivalent_diameter_mm(0.0) == 0.0


def test_paint_size_limit_is_inclusive():
    rules = AcceptanceRules(paint_min_size_mm=2.0)
    at_limit = paint(math.pi * 1.0**2)  # diameter exactly 2 mm
    below = paint(math.pi * 0.99**2)
    assert decide_paint([below], rules)[0] == "OK"
    verdict, reasons = decide_paint([below, at_limit], rules)
    assert verdict == "NOK" and len(reasons) == 1 and "2.0 mm" in reasons[0]
    assert decide_paint([], rules) == ("OK", ())


def test_weld_missing_weld_is_nok_and_names_the_seam():
    verdict, reasons = decide_weld([weld("missing_weld", [(10, 49, 0), (14, 49, 0)])], SEAMS)
    assert verdict == "NOK" and reasons == ("missing_weld on seam S2 (4.0 mm)",)


def test_weld_scratch_length_rule_is_per_seam():
    # 3 % of S1 (100 mm) is 3 mm: 2.9 mm passes, 3.1 mm fails
    ok = decide_weld([weld("scratch", [(10, 1, 0), (12.9, 1, 0)])], SEAMS)
    assert ok[0] == "OK"
    nok = decide_weld(
        [weld("scratch", [(10, 1, 0), (11.6, 1, 0)]), weld("scratch", [(30, 1, 0), (31.5, 1, 0)])],
        SEAMS,
    )
    assert nok[0] == "NOK" and "seam S1" in nok[1][0]
    # the same 3.1 mm on the 200 mm seam S2 is below its 6 mm limit
    assert decide_weld([weld("scratch", [(10, 49, 0), (13.1, 49, 0)])], SEAMS)[0] == "OK"


def test_nearest_seam_and_rule_round_trip():
    assert nearest_seam(np.array([[50.0, 45.0, 0.0]]), SEAMS).seam_id == "S2"
    assert nearest_seam(np.zeros((1, 3)), []) is None
    rules = AcceptanceRules(paint_min_size_mm=1.5)
    assert AcceptanceRules.from_dict(rules.to_dict()) == rules
    with pytest.raises(ValueError, match="valid keys"):
        AcceptanceRules.from_dict({"paint_min_size": 1})
