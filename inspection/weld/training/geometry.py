"""CAD geometry of the rectified windows: per-pixel CAD hits, depth targets and the
cross-view correspondence grid with mutual visibility (the region V of the weld paper's
Eq. 4).

Every pixel of a (possibly downscaled) rectified window is a ray of the window's pinhole
camera (Eq. 2, :attr:`~inspection.weld.training.rectify.RectifiedRoi.roi_camera`); casting it
on the nominal CAD (:class:`~inspection.weld.lifting.raycast.CadSurface`, Embree) gives
:class:`WindowHits`: the surface point, its camera-frame depth, the incidence angle and the
pixel's footprint on the surface. From those:

- :func:`cad_depth_target` -- the depth the monocular head is trained on when an archive has
  no rendered depth (customer archives): CAD ray-cast depth where the ray meets the CAD at
  a usable angle;
- :func:`view_correspondence` -- for each pixel of a source view, where its surface point
  appears in the target view's window (in ``grid_sample`` coordinates, as
  :func:`inspection.weld.nn.losses.cross_view_kl` takes them) and whether the target camera
  sees that point unoccluded, at a usable angle and inside its window;
- :func:`seam_proximity` -- how near each pixel's surface point lies to a CAD weld seam, the
  optional extra input channel of the network (docs/network.md, "CAD seam prior").

These depend only on the calibration and the CAD, so they are computed once per
(calibration, CAD) and shared by every capture of it. The nominal CAD differs from the
as-built module by the fixture and part tolerances (a few tenths of a mm, 1-3 px at
1296 px width), so the grid is exact for the CAD and approximate for the part; the
consistency term compares probability maps, which tolerates that.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from inspection.weld.camera import Camera, pixel_rays, points_to_camera, project_points
from inspection.weld.lifting.raycast import CadSurface
from inspection.weld.surface_curves import resample_polyline
from inspection.weld.training.rectify import RectifiedRoi

__all__ = [
    "CrossViewCorrespondence",
    "WindowHits",
    "cad_depth_target",
    "cast_window",
    "scaled_shape",
    "seam_proximity",
    "view_correspondence",
    "window_pixel_centres",
]


def scaled_shape(shape: tuple[int, int], scale: float) -> tuple[int, int]:
    """``(rows, cols)`` of a window resized by ``scale``, as
    :func:`inspection.weld.nn.preprocess.resize_rgb` makes it (``round``, at least 1)."""
    if not 0.0 < scale <= 1.0:
        raise ValueError(f"scale must be in (0, 1], got {scale}")
    return max(1, round(shape[0] * scale)), max(1, round(shape[1] * scale))


def window_pixel_centres(roi: RectifiedRoi, shape: tuple[int, int]) -> np.ndarray:
    """Window coordinates of the pixel centres of the window resized to ``shape``.

    Pixel ``(i, j)`` of an area-resized image of ``shape`` covers the window pixels around
    ``u = (j + 0.5) * width / cols - 0.5``, ``v = (i + 0.5) * height / rows - 0.5``.

    Returns
    -------
    ndarray of shape (rows, cols, 2), float64
        ``(u, v)`` in full-resolution window pixels (OpenCV convention).
    """
    rows, cols = shape
    u = (np.arange(cols) + 0.5) * (roi.width / cols) - 0.5
    v = (np.arange(rows) + 0.5) * (roi.height / rows) - 0.5
    uu, vv = np.meshgrid(u, v)
    return np.stack([uu, vv], axis=-1)


@dataclass(frozen=True, eq=False)
class WindowHits:
    """CAD hits of the rays through every pixel of a (resized) rectified window.

    Attributes
    ----------
    camera : str
    shape : (rows, cols)
    points_mm : ndarray of shape (rows, cols, 3), float64, module frame
        First CAD hit; NaN where the ray misses.
    normals : ndarray of shape (rows, cols, 3), float64
        Outward unit normal of the hit triangle; NaN on a miss.
    depth_mm : ndarray of shape (rows, cols), float32
        Camera-frame z of the hit (the depth the simulator renders); NaN on a miss.
    cos_incidence : ndarray of shape (rows, cols), float32
        ``|d . n|`` (1: looking straight at the surface); NaN on a miss.
    footprint_mm : ndarray of shape (rows, cols), float32
        Length on the surface of one pixel of this grid along the steepest direction,
        ``z / f_eff / cos(incidence)``; NaN on a miss.
    window_camera : Camera
        The full-resolution window's pinhole camera (``RectifiedRoi.roi_camera``).
    """

    camera: str
    shape: tuple[int, int]
    points_mm: np.ndarray
    normals: np.ndarray
    depth_mm: np.ndarray
    cos_incidence: np.ndarray
    footprint_mm: np.ndarray
    window_camera: Camera

    def grid_pixels(self, points_mm: np.ndarray) -> np.ndarray:
        """Grid coordinates ``(col, row)`` of module-frame points (Eq. 1 in the window,
        then the resize), (n, 2) float64; NaN behind the camera."""
        uv = project_points(points_mm, self.window_camera)
        w, h = self.window_camera.image_size
        rows, cols = self.shape
        return np.column_stack(
            [(uv[:, 0] + 0.5) * cols / w - 0.5, (uv[:, 1] + 0.5) * rows / h - 0.5]
        )

    @property
    def hit(self) -> np.ndarray:
        """(rows, cols) bool: the ray meets the CAD."""
        return np.isfinite(self.depth_mm)


def cast_window(
    roi: RectifiedRoi, surface: CadSurface, *, shape: tuple[int, int] | None = None
) -> WindowHits:
    """Cast the ray of every pixel of the window (resized to ``shape``) on the CAD.

    Parameters
    ----------
    roi : RectifiedRoi
    surface : CadSurface
        Nominal CAD of the station's part.
    shape : (rows, cols), optional
        Pixel grid; default the window's full resolution.

    Returns
    -------
    WindowHits
    """
    shape = roi.shape if shape is None else (int(shape[0]), int(shape[1]))
    cam = roi.roi_camera
    uv = window_pixel_centres(roi, shape).reshape(-1, 2)
    origins, directions = pixel_rays(uv, cam)
    hits = surface.cast(origins, directions)
    rows, cols = shape
    pts = hits.points_mm.reshape(rows, cols, 3)
    depth = np.full(len(uv), np.nan)
    ok = hits.hit
    if ok.any():
        depth[ok] = points_to_camera(hits.points_mm[ok], cam)[:, 2]
    f_eff = float(cam.K[0, 0]) * cols / roi.width
    cos = hits.cos_incidence
    with np.errstate(divide="ignore", invalid="ignore"):
        footprint = depth / f_eff / cos
    return WindowHits(
        camera=roi.name,
        shape=shape,
        points_mm=pts,
        normals=hits.normals.reshape(rows, cols, 3),
        depth_mm=depth.reshape(shape).astype(np.float32),
        cos_incidence=cos.reshape(shape).astype(np.float32),
        footprint_mm=footprint.reshape(shape).astype(np.float32),
        window_camera=cam,
    )


#: Gaussian width of :func:`seam_proximity` (mm on the part): about two bead half-widths.
SEAM_PRIOR_SIGMA_MM = 2.5


def seam_proximity(
    hits: WindowHits,
    seams_mm: list[np.ndarray] | tuple[np.ndarray, ...],
    *,
    sigma_mm: float = SEAM_PRIOR_SIGMA_MM,
    step_mm: float = 0.25,
) -> np.ndarray:
    """Nearness of each pixel's CAD surface point to the nearest weld seam centre line.

    ``p = exp(-d**2 / (2 sigma**2))`` with ``d`` the 3-D distance (module frame, mm) from
    the first CAD hit of the pixel's ray to the nearest seam centre line (sampled every
    ``step_mm``); 0 where the ray misses the CAD. It depends only on the calibration and
    the CAD. It tells the network where a missing weld can be (only on a seam) and that a
    bright or dark line away from every seam is not a bead.

    Parameters
    ----------
    hits : WindowHits
        :func:`cast_window` of the window at the network's input grid.
    seams_mm : sequence of ndarray of shape (k, 3)
        Seam centre lines (archive-v1 ``weld_seams[].polyline_mm``), k >= 1.
    sigma_mm : float > 0
    step_mm : float > 0

    Returns
    -------
    ndarray of shape hits.shape, float32 in [0, 1]
    """
    from scipy.spatial import cKDTree

    if not sigma_mm > 0 or not step_mm > 0:
        raise ValueError(f"sigma_mm and step_mm must be > 0, got {sigma_mm}, {step_mm}")
    samples = [resample_polyline(np.asarray(seam, np.float64), step_mm) for seam in seams_mm]
    out = np.zeros(hits.shape, np.float32)
    if not samples or not any(len(p) for p in samples):
        raise ValueError("seam_proximity needs at least one seam point")
    ok = hits.hit
    if ok.any():
        tree = cKDTree(np.concatenate(samples))
        d, _ = tree.query(hits.points_mm[ok], distance_upper_bound=5.0 * sigma_mm)
        out[ok] = np.exp(-0.5 * np.square(d / sigma_mm)).astype(np.float32)  # inf -> 0
    return out


def cad_depth_target(
    hits: WindowHits, *, max_incidence_deg: float = 75.0
) -> tuple[np.ndarray, np.ndarray]:
    """Depth target from the nominal CAD, for archives without rendered depth.

    Parameters
    ----------
    hits : WindowHits
    max_incidence_deg : float
        Pixels that see the surface more obliquely are left out: there a small pose error
        moves the hit far along the ray, so the CAD depth is not reliable.

    Returns
    -------
    depth_mm : ndarray of shape (rows, cols), float32
        Camera-frame z of the CAD hit; NaN where not reliable.
    reliable : ndarray of shape (rows, cols), bool
    """
    cos_max = np.cos(np.deg2rad(max_incidence_deg))
    reliable = hits.hit & (np.nan_to_num(hits.cos_incidence) >= cos_max)
    depth = np.where(reliable, hits.depth_mm, np.nan).astype(np.float32)
    return depth, reliable


@dataclass(frozen=True, eq=False)
class CrossViewCorrespondence:
    """Where each pixel of a source view's window appears in a target view's window.

    Attributes
    ----------
    source, target : str
        Camera names.
    grid : ndarray of shape (rows, cols, 2), float32
        ``grid_sample`` coordinates (``align_corners=False``, x first) in the *target*
        window for every pixel of the source grid; scale-free (the same for any resizing
        of the target window). 2.0 (outside) where the source ray misses the CAD.
    visible : ndarray of shape (rows, cols), bool
        Mutual visibility: the source ray hits the CAD at a usable angle, and the target
        camera sees that point first along its line of sight, at a usable angle, inside
        its window.
    """

    source: str
    target: str
    grid: np.ndarray
    visible: np.ndarray


def view_correspondence(
    source_hits: WindowHits,
    target: RectifiedRoi,
    surface: CadSurface,
    *,
    max_incidence_deg: float = 60.0,
    visibility_tolerance_mm: float = 0.1,
) -> CrossViewCorrespondence:
    """The CAD correspondence of a source window onto a target window (Eq. 4's ``P_hat`` and V).

    Parameters
    ----------
    source_hits : WindowHits
        CAD hits of the source window's pixel grid (:func:`cast_window`).
    target : RectifiedRoi
        The other view's window.
    surface : CadSurface
        Nominal CAD.
    max_incidence_deg : float
        Both cameras must see the point closer to the normal than this. A surface offset
        ``dz`` between the nominal CAD and the part moves the correspondence along the
        surface by ``dz tan(theta)``: with the fixture and part tolerances (~0.3 mm) that is
        0.5 mm at 60 degrees but 1.7 mm at 80 (measured on simulated captures: 3-30 px at
        1296 px width for the edge camera's grazing view of the top face).
    visibility_tolerance_mm : float
        The target's first hit along its line of sight must lie this close to the point.

    Returns
    -------
    CrossViewCorrespondence
    """
    rows, cols = source_hits.shape
    pts = source_hits.points_mm.reshape(-1, 3)
    nrm = source_hits.normals.reshape(-1, 3)
    cos_max = np.cos(np.deg2rad(max_incidence_deg))
    ok = np.isfinite(pts).all(axis=1) & (
        np.nan_to_num(source_hits.cos_incidence.reshape(-1)) >= cos_max
    )
    grid = np.full((len(pts), 2), 2.0)
    visible = np.zeros(len(pts), dtype=bool)
    idx = np.flatnonzero(ok)
    if len(idx):
        cam = target.roi_camera
        to_cam = cam.center - pts[idx]
        dist = np.linalg.norm(to_cam, axis=1)
        cos_t = np.einsum("ij,ij->i", nrm[idx], to_cam) / np.maximum(dist, 1e-12)
        uv = project_points(pts[idx], cam)
        g = np.column_stack(
            [
                (2.0 * uv[:, 0] + 1.0) / target.width - 1.0,
                (2.0 * uv[:, 1] + 1.0) / target.height - 1.0,
            ]
        )
        finite = np.isfinite(g).all(axis=1)
        grid[idx[finite]] = g[finite]
        inside = finite & (np.abs(np.nan_to_num(g, nan=2.0)) <= 1.0).all(axis=1)
        candidate = inside & (cos_t >= cos_max)
        seen = np.zeros(len(idx), dtype=bool)
        if candidate.any():
            seen[candidate] = surface.visible_from(
                pts[idx[candidate]], cam.center, tolerance_mm=visibility_tolerance_mm
            )
        visible[idx] = seen
    return CrossViewCorrespondence(
        source=source_hits.camera,
        target=target.name,
        grid=grid.reshape(rows, cols, 2).astype(np.float32),
        visible=visible.reshape(rows, cols),
    )
