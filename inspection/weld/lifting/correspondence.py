"""Cross-view correspondence of chain points through the CAD surface.

For each centreline point ``a`` of view A (weld paper, Sec. 3: "when both views observe the
same defect region"):

1. its ray (Eq. 2) is cast onto the CAD mesh: hit ``X~`` (:mod:`.raycast`);
2. ``X~`` is projected into view B (Eq. 1): ``q``; B sees the hit when its own ray towards
   ``X~`` meets the mesh first at ``X~`` (not occluded) and facing it;
3. a chain of the same class must pass within ``search_radius_mm`` of ``q`` in B (the CAD
   is nominal, the part as built and the calibration are off by a fraction of a mm);
4. the partner ``b`` is refined on that chain with the epipolar line of ``a``: the chain's
   crossing with the line nearest ``q``, sub-pixel (ideal, undistorted coordinates, where
   epipolar lines are straight). Where the chain runs along the epipolar line the crossing
   is ill-defined; :attr:`ChainMatch.epipolar_sin` records the sine of the crossing angle
   so that triangulation can be refused there.

Pure: arrays and cameras in, arrays out.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from inspection.weld.camera import Camera, points_to_camera, project_points, undistort_pixels
from inspection.weld.lifting._arrays import as_points
from inspection.weld.lifting.projection import epipolar_fundamental
from inspection.weld.lifting.raycast import CadSurface, RayHits
from inspection.weld.lifting.skeleton import PixelChain

__all__ = ["ChainMatch", "match_through_cad"]


@dataclass(frozen=True)
class ChainMatch:
    """Partners in view B of the points of one chain of view A.

    Attributes
    ----------
    target_chain : (n,) int64
        Index into the target chains of the partner's chain; -1 without a partner.
    target_pixels : (n, 2) float64
        Partner in raw pixels of B; NaN without one.
    target_normals : (n, 2) float64
        Unit normal of B's chain at the partner (raw pixels); NaN without one.
    epipolar_sin : (n,) float64
        |sin| of the angle between B's chain and the epipolar line of the point; NaN
        without a partner.
    on_epipolar : (n,) bool
        The partner is the chain's crossing with the epipolar line (otherwise it is only
        the chain point nearest the CAD prediction, good for association, not for depth).
    visible : (n,) bool
        View B sees the CAD hit of the point (in front, in the image, not occluded).
    predicted : (n, 2) float64
        ``q``: the CAD hit projected into B, raw pixels; NaN without a hit.
    """

    target_chain: np.ndarray
    target_pixels: np.ndarray
    target_normals: np.ndarray
    epipolar_sin: np.ndarray
    on_epipolar: np.ndarray
    visible: np.ndarray
    predicted: np.ndarray

    @property
    def matched(self) -> np.ndarray:
        """(n,) bool: a partner was found."""
        return self.target_chain >= 0


def _empty(n: int) -> ChainMatch:
    nan2 = np.full((n, 2), np.nan)
    return ChainMatch(
        np.full(n, -1, dtype=np.int64),
        nan2.copy(),
        nan2.copy(),
        np.full(n, np.nan),
        np.zeros(n, dtype=bool),
        np.zeros(n, dtype=bool),
        nan2.copy(),
    )


def match_through_cad(
    pixels: Any,
    hits: RayHits,
    camera_a: Camera,
    camera_b: Camera,
    chains_b: Sequence[PixelChain],
    surface: CadSurface,
    *,
    search_radius_mm: float = 2.0,
    visibility_tolerance_mm: float = 0.1,
    use_epipolar: bool = True,
    tangent_reach_px: float = 4.0,
) -> ChainMatch:
    """Find each chain point's partner in the other view through the CAD surface.

    Parameters
    ----------
    pixels : (n, 2) float
        Raw pixels of the chain points in view A.
    hits : RayHits
        Their rays' CAD hits (``surface.cast_from_camera(pixels, camera_a)``).
    camera_a, camera_b : Camera
    chains_b : sequence of PixelChain
        Candidate chains in view B (same class as the chain).
    surface : CadSurface
    search_radius_mm : float
        How far (on the part, converted to B's pixels at the hit's depth) B's chain may
        pass from the CAD prediction ``q``.
    visibility_tolerance_mm : float
        See :meth:`CadSurface.visible_from`.
    use_epipolar : bool
        Refine with the epipolar line (default); off, the partner is the nearest chain point.
    tangent_reach_px : float
        The chain direction used for the crossing angle is the chord over this many
        pixels either side (a pixel chain's local direction is noisy).

    Returns
    -------
    ChainMatch
    """
    a = as_points(pixels, 2, "pixels")
    n = len(a)
    if len(hits) != n:
        raise ValueError(f"hits has {len(hits)} entries for {n} pixels")
    out = _empty(n)
    ok = hits.hit
    if n == 0 or not ok.any():
        return out
    idx = np.flatnonzero(ok)
    X = hits.points_mm[idx]
    q = project_points(X, camera_b)
    out.predicted[idx] = q
    w, h = camera_b.image_size
    inside = (
        np.all(np.isfinite(q), axis=1)
        & (q[:, 0] > -0.5)
        & (q[:, 0] < w - 0.5)
        & (q[:, 1] > -0.5)
        & (q[:, 1] < h - 0.5)
    )
    vis = np.zeros(len(idx), dtype=bool)
    if inside.any():
        vis[inside] = surface.visible_from(
            X[inside], camera_b.center, tolerance_mm=visibility_tolerance_mm
        )
    # A hit facing away from B cannot be seen by it (the visibility ray would stop earlier).
    out.visible[idx] = vis
    if not chains_b or not vis.any():
        return out

    # Stacked target chain points.
    lengths = np.array([len(c) for c in chains_b])
    pts_raw = np.vstack([c.pixels for c in chains_b])
    chain_of = np.repeat(np.arange(len(chains_b)), lengths)
    first = np.r_[0, np.cumsum(lengths)[:-1]]
    last = first + lengths - 1
    tree = cKDTree(pts_raw)
    sel = idx[vis]
    qv = q[vis]
    depth = points_to_camera(X[vis], camera_b)[:, 2]
    radius = search_radius_mm * camera_b.K[0, 0] / np.maximum(depth, 1e-9)
    dist, nearest = tree.query(qv, k=1)
    found = dist <= radius
    if not found.any():
        return out
    sel, qv, radius, nearest = sel[found], qv[found], radius[found], nearest[found]
    c_of = chain_of[nearest]
    out.target_chain[sel] = c_of
    # Default partner: the nearest chain point (association only).
    step = np.median(np.linalg.norm(np.diff(pts_raw, axis=0), axis=1)) if len(pts_raw) > 1 else 1.0
    reach = max(1, int(np.ceil(tangent_reach_px / max(step, 1e-6))))
    tangent_raw = _tangents(pts_raw, first, last, chain_of, reach)
    out.target_pixels[sel] = pts_raw[nearest]
    out.target_normals[sel] = _normal(tangent_raw[nearest])

    ideal_b = np.vstack([undistort_pixels(c.pixels, camera_b) for c in chains_b])
    ideal_a = undistort_pixels(a[sel], camera_a)
    F = epipolar_fundamental(camera_a, camera_b)
    lines = np.column_stack([ideal_a, np.ones(len(sel))]) @ F.T  # (m, 3)
    lines /= np.maximum(np.linalg.norm(lines[:, :2], axis=1, keepdims=True), 1e-300)
    line_dir = np.column_stack([-lines[:, 1], lines[:, 0]])
    tangent_ideal = _tangents(ideal_b, first, last, chain_of, reach)
    out.epipolar_sin[sel] = np.abs(_cross2(tangent_ideal[nearest], line_dir))
    if not use_epipolar:
        return out

    # Crossings of the epipolar line with the chain's segments near the prediction.
    half = int(np.ceil(radius.max() / max(step, 1e-6))) + 2
    offs = np.arange(-half, half + 1)
    k = nearest[:, None] + offs[None, :]  # vertex indices (m, 2h+1)
    lo, hi = first[c_of][:, None], last[c_of][:, None]
    valid_v = (k >= lo) & (k <= hi)
    kc = np.clip(k, 0, len(pts_raw) - 1)
    pv = ideal_b[kc]  # (m, K, 2)
    s = np.einsum("mkd,md->mk", pv, lines[:, :2]) + lines[:, 2:3]
    s0, s1 = s[:, :-1], s[:, 1:]
    seg_ok = valid_v[:, :-1] & valid_v[:, 1:] & (np.sign(s0) != np.sign(s1)) | (
        valid_v[:, :-1] & (s0 == 0)
    )
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(s0 != s1, s0 / (s0 - s1), 0.0)
    t = np.clip(t, 0.0, 1.0)
    cross_ideal = pv[:, :-1] + t[..., None] * (pv[:, 1:] - pv[:, :-1])
    q_ideal = undistort_pixels(qv, camera_b)
    d2 = np.sum((cross_ideal - q_ideal[:, None, :]) ** 2, axis=2)
    d2[~seg_ok] = np.inf
    best = np.argmin(d2, axis=1)
    rows = np.arange(len(sel))
    has = np.isfinite(d2[rows, best]) & (np.sqrt(d2[rows, best]) <= radius)
    if not has.any():
        return out
    r = rows[has]
    b = best[has]
    k0 = kc[r, b]
    k1 = kc[r, b + 1]
    tt = t[r, b]
    raw = pts_raw[k0] + tt[:, None] * (pts_raw[k1] - pts_raw[k0])
    near_k = np.where(tt < 0.5, k0, k1)
    target = sel[has]
    out.target_pixels[target] = raw
    out.target_normals[target] = _normal(tangent_raw[near_k])
    out.epipolar_sin[target] = np.abs(_cross2(tangent_ideal[near_k], line_dir[has]))
    out.on_epipolar[target] = True
    return out


def _tangents(
    pts: np.ndarray, first: np.ndarray, last: np.ndarray, chain_of: np.ndarray, reach: int = 1
) -> np.ndarray:
    """Unit tangent at every stacked chain point: the chord ``reach`` points either side,
    within its chain."""
    i = np.arange(len(pts))
    prev = np.maximum(i - reach, first[chain_of])
    nxt = np.minimum(i + reach, last[chain_of])
    d = pts[nxt] - pts[prev]
    n = np.linalg.norm(d, axis=1, keepdims=True)
    return np.divide(d, n, out=np.zeros_like(d), where=n > 0)


def _cross2(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """z component of the cross product of rows of 2-vectors."""
    return a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]


def _normal(tangent: np.ndarray) -> np.ndarray:
    t = np.asarray(tangent, dtype=np.float64)
    n = np.column_stack([-t[:, 1], t[:, 0]])
    norm = np.linalg.norm(n, axis=1, keepdims=True)
    return np.divide(n, norm, out=np.full_like(n, np.nan), where=norm > 0)
