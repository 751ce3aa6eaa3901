"""Seam-guided centrelines of missing-weld masks.

A missing weld is a stretch of a known seam where the bead is absent, so its mask is a
band as wide as the bead (2.5 mm) and often not much longer: seen at an angle, shorter
than wide. Thinning such a blob gives a centreline from corner to corner, or across the
seam. Since the CAD says where the seams run, the centreline is found along the seam
instead (the paper's lifting is "anchored on the CAD geometry"):

1. :func:`seam_guides` projects every CAD seam into the view (Eq. 1, raw pixels), keeps
   the stretches the camera sees (not occluded) and resamples them every pixel;
2. :func:`guided_chain` walks the guide of the seam that runs through the mask component:
   at each guide point it scans the mask across the seam (along the image of the surface
   direction perpendicular to the seam, which is how the bead's cross-section and the
   gap's cut ends appear; as far as half the bead width plus the CAD's tolerance) and
   takes the middle of the mask's cross-section. Where the cross-sections are, the defect is; the chain is
   the guide moved across by the cross-section middles (a robust quadratic fit along the
   seam: the nominal seam is off from the real bead by a smooth amount), in seam order,
   so it is centred on the *real* bead position in the image. Partial
   cross-sections at the ends are left out; the caller extends the ends to the mask
   boundary like a flat-ended skeleton chain.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from inspection.weld.camera import Camera, points_to_camera, project_points
from inspection.weld.lifting._arrays import arc_length
from inspection.weld.lifting.raycast import CadSurface

__all__ = ["SeamGuide", "guided_chain", "seam_guides"]


@dataclass(frozen=True, eq=False)
class SeamGuide:
    """A seam's visible projection into one view.

    Attributes
    ----------
    seam_id : str
    pixels : (k, 2) float64
        Raw pixel coordinates along the seam, about a pixel apart, in seam order
        (one visible stretch; a seam hidden in the middle gives two guides).
    half_width_px : (k,) float64
        Half the bead width in pixels at each point (at its depth).
    px_per_mm : (k,) float64
        Image scale at each point, ``f / depth``.
    across_px : (k, 2) float64, optional
        Unit image direction of the seam's cross-section (the projection of the surface
        direction perpendicular to the seam); default perpendicular to the guide in the
        image.
    """

    seam_id: str
    pixels: np.ndarray
    half_width_px: np.ndarray
    px_per_mm: np.ndarray
    across_px: np.ndarray | None = None


def seam_guides(camera: Camera, surface: CadSurface, *, step_mm: float = 0.1) -> list[SeamGuide]:
    """The visible projections of the CAD seams into ``camera``.

    They depend only on the camera and the CAD, so they are computed once per camera and
    kept on the surface object (:meth:`CadSurface.memo`).

    Parameters
    ----------
    camera : Camera
    surface : CadSurface
        With its ``seams`` (centre lines on the mesh surface).
    step_mm : float
        The seams are sampled at this spacing on the part before projecting.

    Returns
    -------
    list of SeamGuide
    """
    key = (
        "seam_guides",
        camera.name,
        camera.K.tobytes(),
        camera.dist.tobytes(),
        camera.R.tobytes(),
        camera.t.tobytes(),
        camera.image_size,
        float(step_mm),
    )
    return surface.memo(key, lambda: _seam_guides(camera, surface, step_mm))


def _seam_guides(camera: Camera, surface: CadSurface, step_mm: float) -> list[SeamGuide]:
    out = []
    w, h = camera.image_size
    for seam in surface.seams:
        p = seam.polyline_mm
        if len(p) < 2:
            continue
        s = arc_length(p)
        si = np.linspace(0.0, s[-1], max(2, int(np.ceil(s[-1] / step_mm)) + 1))
        P = np.column_stack([np.interp(si, s, p[:, d]) for d in range(3)])
        q = project_points(P, camera)
        depth = points_to_camera(P, camera)[:, 2]
        ok = (
            np.all(np.isfinite(q), axis=1)
            & (q[:, 0] >= -1)
            & (q[:, 0] <= w)
            & (q[:, 1] >= -1)
            & (q[:, 1] <= h)
        )
        if not ok.any():
            continue
        # Seen when the camera's line of sight first meets the mesh at the seam (the seam
        # polyline lies on the surface, between vertices on chords: a small tolerance).
        ray = P - camera.center
        dist = np.linalg.norm(ray, axis=1)
        hits = surface.cast(np.broadcast_to(camera.center, P.shape), ray / dist[:, None])
        ok &= hits.hit & (np.abs(hits.distance_mm - dist) <= 0.15)
        if not ok.any():
            continue
        # The cross-section direction: on the surface, perpendicular to the seam.
        tangent = np.gradient(P, axis=0)
        normal = np.where(hits.hit[:, None], hits.normals, 0.0)
        across = np.cross(tangent, normal)
        across /= np.maximum(np.linalg.norm(across, axis=1, keepdims=True), 1e-12)
        q_across = project_points(P + 0.05 * across, camera) - q
        q_across /= np.maximum(np.linalg.norm(q_across, axis=1, keepdims=True), 1e-12)
        scale = camera.K[0, 0] / np.maximum(depth, 1e-9)
        edges = np.flatnonzero(np.diff(np.r_[0, ok.astype(np.int8), 0]))
        for a, b in zip(edges[::2], edges[1::2], strict=True):
            if b - a < 2:
                continue
            px, extra = _resample_px(q[a:b], np.column_stack([scale[a:b], q_across[a:b]]), 1.0)
            sc = extra[:, 0]
            ac = extra[:, 1:]
            ac /= np.maximum(np.linalg.norm(ac, axis=1, keepdims=True), 1e-12)
            out.append(SeamGuide(seam.seam_id, px, 0.5 * seam.width_mm * sc, sc, ac))
    return out


def _resample_px(q: np.ndarray, values: np.ndarray, step: float) -> tuple[np.ndarray, np.ndarray]:
    """Pixels every ``step`` px along ``q`` and ``values`` (k, m) interpolated with them."""
    s = arc_length(q)
    if s[-1] <= 0:
        return q[:1], values[:1]
    si = np.linspace(0.0, s[-1], max(2, int(np.ceil(s[-1] / step)) + 1))
    px = np.column_stack([np.interp(si, s, q[:, d]) for d in range(2)])
    return px, np.column_stack([np.interp(si, s, values[:, d]) for d in range(values.shape[1])])


def _smooth_offset(mid: np.ndarray, iterations: int = 3) -> np.ndarray:
    """A robust low-order polynomial fit of the cross-section middles along the guide.

    The nominal seam's projection is off from the real bead by a smooth amount (the
    fixture's rigid pose error and the calibration), so the offset is fitted with a
    quadratic (linear for short runs), points beyond 2.5 robust sigmas left out: the
    mask's noisy or notched edges do not bend the chain.
    """
    k = len(mid)
    x = np.linspace(-1.0, 1.0, k)
    deg = 2 if k >= 20 else (1 if k >= 6 else 0)
    keep = np.ones(k, dtype=bool)
    coef = np.polyfit(x, mid, deg)
    for _ in range(iterations):
        coef = np.polyfit(x[keep], mid[keep], deg)
        r = mid - np.polyval(coef, x)
        scale = max(0.5, 1.4826 * float(np.median(np.abs(r[keep]))))
        new = np.abs(r) <= 2.5 * scale
        if new.sum() <= deg + 1 or np.array_equal(new, keep):
            break
        keep = new
    return np.polyval(coef, x)


def guided_chain(
    component: np.ndarray,
    origin: tuple[int, int],
    guides: list[SeamGuide],
    *,
    search_mm: float,
    min_hits: int = 3,
    full_fraction: float = 0.6,
) -> np.ndarray | None:
    """The centreline of one mask component along the seam that runs through it.

    Parameters
    ----------
    component : (h, w) bool
        The component, cropped.
    origin : (x0, y0)
        Raw pixel of the crop's top-left pixel.
    guides : list of SeamGuide
        Of the view.
    search_mm : float
        How far from a guide point (across the guide, beyond the bead's half-width) the
        mask is scanned: the CAD's tolerance, mm on the part.
    min_hits : int
        Guide points with a cross-section needed to accept a seam.
    full_fraction : float
        A cross-section counts when it is at least this share of the median one (the
        partial sections at the defect's ends are left out; the caller extends the chain's
        ends to the mask boundary).

    Returns
    -------
    (n, 2) float64 or None
        Cross-section middles in crop coordinates, in seam order; None when no seam runs
        through the component.
    """
    H, W = component.shape
    o = np.asarray(origin, dtype=np.float64)
    best: tuple[int, np.ndarray] | None = None
    for g in guides:
        q = g.pixels - o
        reach = g.half_width_px + search_mm * g.px_per_mm
        near = (
            (q[:, 0] >= -reach)
            & (q[:, 0] <= W - 1 + reach)
            & (q[:, 1] >= -reach)
            & (q[:, 1] <= H - 1 + reach)
        )
        if near.sum() < min_hits:
            continue
        idx = np.flatnonzero(near)
        if g.across_px is not None:
            n = g.across_px[idx]
        else:
            t = np.gradient(q, axis=0)[idx]
            t /= np.maximum(np.linalg.norm(t, axis=1, keepdims=True), 1e-12)
            n = np.column_stack([-t[:, 1], t[:, 0]])
        R = float(reach[idx].max())
        u = np.arange(-R, R + 0.25, 0.5)
        pts = q[idx, None, :] + u[None, :, None] * n[:, None, :]  # (k, m, 2)
        xi = np.round(pts[..., 0]).astype(int)
        yi = np.round(pts[..., 1]).astype(int)
        inside = (xi >= 0) & (xi < W) & (yi >= 0) & (yi < H)
        inside &= np.abs(u)[None, :] <= reach[idx, None]
        hit = np.zeros(inside.shape, dtype=bool)
        hit[inside] = component[yi[inside], xi[inside]]
        has = hit.any(axis=1)
        if has.sum() < min_hits:
            continue
        uu = np.where(hit, u[None, :], np.nan)
        with np.errstate(all="ignore"):
            lo = np.nanmin(np.where(has[:, None], uu, 0.0), axis=1)
            hi = np.nanmax(np.where(has[:, None], uu, 0.0), axis=1)
        span = np.where(has, hi - lo, 0.0)
        # Only full cross-sections: near the defect's ends a scan line slightly oblique to
        # the mask's end edge catches part of it and its middle is off to one side.
        full = has & (span >= full_fraction * np.median(span[has]))
        k = np.flatnonzero(full)
        if len(k) < min_hits:
            continue
        runs = np.split(k, np.flatnonzero(np.diff(k) > 4) + 1)
        run = max(runs, key=len)
        if len(run) < min_hits:
            continue
        mid = _smooth_offset(0.5 * (lo[run] + hi[run]))
        chain = q[idx[run]] + mid[:, None] * n[run]
        if best is None or len(run) > best[0]:
            best = (len(run), chain)
    return None if best is None else best[1]
