"""Resizing of ROIs and labels to the network's processing scale, shared by training and
inference so that both see the same pixels.

The network processes each weld ROI at ``model.input_scale`` (0.5 by default). Images are
reduced with ``cv2.INTER_AREA`` (pixel-area averaging: a 2 px scratch keeps at least half
its contrast instead of being skipped by point sampling). Labels are reduced by class area
fraction with a low threshold for the defect classes, so that a thin defect keeps a label
line at the reduced scale (nearest-neighbour sampling would break it into dashes).
"""

from __future__ import annotations

import cv2
import numpy as np
import torch

__all__ = ["downscale_labels", "image_to_tensor", "resize_rgb"]


def _target_size(shape: tuple[int, int], scale: float) -> tuple[int, int]:
    """(width, height) for cv2 after scaling (H, W) by ``scale``, at least 1 px."""
    if not 0.0 < scale <= 1.0:
        raise ValueError(f"scale must be in (0, 1], got {scale}")
    return max(1, round(shape[1] * scale)), max(1, round(shape[0] * scale))


def resize_rgb(image: np.ndarray, scale: float) -> np.ndarray:
    """Reduce an RGB image by ``scale`` with pixel-area averaging.

    Parameters
    ----------
    image : ndarray of shape (H, W, 3), uint8
    scale : float in (0, 1]

    Returns
    -------
    ndarray of shape (round(H * scale), round(W * scale), 3), uint8
        The input itself when ``scale`` is 1.
    """
    image = np.asarray(image)
    if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
        raise ValueError(
            f"image must be an (H, W, 3) uint8 RGB array, got shape {image.shape} dtype {image.dtype}"
        )
    if scale == 1.0:
        return image
    return cv2.resize(image, _target_size(image.shape[:2], scale), interpolation=cv2.INTER_AREA)


def image_to_tensor(image: np.ndarray) -> torch.Tensor:
    """(H, W, 3) uint8 RGB -> contiguous (3, H, W) float32 tensor in [0, 1]."""
    image = np.asarray(image)
    if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
        raise ValueError(
            f"image must be an (H, W, 3) uint8 RGB array, got shape {image.shape} dtype {image.dtype}"
        )
    return torch.from_numpy(np.ascontiguousarray(image.transpose(2, 0, 1))).float().div_(255.0)


def downscale_labels(
    labels: np.ndarray,
    scale: float,
    *,
    num_classes: int = 3,
    defect_fraction: float = 0.25,
    ignore_index: int = 255,
) -> np.ndarray:
    """Reduce a label mask by ``scale``, keeping thin defects connected.

    Each output pixel takes the defect class (1 .. num_classes-1) with the largest area
    fraction of its footprint if that fraction is at least ``defect_fraction``; otherwise
    ``ignore_index`` if at least half its footprint is ignored; otherwise background (0).

    Parameters
    ----------
    labels : ndarray of shape (H, W), uint8
        0 background, 1 scratch, 2 missing weld, ``ignore_index`` not annotated.
    scale : float in (0, 1]

    Returns
    -------
    ndarray of shape (round(H * scale), round(W * scale)), uint8
    """
    labels = np.asarray(labels)
    if labels.ndim != 2 or labels.dtype != np.uint8:
        raise ValueError(
            f"labels must be an (H, W) uint8 mask, got shape {labels.shape} dtype {labels.dtype}"
        )
    valid = (labels < num_classes) | (labels == ignore_index)
    if not valid.all():
        raise ValueError(
            f"labels hold values {sorted(set(np.unique(labels[~valid]).tolist()))} outside 0..{num_classes - 1} and {ignore_index}"
        )
    if scale == 1.0:
        return labels.copy()
    size = _target_size(labels.shape, scale)

    def fraction(mask: np.ndarray) -> np.ndarray:
        return cv2.resize(mask.astype(np.float32), size, interpolation=cv2.INTER_AREA)

    out = np.zeros((size[1], size[0]), np.uint8)
    out[fraction(labels == ignore_index) >= 0.5] = ignore_index
    best = np.zeros(out.shape, np.float32)
    for cls in range(1, num_classes):
        f = fraction(labels == cls)
        take = (f >= defect_fraction) & (f > best)
        out[take] = cls
        best = np.where(take, f, best)
    return out
