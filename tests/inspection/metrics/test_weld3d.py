"""3D localisation metrics: sampling, point-to-curve distance, matching and the scores."""

from __future__ import annotations

import math

import numpy as np
import pytest

from inspection.io.models import WeldLabels
from inspection.metrics.weld3d import (
    WeldPrediction,
    WeldTruth,
    evaluate_localisation,
    far_stretches_mm,
    point_to_polyline_distance,
    polyline_length_mm,
    sample_polyline,
    weld_predictions_from_records,
    weld_truths_from_labels,
)


def line(x0, x1, y=0.0, z=0.0):
    return np.array([[x0, y, z], [x1, y, z]], dtype=np.float64)


def truth(poly, did="d1", cls="scratch", faces=("busbar_1", "front"), cap="C1"):
    return WeldTruth(cap, did, cls, np.asarray(poly, np.float64), tuple(faces))


def record(poly, rid="r1", cls="scratch", length=None, bound=1.0, cap="C1"):
    poly = np.asarray(poly, np.float64)
    return WeldPrediction(
        cap, rid, cls, poly, polyline_length_mm(poly) if length is None else length, bound
    )


# --------------------------------------------------------------------------- geometry


def test_sampling_has_half_mm_steps_and_both_endpoints():
    pts = sample_polyline(line(0, 10))
    assert pts.shape == (21, 3)
    np.testing.assert_allclose(np.diff(pts[:, 0]), 0.5)
    np.testing.assert_array_equal(pts[[0, -1]], line(0, 10))
    pts = sample_polyline(line(0, 10.2))  # last step is the 0.2 mm remainder
    assert pts.shape == (22, 3)
    np.testing.assert_allclose(pts[-1], [10.2, 0, 0])
    np.testing.assert_allclose(np.diff(pts[:, 0])[:-1], 0.5)
    assert pts[-1, 0] - pts[-2, 0] == pytest.approx(0.2)


def test_sampling_follows_arc_length_round_corners_and_skips_repeated_vertices():
    poly = np.array([[0, 0, 0], [0.75, 0, 0], [0.75, 0, 0], [0.75, 1.25, 0]], float)
    pts = sample_polyline(poly)
    np.testing.assert_allclose(
        pts, [[0, 0, 0], [0.5, 0, 0], [0.75, 0.25, 0], [0.75, 0.75, 0], [0.75, 1.25, 0]]
    )
    assert polyline_length_mm(poly) == pytest.approx(2.0)
    assert sample_polyline([[1.0, 2.0, 3.0]]).shape == (1, 3)
    with pytest.raises(ValueError, match=r"shape \(n, 3\)"):
        sample_polyline([[1.0, 2.0]])


def test_point_to_curve_distance_uses_segments_not_vertices():
    poly = np.array([[0, 0, 0], [10, 0, 0], [10, 10, 0]], float)
    q = np.array([[5, 3, 0], [-4, 3, 0], [12, 5, 0], [5, 0, 4], [10, 0, 0]], float)
    np.testing.assert_allclose(point_to_polyline_distance(q, poly), [3, 5, 2, 4, 0])
    rng = np.random.default_rng(0)
    poly = rng.normal(size=(7, 3)) * 5
    q = rng.normal(size=(200, 3)) * 5
    dense = sample_polyline(poly, 0.005)  # nearest dense sample is <= 2.5 um off
    brute = np.sqrt(((q[:, None, :] - dense[None]) ** 2).sum(-1)).min(1)
    d = point_to_polyline_distance(q, poly)
    assert np.all(d <= brute + 1e-12) and np.all(brute - d <= 2.5e-3)


def test_far_stretches_are_measured_between_interpolated_crossings():
    arc = np.arange(0, 5.01, 0.5)
    d = np.array([0, 0, 0, 3, 4, 5, 4, 3, 0, 0, 4])
    # crossings at s = 1.5 and 3.5; a far tail from 4.5 + 0.5 * 3/4 = 4.875 to the end at 5
    np.testing.assert_allclose(far_stretches_mm(arc, d, 3.0), [2.0, 0.125])
    assert far_stretches_mm(arc, np.zeros_like(arc), 3.0).size == 0
    np.testing.assert_allclose(far_stretches_mm(arc, np.full_like(arc, 9.0), 3.0), [5.0])


# --------------------------------------------------------------------------- scores


def test_identical_record_scores_perfectly():
    t = truth(np.array([[0, 0, 0], [10, 0, 0], [10, 0, -5]], float))
    m = evaluate_localisation([t], [record(t.polyline_mm)])
    assert m.recall == 1.0 and m.recall_by_class["scratch"] == 1.0
    assert m.point_error_mean_mm == pytest.approx(0.0, abs=1e-12)
    assert m.point_error_p95_mm == pytest.approx(0.0, abs=1e-12)
    assert m.length_error_mean_pct == pytest.approx(0.0, abs=1e-9)
    assert (m.n_cross_face, m.n_continuous, m.continuity_recall) == (1, 1, 1.0)
    assert m.uncertainty_coverage == 1.0 and m.n_matched_samples == 31
    assert m.matched_record_ids == {"r1"} and not m.unmatched_record_ids


