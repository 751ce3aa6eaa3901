"""The weld parts of `linesight evaluate`'s printout: readable tables of the metrics-v1 numbers."""

from linesight.evaluation import _weld_2d_text, _weld_3d_text

W2D = {
    "n_views": 4,
    "confusion": [[90, 2, 0], [1, 5, 0], [0, 0, 2]],
    "classes": ["background", "scratch", "missing_weld"],
    "pixel_accuracy": 0.97,
    "iou": {"background": 0.967, "scratch": 0.625, "missing_weld": 1.0},
    "miou": 0.864,
    "defects_total": {"scratch": 2, "missing_weld": 1, "overall": 3},
    "defects_detected": {"scratch": 1, "missing_weld": 1, "overall": 2},
    "defect_recall": {"scratch": 0.5, "missing_weld": 1.0, "overall": 2 / 3},
    "image": {"tp": 2, "fp": 1, "fn": 0, "tn": 1},
}

W3D = {
    "n_truths": 3,
    "n_records": 4,
    "n_matched_records": 2,
    "n_unmatched_records": 2,
    "recall": 2 / 3,
    "recall_by_class": {"scratch": 0.5, "missing_weld": 1.0},
    "point_error_mean_mm": 0.2345,
    "point_error_p95_mm": 0.9,
    "length_error_mean_pct": 3.456,
    "n_cross_face": 2,
    "n_continuous": 1,
    "continuity_recall": 0.5,
    "n_matched_samples": 40,
    "uncertainty_coverage": float("nan"),
}


def test_weld_2d_text_lists_every_class_and_the_confusion():
    text = _weld_2d_text(W2D)
    assert "pixel accuracy: 0.9700" in text
    rows: dict[str, list[list[str]]] = {}
    for line in text.splitlines():
        if line.strip():
            rows.setdefault(line.split()[0], []).append(line.split())
    metrics, confusion = rows["scratch"]  # the class table first, then the confusion
    assert metrics[1:] == ["0.625", "2", "1", "0.500"]
    assert confusion[1:] == ["1", "5", "0"]
    assert rows["overall"][0][1:] == ["mIoU", "0.864", "3", "2", "0.667"]
    assert rows["background"][-1][1:] == ["90", "2", "0"]  # after the confusion header
    assert "TP 2, FP 1, FN 0, TN 1" in text


def test_weld_3d_text_has_the_metrics_v1_rows():
    text = _weld_3d_text(W3D)
    assert "3 / 4 (2, 2)" in text
    assert "3D recall, scratch" in text and "50.0 %" in text
    assert "0.234 mm" in text or "0.235 mm" in text
    assert "3.46 %" in text
    assert "50.0 % (1 of 2)" in text
    assert "NA of 40 samples" in text  # no matched samples with bounds: NA, not nan
