"""The weld-centred region of interest of each view, from the CAD seams' projection.

The weld paper (Sec. 3 and 5) crops "the weld-centred area of interest" from each
rectified frame before segmentation: a fixed window of about 400 x 2200 px at the full
5 MP resolution. :func:`weld_roi` derives that window from the geometry instead of fixing
it: the bounding rectangle of the CAD weld seams projected into the view (Eq. 1, lens
distortion included, so the rectangle is in raw pixels), widened by the seams' bead width
and a margin for the fixture's pose tolerance, clipped to the image.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from inspection.weld.camera import Camera, points_to_camera, project_points
from inspection.weld.lifting._arrays import as_points

__all__ = ["Roi", "weld_roi"]


@dataclass(frozen=True)
class Roi:
    """A pixel rectangle ``[x0, y0, x1, y1]``, inclusive, in raw pixels of one view.

    ``empty`` is True when no seam projects into the image (then the numbers are 0).
    """

    x0: int
    y0: int
    x1: int
    y1: int
    empty: bool = False

    @property
    def width(self) -> int:
        return 0 if self.empty else self.x1 - self.x0 + 1

    @property
    def height(self) -> int:
        return 0 if self.empty else self.y1 - self.y0 + 1

    def slices(self) -> tuple[slice, slice]:
        """``(rows, cols)`` slices that crop an (H, W[, C]) image to the rectangle."""
        if self.empty:
            return slice(0, 0), slice(0, 0)
        return slice(self.y0, self.y1 + 1), slice(self.x0, self.x1 + 1)

    def to_list(self) -> list[int]:
        return [self.x0, self.y0, self.x1, self.y1]


def weld_roi(
    camera: Camera,
    seams_mm: Sequence[Any],
    *,
    widths_mm: Sequence[float] | None = None,
    margin_mm: float = 3.0,
    step_mm: float = 0.5,
) -> Roi:
    """The rectangle around the projected weld seams of one view, in raw pixels.

    Parameters
    ----------
    camera : Camera
    seams_mm : sequence of (k, 3) float
        Seam centre lines, module frame (archive-v1 ``weld_seams[].polyline_mm``).
    widths_mm : sequence of float, optional
        Bead width of each seam; default 0.
    margin_mm : float
        Added around the beads on the part (fixture tolerance, defects next to the seams).
    step_mm : float
        The seams are sampled at this spacing before projecting (curved seams).

    Returns
    -------
    Roi
        Clipped to the image; ``empty`` when no seam point projects into it.
    """
    widths = [0.0] * len(seams_mm) if widths_mm is None else [float(w) for w in widths_mm]
    if len(widths) != len(seams_mm):
        raise ValueError(f"widths_mm has {len(widths)} entries for {len(seams_mm)} seams")
    pts, pad = [], []
    for seam, w in zip(seams_mm, widths, strict=True):
        p = as_points(seam, 3, "seam polyline_mm")
        if len(p) >= 2:
            seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
            s = np.r_[0.0, np.cumsum(seg)]
            si = np.linspace(0.0, s[-1], max(2, int(np.ceil(s[-1] / step_mm)) + 1))
            p = np.column_stack([np.interp(si, s, p[:, d]) for d in range(3)])
        pts.append(p)
        pad.append(np.full(len(p), 0.5 * w + margin_mm))
    if not pts:
        return Roi(0, 0, 0, 0, empty=True)
    P = np.vstack(pts)
    r_mm = np.concatenate(pad)
    px = project_points(P, camera)
    depth = points_to_camera(P, camera)[:, 2]
    w, h = camera.image_size
    ok = np.all(np.isfinite(px), axis=1) & (depth > 0)
    r_px = np.where(ok, r_mm * camera.K[0, 0] / np.where(depth > 0, depth, 1.0), 0.0)
    inside = (
        ok
        & (px[:, 0] + r_px >= 0)
        & (px[:, 0] - r_px <= w - 1)
        & (px[:, 1] + r_px >= 0)
        & (px[:, 1] - r_px <= h - 1)
    )
    if not inside.any():
        return Roi(0, 0, 0, 0, empty=True)
    x0 = int(np.floor(np.min(px[inside, 0] - r_px[inside])))
    x1 = int(np.ceil(np.max(px[inside, 0] + r_px[inside])))
    y0 = int(np.floor(np.min(px[inside, 1] - r_px[inside])))
    y1 = int(np.ceil(np.max(px[inside, 1] + r_px[inside])))
    return Roi(max(0, x0), max(0, y0), min(w - 1, x1), min(h - 1, y1))
