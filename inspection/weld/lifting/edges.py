"""Contrast edges of the CAD in a view: where they should be, and where the image has them.

The outlines of the module's parts (busbars against the housing, screw heads, the housing
against the background) are the sharpest, most reliable structure of a weld image: bright
metal against a dark housing, the part against an empty background. Their image position
depends on where the module sits, so they register the CAD to the view
(:mod:`.alignment`).

:func:`predict_edges` finds them once per (CAD, camera): the CAD is ray cast on a pixel
grid and labelled by part (:attr:`~inspection.weld.lifting.raycast.CadSurface.triangle_body`,
-1 where the ray misses), every pair of neighbouring grid pixels with different labels is
refined by bisection to the boundary (1/128 of the grid step), and the boundary point is
kept with the 3-D point on the nearer part (the occluding contour or the contact line),
the image normal pointing away from that part, and both labels. Points near a third label
(junctions) or the image border are left out; the rest are thinned to one per
``spacing_px``.

:func:`measure_edge_offsets` looks for each predicted edge in an image: the grey-level
profile along the edge normal is sampled over a window, and the edge is the strongest
step of the polarity the two sides show (nearer part brighter or darker than the far
side), located to a fraction of a pixel by a parabola through the peak of the derivative.
These are the image measurements; the pose solve of :mod:`.alignment` weighs them robustly
(defects, seams and shadows make some of them wrong).

Written here rather than taken from a library: OpenCV and scikit-image find edges in an
image (Canny) but have no model-based edge search along predicted normals (the
moving-edges / RAPiD scheme of model-based tracking); the 1-D search is a few array
operations on ``cv2.remap`` samples.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from scipy.ndimage import gaussian_filter, map_coordinates

from inspection.weld.camera import Camera, pixel_rays
from inspection.weld.lifting._arrays import as_points
from inspection.weld.lifting.raycast import CadSurface

__all__ = [
    "EdgeModel",
    "cad_edges",
    "edge_candidates",
    "gray_image",
    "measure_edge_offsets",
    "predict_edges",
]

_BISECTIONS = 7


@dataclass(frozen=True, eq=False)
class EdgeModel:
    """The CAD's contrast edges as one camera sees the nominal CAD.

    Attributes
    ----------
    points_mm : (m, 3) float64, module frame (nominal CAD)
        The edge point on the nearer part.
    pixels : (m, 2) float64
        Its raw pixel (the refined boundary).
    normals_px : (m, 2) float64
        Unit image normal of the edge, pointing away from the nearer part.
    body : (m,) int64
        The nearer part (:attr:`CadSurface.triangle_body`).
    other : (m,) int64
        The part on the far side; -1 for the background.
    """

    points_mm: np.ndarray
    pixels: np.ndarray
    normals_px: np.ndarray
    body: np.ndarray
    other: np.ndarray

    def __len__(self) -> int:
        return len(self.points_mm)


def _labels(
    surface: CadSurface, pixels: np.ndarray, camera: Camera
) -> tuple[np.ndarray, np.ndarray]:
    """Part label (-1 on a miss) and distance (inf on a miss) of each raw pixel's ray."""
    o, d = pixel_rays(pixels, camera)
    tri = np.asarray(surface.intersector.intersects_first(o, d), dtype=np.int64)
    lab = np.full(len(pixels), -1, dtype=np.int64)
    dist = np.full(len(pixels), np.inf)
    hit = tri >= 0
    if hit.any():
        lab[hit] = surface.triangle_body[tri[hit]]
        t = surface.triangles[tri[hit]]
        n = surface.face_normals[tri[hit]]
        with np.errstate(divide="ignore", invalid="ignore"):
            lam = np.einsum("ij,ij->i", t[:, 0] - o[hit], n) / np.einsum("ij,ij->i", d[hit], n)
        dist[hit] = lam
    return lab, dist


