"""Capture-level decision confusion, re-inspection rate and traceability coverage."""

from __future__ import annotations

import math

import pytest

from inspection.io.models import PaintLabels, WeldLabels
from inspection.metrics.decisions import (
    decision_confusion,
    labels_truth_nok,
    reinspection_rate,
    traceability_coverage,
)

WELD_DEFECT = {"defect_id": "d1", "class": "scratch", "polyline_mm": [[0, 0, 0], [1, 0, 0]]}


def weld_labels(cid, defects=()):
    return WeldLabels.model_validate(
        {"schema": "linesight.labels/1", "capture_id": cid, "defects": list(defects)}
    )


def decision(cid, value, part="P"):
    return {"schema": "linesight.decision/1", "capture_id": cid, "part_id": part, "decision": value}


def test_truth_from_labels():
    paint = PaintLabels.model_validate(
        {
            "schema": "linesight.labels/1",
            "capture_id": "B1",
            "defects": [{"defect_id": "d", "part_uv_mm": [1, 2], "seen_in": []}],
        }
    )
    truth = labels_truth_nok([weld_labels("M1"), weld_labels("M2", [WELD_DEFECT]), paint])
    assert truth == {"M1": False, "M2": True, "B1": True}
    with pytest.raises(ValueError, match="M1 has two labels"):
        labels_truth_nok([weld_labels("M1"), weld_labels("M1")])


def test_confusion_counts_undecided_captures_in_their_own_column():
    truth = {"a": False, "b": False, "c": False, "d": True, "e": True, "f": True, "g": True}
    decisions = [
        decision("a", "OK"),
        decision("b", "NOK"),
        decision("d", "NOK"),
        decision("e", "NOK"),
        decision("f", "OK"),
        decision("z", "NOK"),  # not labelled: not in the confusion matrix
    ]
    cm = decision_confusion(truth, decisions)
    assert (cm.ok_ok, cm.ok_nok, cm.ok_none) == (1, 1, 1)
    assert (cm.nok_ok, cm.nok_nok, cm.nok_none) == (1, 2, 1)
    assert cm.n_captures == 7
    frame = cm.to_frame()
    assert frame.loc["NOK", "no decision"] == 1 and frame.loc["OK", "NOK"] == 1
    # Re-inspection rate: decided NOK over all decided captures (4 of 6).
    assert reinspection_rate(decisions) == pytest.approx(4 / 6)
    assert math.isnan(reinspection_rate([]))


def test_bad_decisions_are_clear_errors():
    with pytest.raises(ValueError, match="capture a has two decisions"):
        reinspection_rate([decision("a", "OK"), decision("a", "NOK")])
    with pytest.raises(
        ValueError, match=r"capture a: 'decision' must be 'OK' or 'NOK', got 'maybe'"
    ):
        decision_confusion({"a": True}, [decision("a", "maybe")])


def test_traceability_coverage_by_hand():
    truth = {"c1": True, "c2": True, "c3": True, "c4": False, "c5": True}
    parts = {"c1": "P1", "c2": "P2", "c3": "P3", "c4": "P4", "c5": "P1"}  # P1 captured twice
    records = [
        {"record_id": "r1", "capture_id": "c1", "part_id": "P1"},  # matched, right part: covers c1
        {"record_id": "r2", "capture_id": "c2", "part_id": "P9"},  # matched, wrong part id
        {"record_id": "r3", "capture_id": "c3", "part_id": "P3"},  # not matched (a false alarm)
        {"record_id": "r4", "capture_id": "c4", "part_id": "P4"},  # clean capture
        {"record_id": "r5", "capture_id": "c5", "part_id": "P1"},  # matched: covers c5
    ]
    cov = traceability_coverage(truth, parts, records, {"r1", "r2", "r4", "r5"})
    assert (cov.n_defective_captures, cov.n_covered_captures) == (4, 2)
    assert cov.coverage == pytest.approx(0.5)
    assert (cov.n_defective_parts, cov.n_covered_parts) == (3, 1)  # P1, P2, P3; P1 covered
    assert cov.part_coverage == pytest.approx(1 / 3)
    assert cov.uncovered_capture_ids == ("c2", "c3")
    assert cov.to_json()["coverage"] == 0.5


def test_traceability_needs_every_part_id_and_handles_no_defects():
    with pytest.raises(ValueError, match=r"no part_id given for labelled capture\(s\) \['c1'\]"):
        traceability_coverage({"c1": True}, {}, [], set())
    cov = traceability_coverage({"c1": False}, {"c1": "P1"}, [], set())
    assert math.isnan(cov.coverage) and math.isnan(cov.part_coverage)
