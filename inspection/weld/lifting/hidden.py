"""Gaps no camera can see: one defect's pieces joined across a face hidden from every view.

A scratch that runs over a busbar, down the busbar's side turned away from both cameras
and on over the housing is seen as two pieces: each view's mask stops at the busbar's rim
and starts again below it. Nothing in the images joins them, and the fusion's joins (free
ends within ``join_gap_mm``, the spanning tree's 3 mm edges, the chord bridges of chains
that run on in the image through pixels without a 3-D point) are all too short or do not
apply, so the defect came out as two records (not continuous by metrics-v1) missing the
hidden stretch's length.

The CAD tells the two cases apart: a gap between two free ends that the cameras *see*
(in frame, unoccluded, within the grazing limit) and show no defect in is a gap between
two defects; a gap that no camera can see says nothing either way, and where the two
pieces run towards each other on either side of it they are one defect.
:func:`hidden_end_bridges` finds such pairs of free ends; the fusion then joins the pieces
on the chord (:func:`.fusion.fuse_curve`, ``end_bridges``), with the extra uncertainty of
any bridge (``bridge_sigma_fraction``).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from inspection.weld.camera import Camera, project_points
from inspection.weld.lifting.fusion import PointSet
from inspection.weld.lifting.raycast import CadSurface

__all__ = ["gap_seen_share", "hidden_end_bridges"]


def gap_seen_share(
    surface: CadSurface,
    cameras: Sequence[Camera],
    a_mm: np.ndarray,
    b_mm: np.ndarray,
    *,
    step_mm: float = 0.25,
    end_margin_mm: float = 0.3,
    max_incidence_deg: float = 85.0,
    tolerance_mm: float = 0.1,
) -> float:
    """Share of the surface between two points that at least one camera sees.

    The chord from ``a_mm`` to ``b_mm`` is sampled every ``step_mm`` (leaving out
    ``end_margin_mm`` at either end: the ends themselves are seen) and each sample is
    moved to its closest point on the CAD. A sample is seen by a camera when it projects
    inside the camera's frame, nothing lies in front of it
    (:meth:`CadSurface.visible_from`) and the camera looks at its triangle within
    ``max_incidence_deg`` of the normal (more grazing rays give no 3-D point either:
    :class:`.pipeline.RayCastLifter`).

    Parameters
    ----------
    surface : CadSurface
    cameras : sequence of Camera
        Module frame.
    a_mm, b_mm : (3,) float
        The two ends, module frame.
    step_mm, end_margin_mm, max_incidence_deg, tolerance_mm : float

    Returns
    -------
    float
        In [0, 1]; 1.0 when the chord is too short to hold a sample past the margins.
    """
    a = np.asarray(a_mm, dtype=np.float64).reshape(3)
    b = np.asarray(b_mm, dtype=np.float64).reshape(3)
    length = float(np.linalg.norm(b - a))
    inner = length - 2.0 * end_margin_mm
    if inner <= 0:
        return 1.0
    n = max(1, int(np.ceil(inner / step_mm)))
    s = end_margin_mm + (np.arange(n) + 0.5) * (inner / n)
    pts = a + (s / length)[:, None] * (b - a)
    on, _, tri = surface.nearest(pts)
    normals = surface.face_normals[np.asarray(tri, dtype=np.int64)]
    min_cos = float(np.cos(np.radians(max_incidence_deg)))
    seen = np.zeros(len(on), dtype=bool)
    for cam in cameras:
        uv = project_points(on, cam)
        w, h = cam.image_size
        ok = (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)
        view = cam.center[None, :] - on
        view /= np.maximum(np.linalg.norm(view, axis=1, keepdims=True), 1e-12)
        ok &= np.einsum("ij,ij->i", view, normals) >= min_cos
        if ok.any():
            idx = np.flatnonzero(ok)
            ok[idx] = surface.visible_from(on[idx], cam.center, tolerance_mm=tolerance_mm)
        seen |= ok
    return float(seen.mean())


def _outward(points: np.ndarray, end: int, reach_mm: float) -> np.ndarray:
    """Unit direction in which a point set leaves its first (0) or last (-1) point."""
    p = points if end == 0 else points[::-1]
    d = np.linalg.norm(p - p[0], axis=1)
    k = int(np.argmax(d >= reach_mm)) if (d >= reach_mm).any() else len(p) - 1
    t = p[0] - p[k]
    n = float(np.linalg.norm(t))
    return t / n if n > 0 else t


def hidden_end_bridges(
    sets: Sequence[PointSet],
    surface: CadSurface,
    cameras: Sequence[Camera],
    *,
    max_gap_mm: float = 6.0,
    max_seen_share: float = 0.25,
    min_gap_mm: float = 0.5,
    tangent_reach_mm: float = 1.0,
    cannot_link: Sequence[tuple[int, int]] = (),
    max_incidence_deg: float = 85.0,
) -> list[tuple[int, int, int, int]]:
    """Pairs of free chain ends that face each other across a stretch no camera sees.

    Two point sets of one class are joined end to end when a free end of each
    (:attr:`PointSet.free_ends`) lies between ``min_gap_mm`` and ``max_gap_mm`` from the
    other's, each set leaves its end towards the other (the chord makes less than 90
    degrees with the set's direction over its last ``tangent_reach_mm``) and at most
    ``max_seen_share`` of the surface between them is seen by a camera
    (:func:`gap_seen_share`). Each end takes part in at most one join, the shortest gaps
    first; the two ends of one set are never joined to each other.

    Parameters
    ----------
    sets : sequence of PointSet
    surface : CadSurface
    cameras : sequence of Camera
    max_gap_mm, max_seen_share, min_gap_mm, tangent_reach_mm, max_incidence_deg : float
    cannot_link : sequence of (int, int)
        Index pairs into ``sets`` that are two defects (never joined).

    Returns
    -------
    list of (i, end_i, j, end_j)
        Indices into ``sets`` and point indices (0 or ``len - 1``) of the joined ends,
        ``i < j``.
    """
    apart = {(min(i, j), max(i, j)) for i, j in cannot_link}
    ends: list[tuple[int, int]] = []
    for i, s in enumerate(sets):
        if len(s) < 2:
            continue
        for e, free in zip((0, len(s) - 1), s.free_ends, strict=True):
            if free:
                ends.append((i, e))
    cand = []
    for x in range(len(ends)):
        i, ei = ends[x]
        for y in range(x + 1, len(ends)):
            j, ej = ends[y]
            if i == j or sets[i].class_name != sets[j].class_name or (i, j) in apart:
                continue
            a, b = sets[i].points_mm[ei], sets[j].points_mm[ej]
            d = float(np.linalg.norm(b - a))
            if not min_gap_mm <= d <= max_gap_mm:
                continue
            u = (b - a) / d
            ta = _outward(sets[i].points_mm, 0 if ei == 0 else -1, tangent_reach_mm)
            tb = _outward(sets[j].points_mm, 0 if ej == 0 else -1, tangent_reach_mm)
            if ta @ u <= 0 or tb @ -u <= 0:
                continue
            cand.append((d, i, ei, j, ej))
    out, used = [], set()
    for _, i, ei, j, ej in sorted(cand):
        if (i, ei) in used or (j, ej) in used:
            continue
        seen = gap_seen_share(
            surface,
            cameras,
            sets[i].points_mm[ei],
            sets[j].points_mm[ej],
            max_incidence_deg=max_incidence_deg,
        )
        if seen > max_seen_share:
            continue
        used |= {(i, ei), (j, ej)}
        out.append((i, ei, j, ej))
    return out