def predict_edges(
    surface: CadSurface,
    camera: Camera,
    *,
    grid_px: float = 6.0,
    spacing_px: float = 4.0,
    border_px: float = 40.0,
) -> EdgeModel:
    """The contrast edges of the nominal CAD in a camera's image (see the module docstring).

    Parameters
    ----------
    surface : CadSurface
    camera : Camera
    grid_px : float
        Step of the labelling grid, raw pixels. Parts narrower than about two steps in the
        image are missed.
    spacing_px : float
        Edge points are thinned to about one per this many pixels of edge.
    border_px : float
        Edge points this close to the image border are left out (the search window must
        fit in the image).

    Returns
    -------
    EdgeModel
    """
    w, h = camera.image_size
    xs = np.arange(0.0, w, grid_px)
    ys = np.arange(0.0, h, grid_px)
    gx, gy = np.meshgrid(xs, ys)
    grid = np.column_stack([gx.ravel(), gy.ravel()])
    lab, _ = _labels(surface, grid, camera)
    L = lab.reshape(len(ys), len(xs))
    # Pairs of 4-neighbours with different labels, away from junctions with a third label:
    # every pixel of the 3 x 3 blocks around both holds one of the pair's two labels.
    H, W = L.shape
    pad = np.pad(L, 2, mode="edge")
    a_idx, b_idx = [], []
    for dy, dx in ((0, 1), (1, 0)):
        A = L[: H - dy, : W - dx]
        B = L[dy:, dx:]
        ok = A != B
        for oy in (-1, 0, 1):
            for ox in (-1, 0, 1):
                for sy, sx in ((0, 0), (dy, dx)):
                    S = pad[2 + sy + oy : 2 + sy + oy + H - dy, 2 + sx + ox : 2 + sx + ox + W - dx]
                    ok &= (S == A) | (S == B)
        r, c = np.nonzero(ok)
        a_idx.append(r * len(xs) + c)
        b_idx.append((r + dy) * len(xs) + (c + dx))
    ia = np.concatenate(a_idx)
    ib = np.concatenate(b_idx)
    if len(ia) == 0:
        return _empty_model()
    pa, pb = grid[ia].copy(), grid[ib].copy()
    la, lb = lab[ia], lab[ib]
    keep = np.ones(len(ia), dtype=bool)
    for _ in range(_BISECTIONS):
        mid = 0.5 * (pa + pb)
        lm, _ = _labels(surface, mid, camera)
        to_a = lm == la
        to_b = lm == lb
        keep &= to_a | to_b
        pa[to_a] = mid[to_a]
        pb[to_b] = mid[to_b]
    pa, pb, la, lb = pa[keep], pb[keep], la[keep], lb[keep]
    if len(pa) == 0:
        return _empty_model()
    ha = surface.cast_from_camera(pa, camera)
    hb = surface.cast_from_camera(pb, camera)
    da = np.where(ha.hit, ha.distance_mm, np.inf)
    db = np.where(hb.hit, hb.distance_mm, np.inf)
    a_near = da <= db
    near_lab = np.where(a_near, la, lb)
    far_lab = np.where(a_near, lb, la)
    near_px = np.where(a_near[:, None], pa, pb)
    pts = np.where(a_near[:, None], ha.points_mm, hb.points_mm)
    ok = np.all(np.isfinite(pts), axis=1) & (near_lab >= 0)
    # Image normal: the gradient of the smoothed indicator of the nearer part, pointing out.
    normals = np.full((len(pa), 2), np.nan)
    for body in np.unique(near_lab[ok]):
        sel = np.flatnonzero(ok & (near_lab == body))
        ind = gaussian_filter((body == L).astype(np.float64), 1.0)
        gy_, gx_ = np.gradient(ind)
        rc = np.vstack([near_px[sel, 1] / grid_px, near_px[sel, 0] / grid_px])
        g = np.column_stack(
            [
                map_coordinates(gx_, rc, order=1, mode="nearest"),
                map_coordinates(gy_, rc, order=1, mode="nearest"),
            ]
        )
        normals[sel] = -g
    nn = np.linalg.norm(normals, axis=1)
    ok &= np.isfinite(nn) & (nn > 1e-6)
    normals[ok] /= nn[ok, None]
    b = 0.5 * (pa + pb)
    ok &= (
        (b[:, 0] >= border_px)
        & (b[:, 0] <= w - 1 - border_px)
        & (b[:, 1] >= border_px)
        & (b[:, 1] <= h - 1 - border_px)
    )
    idx = np.flatnonzero(ok)
    if len(idx) == 0:
        return _empty_model()
    # Thin to one point per spacing_px cell (first in a fixed order: deterministic).
    cell = np.floor(b[idx] / max(spacing_px, 1e-6)).astype(np.int64)
    _, first = np.unique(cell, axis=0, return_index=True)
    idx = idx[np.sort(first)]
    return EdgeModel(
        pts[idx].copy(),
        b[idx].copy(),
        normals[idx].copy(),
        near_lab[idx].copy(),
        far_lab[idx].copy(),
    )


