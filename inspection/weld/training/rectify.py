"""The weld-centred ROI of one view, rectified: crops, the ROI's pinhole camera, maps back.

The weld paper (Sec. 3) geometrically corrects each raw frame "so that subsequent
processing operates on rectified images that follow the pinhole model" of its Eq. (1) and
(2), then crops the weld-centred area of interest. :class:`RectifiedRoi` is that crop for
one calibrated camera:

- the window is :func:`inspection.weld.lifting.roi.weld_roi` of the CAD seams projected by
  the distortion-free camera (so it is a rectangle in *ideal* pixels), grown to a multiple
  of ``multiple`` px;
- :meth:`RectifiedRoi.rectify` resamples a raw image (or label mask, or depth map) into it
  with ``cv2.remap`` (maps from ``cv2.initUndistortRectifyMap`` with the principal point
  moved to the window);
- :attr:`RectifiedRoi.roi_camera` is the window's own pinhole camera (zero distortion,
  ``K`` shifted), so projecting into the crop or casting rays from its pixels is plain
  Eq. (1) / (2) on a :class:`~inspection.weld.camera.Camera`;
- :meth:`RectifiedRoi.to_raw` resamples per-pixel values of the crop (class
  probabilities) back onto the raw pixel grid, which is what records-v1 masks are in.

The maps depend only on the camera and the CAD, so a caller builds one per (calibration,
CAD) and reuses it for every capture.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

import cv2
import numpy as np

from inspection.weld.camera import Camera, undistort_pixels
from inspection.weld.lifting.roi import weld_roi

__all__ = ["DEFAULT_ROI_MARGIN_MM", "RectifiedRoi", "rectified_roi"]

#: Margin around the projected beads (mm on the part). Scratches are defects wherever
#: they run, not only on the beads: in simulated archives about 15 % of the scratch pixels
#: of the top view lie more than 3 mm from every seam, none more than 8 mm.
DEFAULT_ROI_MARGIN_MM = 8.0

_INTERPOLATION = {"linear": cv2.INTER_LINEAR, "nearest": cv2.INTER_NEAREST}


@dataclass(frozen=True, eq=False)
class RectifiedRoi:
    """The rectified weld ROI of one camera and the maps between it and the raw image.

    Attributes
    ----------
    camera : Camera
        The calibrated (raw, distorted) camera.
    x0, y0 : int
        Top-left pixel of the window in the camera's full *ideal* (undistorted) image.
    width, height : int
        Window size, px.
    map_x, map_y : ndarray of shape (height, width), float32
        Raw pixel coordinates of each window pixel (for ``cv2.remap``).
    raw_box : tuple of 4 int
        ``(x0, y0, x1, y1)``, inclusive: the raw pixels the window covers (clipped to the
        raw image).
    inv_x, inv_y : ndarray of shape (y1 - y0 + 1, x1 - x0 + 1), float32
        Window coordinates of each raw pixel of ``raw_box`` (for ``cv2.remap`` back).
    """

    camera: Camera
    x0: int
    y0: int
    width: int
    height: int
    map_x: np.ndarray
    map_y: np.ndarray
    raw_box: tuple[int, int, int, int]
    inv_x: np.ndarray
    inv_y: np.ndarray

    @property
    def name(self) -> str:
        """The camera name."""
        return self.camera.name

    @property
    def shape(self) -> tuple[int, int]:
        """``(height, width)`` of the window."""
        return (self.height, self.width)

    @property
    def roi_camera(self) -> Camera:
        """The window's pinhole camera: same pose, ``K`` with the principal point moved to the
        window, no distortion, ``image_size = (width, height)``.

        Window pixel ``(u, v)`` (OpenCV convention) is the ray of Eq. (2) of this camera;
        Eq. (1) with it gives window pixels.
        """
        K = self.camera.K.copy()
        K[0, 2] -= self.x0
        K[1, 2] -= self.y0
        return Camera(
            self.camera.name,
            K,
            np.zeros(5),
            self.camera.R,
            self.camera.t,
            (self.width, self.height),
        )

    def rectify(
        self,
        image: np.ndarray,
        *,
        interpolation: Literal["linear", "nearest"] = "linear",
        fill: float = 0,
    ) -> np.ndarray:
        """Resample a raw image of this camera into the rectified window.

        Parameters
        ----------
        image : ndarray of shape (H, W) or (H, W, C)
            Raw frame (any dtype OpenCV remaps: uint8, uint16, float32), at the camera's
            ``image_size``.
        interpolation : {"linear", "nearest"}
            Bilinear for images, nearest for label masks and depth maps (no mixing of
            classes or of depths across an occluding edge).
        fill : float
            Value of window pixels whose raw position is outside the raw image.

        Returns
        -------
        ndarray of shape (height, width[, C]), the dtype of ``image``
        """
        image = np.asarray(image)
        w, h = self.camera.image_size
        if image.shape[:2] != (h, w):
            raise ValueError(
                f"camera {self.name!r}: image is {image.shape[1]}x{image.shape[0]} px, the "
                f"calibration's image_size is {w}x{h}"
            )
        if interpolation not in _INTERPOLATION:
            raise ValueError(f"interpolation must be 'linear' or 'nearest', got {interpolation!r}")
        return cv2.remap(
            image,
            self.map_x,
            self.map_y,
            _INTERPOLATION[interpolation],
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=fill,
        )

    def valid(self) -> np.ndarray:
        """(height, width) bool: window pixels whose raw position lies inside the raw image."""
        w, h = self.camera.image_size
        return (
            (self.map_x >= -0.5)
            & (self.map_x <= w - 0.5)
            & (self.map_y >= -0.5)
            & (self.map_y <= h - 0.5)
        )

    def to_raw(self, values: np.ndarray, *, fill: Sequence[float] | float = 0.0) -> np.ndarray:
        """Resample per-pixel values of the window onto the raw pixel grid (bilinear).

        Parameters
        ----------
        values : ndarray of shape (height, width) or (C, height, width), float32
            E.g. class probabilities (C = 3) or a confidence map, in window pixels.
        fill : float or sequence of C float
            Value of raw pixels outside the window (e.g. ``(1, 0, 0)``: background for
            probabilities).

        Returns
        -------
        ndarray of shape (H, W) or (C, H, W), float32, at the camera's ``image_size``
            A convex combination of window values inside the window, so probabilities stay
            probabilities.
        """
        box_values = self.to_raw_box(values, fill=fill)
        planar = box_values.ndim == 2
        v = box_values[None] if planar else box_values
        fills = np.broadcast_to(np.asarray(fill, dtype=np.float64), (v.shape[0],))
        w, h = self.camera.image_size
        out = np.empty((v.shape[0], h, w), np.float32)
        out[:] = fills[:, None, None]
        bx0, by0, bx1, by1 = self.raw_box
        out[:, by0 : by1 + 1, bx0 : bx1 + 1] = v
        return out[0] if planar else out

    def to_raw_box(self, values: np.ndarray, *, fill: Sequence[float] | float = 0.0) -> np.ndarray:
        """:meth:`to_raw` on the raw pixels of ``raw_box`` only (every raw pixel outside it
        is ``fill``): what a caller that decides per pixel needs, without the full frame.

        Returns
        -------
        ndarray of shape (by1 - by0 + 1, bx1 - bx0 + 1) or (C, ...), float32
            Rows ``by0..by1`` and columns ``bx0..bx1`` of the raw grid (``raw_box``).
        """
        v = np.asarray(values, dtype=np.float32)
        planar = v.ndim == 2
        if planar:
            v = v[None]
        if v.ndim != 3 or v.shape[1:] != self.shape:
            raise ValueError(
                f"values must have shape ({self.height}, {self.width}) or (C, {self.height}, "
                f"{self.width}) (the window), got {np.asarray(values).shape}"
            )
        channels = v.shape[0]
        fills = np.broadcast_to(np.asarray(fill, dtype=np.float64), (channels,))
        bx0, by0, bx1, by1 = self.raw_box
        out = np.empty((channels, by1 - by0 + 1, bx1 - bx0 + 1), np.float32)
        # cv2.remap handles at most 4 channels per call.
        for start in range(0, channels, 4):
            part = np.ascontiguousarray(v[start : start + 4].transpose(1, 2, 0))
            border = tuple(float(f) for f in fills[start : start + 4]) + (0.0,) * 4
            res = cv2.remap(
                part,
                self.inv_x,
                self.inv_y,
                cv2.INTER_LINEAR,
                borderMode=cv2.BORDER_CONSTANT,
                borderValue=border[:4],
            )
            out[start : start + 4] = res.reshape(res.shape[0], res.shape[1], -1).transpose(2, 0, 1)
        return out[0] if planar else out

    def raw_to_window(self, pixels: Any) -> np.ndarray:
        """Window coordinates of raw pixel coordinates, (n, 2) float64 (undistorted, shifted)."""
        ideal = undistort_pixels(pixels, self.camera)
        return ideal - np.array([self.x0, self.y0], dtype=np.float64)


def _grow(lo: int, hi: int, size: int, multiple: int, limit: int) -> tuple[int, int]:
    """Grow ``[lo, hi]`` (inclusive) to a length that is a multiple, inside ``[0, limit)``."""
    length = hi - lo + 1
    target = -(-length // multiple) * multiple
    target = min(target, (limit // multiple) * multiple) if limit >= multiple else limit
    extra = target - length
    lo = max(0, lo - extra // 2)
    hi = lo + target - 1
    if hi > limit - 1:
        hi = limit - 1
        lo = max(0, hi - target + 1)
    return lo, hi


def rectified_roi(
    camera: Camera,
    seams_mm: Sequence[Any],
    *,
    widths_mm: Sequence[float] | None = None,
    margin_mm: float = DEFAULT_ROI_MARGIN_MM,
    multiple: int = 4,
) -> RectifiedRoi:
    """The rectified weld ROI of one camera (see the module docstring).

    Parameters
    ----------
    camera : Camera
        Calibrated raw camera.
    seams_mm : sequence of (k, 3) float
        CAD weld seam centre lines, module frame (archive-v1 ``weld_seams[].polyline_mm``).
    widths_mm : sequence of float, optional
        Bead width of each seam.
    margin_mm : float
        Margin around the beads on the part.
    multiple : int
        Width and height are made multiples of this (so that processing scales 1/2 and 1/4
        give whole pixels); the window grows symmetrically and stays inside the image.

    Returns
    -------
    RectifiedRoi

    Raises
    ------
    ValueError
        No seam projects into the camera's image.
    """
    if multiple < 1:
        raise ValueError(f"multiple must be >= 1, got {multiple}")
    ideal = camera.with_intrinsics(camera.K, np.zeros(5))
    roi = weld_roi(ideal, seams_mm, widths_mm=widths_mm, margin_mm=margin_mm)
    if roi.empty:
        raise ValueError(
            f"camera {camera.name!r}: no CAD weld seam projects into its {camera.width}x"
            f"{camera.height} image; check the calibration's pose and the CAD's weld_seams"
        )
    x0, x1 = _grow(roi.x0, roi.x1, camera.width, multiple, camera.width)
    y0, y1 = _grow(roi.y0, roi.y1, camera.height, multiple, camera.height)
    width, height = x1 - x0 + 1, y1 - y0 + 1
    K_roi = camera.K.copy()
    K_roi[0, 2] -= x0
    K_roi[1, 2] -= y0
    map_x, map_y = cv2.initUndistortRectifyMap(
        camera.K, camera.dist, None, K_roi, (width, height), cv2.CV_32FC1
    )
    W, H = camera.image_size
    bx0 = int(np.clip(np.floor(map_x.min()), 0, W - 1))
    bx1 = int(np.clip(np.ceil(map_x.max()), 0, W - 1))
    by0 = int(np.clip(np.floor(map_y.min()), 0, H - 1))
    by1 = int(np.clip(np.ceil(map_y.max()), 0, H - 1))
    cols, rows = np.meshgrid(np.arange(bx0, bx1 + 1), np.arange(by0, by1 + 1))
    raw_px = np.column_stack([cols.ravel(), rows.ravel()]).astype(np.float64)
    window = undistort_pixels(raw_px, camera) - np.array([x0, y0], dtype=np.float64)
    inv_x = window[:, 0].reshape(rows.shape).astype(np.float32)
    inv_y = window[:, 1].reshape(rows.shape).astype(np.float32)
    for arr in (map_x, map_y, inv_x, inv_y):
        arr.setflags(write=False)
    return RectifiedRoi(
        camera, x0, y0, width, height, map_x, map_y, (bx0, by0, bx1, by1), inv_x, inv_y
    )
