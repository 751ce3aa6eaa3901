"""Retraining data selection (inspection.selection): known answers on tiny frames, properties."""

import math

import numpy as np
import pandas as pd
import pytest

from inspection.decisions import Seam
from inspection.selection import (
    MANIFEST_COLUMNS,
    SelectionRules,
    SelectionWeights,
    capture_facets,
    confidence_scores,
    disagreement_scores,
    label_facet_counts,
    paint_size_margins,
    representation_scores,
    select_captures,
    threshold_margin_scores,
    weld_scratch_margins,
)


def _candidates(*ids, labelled=(), parts=None, colours=None):
    n = len(ids)
    return pd.DataFrame(
        {
            "capture_id": list(ids),
            "part_id": list(parts) if parts else [f"P-{c}" for c in ids],
            "station_id": ["paint-01"] * n,
            "kind": ["deflectometry"] * n,
            "day": ["2026-12-01"] * n,
            "folder": [f"captures/2026-12-01/paint-01/{c}" for c in ids],
            "images": [[f"captures/2026-12-01/paint-01/{c}/seg01/p1.png"] for c in ids],
            "colour": list(colours) if colours else ["white"] * n,
            "labelled": [c in labelled for c in ids],
        }
    )


def _records(rows):
    """rows: (capture_id, record_id, confidence[, segments])."""
    return pd.DataFrame(
        [
            {
                "capture_id": r[0],
                "record_id": r[1],
                "class": "surface_defect",
                "confidence": r[2],
                "segments": list(r[3]) if len(r) > 3 else [1],
            }
            for r in rows
        ],
        columns=["capture_id", "record_id", "class", "confidence", "segments"],
    )


# --------------------------------------------------------------------------- reasons


def test_confidence_score_is_one_at_the_threshold_and_falls_linearly_over_the_band():
    recs = _records([("A", "a1", 0.5), ("B", "b1", 0.6), ("C", "c1", 0.95), ("B", "b2", 0.9)])
    got = confidence_scores(recs, detection_threshold=0.5, band=0.2).set_index("capture_id")
    assert got.loc["A", "score"] == pytest.approx(1.0)
    assert got.loc["B", "score"] == pytest.approx(0.5)  # its least certain record counts
    assert "C" not in got.index  # 0.45 from the threshold: outside the band
    assert "b1" in got.loc["B", "reason"] and "0.60" in got.loc["B", "reason"]


@pytest.mark.parametrize("closer, farther", [(0.52, 0.58), (0.45, 0.35), (0.5, 0.51)])
def test_confidence_nearer_the_threshold_scores_higher(closer, farther):
    recs = _records([("A", "a", closer), ("B", "b", farther)])
    got = confidence_scores(recs).set_index("capture_id")["score"]
    assert got["A"] > got.get("B", 0.0)


def test_threshold_margin_score_known_answers():
    margins = pd.DataFrame(
        {
            "capture_id": ["A", "B", "C"],
            "rule": ["size"] * 3,
            "value": [0.3, 0.33, 0.6],
            "limit": [0.3, 0.3, 0.3],
        }
    )
    got = threshold_margin_scores(margins, band=0.25).set_index("capture_id")["score"]
    assert got["A"] == pytest.approx(1.0)
    assert got["B"] == pytest.approx(1 - 0.1 / 0.25)
    assert "C" not in got.index


def test_threshold_margin_rejects_a_zero_limit():
    margins = pd.DataFrame({"capture_id": ["A"], "rule": ["x"], "value": [1.0], "limit": [0.0]})
    with pytest.raises(ValueError, match=r"margins.limit: row 0 .* must be > 0"):
        threshold_margin_scores(margins)


def test_disagreement_scores_flip_highest_and_names_the_change():
    changes = pd.DataFrame(
        {
            "capture_id": ["A", "B", "B", "C"],
            "change": ["decision_flip", "new", "vanished", "new"],
            "old_decision": ["OK", None, None, None],
            "new_decision": ["NOK", None, None, None],
        }
    )
    got = disagreement_scores(changes).set_index("capture_id")
    assert got.loc["A", "score"] == 1.0 and "OK -> NOK" in got.loc["A", "reason"]
    assert got.loc["B", "score"] == 1.0  # two defect-level changes
    assert got.loc["C", "score"] == 0.5
    assert "1 defect(s) only the new version found" in got.loc["C", "reason"]