_EDGE_CACHE: weakref.WeakKeyDictionary[CadSurface, dict[tuple, EdgeModel]] = (
    weakref.WeakKeyDictionary()
)


def _camera_key(camera: Camera) -> tuple:
    return (
        camera.name,
        tuple(camera.image_size),
        np.asarray(camera.K, dtype=np.float64).tobytes(),
        np.asarray(camera.dist, dtype=np.float64).tobytes(),
        np.asarray(camera.R, dtype=np.float64).tobytes(),
        np.asarray(camera.t, dtype=np.float64).tobytes(),
    )


def cad_edges(surface: CadSurface, camera: Camera, *, spacing_px: float = 6.0) -> EdgeModel:
    """:func:`predict_edges` with pixel values scaled to the camera's image width (6 px
    grid, 40 px border and ``spacing_px`` at 2592 px), computed once per (CAD, camera).

    The result is memoised on the surface object (a weak reference: it goes with the
    surface), like the surface's own Embree scene; it depends on nothing else.
    """
    per_surface = _EDGE_CACHE.setdefault(surface, {})
    key = (*_camera_key(camera), float(spacing_px))
    model = per_surface.get(key)
    if model is None:
        scale = camera.image_size[0] / 2592.0
        model = predict_edges(
            surface,
            camera,
            grid_px=6.0 * scale,
            spacing_px=spacing_px * scale,
            border_px=40.0 * scale,
        )
        per_surface[key] = model
    return model


def _empty_model() -> EdgeModel:
    return EdgeModel(
        np.zeros((0, 3)),
        np.zeros((0, 2)),
        np.zeros((0, 2)),
        np.zeros(0, dtype=np.int64),
        np.zeros(0, dtype=np.int64),
    )


def gray_image(image: Any, *, blur_px: float = 1.0) -> np.ndarray:
    """An image as float32 grey levels in [0, 1], lightly smoothed for edge search.

    Parameters
    ----------
    image : (H, W) or (H, W, 3) uint8, uint16 or float
        A raw view image (RGB in memory, as :func:`inspection.io.images.read_png` returns).
    blur_px : float
        Gaussian sigma of the smoothing (0: none); it takes out sensor noise and the fine
        texture of brushed metal without moving a step edge.

    Returns
    -------
    (H, W) float32
    """
    arr = np.asarray(image)
    if not (arr.ndim == 2 or (arr.ndim == 3 and arr.shape[2] in (3, 4))):
        raise ValueError(f"image must be (H, W) grey or (H, W, 3) RGB, got shape {arr.shape}")
    if arr.dtype not in (np.uint8, np.uint16) and not np.issubdtype(arr.dtype, np.floating):
        raise ValueError(f"image must be uint8, uint16 or float, got {arr.dtype}")
    scale = 255.0 if arr.dtype == np.uint8 else 65535.0 if arr.dtype == np.uint16 else 1.0
    if arr.ndim == 3:
        src = np.ascontiguousarray(arr[..., :3])
        if src.dtype not in (np.uint8, np.uint16):
            src = src.astype(np.float32)
        g = cv2.cvtColor(src, cv2.COLOR_RGB2GRAY)  # 0.299 R + 0.587 G + 0.114 B
    else:
        g = np.ascontiguousarray(arr)
        if g.dtype not in (np.uint8, np.uint16):
            g = g.astype(np.float32)
    if blur_px > 0:  # converts to float32 and smooths in one pass (cv2.GaussianBlur's kernel)
        k = cv2.getGaussianKernel(int(round(blur_px * 8 + 1)) | 1, float(blur_px), cv2.CV_32F)
        return cv2.sepFilter2D(
            g, cv2.CV_32F, k * np.float32(1.0 / scale), k, borderType=cv2.BORDER_REFLECT_101
        )
    return g.astype(np.float32) * np.float32(1.0 / scale)