def test_record_offset_by_1_mm_has_mean_error_1():
    t = truth(line(0, 10))
    m = evaluate_localisation([t], [record(line(0, 10, y=1.0), bound=1.5)])
    assert m.point_error_mean_mm == pytest.approx(1.0)
    assert m.point_error_p95_mm == pytest.approx(1.0)
    assert m.uncertainty_coverage == 1.0 and m.continuity_recall == 1.0
    m = evaluate_localisation([t], [record(line(0, 10, y=1.0), bound=0.5)])
    assert m.uncertainty_coverage == 0.0


def test_truth_split_into_two_records_fails_continuity_but_is_recalled():
    t = truth(line(0, 10))
    recs = [record(line(0, 5), "r1", length=4.0), record(line(5, 10), "r2", length=5.5)]
    m = evaluate_localisation([t], recs)
    assert m.recall == 1.0 and m.truths[0].record_ids == ("r1", "r2")
    assert m.continuity_recall == 0.0 and m.truths[0].continuous is False
    assert m.length_error_mean_pct == pytest.approx(5.0)  # |4 + 5.5 - 10| / 10


def test_gap_longer_than_2_mm_fails_continuity():
    t = truth(line(0, 40))

    def detour(a, b):  # follows the truth, but leaves it 4 mm sideways between x = a and b
        return record([[0, 0, 0], [a, 0, 0], [a, 4, 0], [b, 4, 0], [b, 0, 0], [40, 0, 0]])

    ok = evaluate_localisation([t], [detour(18, 26)])  # far for x in (21, 23): exactly 2 mm
    assert ok.truths[0].longest_gap_mm == pytest.approx(2.0) and ok.continuity_recall == 1.0
    bad = evaluate_localisation([t], [detour(18, 27)])  # far for x in (21, 24): 3 mm
    assert bad.recall == 1.0  # still matched: 37 of 48 mm lie within 3 mm
    assert bad.truths[0].longest_gap_mm == pytest.approx(3.0) and bad.continuity_recall == 0.0
    # A record that stops short leaves the end of the truth uncovered.
    short = evaluate_localisation([truth(line(0, 10))], [record(line(0, 4))])
    assert short.truths[0].longest_gap_mm == pytest.approx(3.0) and short.continuity_recall == 0.0
    assert (
        evaluate_localisation([truth(line(0, 10))], [record(line(0, 6))]).continuity_recall == 1.0
    )


def test_single_face_truths_are_not_in_continuity_recall():
    m = evaluate_localisation([truth(line(0, 10), faces=("front", "front"))], [record(line(0, 10))])
    assert m.n_cross_face == 0 and math.isnan(m.continuity_recall)
    assert m.truths[0].continuous is None


def test_length_error_by_hand():
    ts = [truth(line(0, 10), "d1"), truth(line(0, 20, y=50), "d2"), truth(line(0, 10, y=100), "d3")]
    recs = [record(line(0, 10), "r1", length=9.0), record(line(0, 20, y=50), "r2", length=23.0)]
    m = evaluate_localisation(ts, recs)
    assert [o.length_error_pct for o in m.truths[:2]] == pytest.approx([10.0, 15.0])
    assert math.isnan(m.truths[2].length_error_pct)  # not matched: not in the mean
    assert m.length_error_mean_pct == pytest.approx(12.5)
    assert m.recall == pytest.approx(2 / 3)


def test_uncertainty_coverage_by_hand():
    ts = [truth(line(0, 10), "d1"), truth(line(0, 4, y=50), "d2")]
    recs = [record(line(0, 10, y=0.5), "r1", bound=1.0), record(line(0, 4, y=52), "r2", bound=1.0)]
    m = evaluate_localisation(ts, recs)
    assert m.n_matched_samples == 21 + 9
    assert m.uncertainty_coverage == pytest.approx(21 / 30)
    assert m.point_error_mean_mm == pytest.approx((21 * 0.5 + 9 * 2.0) / 30)


def test_match_needs_half_the_samples_within_3_mm():
    rec = record(line(0, 9.5))  # 20 samples at x = 0, 0.5, ..., 9.5
    # within 3 mm of a truth ending at x = 1.6: x <= 4.6, i.e. 10 of 20 samples (50 %)
    assert evaluate_localisation([truth(line(0, 1.6))], [rec]).recall == 1.0
    # ending at x = 1.4: x <= 4.4, 9 of 20
    m = evaluate_localisation([truth(line(0, 1.4))], [rec])
    assert m.recall == 0.0 and m.unmatched_record_ids == ("r1",)
    assert math.isnan(m.point_error_mean_mm) and math.isnan(m.uncertainty_coverage)


def test_class_and_capture_must_agree():
    t = truth(line(0, 10))
    assert evaluate_localisation([t], [record(line(0, 10), cls="missing_weld")]).recall == 0.0
    assert evaluate_localisation([t], [record(line(0, 10), cap="C2")]).recall == 0.0


