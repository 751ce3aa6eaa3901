"""2D segmentation metrics on tiny hand-made masks with hand-computed answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from inspection.metrics.weld2d import segmentation_metrics, view_segmentation_stats


def test_confusion_iou_miou_and_accuracy_by_hand():
    truth = np.zeros((4, 4), np.uint8)
    truth[1:3, 1:3] = 1  # 4 scratch px
    pred = np.zeros_like(truth)
    pred[1:3, 1:3] = 1
    pred[2, 2] = 0  # one scratch px missed
    pred[0, 0] = 1  # one background px called scratch
    m = segmentation_metrics([view_segmentation_stats(truth, pred)])
    np.testing.assert_array_equal(m.confusion, [[11, 1, 0], [1, 3, 0], [0, 0, 0]])
    assert m.pixel_accuracy == pytest.approx(14 / 16)
    assert m.iou[0] == pytest.approx(11 / 13)
    assert m.iou[1] == pytest.approx(3 / 5)
    assert math.isnan(m.iou[2])  # missing weld in neither truth nor prediction: NA
    assert m.miou == pytest.approx((11 / 13 + 3 / 5) / 2)


def test_defect_detected_at_exactly_30_percent_of_its_pixels():
    truth = np.zeros((3, 12), np.uint8)
    truth[1, 1:11] = 2  # one missing-weld defect of 10 px
    pred = np.zeros_like(truth)
    pred[1, 1:4] = 2  # 3 of 10 px: exactly 30 %
    v = view_segmentation_stats(truth, pred)
    assert (v.defects_total[2], v.defects_detected[2]) == (1, 1)
    pred[1, 3] = 0  # 2 of 10 px
    assert view_segmentation_stats(truth, pred).defects_detected[2] == 0
    pred[1, 1:11] = 1  # every pixel, but as the wrong class
    assert view_segmentation_stats(truth, pred).defects_detected[2] == 0


def test_defects_are_8_connected_components():
    truth = np.zeros((5, 5), np.uint8)
    truth[0, 0] = truth[1, 1] = truth[2, 2] = 1  # a diagonal: one defect with 8-connectivity
    truth[4, 4] = 1  # a second one (not touching)
    pred = np.zeros_like(truth)
    pred[0, 0] = 1  # 1 of 3 px of the first defect: 33 %
    v = view_segmentation_stats(truth, pred)
    assert (v.defects_total[1], v.defects_detected[1]) == (2, 1)
    m = segmentation_metrics([v])
    assert m.defect_recall["scratch"] == pytest.approx(0.5)
    assert math.isnan(m.defect_recall["missing_weld"])
    assert m.defect_recall["overall"] == pytest.approx(0.5)


def test_overall_defect_recall_pools_classes():
    truth = np.zeros((6, 6), np.uint8)
    truth[0, 0:2] = 1
    truth[5, 0:2] = 2
    truth[5, 4:6] = 2
    pred = truth.copy()
    pred[5, 4:6] = 0
    m = segmentation_metrics([view_segmentation_stats(truth, pred)])
    assert m.defects_total == {"scratch": 1, "missing_weld": 2, "overall": 3}
    assert m.defect_recall["scratch"] == 1.0
    assert m.defect_recall["missing_weld"] == 0.5
    assert m.defect_recall["overall"] == pytest.approx(2 / 3)


def test_image_level_needs_one_component_of_one_class_of_20_px():
    truth = np.zeros((10, 30), np.uint8)
    pred = np.zeros_like(truth)
    pred[0, 0:19] = 1  # 19 px
    assert not view_segmentation_stats(truth, pred).predicted_defective
    pred[1, 19] = 1  # diagonal neighbour: one 8-connected component of 20 px
    assert view_segmentation_stats(truth, pred).predicted_defective
    pred[:] = 0
    pred[5, 0:10] = 1
    pred[5, 10:20] = 2  # touching, but 10 px of each class
    assert not view_segmentation_stats(truth, pred).predicted_defective
    pred[:] = 0
    pred[2, 0:10] = 1
    pred[7, 0:10] = 1  # 20 px of one class, but two components
    assert not view_segmentation_stats(truth, pred).predicted_defective


def test_image_confusion_and_missing_prediction_counts_as_background():
    clean = np.zeros((8, 8), np.uint8)
    dirty = clean.copy()
    dirty[3, 3] = 1  # one non-zero pixel makes the view truly defective
    blob = np.zeros_like(clean)
    blob[2:7, 2:6] = 2  # 20 px
    views = [
        view_segmentation_stats(dirty, blob),  # TP
        view_segmentation_stats(dirty, None),  # FN: no mask written
        view_segmentation_stats(clean, blob),  # FP
        view_segmentation_stats(clean, clean),  # TN
    ]
    assert not views[1].predicted_defective
    np.testing.assert_array_equal(views[1].confusion, [[63, 0, 0], [1, 0, 0], [0, 0, 0]])
    m = segmentation_metrics(iter(views))  # a generator works: consumed once
    assert (m.image.tp, m.image.fn, m.image.fp, m.image.tn) == (1, 1, 1, 1)
    assert m.n_views == 4
    assert m.image.to_frame().loc["defective", "ok"] == 1


def test_pooling_equals_one_big_view():
    rng = np.random.default_rng(3)
    a_t, a_p, b_t, b_p = (rng.integers(0, 3, (16, 16)).astype(np.uint8) for _ in range(4))
    pooled = segmentation_metrics(
        [view_segmentation_stats(a_t, a_p), view_segmentation_stats(b_t, b_p)]
    )
    gap = np.zeros((16, 1), np.uint8)  # a background column keeps components apart
    single = segmentation_metrics(
        [view_segmentation_stats(np.hstack([a_t, gap, b_t]), np.hstack([a_p, gap, b_p]))]
    )
    np.testing.assert_array_equal(pooled.confusion[1:, 1:], single.confusion[1:, 1:])
    assert pooled.defects_total == single.defects_total
    assert pooled.defects_detected == single.defects_detected
    np.testing.assert_allclose(pooled.iou[1:], single.iou[1:])


def test_perfect_prediction_scores_one():
    rng = np.random.default_rng(1)
    truth = rng.integers(0, 3, (32, 32)).astype(np.uint8)
    m = segmentation_metrics([view_segmentation_stats(truth, truth.astype(np.int64))])
    assert m.pixel_accuracy == 1.0 and m.miou == 1.0
    assert m.defect_recall["overall"] == 1.0
    js = m.to_json()
    assert js["iou"]["scratch"] == 1.0 and js["classes"] == [
        "background",
        "scratch",
        "missing_weld",
    ]


def test_empty_input_gives_na():
    m = segmentation_metrics([])
    assert m.n_views == 0 and math.isnan(m.pixel_accuracy) and math.isnan(m.miou)


def test_bad_masks_are_clear_errors():
    truth = np.zeros((4, 4), np.uint8)
    with pytest.raises(
        ValueError, match=r"predicted_mask has shape \(4, 5\) but the truth mask has \(4, 4\)"
    ):
        view_segmentation_stats(truth, np.zeros((4, 5), np.uint8))
    with pytest.raises(ValueError, match="holds the value 3"):
        view_segmentation_stats(truth + 3)
    with pytest.raises(ValueError, match="holds the value -1"):
        view_segmentation_stats(truth.astype(np.int16) - 1)
    with pytest.raises(TypeError, match="integer class indices"):
        view_segmentation_stats(truth.astype(np.float32))
    with pytest.raises(ValueError, match="one-channel"):
        view_segmentation_stats(np.zeros((4, 4, 3), np.uint8))


def test_per_view_row_for_tables():
    truth = np.zeros((6, 6), np.uint8)
    truth[1, 1:4] = 1
    row = view_segmentation_stats(truth, truth, capture_id="M1", camera="top").to_row()
    assert row["capture_id"] == "M1" and row["camera"] == "top"
    assert row["px_scratch_as_scratch"] == 3 and row["px_background_as_background"] == 33
    assert row["scratch_defects"] == 1 and row["scratch_detected"] == 1
    assert row["truly_defective"] and not row["predicted_defective"]  # 3 px < 20 px
