"""Monocular 3-D points for defect pixels that triangulation cannot serve (weld paper, Sec. 3).

"In areas where the dual-view configuration is ill-conditioned (cases of near gazing angles
or partially occluded welds), the methodology relies on a single-image depth estimator that
has been pre-calibrated to the module geometry. Thus, the predicted depth map is aligned to
the CAD frame and intersected with the segmented mask, providing a dense set of 3D samples
that complement the triangulated points. Each 3D sample is associated with a weight that
depends on the segmentation confidence, the incidence angle and the local conditioning of
the triangulation."

The network's depth head predicts relative depth of the rectified weld window. Here:

1. :func:`reliable_cad_weight` -- where the CAD ray-cast depth can anchor it: the ray meets
   the CAD, not too obliquely, and the segmenter calls the pixel background (a defect is
   where the part may differ from the CAD);
2. :func:`align_monocular_depth` -- the per-image scale and shift onto the CAD depth
   (:func:`inspection.weld.nn.depth.align_scale_shift`, Huber-robust) and the robust
   residual sigma, which is the monocular depth's own uncertainty;
   :func:`align_monocular_depth_local` fits the same scale and shift in a neighbourhood
   of every pixel, for a depth head trained to be right only locally (on crops);
3. :func:`monocular_points` -- the 3-D point of a pixel at its aligned depth along its ray
   (Eq. 2 with the aligned depth);
4. :class:`MonocularLifter` -- the lifting stage's single-view hook
   (:class:`inspection.weld.lifting.pipeline.SingleViewLifter`, ``source = "monocular"``).
   Each sample gets the weight of :func:`inspection.weld.nn.depth.depth_sample_weight`
   (segmentation confidence, incidence angle; no triangulation conditioning for a
   single-view sample, factor 1), which scales the depth variance as ``sigma^2 / w``.
   Where the pixel's ray also meets the CAD, the monocular depth and the CAD hit are fused
   by inverse variance along the ray (the CAD hit's variance along the ray from its
   Eq. (6) covariance; the lateral covariance stays the ray cast's); where the ray misses the CAD (a defect past a silhouette, a part out of
   tolerance), the monocular point stands alone.

Pure: arrays and cameras in, arrays out.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
from scipy.ndimage import map_coordinates

from inspection.weld.camera import Camera, pixel_rays
from inspection.weld.lifting.raycast import RayHits
from inspection.weld.lifting.uncertainty import CalibrationSigma, ray_cast_covariance
from inspection.weld.nn.depth import align_scale_shift, depth_sample_weight

__all__ = [
    "MonocularAlignment",
    "MonocularLifter",
    "LocalAlignment",
    "MonocularView",
    "align_monocular_depth",
    "align_monocular_depth_local",
    "monocular_points",
    "reliable_cad_weight",
]


def _image(value: Any, name: str, shape: tuple[int, int] | None = None) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim != 2:
        raise ValueError(f"{name} must be an (h, w) map, got shape {arr.shape}")
    if shape is not None and arr.shape != shape:
        raise ValueError(f"{name} has shape {arr.shape}, expected {shape}")
    return arr


def reliable_cad_weight(
    cad_depth_mm: Any,
    cos_incidence: Any,
    background_probability: Any | None = None,
    *,
    max_incidence_deg: float = 60.0,
    min_background: float = 0.9,
) -> np.ndarray:
    """Where the CAD ray-cast depth is reliable enough to anchor the monocular depth.

    Parameters
    ----------
    cad_depth_mm : (h, w) float
        Camera-frame depth of the CAD hit of each pixel; NaN where the ray misses.
    cos_incidence : (h, w) float
        ``|d . n|`` of the hit.
    background_probability : (h, w) float, optional
        Segmenter probability of background; pixels below ``min_background`` are left out.
    max_incidence_deg : float
        More oblique hits are left out (a small pose error moves them far along the ray).
    min_background : float

    Returns
    -------
    (h, w) float64 in [0, 1]
        ``cos(theta)^2`` of the usable pixels (the same inverse-variance factor as
        :func:`~inspection.weld.nn.depth.depth_sample_weight`), 0 elsewhere.
    """
    depth = _image(cad_depth_mm, "cad_depth_mm")
    cos = _image(cos_incidence, "cos_incidence", depth.shape)
    ok = np.isfinite(depth) & np.isfinite(cos) & (cos >= np.cos(np.deg2rad(max_incidence_deg)))
    if background_probability is not None:
        bg = _image(background_probability, "background_probability", depth.shape)
        ok &= bg >= min_background
    return np.where(ok, np.nan_to_num(cos) ** 2, 0.0)


class MonocularAlignment(NamedTuple):
    """Result of :func:`align_monocular_depth`.

    depth_mm : (h, w) float32 -- ``scale * pred + shift``, camera-frame depth, mm.
    scale, shift : float
    valid : bool -- False when the weighted pixels cannot fix a scale (then ``depth_mm`` is
        NaN everywhere).
    sigma_mm : float -- robust (1.4826 x median absolute) residual on the anchor pixels.
    n_pixels : int -- anchor pixels used.
    """

    depth_mm: np.ndarray
    scale: float
    shift: float
    valid: bool
    sigma_mm: float
    n_pixels: int


def align_monocular_depth(
    predicted: Any,
    cad_depth_mm: Any,
    weight: Any,
    *,
    huber_mm: float = 0.5,
    min_pixels: int = 100,
) -> MonocularAlignment:
    """Anchor a relative depth map to the CAD frame with one scale and shift per image.

    Parameters
    ----------
    predicted : (h, w) float
        The network's relative depth (any affine frame).
    cad_depth_mm : (h, w) float
        CAD ray-cast camera-frame depth, NaN where unknown.
    weight : (h, w) float >= 0
        Anchor weight (:func:`reliable_cad_weight`); 0 excludes.
    huber_mm : float
        Huber threshold of the robust fit (pixels that the CAD does not describe: the
        as-built part's tolerances, a screw head). The fit is then repeated by plain
        weighted least squares on the pixels within ``max(3 sigma, huber_mm)`` of it
        (``sigma`` the robust residual), which removes the outliers' remaining pull.
    min_pixels : int
        Fewer anchor pixels make the alignment invalid.

    Returns
    -------
    MonocularAlignment
    """
    pred = _image(predicted, "predicted")
    ref = _image(cad_depth_mm, "cad_depth_mm", pred.shape)
    w = _image(weight, "weight", pred.shape)
    w = np.where(np.isfinite(ref) & np.isfinite(pred), w, 0.0)
    n = int(np.count_nonzero(w > 0))
    nan_map = np.full(pred.shape, np.nan, np.float32)
    if n < min_pixels:
        return MonocularAlignment(nan_map, 1.0, 0.0, False, float("inf"), n)
    fit = align_scale_shift(
        np.nan_to_num(pred)[None], np.nan_to_num(ref)[None], w[None], huber_mm=huber_mm
    )
    if not bool(fit.valid[0]):
        return MonocularAlignment(nan_map, 1.0, 0.0, False, float("inf"), n)
    # Trimmed refit: Huber bounds the outliers' pull but does not remove it.
    residual = np.abs(fit.scale[0] * pred + fit.shift[0] - ref)
    sigma = 1.4826 * float(np.median(residual[w > 0]))
    keep = np.where(residual <= max(3.0 * sigma, huber_mm), w, 0.0)
    if np.count_nonzero(keep > 0) >= min_pixels:
        refit = align_scale_shift(np.nan_to_num(pred)[None], np.nan_to_num(ref)[None], keep[None])
        if bool(refit.valid[0]):
            fit = refit
    scale, shift = float(fit.scale[0]), float(fit.shift[0])
    aligned = scale * pred + shift
    residual = np.abs(aligned - ref)[w > 0]
    sigma = float(1.4826 * np.median(residual))
    return MonocularAlignment(aligned.astype(np.float32), scale, shift, True, sigma, n)


class LocalAlignment(NamedTuple):
    """Result of :func:`align_monocular_depth_local` (maps on the input grid).

    depth_mm : (h, w) float32 -- ``scale * pred + shift`` per pixel; NaN where invalid.
    scale, shift : (h, w) float32 -- the local affine map.
    sigma_mm : (h, w) float32 -- RMS residual of the local fit on its anchor pixels.
    valid : (h, w) bool -- enough anchor weight and spread of the prediction nearby.
    """

    depth_mm: np.ndarray
    scale: np.ndarray
    shift: np.ndarray
    sigma_mm: np.ndarray
    valid: np.ndarray


def align_monocular_depth_local(
    predicted: Any,
    cad_depth_mm: Any,
    weight: Any,
    *,
    radius_px: int,
    min_weight: float = 20.0,
    ridge: float = 1e-3,
) -> LocalAlignment:
    """Scale and shift onto the CAD depth fitted in a square neighbourhood of every pixel.

    The same weighted least squares as :func:`align_monocular_depth`, on the anchor pixels
    within ``radius_px`` (box sums with ``cv2.boxFilter``, as in the guided filter of He et
    al. 2013), then the coefficients averaged over the same box. Use it when the depth
    network is only trained to be right up to an affine map *locally* (on training crops):
    one affine map for the whole image then leaves errors of millimetres.

    Parameters
    ----------
    predicted, cad_depth_mm, weight : (h, w) float
        As :func:`align_monocular_depth`.
    radius_px : int
        Half-size of the neighbourhood, px of this grid.
    min_weight : float
        Less anchor weight in the neighbourhood makes a pixel invalid.
    ridge : float
        The local scale is shrunk towards the image's scale (:func:`align_monocular_depth`
        without Huber) with a weight of ``ridge`` times the prediction's variance on all
        anchors, so that a neighbourhood where the prediction is flat (scale and shift
        cannot be told apart) keeps the image's scale with a local shift.

    Returns
    -------
    LocalAlignment
    """
    import cv2

    pred = _image(predicted, "predicted")
    ref = _image(cad_depth_mm, "cad_depth_mm", pred.shape)
    w = _image(weight, "weight", pred.shape)
    if radius_px < 1:
        raise ValueError(f"radius_px must be >= 1, got {radius_px}")
    ok = np.isfinite(ref) & np.isfinite(pred) & (w > 0)
    w = np.where(ok, w, 0.0)
    p = np.where(ok, pred, 0.0)
    r = np.where(ok, ref, 0.0)
    size = (2 * radius_px + 1, 2 * radius_px + 1)

    def box(x: np.ndarray) -> np.ndarray:
        return cv2.boxFilter(x, cv2.CV_64F, size, normalize=False, borderType=cv2.BORDER_CONSTANT)

    sw = box(w)
    safe = np.maximum(sw, 1e-12)
    r0 = float(np.average(r[ok], weights=w[ok])) if ok.any() else 0.0
    mp, mr = box(w * p) / safe, box(w * (r - r0)) / safe
    vp = box(w * p * p) / safe - mp * mp
    cov = box(w * p * (r - r0)) / safe - mp * mr
    global_var = float(np.var(p[ok])) if ok.any() else 1.0
    s0 = 0.0
    if ok.sum() >= 2 and global_var > 0:
        fit = align_scale_shift(p[None], r[None], w[None])
        s0 = float(fit.scale[0]) if bool(fit.valid[0]) else 0.0
    lam = ridge * max(global_var, 1e-12)
    scale = (cov + lam * s0) / (np.maximum(vp, 0.0) + lam)
    shift = mr - scale * mp + r0
    valid = sw >= min_weight
    # Average the coefficients over the box (guided filter), over valid pixels only.
    cnt = np.maximum(box(valid.astype(np.float64)), 1e-12)
    scale = box(np.where(valid, scale, 0.0)) / cnt
    shift = box(np.where(valid, shift, 0.0)) / cnt
    aligned = scale * np.nan_to_num(pred) + shift
    res2 = box(w * (aligned - np.where(ok, ref, aligned)) ** 2) / safe
    sigma = np.sqrt(np.maximum(res2, 0.0))
    valid &= np.isfinite(pred) & np.isfinite(aligned)
    nan = np.float32(np.nan)
    return LocalAlignment(
        np.where(valid, aligned, nan).astype(np.float32),
        scale.astype(np.float32),
        shift.astype(np.float32),
        np.where(valid, sigma, nan).astype(np.float32),
        valid,
    )


def monocular_points(
    window_px: Any, depth_mm: Any, window_camera: Camera
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """3-D points of window pixels at their (aligned) monocular depth.

    ``X = C + (z / (d . a)) d`` with ``d`` the unit ray of the pixel (Eq. 2), ``a`` the
    optical axis and ``z`` the camera-frame depth sampled bilinearly from ``depth_mm``.

    Parameters
    ----------
    window_px : (n, 2) float
        Pixel coordinates in the depth map's grid (OpenCV convention).
    depth_mm : (h, w) float
        Camera-frame depth, mm (NaN unknown).
    window_camera : Camera
        The distortion-free camera of that grid (e.g.
        :attr:`inspection.weld.training.rectify.RectifiedRoi.roi_camera`).

    Returns
    -------
    points_mm : (n, 3) float64, module frame; NaN where invalid
    distance_mm : (n,) float64, along the unit ray from the camera centre
    valid : (n,) bool -- inside the grid with a finite depth
    """
    px = np.asarray(window_px, dtype=np.float64).reshape(-1, 2)
    depth = _image(depth_mm, "depth_mm")
    h, w = depth.shape
    inside = (px[:, 0] >= -0.5) & (px[:, 0] <= w - 0.5) & (px[:, 1] >= -0.5) & (px[:, 1] <= h - 0.5)
    z = np.full(len(px), np.nan)
    if inside.any():
        z[inside] = map_coordinates(
            depth, [px[inside, 1], px[inside, 0]], order=1, mode="nearest", prefilter=False
        )
    origins, d = pixel_rays(px, window_camera) if len(px) else (np.zeros((0, 3)),) * 2
    along = d @ window_camera.optical_axis if len(px) else np.zeros(0)
    valid = inside & np.isfinite(z) & (z > 0) & (along > 0)
    lam = np.where(valid, z / np.where(along > 0, along, 1.0), np.nan)
    pts = origins + lam[:, None] * d if len(px) else np.zeros((0, 3))
    return pts, lam, valid


@dataclass(frozen=True, eq=False)
class MonocularView:
    """The aligned monocular depth of one view, in its rectified window.

    Attributes
    ----------
    camera : Camera
        The raw (calibrated) camera the lifting stage's pixels refer to.
    window_camera : Camera
        Distortion-free camera of the window grid the maps are sampled on.
    window_offset : (2,) float
        ``(x0, y0)``: window pixel = ideal pixel of ``camera`` minus this.
    depth_mm : (h, w) float32
        Aligned camera-frame depth on the window grid, mm; NaN unknown.
    sigma_mm : (h, w) float32
        1-sigma of ``depth_mm`` (the alignment's residual), mm; NaN unknown.
    confidence : (h, w) float32 or None
        Segmenter probability of the pixel's class on the same grid (None: 1).
    """

    camera: Camera
    window_camera: Camera
    window_offset: tuple[float, float]
    depth_mm: np.ndarray
    sigma_mm: np.ndarray
    confidence: np.ndarray | None = None

    @classmethod
    def from_alignment(
        cls,
        camera: Camera,
        window_camera: Camera,
        window_offset: tuple[float, float],
        alignment: MonocularAlignment | LocalAlignment,
        confidence: np.ndarray | None = None,
    ) -> MonocularView:
        """From a global (:class:`MonocularAlignment`) or local alignment on the window grid."""
        depth = np.asarray(alignment.depth_mm, dtype=np.float32)
        sigma = np.broadcast_to(np.asarray(alignment.sigma_mm, dtype=np.float32), depth.shape)
        valid = np.broadcast_to(np.asarray(alignment.valid), depth.shape)
        return cls(
            camera,
            window_camera,
            window_offset,
            np.where(valid, depth, np.nan).astype(np.float32),
            np.where(valid, sigma, np.nan).astype(np.float32),
            confidence,
        )

    def window_pixels(self, raw_pixels: Any) -> np.ndarray:
        """Window-grid coordinates of raw pixels, (n, 2) float64."""
        from inspection.weld.camera import undistort_pixels

        ideal = undistort_pixels(raw_pixels, self.camera)
        return ideal - np.asarray(self.window_offset, dtype=np.float64)


class MonocularLifter:
    """Single-view hook of the lifting stage with ``point_source = "monocular"``.

    Parameters
    ----------
    views : mapping of camera name -> MonocularView
    fuse_ray_cast : bool
        Where the pixel's ray meets the CAD, fuse the monocular depth with the CAD hit
        (inverse-variance weighted distance along the ray). False: the monocular point
        alone.
    max_incidence_deg, min_confidence : float
        Passed to :func:`~inspection.weld.nn.depth.depth_sample_weight`; samples beyond
        them get no monocular point.
    miss_incidence_deg : float
        Incidence assumed where the ray misses the CAD (no normal known).
    min_sigma_mm : float
        Floor of the monocular depth's 1-sigma (a local fit can look better than it is).

    Notes
    -----
    A view without a :class:`MonocularView` lifts no monocular point, nor do pixels
    whose aligned depth is unknown (NaN).
    """

    source = "monocular"

    def __init__(
        self,
        views: Mapping[str, MonocularView],
        *,
        fuse_ray_cast: bool = True,
        max_incidence_deg: float = 80.0,
        min_confidence: float = 0.0,
        miss_incidence_deg: float = 45.0,
        min_sigma_mm: float = 0.05,
    ) -> None:
        self.views = dict(views)
        self.min_sigma_mm = float(min_sigma_mm)
        self.fuse_ray_cast = bool(fuse_ray_cast)
        self.max_incidence_deg = float(max_incidence_deg)
        self.min_confidence = float(min_confidence)
        self.miss_incidence_deg = float(miss_incidence_deg)

    def lift(
        self,
        view: str,
        camera: Camera,
        pixels: np.ndarray,
        hits: RayHits,
        sigma: CalibrationSigma,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Monocular points (n, 3), covariances (n, 3, 3) and validity (n,) for raw ``pixels``.

        The :class:`~inspection.weld.lifting.pipeline.SingleViewLifter` protocol: one source
        (``"monocular"``) for every valid point, so pixels the monocular depth cannot serve
        are invalid here; :meth:`lift_with_sources` also returns ray-cast points for them.

        Parameters
        ----------
        view : str
            Camera name.
        camera : Camera
            The raw camera of ``pixels``.
        pixels : (n, 2) float
            Raw pixel coordinates (centreline chain points).
        hits : RayHits
            Their rays' nominal CAD hits (from the lifting stage).
        sigma : CalibrationSigma
        """
        X, C, ok, sources = self.lift_with_sources(view, camera, pixels, hits, sigma)
        mono = ok & (sources == self.source)
        X[~mono] = np.nan
        C[~mono] = np.nan
        return X, C, mono

    def lift_with_sources(
        self,
        view: str,
        camera: Camera,
        pixels: np.ndarray,
        hits: RayHits,
        sigma: CalibrationSigma,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """As :meth:`lift`, plus a per-point source: ``"monocular"`` where the monocular
        depth contributed, ``"ray_cast"`` where only the CAD hit could (the monocular depth
        is unknown there or its weight is 0), ``""`` where neither.

        Returns
        -------
        points : (n, 3) float64
        covariances : (n, 3, 3) float64
        valid : (n,) bool
        sources : (n,) object array of str
        """
        px = np.asarray(pixels, dtype=np.float64).reshape(-1, 2)
        n = len(px)
        X = np.full((n, 3), np.nan)
        C = np.full((n, 3, 3), np.nan)
        sources = np.full(n, "", dtype=object)
        hit = hits.hit & np.isfinite(hits.cos_incidence) if n else np.zeros(0, dtype=bool)
        mv = self.views.get(view)
        use = np.zeros(n, dtype=bool)
        if n and mv is not None:
            wpx = mv.window_pixels(px)
            _, lam_m, valid = monocular_points(wpx, mv.depth_mm, mv.window_camera)
            h, w = mv.sigma_mm.shape
            col = np.clip(np.rint(wpx[:, 0]), 0, w - 1).astype(np.int64)
            row = np.clip(np.rint(wpx[:, 1]), 0, h - 1).astype(np.int64)
            sigma_z = np.asarray(mv.sigma_mm, dtype=np.float64)[row, col]
            origins, d = pixel_rays(px, camera)
            conf = np.ones(n)
            if mv.confidence is not None:
                conf = map_coordinates(
                    np.asarray(mv.confidence, dtype=np.float64),
                    [wpx[:, 1], wpx[:, 0]],
                    order=0,
                    mode="nearest",
                    prefilter=False,
                )
                conf = np.clip(conf, 0.0, 1.0)
            theta = np.where(
                hit,
                np.arccos(np.clip(np.nan_to_num(hits.cos_incidence, nan=1.0), 0.0, 1.0)),
                np.deg2rad(self.miss_incidence_deg),
            )
            weight = depth_sample_weight(
                conf,
                theta,
                max_incidence_deg=self.max_incidence_deg,
                min_confidence=self.min_confidence,
            )
            along = d @ camera.optical_axis
            sigma_lam = (
                np.maximum(sigma_z, self.min_sigma_mm)
                / np.sqrt(np.maximum(weight, 1e-12))
                / np.maximum(along, 1e-6)
            )
            use = valid & (weight > 0) & np.isfinite(sigma_lam)
            f = float(camera.K[0, 0])
            alone = np.flatnonzero(use & ~(hit & self.fuse_ray_cast))
            if len(alone):
                dv = d[alone]
                dd = np.einsum("ni,nj->nij", dv, dv)
                lateral = (sigma.pixel_sigma * lam_m[alone] / f) ** 2
                X[alone] = origins[alone] + lam_m[alone, None] * dv
                C[alone] = (sigma_lam[alone] ** 2)[:, None, None] * dd + lateral[:, None, None] * (
                    np.eye(3) - dd
                )
            fuse = np.flatnonzero(use & hit & self.fuse_ray_cast)
            if len(fuse):
                # Both estimates lie on the pixel's ray: fuse the distances along it by
                # inverse variance; the lateral covariance stays the ray cast's.
                Xr = hits.points_mm[fuse]
                Cr = ray_cast_covariance(Xr, hits.normals[fuse], camera, sigma)
                dv = d[fuse]
                var_r = np.einsum("ni,nij,nj->n", dv, Cr, dv)
                var_m = sigma_lam[fuse] ** 2
                lam_r = np.einsum("ni,ni->n", dv, Xr - origins[fuse])
                var_f = 1.0 / (1.0 / np.maximum(var_r, 1e-12) + 1.0 / var_m)
                lam_f = var_f * (lam_r / np.maximum(var_r, 1e-12) + lam_m[fuse] / var_m)
                X[fuse] = origins[fuse] + lam_f[:, None] * dv
                P = np.eye(3)[None] - np.einsum("ni,nj->nij", dv, dv)
                C[fuse] = np.einsum("nij,njk,nlk->nil", P, Cr, P) + var_f[:, None, None] * (
                    np.einsum("ni,nj->nij", dv, dv)
                )
            sources[use] = self.source
        rest = np.flatnonzero(hit & ~use)
        if len(rest):
            X[rest] = hits.points_mm[rest]
            C[rest] = ray_cast_covariance(X[rest], hits.normals[rest], camera, sigma)
            sources[rest] = "ray_cast"
        return X, C, sources != "", sources
