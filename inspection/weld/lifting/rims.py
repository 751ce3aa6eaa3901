"""Rays that pass just beyond an occluding edge of the CAD: seen on the nearer surface.

A pixel at the silhouette of a nearer surface (a busbar's top edge, seen from a camera
that looks past it onto the housing) sees that surface's rim. Its ray, cast on a CAD
whose pose is known to a tenth of a millimetre, may pass just beyond the rim and land on
the surface behind, one or two millimetres farther along the ray (weld paper Eq. 2 is
exact only for an exact CAD). The surface behind is the wrong answer for a defect the
pixel sees on the rim: a scratch over a busbar's edge came back as a line on the housing
beside it, up to 2 mm low and several mm off along the ray at grazing incidence.

:func:`snap_to_rims` looks around each ray: rays are cast through pixels out to
``reach_mm`` from it (at the hit's distance; eight directions, ``samples`` steps each) on
the same surface. Where, walking out from the pixel, the hits step from the centre hit's
part onto another part (``triangle_body``: a busbar over the housing) nearer to the
camera by more than ``jump_mm`` along the ray between two neighbouring samples, the
pixel's ray passes just beyond that part's rim: its point becomes the point of its own
ray at that nearer hit's distance, on that hit's triangle. At a concave corner (a busbar's
face standing on the housing, seen from the side it faces) the walk climbs the face
continuously and nothing moves; smooth bends and fillets belong to one part and never
count. Pixels away from occluding edges keep their hits; only those whose eight rays at
the full reach do not all land on their own part are walked (a screening cast).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from inspection.weld.camera import Camera
from inspection.weld.lifting.raycast import RayHits

__all__ = ["snap_to_rims"]

#: The eight directions in which the neighbouring rays are cast (unit vectors, pixels).
_DIRECTIONS = np.array(
    [[1, 0], [-1, 0], [0, 1], [0, -1], [1, 1], [1, -1], [-1, 1], [-1, -1]], dtype=np.float64
)
_DIRECTIONS /= np.linalg.norm(_DIRECTIONS, axis=1, keepdims=True)


def snap_to_rims(
    cast: Callable[[np.ndarray], RayHits],
    pixels: Any,
    hits: RayHits,
    camera: Camera,
    triangle_body: Any,
    *,
    reach_mm: float = 0.3,
    jump_mm: float = 0.5,
    samples: int = 6,
    ordered: bool = False,
) -> tuple[RayHits, np.ndarray]:
    """The hits of ``pixels`` with rays just beyond an occluding edge moved onto its rim.

    Parameters
    ----------
    cast : callable
        ``cast(pixels (m, 2)) -> RayHits``: first hits of those raw pixels' rays on the
        surface ``hits`` were cast on (nominal or aligned CAD).
    pixels : (n, 2) float
        Raw pixels of ``camera``.
    hits : RayHits
        ``cast(pixels)``.
    camera : Camera
    triangle_body : (m,) int
        Part of each mesh triangle (:attr:`CadSurface.triangle_body`).
    reach_mm : float
        How far from the pixel (mm at the hit's distance, converted with the focal
        length) the neighbouring rays are cast: the CAD pose's uncertainty. 0 disables.
    jump_mm : float
        Smallest step towards the camera (mm along the ray) between two neighbouring
        samples of a walk that counts as an occluding edge.
    samples : int
        Steps per direction out to ``reach_mm``.
    ordered : bool
        ``pixels`` are a chain in order (one defect's centre line): a run of consecutive
        pixels is moved onto a part only where the chain goes on, next to the run, on
        that part. A defect on the surface behind, running beside the rim, stays there.

    Returns
    -------
    hits : RayHits
        ``hits`` with the snapped entries replaced: point on the pixel's own ray at the
        nearer hit's distance, that hit's triangle and normal, incidence recomputed.
    snapped : (n,) bool
    """
    px = np.asarray(pixels, dtype=np.float64).reshape(-1, 2)
    n = len(px)
    snapped = np.zeros(n, dtype=bool)
    ok = hits.hit
    if reach_mm <= 0 or not ok.any():
        return hits, snapped
    idx = np.flatnonzero(ok)
    f = float(np.mean(np.diag(camera.K)[:2]))
    body = np.asarray(triangle_body, dtype=np.int64)
    k, m = len(_DIRECTIONS), int(samples)
    # screening: only where a walk's far end leaves the centre hit's part (or the mesh)
    # can it have stepped onto another part; most chain pixels are nowhere near a rim
    reach_px = np.maximum(reach_mm * f / hits.distance_mm[idx], 0.5)
    ends = cast((px[idx, None, :] + reach_px[:, None, None] * _DIRECTIONS[None]).reshape(-1, 2))
    end_body = np.where(ends.hit, body[np.maximum(ends.triangle_ids, 0)], -1).reshape(-1, k)
    near_rim = (end_body != body[hits.triangle_ids[idx]][:, None]).any(axis=1)
    idx = idx[near_rim]
    if len(idx) == 0:
        return hits, snapped
    reach_px = reach_px[near_rim]
    frac = np.arange(1, m + 1) / m
    offsets = _DIRECTIONS[:, None, :] * frac[None, :, None]  # (k, m, 2)
    probe = (px[idx, None, None, :] + reach_px[:, None, None, None] * offsets[None]).reshape(-1, 2)
    near = cast(probe)
    X, t0 = hits.points_mm[idx], hits.distance_mm[idx]
    b0 = body[hits.triangle_ids[idx]]
    t_walk = np.where(near.hit, near.distance_mm, np.nan).reshape(-1, k, m)
    b_walk = np.where(near.hit, body[np.maximum(near.triangle_ids, 0)], -1).reshape(-1, k, m)
    t_prev = np.concatenate(
        [np.broadcast_to(t0[:, None, None], (len(idx), k, 1)), t_walk[..., :-1]], axis=2
    )
    b_prev = np.concatenate(
        [np.broadcast_to(b0[:, None, None], (len(idx), k, 1)), b_walk[..., :-1]], axis=2
    )
    step = (
        (t_prev - t_walk > jump_mm)
        & (b_prev == b0[:, None, None])
        & (b_walk != b0[:, None, None])
        & (b_walk >= 0)
    )
    # first such step along each direction; the near part's depth there is the median of
    # the walk's samples on it from that step on (a sample grazing the rim itself can land
    # far off on an aligned CAD, whose parts are moved along the ray)
    first = np.where(step.any(axis=2), np.argmax(step, axis=2), -1)
    cand = first >= 0
    if not cand.any():
        return hits, snapped
    after = np.arange(m)[None, None, :] >= first[..., None]
    on_near = (
        cand[..., None]
        & after
        & (b_walk == np.take_along_axis(b_walk, np.maximum(first, 0)[..., None], axis=2))
    )
    t_dir = np.full(cand.shape, np.nan)  # nan where no candidate
    t_dir[cand] = np.nanmedian(np.where(on_near, t_walk, np.nan)[cand], axis=1)
    # of the directions, the one whose near depth is closest to the rim (largest)
    t_c = np.where(cand, t_dir, -np.inf)
    best = np.argmax(t_c, axis=1)
    rows = np.flatnonzero(np.isfinite(t_c[np.arange(len(idx)), best]))
    i, j = idx[rows], best[rows]
    # the sample whose depth is nearest that median: its triangle and normal
    dev = np.abs(t_walk[rows, j] - t_dir[rows, j][:, None])
    dev = np.where(on_near[rows, j], dev, np.inf)
    flat = (rows * k + j) * m + np.argmin(dev, axis=1)
    if ordered:
        keep = _continued_on_target(
            i, body[near.triangle_ids[flat]], body[np.maximum(hits.triangle_ids, 0)], ok
        )
        i, j, rows, flat = i[keep], j[keep], rows[keep], flat[keep]
        if len(i) == 0:
            return hits, snapped
    pts = hits.points_mm.copy()
    tri = hits.triangle_ids.copy()
    dist = hits.distance_mm.copy()
    nrm = hits.normals.copy()
    cos = hits.cos_incidence.copy()
    d = (X[rows] - camera.center) / t0[rows, None]  # the pixel's own ray (unit)
    dist[i] = t_dir[rows, j]
    pts[i] = camera.center + dist[i, None] * d
    tri[i] = near.triangle_ids[flat]
    nrm[i] = near.normals[flat]
    cos[i] = np.abs(np.einsum("ij,ij->i", d, nrm[i]))
    snapped[i] = True
    return RayHits(pts, tri, dist, nrm, cos), snapped


def _continued_on_target(
    moved: np.ndarray, target: np.ndarray, body: np.ndarray, hit: np.ndarray, run_px: int = 3
) -> np.ndarray:
    """Which of the ``moved`` chain indices (sorted) to keep: those in a run of consecutive
    moved indices next to which, before or after the run, the chain goes on for at least
    ``run_px`` unmoved hits on one of the parts the run is moved onto. ``target``
    (len(moved),) the part each is moved onto; ``body`` (n,) and ``hit`` (n,) the
    chain's own hits."""
    keep = np.zeros(len(moved), dtype=bool)
    if len(moved) == 0:
        return keep
    n = len(body)
    is_moved = np.zeros(n, dtype=bool)
    is_moved[moved] = True
    breaks = np.flatnonzero(np.diff(moved) > 1) + 1
    for run in np.split(np.arange(len(moved)), breaks):
        parts = set(target[run].tolist())
        for start, step in ((moved[run[0]] - 1, -1), (moved[run[-1]] + 1, 1)):
            stretch = [start + step * q for q in range(run_px)]
            if (
                all(
                    0 <= e < n and hit[e] and not is_moved[e] and int(body[e]) in parts
                    for e in stretch
                )
                and len({int(body[e]) for e in stretch}) == 1
            ):
                keep[run] = True
    return keep
