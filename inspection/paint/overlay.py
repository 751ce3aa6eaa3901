"""Overlay images for people: detections drawn on a derivative or raw segment image."""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from inspection.paint._validate import check_image
from inspection.paint.segment import SegmentDefect

__all__ = ["overlay_detections"]

_LOW = np.array([255, 220, 0], np.float64)  # RGB: yellow for confidence 0.5
_HIGH = np.array([255, 0, 0], np.float64)  # red for confidence 1.0


def _display_grey(image: np.ndarray) -> np.ndarray:
    """Any one-channel image as uint8 for display (floats: 1-99 % percentile stretch)."""
    if image.dtype == np.uint8:
        return image
    if image.dtype == np.uint16:
        return (image >> 8).astype(np.uint8)
    x = np.asarray(image, np.float32)
    finite = x[np.isfinite(x)]
    if finite.size == 0:
        return np.zeros(x.shape, np.uint8)
    lo, hi = np.percentile(finite, [1, 99])
    span = float(hi - lo) if hi > lo else 1.0
    y = np.nan_to_num((x - lo) * (255.0 / span), nan=0.0)
    return np.clip(y, 0, 255).astype(np.uint8)


def overlay_detections(image: np.ndarray, defects: Sequence[SegmentDefect]) -> np.ndarray:
    """Draw detections (box, centroid, index) on a segment image.

    Parameters
    ----------
    image : ndarray of shape (H, W)
        A raw fringe image (uint8/uint16) or a float map such as the phase derivative
        (stretched between its 1st and 99th percentiles).
    defects : sequence of SegmentDefect
        Drawn as boxes (a 2 px margin around ``bbox_px``) coloured from yellow (confidence
        0.5) to red (1.0), a cross at the centroid and the 1-based index.

    Returns
    -------
    ndarray of shape (H, W, 3), uint8, RGB
    """
    check_image(image, "image")
    grey = _display_grey(image)
    rgb = cv2.cvtColor(grey, cv2.COLOR_GRAY2RGB)
    h, w = grey.shape
    for i, d in enumerate(defects, start=1):
        a = float(np.clip((d.confidence - 0.5) * 2.0, 0.0, 1.0))
        colour = tuple(int(c) for c in (1 - a) * _LOW + a * _HIGH)
        x0, y0, x1, y1 = d.bbox_px
        cv2.rectangle(
            rgb,
            (max(0, x0 - 2), max(0, y0 - 2)),
            (min(w - 1, x1 + 2), min(h - 1, y1 + 2)),
            colour,
            1,
        )
        cx, cy = (int(round(v)) for v in d.centroid_px)
        cv2.drawMarker(rgb, (cx, cy), colour, cv2.MARKER_CROSS, 6, 1)
        cv2.putText(
            rgb,
            str(i),
            (max(0, x0 - 2), max(10, y0 - 4)),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.35,
            colour,
            1,
            cv2.LINE_AA,
        )
    return rgb
