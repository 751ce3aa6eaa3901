"""Scoring an inspection against the archive's ground truth (metrics-v1).

:func:`collect_inputs` is the I/O half (labels from the archive, records, decisions and
masks from an inspect output folder); :func:`evaluate_inputs` is pure and calls
:mod:`inspection.metrics`; :func:`write_report` writes the tables as CSV and JSON.
The Dagster evaluation asset builds the same :class:`EvaluationInputs` from the warehouse.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from inspection.io.archive import Archive, CaptureInputError
from inspection.io.models import PaintLabels, WeldLabels
from inspection.metrics import (
    DecisionConfusion,
    LocalisationMetrics,
    PaintCaptureInfo,
    PaintEvaluation,
    PaintPrediction,
    PaintTruth,
    SegmentationMetrics,
    TraceabilityCoverage,
    ViewSegmentationStats,
    WeldPrediction,
    WeldTruth,
    decision_confusion,
    evaluate_localisation,
    evaluate_paint,
    labels_truth_nok,
    paint_capture_info,
    paint_predictions_from_records,
    paint_truths_from_labels,
    reinspection_rate,
    segmentation_metrics,
    traceability_coverage,
    view_segmentation_stats,
    weld_predictions_from_records,
    weld_truths_from_labels,
)

__all__ = [
    "EvaluationInputs",
    "EvaluationReport",
    "collect_inputs",
    "evaluate_inputs",
    "read_jsonl",
    "write_report",
]


class EvaluationError(ValueError):
    """The inspect output cannot be read (missing or malformed files)."""


def read_jsonl(path: Path) -> list[dict[str, Any]]:
    """Read a JSON-lines file; a malformed line is an :class:`EvaluationError` naming it."""
    rows = []
    if not Path(path).is_file():
        raise EvaluationError(f"{path}: no such file (run `linesight inspect` first)")
    with open(path, encoding="utf-8") as fh:
        for n, line in enumerate(fh, 1):
            if not line.strip():
                continue
            try:
                row = json.loads(line)
            except json.JSONDecodeError as exc:
                raise EvaluationError(f"{path}:{n}: not valid JSON ({exc.msg})") from None
            if not isinstance(row, dict):
                raise EvaluationError(f"{path}:{n}: expected a JSON object")
            rows.append(row)
    return rows


@dataclass
class EvaluationInputs:
    """Everything the metrics need, gathered from the archive and an inspection."""

    paint_truths: list[PaintTruth] = field(default_factory=list)
    paint_predictions: list[PaintPrediction] = field(default_factory=list)
    paint_captures: list[PaintCaptureInfo] = field(default_factory=list)
    weld_truths: list[WeldTruth] = field(default_factory=list)
    weld_predictions: list[WeldPrediction] = field(default_factory=list)
    weld_captures: list[str] = field(default_factory=list)
    weld_views: list[ViewSegmentationStats] = field(default_factory=list)
    labels: list[PaintLabels | WeldLabels] = field(default_factory=list)
    part_ids: dict[str, str] = field(default_factory=dict)
    records: list[dict[str, Any]] = field(default_factory=list)
    decisions: list[dict[str, Any]] = field(default_factory=list)
    label_problems: list[dict[str, str]] = field(default_factory=list)


@dataclass
class EvaluationReport:
    paint: PaintEvaluation | None
    weld_2d: SegmentationMetrics | None
    weld_3d: LocalisationMetrics | None
    decisions: DecisionConfusion
    reinspection_rate: float
    traceability: TraceabilityCoverage
    n_labelled: int
    label_problems: list[dict[str, str]]

    def summary_json(self) -> dict[str, Any]:
        def num(v: float) -> float | None:
            return None if v is None or (isinstance(v, float) and math.isnan(v)) else v

        out: dict[str, Any] = {
            "labelled_captures": self.n_labelled,
            "decisions": self.decisions.to_json(),
            "reinspection_rate": num(self.reinspection_rate),
            "traceability": self.traceability.to_json(),
            "label_problems": self.label_problems,
        }
        if self.paint is not None:
            out["paint"] = {
                "by_segment": self.paint.by_segment.to_json(),
                "by_colour": self.paint.by_colour.to_json(),
            }
        if self.weld_2d is not None:
            out["weld_2d"] = self.weld_2d.to_json()
        if self.weld_3d is not None:
            out["weld_3d"] = self.weld_3d.to_json()
        return out

    def to_text(self) -> str:
        parts: list[str] = []
        if self.paint is not None:
            parts += [
                "Paint: defect detection results by segment (metrics-v1)",
                self.paint.by_segment.to_text(),
                "",
                "Paint: defect detection results by colour (metrics-v1)",
                self.paint.by_colour.to_text(),
                "",
            ]
        if self.weld_2d is not None:
            parts += [
                "Weld: 2D segmentation (metrics-v1)",
                _weld_2d_text(self.weld_2d.to_json()),
                "",
            ]
        if self.weld_3d is not None:
            parts += [
                "Weld: 3D localisation (metrics-v1)",
                _weld_3d_text(self.weld_3d.to_json()),
                "",
            ]
        parts += [
            "Decisions (captures): truth x predicted",
            self.decisions.to_frame().to_string(),
            "",
            f"Re-inspection rate: {_pct(self.reinspection_rate)}",
            f"Traceability coverage: {_pct(self.traceability.coverage)} "
            f"({self.traceability.n_covered_captures} of {self.traceability.n_defective_captures} "
            f"truly defective captures; per distinct part {_pct(self.traceability.part_coverage)})",
        ]
        if self.label_problems:
            parts += ["", f"{len(self.label_problems)} labelled capture(s) could not be scored:"]
            parts += [f"  {p['path']}: {p['error']}" for p in self.label_problems[:20]]
        return "\n".join(parts)


def _pct(v: float) -> str:
    return "NA" if v is None or math.isnan(v) else f"{100 * v:.1f} %"


def _num(v: Any, fmt: str = ".3f") -> str:
    return "NA" if v is None or (isinstance(v, float) and math.isnan(v)) else format(v, fmt)


def _weld_2d_text(w: dict[str, Any]) -> str:
    """The 2-D segmentation metrics as plain-text tables (the JSON has them all)."""
    classes = list(w["classes"])
    rows = [
        {
            "class": c,
            "IoU": _num(w["iou"].get(c)),
            "defects": w.get("defects_total", {}).get(c, ""),
            "detected": w.get("defects_detected", {}).get(c, ""),
            "defect recall": _num(w.get("defect_recall", {}).get(c)),
        }
        for c in classes
    ]
    rows.append(
        {
            "class": "overall",
            "IoU": f"mIoU {_num(w['miou'])}",
            "defects": w.get("defects_total", {}).get("overall", ""),
            "detected": w.get("defects_detected", {}).get("overall", ""),
            "defect recall": _num(w.get("defect_recall", {}).get("overall")),
        }
    )
    lines = [
        f"views: {w['n_views']}   pixel accuracy: {_num(w['pixel_accuracy'], '.4f')}",
        pd.DataFrame(rows).to_string(index=False),
    ]
    image = w.get("image")
    if image:
        lines.append(
            "views with a defect (truth x predicted): "
            + ", ".join(f"{k.upper()} {image[k]}" for k in ("tp", "fp", "fn", "tn") if k in image)
        )
    conf = pd.DataFrame(w["confusion"], index=classes, columns=classes)
    conf.index.name = "truth \\ predicted (pixels)"
    lines.append(conf.to_string())
    return "\n".join(lines)


def _weld_3d_text(m: dict[str, Any]) -> str:
    """The 3-D localisation metrics as a plain-text table (the JSON has them all)."""
    by_class = m.get("recall_by_class", {})
    rows = [
        (
            "truths / records (matched, unmatched)",
            f"{m['n_truths']} / {m['n_records']} ({m['n_matched_records']}, {m['n_unmatched_records']})",
        ),
        ("3D recall", _pct(m["recall"])),
        *((f"3D recall, {c}", _pct(v)) for c, v in by_class.items()),
        ("mean point-to-curve error", f"{_num(m['point_error_mean_mm'])} mm"),
        ("p95 point-to-curve error", f"{_num(m['point_error_p95_mm'])} mm"),
        ("mean length error", f"{_num(m['length_error_mean_pct'], '.2f')} %"),
        (
            "cross-face continuity recall",
            f"{_pct(m['continuity_recall'])} ({m['n_continuous']} of {m['n_cross_face']})",
        ),
        (
            "uncertainty coverage (bound95)",
            f"{_pct(m['uncertainty_coverage'])} of {m['n_matched_samples']} samples",
        ),
    ]
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"{k:<{width}}  {v}" for k, v in rows)


def collect_inputs(
    archive: Archive,
    out_dir: Path,
    *,
    days: list[str] | None = None,
    stations: list[str] | None = None,
) -> EvaluationInputs:
    """Gather labels from ``archive`` and the inspection in ``out_dir`` (records-v1 files)."""
    out_dir = Path(out_dir)
    records = read_jsonl(out_dir / "records.jsonl")
    decisions = read_jsonl(out_dir / "decisions.jsonl")
    inputs = EvaluationInputs(records=records, decisions=decisions)
    by_capture: dict[str, list[dict[str, Any]]] = {}
    for r in records:
        by_capture.setdefault(str(r.get("capture_id")), []).append(r)
    for ref in archive.capture_refs(days=days, stations=stations):
        try:
            labels = archive.labels(ref)
        except CaptureInputError as exc:
            inputs.label_problems.append({"path": ref.path, "error": str(exc)})
            continue
        if labels is None:
            continue
        try:
            capture = archive.open_capture(ref, check_images=False)
        except CaptureInputError:
            capture = None  # counted with what the labels say; the capture failed inspection
        inputs.labels.append(labels)
        cid = labels.capture_id
        recs = by_capture.get(cid, [])
        if isinstance(labels, PaintLabels):
            truths = paint_truths_from_labels(labels)
            inputs.paint_truths += truths
            inputs.paint_predictions += paint_predictions_from_records(recs)
            if capture is not None:
                info = paint_capture_info(capture.meta)
            else:
                segs = tuple(sorted({t.segment for t in truths}))
                info = PaintCaptureInfo(capture_id=cid, part_id=cid, colour=None, segments=segs)
            inputs.paint_captures.append(info)
            inputs.part_ids[cid] = info.part_id
        else:
            inputs.weld_truths += weld_truths_from_labels(labels)
            inputs.weld_predictions += weld_predictions_from_records(recs)
            inputs.weld_captures.append(cid)
            inputs.part_ids[cid] = capture.part_id if capture is not None else cid
            cameras = sorted(labels.masks)
            for camera in cameras:
                try:
                    truth = archive.label_mask(capture or ref, camera)
                except CaptureInputError as exc:
                    inputs.label_problems.append({"path": ref.path, "error": str(exc)})
                    continue
                if truth is None:
                    continue
                pred = _predicted_mask(out_dir, cid, camera, truth.shape)
                inputs.weld_views.append(
                    view_segmentation_stats(truth, pred, capture_id=cid, camera=camera)
                )
    return inputs


def _predicted_mask(out_dir: Path, capture_id: str, camera: str, shape) -> np.ndarray | None:
    """The predicted mask from ``masks/<capture_id>/<camera>.png``; ``None`` when missing
    (metrics-v1: counts as all background)."""
    from inspection.io.images import ImageError, read_png

    path = out_dir / "masks" / capture_id / f"{camera}.png"
    if not path.is_file():
        return None
    try:
        mask = read_png(path, channels=1, size=(shape[1], shape[0]), bit_depths=(8,))
    except ImageError:
        return None
    return mask


def evaluate_inputs(inputs: EvaluationInputs) -> EvaluationReport:
    """Compute every metrics-v1 score the inputs allow (pure)."""
    paint = (
        evaluate_paint(inputs.paint_truths, inputs.paint_predictions, inputs.paint_captures)
        if inputs.paint_captures
        else None
    )
    weld_2d = segmentation_metrics(inputs.weld_views) if inputs.weld_views else None
    weld_3d = (
        evaluate_localisation(
            inputs.weld_truths, inputs.weld_predictions, captures=inputs.weld_captures
        )
        if inputs.weld_captures
        else None
    )
    labelled = {lab.capture_id for lab in inputs.labels}
    truth_nok = labels_truth_nok(inputs.labels)
    labelled_decisions = [d for d in inputs.decisions if d.get("capture_id") in labelled]
    matched: set[str] = set()
    if paint is not None:
        matched |= set(paint.matching.matched_record_ids)
    if weld_3d is not None:
        matched |= set(weld_3d.matched_record_ids)
    return EvaluationReport(
        paint=paint,
        weld_2d=weld_2d,
        weld_3d=weld_3d,
        decisions=decision_confusion(truth_nok, labelled_decisions),
        reinspection_rate=reinspection_rate(inputs.decisions),
        traceability=traceability_coverage(truth_nok, inputs.part_ids, inputs.records, matched),
        n_labelled=len(labelled),
        label_problems=inputs.label_problems,
    )


def write_report(report: EvaluationReport, folder: Path) -> list[Path]:
    """Write the tables as CSV and everything as JSON into ``folder``; returns the paths."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []

    def csv(frame: pd.DataFrame, name: str) -> None:
        path = folder / name
        frame.to_csv(path, index=False)
        written.append(path)

    if report.paint is not None:
        csv(report.paint.by_segment.to_frame(), "paint_by_segment.csv")
        csv(report.paint.by_colour.to_frame(), "paint_by_colour.csv")
        csv(report.paint.matching.to_frame(), "paint_matches.csv")
    if report.weld_3d is not None:
        csv(report.weld_3d.matches_frame(), "weld_3d_matches.csv")
        csv(report.weld_3d.truths_frame(), "weld_3d_truths.csv")
    csv(report.decisions.to_frame().reset_index(), "decisions_confusion.csv")
    path = folder / "evaluation.json"
    path.write_text(json.dumps(report.summary_json(), indent=2, allow_nan=False) + "\n")
    written.append(path)
    return written
