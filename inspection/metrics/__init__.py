"""Evaluation metrics of ``shared/spec/metrics-v1.md``, as pure functions.

Inputs are arrays, light dataclasses, records-v1 dicts and the label models of
:mod:`inspection.io.models`; outputs are dataclasses and pandas DataFrames. Nothing here
reads files.

- :mod:`.paint`: observation matching and the per-segment / per-colour tables.
- :mod:`.tables`: recall, precision, F-measure and the paper-style score table.
- :mod:`.weld2d`: pooled 2D segmentation scores, streamed per view.
- :mod:`.weld3d`: 3D localisation scores of weld records against labelled polylines.
- :mod:`.decisions`: capture-level decision confusion, re-inspection rate, traceability.
"""

from inspection.metrics.decisions import (
    DecisionConfusion,
    TraceabilityCoverage,
    decision_confusion,
    labels_truth_nok,
    reinspection_rate,
    traceability_coverage,
)
from inspection.metrics.paint import (
    PaintCaptureInfo,
    PaintEvaluation,
    PaintMatch,
    PaintMatching,
    PaintPrediction,
    PaintTruth,
    evaluate_paint,
    match_paint_observations,
    match_radius_px,
    paint_capture_info,
    paint_counts,
    paint_predictions_from_records,
    paint_table,
    paint_truths_from_labels,
)
from inspection.metrics.tables import (
    ScoreTable,
    f_measure,
    format_ratio,
    precision_ratio,
    recall_ratio,
    score_table,
)
from inspection.metrics.weld2d import (
    ImageConfusion,
    SegmentationMetrics,
    ViewSegmentationStats,
    segmentation_metrics,
    view_segmentation_stats,
)
from inspection.metrics.weld3d import (
    LocalisationMetrics,
    TruthLocalisation,
    WeldMatch,
    WeldPrediction,
    WeldTruth,
    evaluate_localisation,
    point_to_polyline_distance,
    polyline_length_mm,
    sample_polyline,
    weld_predictions_from_records,
    weld_truths_from_labels,
)

__all__ = [
    "DecisionConfusion",
    "ImageConfusion",
    "LocalisationMetrics",
    "PaintCaptureInfo",
    "PaintEvaluation",
    "PaintMatch",
    "PaintMatching",
    "PaintPrediction",
    "PaintTruth",
    "ScoreTable",
    "SegmentationMetrics",
    "TraceabilityCoverage",
    "TruthLocalisation",
    "ViewSegmentationStats",
    "WeldMatch",
    "WeldPrediction",
    "WeldTruth",
    "decision_confusion",
    "evaluate_localisation",
    "evaluate_paint",
    "f_measure",
    "format_ratio",
    "labels_truth_nok",
    "match_paint_observations",
    "match_radius_px",
    "paint_capture_info",
    "paint_counts",
    "paint_predictions_from_records",
    "paint_table",
    "paint_truths_from_labels",
    "point_to_polyline_distance",
    "polyline_length_mm",
    "precision_ratio",
    "recall_ratio",
    "reinspection_rate",
    "sample_polyline",
    "score_table",
    "segmentation_metrics",
    "traceability_coverage",
    "view_segmentation_stats",
    "weld_predictions_from_records",
    "weld_truths_from_labels",
]