def test_disagreement_rejects_unknown_changes():
    with pytest.raises(ValueError, match="unknown value"):
        disagreement_scores(pd.DataFrame({"capture_id": ["A"], "change": ["moved"]}))


def test_label_facet_counts_known_answer():
    labelled = pd.DataFrame({"capture_id": ["A", "B", "C"], "colour": ["White", "white", None]})
    defects = pd.DataFrame(
        {
            "capture_id": ["A", "A", "C"],
            "class": [None, None, "scratch"],
            "segments": [[1, 2], [2], []],
        }
    )
    got = label_facet_counts(labelled, defects)
    as_dict = {(f, v): n for f, v, n in got.itertuples(index=False)}
    assert as_dict == {
        ("colour", "white"): 2,
        ("class", "surface_defect"): 2,
        ("class", "scratch"): 1,
        ("segment", "1"): 1,
        ("segment", "2"): 2,
    }


def test_representation_counts_never_labelled_values_as_fully_under_represented():
    counts = pd.DataFrame({"facet": ["colour", "colour"], "value": ["white", "black"], "n": [4, 2]})
    cands = _candidates("A", "B", "C", colours=["purple", "black", "white"])
    got = representation_scores(capture_facets(cands, None), counts).set_index("capture_id")
    # mean over white 4, black 2, purple 0 is 2: only purple is below it
    assert got.loc["A", "score"] == pytest.approx(1.0)
    assert "B" not in got.index and "C" not in got.index
    assert "colour 'purple' (0 labelled, mean 2.0)" in got.loc["A", "reason"]


def test_capture_facets_lists_colour_class_and_record_segments():
    cands = _candidates("A", colours=["Dark  Blue"])
    facets = capture_facets(cands, _records([("A", "a", 0.9, [3, 4])]))
    assert list(facets.itertuples(index=False, name=None)) == [
        ("A", "class", "surface_defect"),
        ("A", "colour", "dark blue"),
        ("A", "segment", "3"),
        ("A", "segment", "4"),
    ]


def test_paint_size_margins_use_the_equivalent_diameter():
    recs = pd.DataFrame(
        {"capture_id": ["A", "W"], "record_id": ["a", "w"], "area_mm2": [math.pi * 0.15**2, None]}
    )
    got = paint_size_margins(recs, 0.3)
    assert len(got) == 1  # the weld row (no area) is skipped
    assert got.loc[0, "value"] == pytest.approx(0.3) and got.loc[0, "limit"] == 0.3


def test_weld_scratch_margins_sum_scratches_per_nearest_seam():
    seam_a = Seam("S1", np.array([[0.0, 0.0, 0.0], [100.0, 0.0, 0.0]]))
    seam_b = Seam("S2", np.array([[0.0, 50.0, 0.0], [100.0, 50.0, 0.0]]))
    recs = pd.DataFrame(
        {
            "capture_id": ["M", "M", "M"],
            "class": ["scratch", "scratch", "missing_weld"],
            "polyline_mm": [
                [[10.0, 1.0, 0.0], [11.0, 1.0, 0.0]],
                [[50.0, -1.0, 0.0], [51.5, -1.0, 0.0]],
                [[10.0, 49.0, 0.0], [20.0, 49.0, 0.0]],
            ],
            "length_mm": [1.0, 1.5, 10.0],
        }
    )
    got = weld_scratch_margins(recs, {"M": [seam_a, seam_b]}, 0.03)
    assert len(got) == 1
    assert got.loc[0, "value"] == pytest.approx(2.5)
    assert got.loc[0, "limit"] == pytest.approx(3.0)
    assert "S1" in got.loc[0, "rule"]


# --------------------------------------------------------------------------- selection


