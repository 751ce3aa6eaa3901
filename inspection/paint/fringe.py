"""Fringe-region segmentation (paint paper, section 3.2).

The camera sees the screen's fringes only where the reflected ray lands on the screen and
the part is present. The paper thresholds the phase-map-derivative image, smooths the
result with a Gaussian kernel, erodes it and keeps blobs by size. Here the threshold is on
the fringe *modulation* ``B`` (the strongest cue: no fringes, no modulation; the derivative
of a noise phase is noisy but not reliably large), and saturated pixels, where the fringe
model no longer holds, are excluded too. Smoothing, erosion and size selection are as in
the paper.
"""

from __future__ import annotations

import cv2
import numpy as np

from inspection.paint._validate import check_image

__all__ = ["fringe_region", "saturated_pixels"]


def saturated_pixels(images, level: float) -> np.ndarray:
    """Pixels where any frame reaches ``level`` times the images' full scale.

    Parameters
    ----------
    images : sequence of N ndarrays of shape (H, W), uint8 or uint16
        Checked fringe images (see :func:`inspection.paint._validate.check_images`).
    level : float
        Fraction of full scale (255 for uint8, 65535 for uint16) counted as saturated.

    Returns
    -------
    ndarray of shape (H, W), uint8
        255 where saturated, 0 elsewhere (OpenCV mask convention).
    """
    full_scale = np.iinfo(images[0].dtype).max
    brightest = images[0].copy()
    for im in images[1:]:
        cv2.max(brightest, im, dst=brightest)
    threshold = max(0.0, level * full_scale - 0.5)
    _, mask = cv2.threshold(brightest, threshold, 255, cv2.THRESH_BINARY)
    return mask.astype(np.uint8, copy=False)


def fringe_region(
    modulation: np.ndarray,
    *,
    full_scale: float,
    saturated_fraction: np.ndarray | None = None,
    min_modulation: float = 0.02,
    rel_modulation: float = 0.25,
    max_saturated_fraction: float = 0.02,
    smooth_sigma_px: float = 6.0,
    erode_px: float = 6.0,
    min_area_fraction: float = 0.01,
) -> np.ndarray:
    """Mask of the fringe-projected region: threshold, smooth, erode, select by size.

    Parameters
    ----------
    modulation : ndarray of shape (h, w), float
        Fringe modulation ``B`` in grey levels, at any resolution (usually a coarse grid);
        every pixel length below is in pixels of this grid.
    full_scale : float
        Full scale of the images (255 or 65535).
    saturated_fraction : ndarray of shape (h, w), float in [0, 1], optional
        Share of saturated pixels per grid cell.
    min_modulation : float
        Absolute floor of ``B`` as a fraction of ``full_scale``.
    rel_modulation : float
        Relative floor of ``B`` as a fraction of its 95th percentile over the image.
    max_saturated_fraction : float
        Cells with a larger saturated share are not fringe region.
    smooth_sigma_px : float
        Gaussian sigma smoothing the thresholded mask (px of this grid); 0 disables.
    erode_px : float
        Erosion radius (px of this grid); the image border counts as outside.
    min_area_fraction : float
        Blobs smaller than this fraction of the image are dropped.

    Returns
    -------
    ndarray of shape (h, w), bool
        True inside the fringe region.
    """
    b = check_image(modulation, "modulation").astype(np.float32, copy=False)
    h, w = b.shape
    p95 = float(np.percentile(b, 95)) if b.size else 0.0
    floor = max(min_modulation * full_scale, rel_modulation * p95)
    mask = (b > floor).astype(np.float32)
    if saturated_fraction is not None:
        sat = check_image(saturated_fraction, "saturated_fraction")
        if sat.shape != b.shape:
            raise ValueError(
                f"saturated_fraction: shape {sat.shape} differs from modulation {b.shape}"
            )
        mask[sat > max_saturated_fraction] = 0.0
    if smooth_sigma_px > 0:
        mask = cv2.GaussianBlur(mask, (0, 0), smooth_sigma_px, borderType=cv2.BORDER_REPLICATE)
    binary = (mask > 0.5).astype(np.uint8)
    r = int(round(erode_px))
    if r > 0:
        kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
        binary = cv2.erode(binary, kernel, borderType=cv2.BORDER_CONSTANT, borderValue=0)
    n, labels, stats, _ = cv2.connectedComponentsWithStats(binary, connectivity=8)
    keep = np.zeros(n, bool)
    keep[1:] = stats[1:, cv2.CC_STAT_AREA] >= min_area_fraction * h * w
    return keep[labels]
