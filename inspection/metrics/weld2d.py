"""Weld (dual view) 2D segmentation scores of metrics-v1.

Over all views of all labelled captures, pooled: a 3x3 pixel confusion matrix of the
classes 0 background, 1 scratch, 2 missing weld (raw pixels; a missing predicted mask is
all background), pixel accuracy, IoU per class and mIoU over the non-NA IoUs; defect-level
recall (each 8-connected truth component of class c is one defect, detected when the
prediction labels at least 30 % of its pixels as c); and an image-level confusion matrix
(truly defective: any non-zero truth pixel; predicted defective: an 8-connected predicted
component of one defect class of at least 20 px).

Streaming: :func:`view_segmentation_stats` reduces one view (two full-size masks) to a
few counts, and :func:`segmentation_metrics` pools any iterable of those, so a caller can
read, score and drop the masks of one view at a time::

    stats = (view_segmentation_stats(truth, pred, capture_id=c, camera=cam)
             for c, cam, truth, pred in iter_views())
    metrics = segmentation_metrics(stats)
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass
from fractions import Fraction
from typing import Any

import cv2
import numpy as np
import pandas as pd

__all__ = [
    "CLASS_NAMES",
    "DEFECT_MIN_OVERLAP",
    "IMAGE_MIN_COMPONENT_PX",
    "ImageConfusion",
    "SegmentationMetrics",
    "ViewSegmentationStats",
    "segmentation_metrics",
    "view_segmentation_stats",
]

CLASS_NAMES = ("background", "scratch", "missing_weld")
"""Mask values 0, 1, 2 of archive-v1 weld labels and records-v1 predicted masks."""

N_CLASSES = len(CLASS_NAMES)
DEFECT_MIN_OVERLAP = 0.30
"""A truth component is detected when at least this share of its pixels is predicted as its class."""
IMAGE_MIN_COMPONENT_PX = 20
"""A view is predicted defective when one defect-class component has at least this many pixels."""


def _as_mask(mask: Any, name: str, shape: tuple[int, int] | None = None) -> np.ndarray:
    """Validate a class mask and return it as a C-contiguous uint8 (H, W) array."""
    arr = np.asarray(mask)
    if arr.ndim != 2:
        raise ValueError(
            f"{name} must be a one-channel (H, W) class mask, got shape {arr.shape}"
            + ("; convert colour masks to class indices first" if arr.ndim == 3 else "")
        )
    if shape is not None and arr.shape != shape:
        raise ValueError(
            f"{name} has shape {arr.shape} but the truth mask has {shape}; masks are raw image size"
        )
    if arr.dtype == np.bool_:
        arr = arr.astype(np.uint8)
    elif arr.dtype.kind not in "iu":
        raise TypeError(f"{name} must hold integer class indices, got dtype {arr.dtype}")
    if arr.size:
        lo, hi = int(arr.min()), int(arr.max())
        if lo < 0 or hi >= N_CLASSES:
            bad = lo if lo < 0 else hi
            raise ValueError(
                f"{name} holds the value {bad}; class masks hold 0 (background), "
                "1 (scratch), 2 (missing weld) only"
            )
    return np.ascontiguousarray(arr, dtype=np.uint8)


def _pixel_confusion(truth: np.ndarray, pred: np.ndarray) -> np.ndarray:
    """3x3 pixel counts (row truth, column prediction) of two valid uint8 class masks.

    ``truth * 3 + pred`` codes each pixel's cell as 0..8; counting the eight non-zero codes
    with ``np.count_nonzero`` is exact and several times faster than ``np.bincount`` (which
    widens 5 MP of uint8 to intp) on mostly-background masks.
    """
    code = truth * np.uint8(N_CLASSES) + pred
    counts = np.zeros(N_CLASSES**2, dtype=np.int64)
    for k in range(1, N_CLASSES**2):
        counts[k] = np.count_nonzero(code == k)
    counts[0] = code.size - counts[1:].sum()
    return counts.reshape(N_CLASSES, N_CLASSES)


def _components(
    binary: np.ndarray,
) -> tuple[int, np.ndarray, np.ndarray, tuple[slice, slice]]:
    """8-connected components of a 0/1 uint8 image (OpenCV), within its non-zero bbox.

    Returns the component count including the background label 0, the labels and the
    areas (one per label) of the crop, and the crop as slices of the full image. Cropping
    first keeps small defects on a full-size frame cheap.
    """
    x, y, w, h = cv2.boundingRect(binary)
    crop = (slice(y, y + h), slice(x, x + w))
    n, labels, stats, _ = cv2.connectedComponentsWithStats(
        np.ascontiguousarray(binary[crop]), connectivity=8, ltype=cv2.CV_32S
    )
    return n, labels, stats[:, cv2.CC_STAT_AREA], crop


@dataclass(frozen=True)
class ViewSegmentationStats:
    """The counts one view contributes to :class:`SegmentationMetrics`.

    Attributes
    ----------
    confusion : ndarray of shape (3, 3), int64
        Pixel counts; row = truth class, column = predicted class.
    defects_total, defects_detected : ndarray of shape (3,), int64
        Truth components per class and how many of them were detected (index 0, the
        background, is always 0).
    truly_defective, predicted_defective : bool
        The view's image-level truth and prediction.
    capture_id, camera : str
        Where the view came from (for per-view tables; may be empty).
    """

    confusion: np.ndarray
    defects_total: np.ndarray
    defects_detected: np.ndarray
    truly_defective: bool
    predicted_defective: bool
    capture_id: str = ""
    camera: str = ""

    def to_row(self) -> dict[str, Any]:
        """A flat dict for a per-view table (counts per class, image-level flags)."""
        row: dict[str, Any] = {"capture_id": self.capture_id, "camera": self.camera}
        for i, a in enumerate(CLASS_NAMES):
            for j, b in enumerate(CLASS_NAMES):
                row[f"px_{a}_as_{b}"] = int(self.confusion[i, j])
        for c in range(1, N_CLASSES):
            row[f"{CLASS_NAMES[c]}_defects"] = int(self.defects_total[c])
            row[f"{CLASS_NAMES[c]}_detected"] = int(self.defects_detected[c])
        row["truly_defective"] = self.truly_defective
        row["predicted_defective"] = self.predicted_defective
        return row


def view_segmentation_stats(
    truth_mask: Any,
    predicted_mask: Any | None = None,
    *,
    capture_id: str = "",
    camera: str = "",
    min_overlap: float = DEFECT_MIN_OVERLAP,
    min_component_px: int = IMAGE_MIN_COMPONENT_PX,
) -> ViewSegmentationStats:
    """Reduce one labelled view to the counts the pooled metrics need.

    Parameters
    ----------
    truth_mask : array_like of shape (H, W), integer
        Ground-truth class mask, raw image pixels: 0 background, 1 scratch, 2 missing weld.
    predicted_mask : array_like of shape (H, W), integer, or None
        Predicted class mask, same size and values; ``None`` (the product wrote no mask:
        the capture failed) counts as all background.
    capture_id, camera : str
        Carried into the result for per-view tables.
    min_overlap : float
        Share of a truth component's pixels that must be predicted as its class for the
        defect to count as detected (metrics-v1: 0.30; inclusive).
    min_component_px : int
        Size of a predicted defect-class component that makes the view predicted
        defective (metrics-v1: 20; inclusive).

    Returns
    -------
    ViewSegmentationStats
    """
    truth = _as_mask(truth_mask, "truth_mask")
    if predicted_mask is None:
        pred = np.zeros_like(truth)
    else:
        pred = _as_mask(predicted_mask, "predicted_mask", shape=truth.shape)
    if not 0.0 < min_overlap <= 1.0:
        raise ValueError(f"min_overlap must be in (0, 1], got {min_overlap}")
    if min_component_px < 1:
        raise ValueError(f"min_component_px must be >= 1, got {min_component_px}")
    overlap = Fraction(min_overlap).limit_denominator(10**6)

    confusion = _pixel_confusion(truth, pred)

    total = np.zeros(N_CLASSES, dtype=np.int64)
    detected = np.zeros(N_CLASSES, dtype=np.int64)
    predicted_defective = False
    for c in range(1, N_CLASSES):
        if confusion[c].sum():  # truth has class c: one defect per 8-connected component
            n, labels, areas, crop = _components((truth == c).view(np.uint8))
            hits = np.bincount(labels[pred[crop] == c], minlength=n)
            # hits / area >= min_overlap in integers, so 3 of 10 px is exactly 30 %.
            ok = hits[1:] * overlap.denominator >= overlap.numerator * areas[1:]
            total[c] = n - 1
            detected[c] = int(ok.sum())
        if not predicted_defective and confusion[:, c].sum() >= min_component_px:
            _, _, areas, _ = _components((pred == c).view(np.uint8))
            predicted_defective = bool(areas[1:].max(initial=0) >= min_component_px)
    return ViewSegmentationStats(
        confusion=confusion,
        defects_total=total,
        defects_detected=detected,
        truly_defective=bool(confusion[1:].sum() > 0),
        predicted_defective=predicted_defective,
        capture_id=capture_id,
        camera=camera,
    )


@dataclass(frozen=True)
class ImageConfusion:
    """Image-level confusion matrix over views (positive = defective)."""

    tp: int
    fp: int
    fn: int
    tn: int

    def to_frame(self) -> pd.DataFrame:
        """2x2 frame: index truth (``defective``, ``ok``), columns predicted."""
        return pd.DataFrame(
            [[self.tp, self.fn], [self.fp, self.tn]],
            index=pd.Index(["defective", "ok"], name="truth"),
            columns=pd.Index(["defective", "ok"], name="predicted"),
        )


def _ratio(num: float, den: float) -> float:
    return num / den if den else math.nan


@dataclass(frozen=True)
class SegmentationMetrics:
    """Pooled 2D segmentation scores (metrics-v1, "Weld ... 2D segmentation").

    Attributes
    ----------
    confusion : ndarray of shape (3, 3), int64
        Pooled pixel counts; row = truth, column = prediction.
    pixel_accuracy : float
        Trace over total (NaN with no pixels).
    iou : ndarray of shape (3,), float64
        IoU per class, ``TP / (TP + FP + FN)``; NaN (NA) where the class is in neither
        truth nor prediction.
    miou : float
        Mean of the non-NA IoUs (NaN when all are NA).
    defects_total, defects_detected : dict of str to int
        Truth components and detected ones per defect class, plus ``"overall"``.
    defect_recall : dict of str to float
        ``detected / total`` per defect class and ``"overall"`` (pooled); NaN with no defects.
    image : ImageConfusion
        Image-level confusion over views.
    n_views : int
    """

    confusion: np.ndarray
    pixel_accuracy: float
    iou: np.ndarray
    miou: float
    defects_total: dict[str, int]
    defects_detected: dict[str, int]
    defect_recall: dict[str, float]
    image: ImageConfusion
    n_views: int

    def to_json(self) -> dict[str, Any]:
        """JSON-ready dict; NA is ``None``."""

        def num(v: float) -> float | None:
            return None if math.isnan(v) else float(v)

        return {
            "n_views": self.n_views,
            "confusion": self.confusion.tolist(),
            "classes": list(CLASS_NAMES),
            "pixel_accuracy": num(self.pixel_accuracy),
            "iou": {c: num(v) for c, v in zip(CLASS_NAMES, self.iou, strict=True)},
            "miou": num(self.miou),
            "defects_total": dict(self.defects_total),
            "defects_detected": dict(self.defects_detected),
            "defect_recall": {k: num(v) for k, v in self.defect_recall.items()},
            "image": {
                "tp": self.image.tp,
                "fp": self.image.fp,
                "fn": self.image.fn,
                "tn": self.image.tn,
            },
        }


def segmentation_metrics(views: Iterable[ViewSegmentationStats]) -> SegmentationMetrics:
    """Pool per-view counts into the metrics-v1 2D segmentation scores.

    Parameters
    ----------
    views : iterable of ViewSegmentationStats
        One entry per view of every labelled capture (consumed once; may be a generator).

    Returns
    -------
    SegmentationMetrics
    """
    confusion = np.zeros((N_CLASSES, N_CLASSES), dtype=np.int64)
    total = np.zeros(N_CLASSES, dtype=np.int64)
    detected = np.zeros(N_CLASSES, dtype=np.int64)
    tp = fp = fn = tn = 0
    n = 0
    for v in views:
        confusion += v.confusion
        total += v.defects_total
        detected += v.defects_detected
        if v.truly_defective:
            tp += v.predicted_defective
            fn += not v.predicted_defective
        else:
            fp += v.predicted_defective
            tn += not v.predicted_defective
        n += 1
    diag = np.diag(confusion).astype(np.float64)
    union = confusion.sum(axis=0) + confusion.sum(axis=1) - np.diag(confusion)
    iou = np.full(N_CLASSES, np.nan)
    np.divide(diag, union, out=iou, where=union > 0)
    valid = iou[~np.isnan(iou)]
    names = CLASS_NAMES[1:]
    totals = {c: int(total[i + 1]) for i, c in enumerate(names)}
    dets = {c: int(detected[i + 1]) for i, c in enumerate(names)}
    totals["overall"] = int(total.sum())
    dets["overall"] = int(detected.sum())
    return SegmentationMetrics(
        confusion=confusion,
        pixel_accuracy=_ratio(float(diag.sum()), float(confusion.sum())),
        iou=iou,
        miou=float(valid.mean()) if valid.size else math.nan,
        defects_total=totals,
        defects_detected=dets,
        defect_recall={k: _ratio(dets[k], totals[k]) for k in totals},
        image=ImageConfusion(tp=int(tp), fp=int(fp), fn=int(fn), tn=int(tn)),
        n_views=n,
    )
