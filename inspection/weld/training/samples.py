"""From raw arrays of one capture to the training views of :mod:`.batches`.

:func:`rectify_view` resamples a raw frame, its label mask and (optionally) its depth map
into the rectified weld window at full resolution (where synthetic defects are painted);
:func:`scale_view` reduces the window to the network's processing scale with the same
resizing the predictors use (:func:`inspection.weld.nn.preprocess.resize_rgb` for the
image, :func:`~inspection.weld.nn.preprocess.downscale_labels` for the labels, which keeps
thin scratches connected).
"""

from __future__ import annotations

import cv2
import numpy as np

from inspection.weld.nn.losses import IGNORE_INDEX
from inspection.weld.nn.preprocess import downscale_labels, resize_rgb
from inspection.weld.training.batches import TrainingView
from inspection.weld.training.geometry import scaled_shape
from inspection.weld.training.rectify import RectifiedRoi

__all__ = ["WindowArrays", "rectify_view", "scale_view"]


class WindowArrays(tuple):
    """``(image, labels, depth_mm)`` of one view in its rectified window (full resolution)."""

    __slots__ = ()

    def __new__(cls, image: np.ndarray, labels: np.ndarray, depth_mm: np.ndarray):
        return super().__new__(cls, (image, labels, depth_mm))

    @property
    def image(self) -> np.ndarray:
        return self[0]

    @property
    def labels(self) -> np.ndarray:
        return self[1]

    @property
    def depth_mm(self) -> np.ndarray:
        return self[2]


def rectify_view(
    roi: RectifiedRoi,
    image: np.ndarray,
    labels: np.ndarray,
    depth_mm: np.ndarray | None = None,
) -> WindowArrays:
    """Rectify one raw view, its labels and depth into the weld window.

    Parameters
    ----------
    roi : RectifiedRoi
    image : ndarray of shape (H, W, 3), uint8, RGB
        Raw frame at the camera's ``image_size``.
    labels : ndarray of shape (H, W), uint8
        Raw-pixel class mask (archive-v1: 0, 1, 2).
    depth_mm : ndarray of shape (H, W), float, optional
        Raw-pixel camera-frame depth, NaN (or 0) where unknown.

    Returns
    -------
    WindowArrays
        ``image`` (h, w, 3) uint8 (bilinear), ``labels`` (h, w) uint8 (nearest; 255 where
        the window reaches past the raw image), ``depth_mm`` (h, w) float32 (nearest; NaN
        unknown).
    """
    image = np.asarray(image)
    labels = np.asarray(labels)
    if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
        raise ValueError(
            f"camera {roi.name!r}: image must be (H, W, 3) uint8 RGB, got {image.shape} {image.dtype}"
        )
    if labels.shape != image.shape[:2] or labels.dtype != np.uint8:
        raise ValueError(
            f"camera {roi.name!r}: labels must be (H, W) uint8 like the image "
            f"{image.shape[:2]}, got {labels.shape} {labels.dtype}"
        )
    img_w = roi.rectify(image, interpolation="linear")
    lab_w = roi.rectify(labels, interpolation="nearest")
    lab_w[~roi.valid()] = IGNORE_INDEX
    if depth_mm is None:
        dep_w = np.full(roi.shape, np.nan, np.float32)
    else:
        d = np.asarray(depth_mm, dtype=np.float32)
        if d.shape != image.shape[:2]:
            raise ValueError(
                f"camera {roi.name!r}: depth map is {d.shape}, the image {image.shape[:2]}"
            )
        d = np.where(np.isfinite(d) & (d > 0), d, np.nan).astype(np.float32)
        dep_w = roi.rectify(d, interpolation="nearest", fill=np.nan)
    return WindowArrays(img_w, lab_w, dep_w)


def scale_view(window: WindowArrays, scale: float) -> TrainingView:
    """Reduce a rectified window to the processing scale.

    Parameters
    ----------
    window : WindowArrays
        From :func:`rectify_view` (possibly with synthetic defects painted in).
    scale : float in (0, 1]

    Returns
    -------
    TrainingView
        Of shape :func:`~inspection.weld.training.geometry.scaled_shape` of the window.
    """
    shape = scaled_shape(window.labels.shape, scale)
    image = resize_rgb(window.image, scale)
    labels = downscale_labels(window.labels, scale, ignore_index=IGNORE_INDEX)
    if scale == 1.0:
        depth = window.depth_mm.astype(np.float32, copy=True)
    else:
        depth = cv2.resize(window.depth_mm, (shape[1], shape[0]), interpolation=cv2.INTER_NEAREST)
    return TrainingView(np.ascontiguousarray(image), labels, depth.astype(np.float32))
