"""Paint matching and tables; known answers: Tables 2 and 3 of the paint paper.

The paper (shared/seeds/001_fddeafbe1636839d.txt) prints per-row TP/FP/FN and ratios. We
rebuild captures whose observations give exactly those counts, run them through the
matcher and the tables, and compare with every printed ratio. Where the printed value does
not follow from the paper's own counts, we assert the value that does and record the
paper's value in PAPER_INCONSISTENT (listed in docs/metrics.md).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from inspection.io.models import PaintCapture, PaintLabels
from inspection.metrics.paint import (
    PaintCaptureInfo,
    PaintPrediction,
    PaintTruth,
    evaluate_paint,
    greedy_match,
    match_paint_observations,
    match_radius_px,
    normalise_colour,
    paint_capture_info,
    paint_counts,
    paint_predictions_from_records,
    paint_table,
    paint_truths_from_labels,
)
from inspection.metrics.tables import format_ratio

# Table 2: segment, samples, TP, FP, FN, recall, precision, F-measure (as printed).
TABLE_2 = [
    (1, 10, 6, 4, 0, "1.00", "0.60", "0.75"),
    (2, 10, 0, 0, 0, "NA", "NA", "NA"),
    (3, 10, 6, 2, 1, "0.86", "0.75", "0.80"),
    (4, 10, 3, 1, 0, "1.00", "0.75", "0.86"),
    (5, 10, 3, 1, 0, "1.00", "0.75", "0.86"),
    (6, 10, 14, 0, 1, "0.93", "1.00", "0.96"),
    (7, 10, 8, 0, 1, "0.89", "1.00", "0.94"),
    (8, 10, 6, 7, 0, "1.00", "0.46", "0.63"),
    (9, 10, 3, 4, 0, "1.00", "0.43", "0.60"),
    (10, 10, 6, 14, 2, "0.75", "0.30", "0.43"),
    (11, 10, 0, 3, 1, "0.00", "0.00", "NA"),
    (12, 10, 2, 0, 0, "1.00", "1.00", "1.00"),
    (13, 10, 2, 0, 0, "1.00", "1.00", "1.00"),
    (14, 10, 4, 0, 0, "1.00", "1.00", "1.00"),
    (15, 10, 3, 0, 0, "1.00", "1.00", "1.00"),
    (16, 10, 3, 0, 0, "1.00", "1.00", "1.00"),
    (17, 10, 0, 0, 2, "0.00", "NA", "NA"),
    (18, 10, 1, 0, 0, "1.00", "1.00", "1.00"),
    (19, 10, 2, 1, 0, "1.00", "0.67", "0.80"),
    (20, 10, 3, 2, 1, "0.75", "0.60", "0.67"),
    (21, 10, 0, 0, 0, "NA", "NA", "NA"),
    (22, 10, 7, 1, 0, "1.00", "0.88", "0.94"),
    (23, 10, 7, 0, 0, "1.00", "1.00", "1.00"),
    (24, 10, 0, 0, 0, "NA", "NA", "NA"),
]
TABLE_2_AVERAGE = ("0.87", "0.76", "0.81")
TABLE_2_MEAN_F = "0.85"

# Table 3: part, colour, TP, FP, FN, recall, precision, F-measure (as printed).
TABLE_3 = [
    (1, "Black", 14, 0, 0, "1.00", "1.00", "1.00"),
    (2, "Dark blue", 3, 1, 1, "0.75", "0.75", "0.75"),
    (3, "Dark Blue", 6, 1, 0, "1.00", "0.86", "0.92"),
    (4, "Dark silver", 9, 2, 2, "0.82", "0.82", "0.82"),
    (5, "Dark blue", 0, 1, 1, "0.00", "0.00", "NA"),
    (6, "Purple", 16, 1, 2, "0.89", "0.94", "0.91"),
    (7, "Dark silver", 9, 2, 1, "0.90", "0.82", "0.86"),
    (8, "White", 5, 19, 2, "0.71", "0.21", "0.32"),
    (9, "White", 12, 9, 0, "1.00", "0.57", "0.73"),
    (10, "Black", 15, 4, 0, "1.00", "0.80", "0.89"),
]

# (table, row key, column) -> (printed by the paper, what its own counts give).
PAPER_INCONSISTENT = {
    # 14/15 = 0.9333, P = 1: F = 0.9655 -> 0.97. The paper's 0.96 is F of the *rounded* R 0.93.
    ("table2", 6, "f_measure"): ("0.96", "0.97"),
    # 7/8 = 0.875, R = 1: F = 0.9333 -> 0.93. The paper's 0.94 is F of the rounded P 0.88.
    ("table2", 22, "f_measure"): ("0.94", "0.93"),
    # 15/19 = 0.789 -> 0.79, not 0.80; F = 0.882 -> 0.88, the paper's 0.89 is F of P = 0.80.
    ("table3", 10, "precision"): ("0.80", "0.79"),
    ("table3", 10, "f_measure"): ("0.89", "0.88"),
}

SEGMENTS = tuple(range(1, 25))


def _build(rows, *, n_captures, cell_of):
    """Truths and predictions giving per-row TP/FP/FN counts.

    ``cell_of(row_key, k)`` says which (capture, segment) holds the k-th item of a row. TP
    truths get an observation 1 px away, FN truths none; FP observations lie 400 px from
    every truth. Items are spread over a 50 px grid, far apart compared with radii of
    ~13.5 px (3x3 bboxes).
    """
    truths, preds = [], []
    for key, tp, fp, fn in rows:
        for k in range(tp + fn):
            cap, seg = cell_of(key, k)
            x, y = 50.0 * (k + 1), 50.0 * (key + 1)
            truths.append(
                PaintTruth(
                    cap,
                    seg,
                    (x, y),
                    (int(x) - 1, int(y) - 1, int(x) + 1, int(y) + 1),
                    f"d{key}-{k}",
                )
            )
            if k < tp:
                preds.append(PaintPrediction(cap, seg, (x + 1.0, y), f"r{key}-{k}"))
        for k in range(fp):
            cap, seg = cell_of(key, k)
            preds.append(
                PaintPrediction(cap, seg, (50.0 * (k + 1), 400.0 + 50.0 * (key + 1)), f"f{key}-{k}")
            )
    return truths, preds


def _check_rows(table, printed, name):
    for rec, row in zip(table.rows.to_dict("records"), printed, strict=True):
        key = row[0]
        for col, value in zip(("recall", "precision", "f_measure"), row[-3:], strict=True):
            expected = PAPER_INCONSISTENT.get((name, key, col), (value, value))[1]
            assert format_ratio(rec[col]) == expected, (name, key, col, rec[col])


def test_table_2_known_answer_through_matching():
    captures = [PaintCaptureInfo(f"C{i:02d}", f"P{i:02d}", "black", SEGMENTS) for i in range(10)]
    truths, preds = _build(
        [(r[0], r[2], r[3], r[4]) for r in TABLE_2],
        n_captures=10,
        cell_of=lambda seg, k: (f"C{k % 10:02d}", seg),
    )
    result = evaluate_paint(truths, preds, captures)
    t = result.by_segment
    assert list(t.rows["segment"]) == list(SEGMENTS)
    assert list(t.rows["samples"]) == [r[1] for r in TABLE_2]
    assert [tuple(x) for x in t.rows[["tp", "fp", "fn"]].to_numpy()] == [r[2:5] for r in TABLE_2]
    _check_rows(t, TABLE_2, "table2")
    assert (
        format_ratio(t.average_recall),
        format_ratio(t.average_precision),
        format_ratio(t.average_f_measure),
    ) == TABLE_2_AVERAGE
    assert format_ratio(t.mean_f_measure) == TABLE_2_MEAN_F
    assert t.average_recall == pytest.approx(0.8657, abs=1e-4)
    assert t.average_precision == pytest.approx(0.7591, abs=1e-4)
    # The matcher reproduced the counts, so the match table agrees with them.
    frame = result.matching.to_frame()
    assert (frame["outcome"] == "TP").sum() == sum(r[2] for r in TABLE_2)
    assert (frame["outcome"] == "FP").sum() == sum(r[3] for r in TABLE_2)
    assert (frame["outcome"] == "FN").sum() == sum(r[4] for r in TABLE_2)
    assert frame.loc[frame["outcome"] == "TP", "distance_px"].eq(1.0).all()


def test_table_3_known_answer_per_part_and_pooled_per_colour():
    captures = [PaintCaptureInfo(f"C{p:02d}", f"P{p:02d}", c, SEGMENTS) for p, c, *_ in TABLE_3]
    truths, preds = _build(
        [(r[0], r[2], r[3], r[4]) for r in TABLE_3],
        n_captures=10,
        cell_of=lambda part, k: (f"C{part:02d}", SEGMENTS[k % 24]),
    )
    matching = match_paint_observations(truths, preds)
    t = paint_table(matching, captures, by="part")
    assert list(t.rows["part"]) == [f"P{p:02d}" for p, *_ in TABLE_3]
    assert list(t.rows["colour"]) == [normalise_colour(r[1]) for r in TABLE_3]
    assert [tuple(x) for x in t.rows[["tp", "fp", "fn"]].to_numpy()] == [r[2:5] for r in TABLE_3]
    _check_rows(t, TABLE_3, "table3")
    # No Average row is printed for Table 3; ours follows the same rule as Table 2.
    assert t.average_recall == pytest.approx(
        np.mean([14 / 14, 3 / 4, 1, 9 / 11, 0, 16 / 18, 9 / 10, 5 / 7, 1, 1])
    )

    by_colour = paint_table(matching, captures, by="colour")
    rows = {r["colour"]: r for r in by_colour.rows.to_dict("records")}
    assert set(rows) == {"black", "dark blue", "dark silver", "purple", "white"}
    # "Dark blue" and "Dark Blue" pool: parts 2, 3, 5.
    assert (rows["dark blue"]["tp"], rows["dark blue"]["fp"], rows["dark blue"]["fn"]) == (9, 3, 2)
    assert rows["dark blue"]["samples"] == 3
    assert rows["white"]["recall"] == pytest.approx(17 / 19)
    assert rows["white"]["precision"] == pytest.approx(17 / 45)


def _t(seg=1, xy=(100.0, 100.0), bbox=(95, 95, 104, 104), did="d1", cap="C1"):
    return PaintTruth(cap, seg, xy, bbox, did)


def _p(xy, rid="r1", seg=1, cap="C1", obs=0):
    return PaintPrediction(cap, seg, xy, rid, obs)


def test_match_radius_uses_inclusive_bbox():
    # bbox 95..104 is 10 px wide and high: radius 10 + 0.5 * hypot(10, 10).
    assert match_radius_px((95, 95, 104, 104)) == pytest.approx(10 + 0.5 * math.hypot(10, 10))
    # A one-pixel bbox has width and height 1, not 0.
    assert match_radius_px((7, 7, 7, 7)) == pytest.approx(10 + 0.5 * math.sqrt(2))
    np.testing.assert_allclose(
        match_radius_px([[0, 0, 2, 3], [0, 0, 0, 0]]), [10 + 0.5 * 5, 10 + 0.5 * math.sqrt(2)]
    )


def test_radius_boundary_is_inclusive():
    # bbox 3 x 4 (0..2, 0..3): radius = 10 + 2.5 = 12.5 exactly.
    truth = _t(xy=(0.0, 0.0), bbox=(0, 0, 2, 3))
    assert len(match_paint_observations([truth], [_p((12.5, 0.0))]).matches) == 1
    assert len(match_paint_observations([truth], [_p((12.5001, 0.0))]).matches) == 0
    assert len(match_paint_observations([truth], [_p((7.5, 10.0))]).matches) == 1  # 3-4-5 * 2.5


def test_greedy_by_increasing_distance_not_optimal_assignment():
    # t0 at 0, t1 at 10; p0 at 6 (6 from t0, 4 from t1), p1 at -9 (9 from t0, 19 from t1).
    # Greedy takes (t1, p0) at 4 first, then (t0, p1) at 9. Radius 16 for both truths.
    tx = np.array([[0.0, 0.0], [10.0, 0.0]])
    px = np.array([[6.0, 0.0], [-9.0, 0.0]])
    pairs = greedy_match(tx, np.array([16.0, 16.0]), px)
    assert pairs == [(1, 0, 4.0), (0, 1, 9.0)]
    # With p1 out of t0's reach the greedy choice leaves t0 unmatched (optimal would not).
    pairs = greedy_match(tx, np.array([8.0, 8.0]), px)
    assert pairs == [(1, 0, 4.0)]


def test_matching_is_one_to_one():
    truths = [_t(did="d1"), _t(xy=(101.0, 100.0), did="d2")]
    preds = [_p((100.5, 100.0), rid="r1")]
    m = match_paint_observations(truths, preds)
    assert len(m.matches) == 1 and len(m.unmatched_truths) == 1 and not m.unmatched_predictions
    m = match_paint_observations([_t()], [_p((100.0, 100.0), "r1"), _p((100.0, 101.0), "r2")])
    assert [x.record_id for x in m.matches] == ["r1"]
    assert [x.record_id for x in m.unmatched_predictions] == ["r2"]


def test_ties_are_broken_by_id_whatever_the_input_order():
    truths = [_t(xy=(0.0, 0.0), did="d2"), _t(xy=(10.0, 0.0), did="d1")]
    preds = [_p((5.0, 0.0), rid="r9")]  # 5 px from both
    for order in (truths, truths[::-1]):
        m = match_paint_observations(order, preds)
        assert [x.defect_id for x in m.matches] == ["d1"]


def test_matching_stays_within_capture_and_segment():
    m = match_paint_observations(
        [_t(seg=1)], [_p((100.0, 100.0), seg=2), _p((100.0, 100.0), cap="C2", rid="r2")]
    )
    assert not m.matches and len(m.unmatched_truths) == 1 and len(m.unmatched_predictions) == 2


def test_every_declared_segment_has_a_row_and_unlabelled_records_are_not_scored():
    caps = [
        PaintCaptureInfo("C1", "P1", "White", (1, 2, 3)),
        PaintCaptureInfo("C2", "P2", "red", (2,)),
    ]
    m = match_paint_observations(
        [_t(seg=2)], [_p((100, 100), seg=2), _p((0, 0), cap="C9", rid="x")]
    )
    counts = paint_counts(m, caps, by="segment")
    assert list(counts["segment"]) == [1, 2, 3]
    assert list(counts["samples"]) == [1, 2, 1]
    assert list(counts["tp"]) == [0, 1, 0] and counts["fp"].sum() == 0
    table = paint_table(m, caps, by="segment")
    assert math.isnan(table.rows["recall"][0]) and table.rows["recall"][1] == 1.0
    colours = paint_counts(m, caps, by="colour")
    assert list(colours["colour"]) == ["red", "white"] and list(colours["samples"]) == [1, 1]


def test_truth_of_unknown_capture_and_bad_grouping_are_errors():
    m = match_paint_observations([_t(cap="C7")], [])
    with pytest.raises(ValueError, match=r"C7.*no entry in captures"):
        paint_counts(m, [PaintCaptureInfo("C1", "P1", None, (1,))])
    with pytest.raises(ValueError, match="by must be"):
        paint_counts(match_paint_observations([], []), [], by="station")
    with pytest.raises(ValueError, match="listed twice"):
        match_paint_observations([_t(), _t()], [])


def test_builders_from_labels_records_and_capture():
    labels = PaintLabels.model_validate(
        {
            "schema": "linesight.labels/1",
            "capture_id": "C1",
            "defects": [
                {
                    "defect_id": "d1",
                    "type": "fisheye",
                    "part_uv_mm": [1.0, 2.0],
                    "seen_in": [
                        {
                            "segment": 3,
                            "centroid_px": [811.2, 402.7],
                            "bbox_px": [801, 392, 822, 414],
                        },
                        {"segment": 4, "centroid_px": [11.0, 402.0], "bbox_px": [1, 392, 22, 414]},
                    ],
                }
            ],
        }
    )
    truths = paint_truths_from_labels(labels)
    assert [(t.segment, t.defect_id) for t in truths] == [(3, "d1"), (4, "d1")]
    assert truths[0].bbox_px == (801, 392, 822, 414)
    records = [
        {"kind": "dual_view_weld", "record_id": "w", "capture_id": "C1"},
        {
            "kind": "deflectometry",
            "record_id": "r1",
            "capture_id": "C1",
            "observations": [
                {
                    "segment": 3,
                    "centroid_px": [811.0, 403.0],
                    "bbox_px": [800, 391, 823, 415],
                    "area_px": 210,
                },
                {
                    "segment": 4,
                    "centroid_px": [60.0, 403.0],
                    "bbox_px": [50, 391, 70, 415],
                    "area_px": 210,
                },
            ],
        },
    ]
    preds = paint_predictions_from_records(records)
    assert [(p.record_id, p.observation, p.segment) for p in preds] == [("r1", 0, 3), ("r1", 1, 4)]
    m = match_paint_observations(truths, preds)
    assert [(x.segment, x.defect_id) for x in m.matches] == [(3, "d1")]
    assert m.matched_record_ids == {"r1"}
    assert [t.segment for t in m.unmatched_truths] == [4]
    capture = PaintCapture.model_validate(
        {
            "schema": "linesight.capture/1",
            "kind": "deflectometry",
            "capture_id": "C1",
            "part_id": "P1",
            "station_id": "paint-01",
            "captured_at": "2026-12-01T08:15:02Z",
            "part": {"colour": "Dark  Blue "},
            "pattern": {"axis": "x", "phase_shifts_rad": [0.0, 2.0, 4.0]},
            "segments": [
                {
                    "segment": s,
                    "images": ["a.png", "b.png", "c.png"],
                    "pixel_to_part_mm": [[1, 0, 0], [0, 1, 0]],
                }
                for s in (3, 4)
            ],
        }
    )
    info = paint_capture_info(capture)
    assert info == PaintCaptureInfo("C1", "P1", "Dark  Blue ", (3, 4))
    assert normalise_colour(info.colour) == "dark blue" and normalise_colour(None) == "unknown"


def test_builders_reject_bad_input_with_the_field_named():
    with pytest.raises(ValueError, match=r"record r1: 'observations' must be a list"):
        paint_predictions_from_records(
            [{"kind": "deflectometry", "record_id": "r1", "capture_id": "C"}]
        )
    with pytest.raises(ValueError, match=r"record r1, observation 0: centroid_px must be finite"):
        paint_predictions_from_records(
            [
                {
                    "kind": "deflectometry",
                    "record_id": "r1",
                    "capture_id": "C",
                    "observations": [{"segment": 1, "centroid_px": [float("nan"), 1.0]}],
                }
            ]
        )
    labels = PaintLabels.model_validate(
        {
            "schema": "linesight.labels/1",
            "capture_id": "C1",
            "defects": [
                {
                    "defect_id": "d1",
                    "part_uv_mm": [1.0, 2.0],
                    "seen_in": [{"segment": 3, "centroid_px": [1.0, 1.0], "bbox_px": [5, 0, 2, 3]}],
                }
            ],
        }
    )
    with pytest.raises(ValueError, match=r"C1, defect d1, segment 3: bbox_px .* x1 < x0"):
        paint_truths_from_labels(labels)


@pytest.mark.parametrize("seed", range(5))
def test_greedy_matching_properties_on_random_scenes(seed):
    rng = np.random.default_rng(seed)
    tx = rng.uniform(0, 100, (12, 2))
    px = rng.uniform(0, 100, (15, 2))
    radius = rng.uniform(2, 20, 12)
    pairs = greedy_match(tx, radius, px)
    ti = [i for i, _, _ in pairs]
    pj = [j for _, j, _ in pairs]
    assert len(set(ti)) == len(ti) and len(set(pj)) == len(pj)  # one-to-one
    d = np.hypot(*(tx[:, None, :] - px[None, :, :]).transpose(2, 0, 1))
    assert all(dist <= radius[i] and dist == d[i, j] for i, j, dist in pairs)
    assert [p[2] for p in pairs] == sorted(p[2] for p in pairs)  # increasing distance
    # Maximal: no unmatched truth is within reach of an unmatched prediction.
    free_t = sorted(set(range(12)) - set(ti))
    free_p = sorted(set(range(15)) - set(pj))
    assert not (d[np.ix_(free_t, free_p)] <= radius[free_t, None]).any()
    # Translating everything changes nothing.
    assert [p[:2] for p in greedy_match(tx + 7.0, radius, px + 7.0)] == [p[:2] for p in pairs]