def edge_candidates(
    gray: np.ndarray,
    pixels: Any,
    normals_px: Any,
    *,
    half_window_px: float,
    step_px: float = 0.5,
    min_contrast: float = 0.03,
    max_candidates: int = 1,
    min_relative: float = 0.3,
) -> tuple[np.ndarray, np.ndarray]:
    """Where the image may have each predicted edge, along its normal.

    The grey-level profile along the normal is sampled over ``+-half_window_px`` (bilinear,
    ``cv2.remap``); the polarity of the edge is the sign of the difference between the
    profile's two outer quarters (the nearer part's side and the far side), and candidate
    edges are the local maxima of the derivative in that polarity, strongest first,
    located to a fraction of a pixel by a parabola through the peak.

    Parameters
    ----------
    gray : (H, W) float32
        :func:`gray_image` of the view.
    pixels : (m, 2) float
        Predicted edge positions, raw pixels.
    normals_px : (m, 2) float
        Unit image normals, pointing away from the nearer part.
    half_window_px : float
        The edge is sought within this distance of the prediction.
    step_px : float
        Sampling step along the normal.
    min_contrast : float
        Grey-level difference (of the [0, 1] range) between the two ends of the window
        below which a point is not measured (no visible edge there).
    max_candidates : int
        Candidates kept per point.
    min_relative : float
        A candidate's step must be at least this share of the point's strongest.

    Returns
    -------
    offsets_px : (m, max_candidates) float64
        Signed distances of candidate edges from the prediction along the normal,
        strongest first; NaN where there is none.
    strength : (m, max_candidates) float64
        Size of each step (grey levels per pixel); 0 where there is none.
    """
    p = as_points(pixels, 2, "pixels")
    nrm = as_points(normals_px, 2, "normals_px")
    m = len(p)
    kc = max(1, int(max_candidates))
    off = np.full((m, kc), np.nan)
    strength = np.zeros((m, kc))
    if m == 0:
        return off, strength
    s = np.arange(-half_window_px, half_window_px + 0.5 * step_px, step_px)
    k = len(s)
    pos = p[:, None, :] + s[None, :, None] * nrm[:, None, :]
    prof = cv2.remap(
        gray,
        pos[..., 0].astype(np.float32),
        pos[..., 1].astype(np.float32),
        interpolation=cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_REPLICATE,
    ).astype(np.float64)
    q = max(2, k // 4)
    contrast = prof[:, -q:].mean(axis=1) - prof[:, :q].mean(axis=1)
    deriv = np.gradient(prof, step_px, axis=1) * np.sign(contrast)[:, None]
    inner = deriv[:, 1:-1]
    is_peak = (inner > deriv[:, :-2]) & (inner >= deriv[:, 2:]) & (inner > 0)
    score = np.where(is_peak, inner, -np.inf)
    if kc == 1:
        order = np.argmax(score, axis=1)[:, None]
    else:  # the kc largest, then sorted among themselves
        kk = min(kc, score.shape[1])
        part = np.argpartition(-score, kk - 1, axis=1)[:, :kk]
        order = np.take_along_axis(
            part, np.argsort(-np.take_along_axis(score, part, axis=1), axis=1), axis=1
        )
    top = np.take_along_axis(score, order, axis=1)
    best = top[:, :1]
    ok = np.isfinite(top) & (top >= min_relative * best)
    ok &= (np.abs(contrast) >= min_contrast)[:, None]
    rows, cols = np.nonzero(ok)
    if len(rows):
        j = order[rows, cols] + 1  # index into deriv
        y0, y1, y2 = deriv[rows, j - 1], deriv[rows, j], deriv[rows, j + 1]
        den = y0 - 2.0 * y1 + y2
        frac = np.where(np.abs(den) > 1e-12, 0.5 * (y0 - y2) / np.where(den == 0, 1, den), 0.0)
        frac = np.clip(frac, -0.5, 0.5)
        off[rows, cols] = s[j] + frac * step_px
        strength[rows, cols] = y1
    return off, strength


def measure_edge_offsets(
    gray: np.ndarray,
    pixels: Any,
    normals_px: Any,
    *,
    half_window_px: float,
    step_px: float = 0.5,
    min_contrast: float = 0.03,
) -> tuple[np.ndarray, np.ndarray]:
    """The strongest edge of the expected polarity near each prediction (:func:`edge_candidates`
    with one candidate).

    Returns
    -------
    offsets_px : (m,) float64
        NaN where no edge was found.
    strength : (m,) float64
    """
    off, st = edge_candidates(
        gray,
        pixels,
        normals_px,
        half_window_px=half_window_px,
        step_px=step_px,
        min_contrast=min_contrast,
    )
    return off[:, 0], st[:, 0]