def _selection_inputs():
    cands = _candidates(
        "A", "B", "C", "D", "E", labelled={"E"}, parts=["P1", "P2", "P2", "P3", "P4"]
    )
    recs = _records([("A", "a", 0.55), ("B", "b", 0.5), ("C", "c", 0.52), ("E", "e", 0.5)])
    changes = pd.DataFrame({"capture_id": ["D"], "change": ["decision_flip"]})
    return cands, recs, changes


def test_select_ranks_by_score_respects_budget_one_per_part_and_skips_labelled():
    cands, recs, changes = _selection_inputs()
    got = select_captures(cands, budget=3, records=recs, changes=changes)
    assert list(got.columns) == list(MANIFEST_COLUMNS)
    # B (1.0) and D (1.0) tie: by capture id; C shares part P2 with B; E is labelled
    assert got["capture_id"].tolist() == ["B", "D", "A"]
    assert got["rank"].tolist() == [1, 2, 3]
    assert got.loc[1, "reason_codes"] == ["version_disagreement"]
    assert got.loc[0, "reason_codes"] == ["low_confidence"]
    assert got.loc[2, "score"] == pytest.approx(0.75)
    assert got.loc[0, "images"] == ["captures/2026-12-01/paint-01/B/seg01/p1.png"]


def test_select_is_deterministic_whatever_the_row_order():
    cands, recs, changes = _selection_inputs()
    first = select_captures(cands, budget=10, records=recs, changes=changes)
    shuffled = select_captures(
        cands.sample(frac=1, random_state=3),
        budget=10,
        records=recs.sample(frac=1, random_state=4),
        changes=changes,
    )
    pd.testing.assert_frame_equal(first, shuffled)


def test_select_budget_zero_and_one_per_part_off():
    cands, recs, changes = _selection_inputs()
    assert select_captures(cands, budget=0, records=recs).empty
    got = select_captures(cands, budget=10, records=recs, rules=SelectionRules(one_per_part=False))
    assert set(got["capture_id"]) == {"A", "B", "C"}


def test_select_zero_weight_switches_a_reason_off():
    cands, recs, changes = _selection_inputs()
    rules = SelectionRules(weights=SelectionWeights(version_disagreement=0.0))
    got = select_captures(cands, budget=10, records=recs, changes=changes, rules=rules)
    assert "D" not in set(got["capture_id"])


def test_select_adds_reasons_of_several_kinds():
    cands = _candidates("A", colours=["purple"])
    recs = _records([("A", "a", 0.5)])
    margins = pd.DataFrame({"capture_id": ["A"], "rule": ["size"], "value": [0.3], "limit": [0.3]})
    counts = pd.DataFrame({"facet": ["colour"], "value": ["white"], "n": [5]})
    got = select_captures(cands, budget=1, records=recs, margins=margins, label_counts=counts)
    assert got.loc[0, "reason_codes"] == ["low_confidence", "near_threshold", "under_represented"]
    assert got.loc[0, "score"] == pytest.approx(1.0 + 1.0 + 0.5)
    assert len(got.loc[0, "reasons"]) == 3


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"budget": -1}, "budget must be an integer >= 0"),
        ({"budget": 2.5}, "budget must be an integer >= 0"),
    ],
)
def test_select_rejects_bad_budgets(kwargs, message):
    with pytest.raises(ValueError, match=message):
        select_captures(_candidates("A"), **kwargs)


def test_select_names_missing_columns_and_duplicates():
    with pytest.raises(ValueError, match=r"candidates: missing column\(s\) \['labelled'\]"):
        select_captures(_candidates("A").drop(columns="labelled"), budget=1)
    with pytest.raises(ValueError, match="appear more than once"):
        select_captures(_candidates("A", "A"), budget=1)
    bad = _records([("A", "a", float("nan"))])
    with pytest.raises(ValueError, match="records.confidence"):
        select_captures(_candidates("A"), budget=1, records=bad)


def test_rules_validate_their_parameters():
    with pytest.raises(ValueError, match="detection_threshold"):
        SelectionRules(detection_threshold=1.5)
    with pytest.raises(ValueError, match="margin_band"):
        SelectionRules(margin_band=0)
    with pytest.raises(ValueError, match="SelectionWeights.near_threshold"):
        SelectionWeights(near_threshold=-1)