def test_a_record_matches_one_truth_the_one_with_most_samples_within():
    t1, t2 = truth(line(0, 10), "d1"), truth(line(0, 10, y=2.5), "d2")
    # All samples within 3 mm of both; mean distance 1.0 vs 1.5: d1.
    m = evaluate_localisation([t1, t2], [record(line(0, 10, y=1.0))])
    assert [x.defect_id for x in m.matches] == ["d1"] and m.recall == 0.5
    # Exactly between: equal counts and distances, the smaller defect_id wins, whatever order.
    for order in ([t1, t2], [t2, t1]):
        m = evaluate_localisation(order, [record(line(0, 10, y=1.25))])
        assert [x.defect_id for x in m.matches] == ["d1"]
    # Most samples within 3 mm wins over a smaller mean distance.
    t3 = truth(line(0, 5, y=0.5), "d0")  # closer on the first half only
    m = evaluate_localisation([t3, truth(line(0, 10, y=2.0), "d9")], [record(line(0, 10))])
    assert [x.defect_id for x in m.matches] == ["d9"]


def test_captures_scope_clean_captures_and_frames():
    m = evaluate_localisation(
        [],
        [record(line(0, 1), "r1", cap="clean"), record(line(0, 1), "r2", cap="x")],
        captures={"clean"},
    )
    assert m.n_records == 1 and m.unmatched_record_ids == ("r1",) and math.isnan(m.recall)
    m = evaluate_localisation([truth(line(0, 10))], [record(line(0, 10))])
    assert list(m.matches_frame()["class"]) == ["scratch"]
    assert m.truths_frame()["record_ids"].tolist() == ["r1"]
    js = m.to_json()
    assert js["n_truths"] == 1 and js["recall_by_class"]["missing_weld"] is None


def test_builders_from_labels_and_records():
    labels = WeldLabels.model_validate(
        {
            "schema": "linesight.labels/1",
            "capture_id": "M1",
            "masks": {"top": "top_mask.png"},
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
    (t,) = weld_truths_from_labels(labels)
    assert (t.capture_id, t.class_, t.cad_faces, t.polyline_mm.shape) == (
        "M1",
        "scratch",
        ("busbar_1", "front"),
        (2, 3),
    )
    recs = [
        {"kind": "deflectometry", "record_id": "p", "capture_id": "M1"},
        {
            "kind": "dual_view_weld",
            "record_id": "r1",
            "capture_id": "M1",
            "part_id": "MOD-1",
            "class": "scratch",
            "polyline_mm": [[12.0, 4.0, 110.0], [12.0, 0.1, 106.0]],
            "length_mm": 5.6,
            "uncertainty": {"sigma_mm": [0.3, 0.4], "bound95_mm": 1.1},
        },
    ]
    (p,) = weld_predictions_from_records(recs)
    assert (p.record_id, p.length_mm, p.bound95_mm, p.part_id) == ("r1", 5.6, 1.1, "MOD-1")
    m = evaluate_localisation([t], [p])
    assert m.recall == 1.0 and m.point_error_mean_mm < 0.2
    bad = dict(recs[1], uncertainty={"sigma_mm": [0.3, 0.4]})
    with pytest.raises(ValueError, match=r"record r1: needs 'uncertainty'"):
        weld_predictions_from_records([bad])
    with pytest.raises(ValueError, match=r"record r1: length_mm must be a finite number"):
        weld_predictions_from_records([dict(recs[1], length_mm=float("nan"))])
    with pytest.raises(ValueError, match="appears twice"):
        evaluate_localisation([], [p, p])


def test_scores_do_not_depend_on_where_the_module_sits():
    rng = np.random.default_rng(5)
    poly = np.cumsum(rng.normal(size=(6, 3)), axis=0) * 4
    noisy = poly + rng.normal(scale=0.4, size=poly.shape)
    shift = np.array([100.0, -40.0, 7.0])
    a = evaluate_localisation([truth(poly)], [record(noisy)])
    b = evaluate_localisation([truth(poly + shift)], [record(noisy + shift)])
    assert a.recall == b.recall == 1.0
    assert a.point_error_mean_mm == pytest.approx(b.point_error_mean_mm, abs=1e-9)
    assert a.point_error_p95_mm == pytest.approx(b.point_error_p95_mm, abs=1e-9)
    assert a.point_error_p95_mm >= a.point_error_mean_mm > 0


def test_bad_polylines_name_the_record_or_truth():
    with pytest.raises(ValueError, match=r"record r7: polyline_mm must be a list of \[x, y, z\]"):
        WeldPrediction("C1", "r7", "scratch", [[0, 0, 0], [1, 0]], 1.0, 1.0)
    with pytest.raises(ValueError, match=r"capture C1, truth d3: polyline_mm holds non-finite"):
        WeldTruth("C1", "d3", "scratch", [[0, 0, 0], [1, 0, float("inf")]])
    with pytest.raises(ValueError, match="zero length"):
        evaluate_localisation([truth([[1, 1, 1], [1, 1, 1]])], [])
