"""Defect attributes (paint paper, section 3.4): fuse close-by detections, then measure.

"Close by defects are first fused by a morphological dilation operation. Later on, a
contour-finding operation is performed to separate different defects", and size, bounding
region and centroid are computed per defect. The connected components of the dilated pool
are exactly the filled outer contours of the paper (holes included), so components are
used; each defect's attributes are measured on its own pool pixels, not on the dilation.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from inspection.paint._validate import check_image, check_same_shape

__all__ = ["Candidate", "fused_candidates", "weighted_centroid", "confidence_over_threshold"]


@dataclass(frozen=True)
class Candidate:
    """A pool member in a region of interest (ROI pixel frame, OpenCV convention).

    Its masks are stored on its own window (the bounding box of its fused region), so
    the work per member follows its size, not the size of the region of interest.

    Attributes
    ----------
    window : (slice, slice)
        Rows and columns of the member's window in the ROI.
    pixels : ndarray of shape (wh, ww), bool
        Its footprint, on the window: pool pixels above the extent threshold and the
        footprint fraction of its peak; area, bounding box and centroid are measured on
        them.
    region : ndarray of shape (wh, ww), bool
        Its fused region (the dilation that joined the pixels), on the window.
    area_px : int
        Number of ``pixels``.
    bbox_px : (int, int, int, int)
        Inclusive ``[x0, y0, x1, y1]`` of ``pixels`` (ROI frame).
    centroid_px : (float, float)
        ``(x, y)``, mean of ``pixels`` weighted by their score (ROI frame).
    peak : float
        Largest score (sigmas).
    peak_yx : (int, int)
        Row and column of the peak (ROI frame).
    """

    window: tuple[slice, slice]
    pixels: np.ndarray
    region: np.ndarray
    area_px: int
    bbox_px: tuple[int, int, int, int]
    centroid_px: tuple[float, float]
    peak: float
    peak_yx: tuple[int, int]

    @property
    def origin(self) -> tuple[int, int]:
        """``(x, y)`` of the window's top-left pixel in the ROI."""
        return self.window[1].start, self.window[0].start

    def upscaled(self, factor: int) -> Candidate:
        """This member, found on a grid of ``factor`` x ``factor`` px blocks, on the pixel
        grid: masks repeated per block, coordinates of block centres."""
        f = int(factor)
        if f == 1:
            return self
        rows, cols = self.window
        x0, y0, x1, y1 = self.bbox_px
        cx, cy = self.centroid_px
        return Candidate(
            window=(slice(rows.start * f, rows.stop * f), slice(cols.start * f, cols.stop * f)),
            pixels=self.pixels.repeat(f, 0).repeat(f, 1),
            region=self.region.repeat(f, 0).repeat(f, 1),
            area_px=self.area_px * f * f,
            bbox_px=(x0 * f, y0 * f, x1 * f + f - 1, y1 * f + f - 1),
            centroid_px=((cx + 0.5) * f - 0.5, (cy + 0.5) * f - 0.5),
            peak=self.peak,
            peak_yx=(self.peak_yx[0] * f + f // 2, self.peak_yx[1] * f + f // 2),
        )

    def overlaps(self, other: Candidate) -> bool:
        """Whether the fused regions of two members of one ROI share a pixel."""
        (ar, ac), (br, bc) = self.window, other.window
        r0, r1 = max(ar.start, br.start), min(ar.stop, br.stop)
        c0, c1 = max(ac.start, bc.start), min(ac.stop, bc.stop)
        if r0 >= r1 or c0 >= c1:
            return False
        a = self.region[r0 - ar.start : r1 - ar.start, c0 - ac.start : c1 - ac.start]
        b = other.region[r0 - br.start : r1 - br.start, c0 - bc.start : c1 - bc.start]
        return bool((a & b).any())


def fused_candidates(
    score: np.ndarray,
    mask: np.ndarray,
    *,
    threshold: float,
    extent_ratio: float = 0.5,
    fuse_px: int = 4,
    footprint_fraction: float = 0.0,
) -> list[Candidate]:
    """Pool members of a score map: hysteresis threshold, fuse by dilation, measure.

    A pool member is a fused group of pixels above ``extent_ratio * threshold`` that
    contains at least one pixel at or above ``threshold`` (hysteresis, as in Canny).

    Parameters
    ----------
    score : ndarray of shape (h, w), float32
        Departure score in noise sigmas.
    mask : ndarray of shape (h, w), bool
        Where pool members may lie (the fringe region).
    threshold : float
        Seed threshold (sigmas).
    extent_ratio : float
        Extent threshold as a fraction of ``threshold``.
    fuse_px : int
        Radius of the elliptical dilation fusing close-by detections (0: no fusing).
    footprint_fraction : float
        The attributes (area, bounding box, centroid) are measured on the member's pixels
        whose score is at least this fraction of its peak (and above the extent threshold),
        so that the measured size follows the defect, not its contrast: a strong defect's
        faint tails above the noise-based extent threshold are not counted.

    Returns
    -------
    list of Candidate
        In order of their first pixel (row-major).
    """
    score = check_image(score, "score")
    check_same_shape([score, mask], ["score", "mask"])
    extent = (score >= extent_ratio * threshold) & mask
    if not extent.any():
        return []
    ext_u8 = extent.astype(np.uint8)
    r = int(fuse_px)
    fused = (
        ext_u8
        if r <= 0
        else cv2.dilate(
            ext_u8, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
        )
    )
    n, labels, stats, _ = cv2.connectedComponentsWithStats(fused, connectivity=8)
    # only components holding a seed (a pixel at or above the threshold) are members;
    # find them in one vectorised pass instead of visiting every component
    seeded = np.unique(labels[(score >= threshold) & extent])
    out: list[Candidate] = []
    for i in seeded[seeded > 0].tolist():
        bx, by, bw, bh = (int(v) for v in stats[i, :4])
        win = (slice(by, by + bh), slice(bx, bx + bw))
        region = labels[win] == i
        sc = score[win]
        pixels = region & extent[win]
        ys, xs = np.nonzero(pixels)
        if ys.size == 0:
            continue
        vals = sc[ys, xs].astype(np.float64)
        j = int(np.argmax(vals))
        peak = float(vals[j])
        if peak < threshold:
            continue
        peak_yx = (int(ys[j]) + by, int(xs[j]) + bx)
        if footprint_fraction > 0:
            core = vals >= footprint_fraction * peak
            pixels = np.zeros_like(pixels)
            ys, xs, vals = ys[core], xs[core], vals[core]
            pixels[ys, xs] = True
        wsum = float(vals.sum())
        out.append(
            Candidate(
                window=win,
                pixels=pixels,
                region=region,
                area_px=int(ys.size),
                bbox_px=(
                    int(xs.min()) + bx,
                    int(ys.min()) + by,
                    int(xs.max()) + bx,
                    int(ys.max()) + by,
                ),
                centroid_px=(
                    float(np.dot(vals, xs) / wsum) + bx,
                    float(np.dot(vals, ys) / wsum) + by,
                ),
                peak=peak,
                peak_yx=peak_yx,
            )
        )
    return out


def weighted_centroid(pixels: np.ndarray, weights: np.ndarray) -> tuple[float, float]:
    """``(x, y)`` mean of the ``pixels`` (bool mask) weighted by ``weights`` (>= 0, same shape).

    Falls back to the unweighted mean where the weights on ``pixels`` sum to zero.
    """
    check_same_shape([pixels, weights], ["pixels", "weights"])
    ys, xs = np.nonzero(pixels)
    if ys.size == 0:
        raise ValueError("pixels: empty mask, no centroid")
    w = np.asarray(weights, np.float64)[ys, xs]
    total = float(w.sum())
    if not total > 0:
        return float(xs.mean()), float(ys.mean())
    return float(np.dot(w, xs) / total), float(np.dot(w, ys) / total)


def confidence_over_threshold(score: float, threshold: float) -> float:
    """Confidence in [0, 1] from a detection's strength over its threshold.

    ``1 / (1 + (threshold / score) ** 2)``: 0.5 exactly at the threshold (a decision near
    the threshold), 0.8 at twice and 0.9 at three times the threshold, 1 in the limit;
    scale-free, so it means the same at every threshold setting.
    """
    if score <= 0:
        return 0.0
    if not np.isfinite(threshold):
        return 0.0
    return float(1.0 / (1.0 + (threshold / score) ** 2))
