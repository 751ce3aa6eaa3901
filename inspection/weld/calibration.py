"""Weld-station camera calibration from circle-grid images (pure: arrays in, results out).

The weld paper (Sec. 3) initialises each camera's intrinsic matrix from dot-pattern images
and then fixes the extrinsics in the module (CAD) frame. Here both steps use images of one
flat circle-grid target (archive-v1 ``calibration/<id>/dots/``):

1. **Detection** (:func:`detect_circle_grid`): ``cv2.findCirclesGrid`` with a blob detector
   sized for the image, on a ``cv2.pyrDown`` copy of large frames; each centre is then
   refined at full resolution to the darkness-weighted centroid of its dot
   (:func:`refine_dot_centres`) and the grid is put in a canonical order
   (:func:`canonical_grid_order`), so that dot ``i`` is always the same physical dot.
2. **Intrinsics** (:func:`calibrate_camera`, first stage): ``cv2.calibrateCameraExtended``
   with OpenCV's five-parameter distortion ``[k1, k2, p1, p2, k3]`` on every view, one pose
   per view; views whose RMS is far above the others are dropped and the fit repeated.
   When the dot diameter is known, the perspective shift between a dot's centroid and the
   image of its centre is removed (:func:`dot_centroid_bias`) and the fit repeated.
3. **Extrinsics to the module frame** (second stage): some images show the target on the
   station's calibration fixture, at poses known in the module frame (``target.json``
   ``fixture_poses``). Their dots have known module-frame coordinates
   (:func:`fixture_points`), so all of a camera's fixture images together form one
   "view" whose pose *is* the camera's module-frame extrinsics. A final
   ``cv2.calibrateCameraExtended`` over the free views plus this merged view estimates
   intrinsics and extrinsics jointly. (The paper instead refines the extrinsics on module
   images against the CAD; a fixture of known pose needs no edge fitting on reflective
   metal, and its accuracy is that of the fixture; ``docs/calibration.md``.)
4. **Uncertainty** (:func:`calibration_covariance`): the Gauss-Newton covariance
   ``sigma^2 (J^T J)^-1`` of that joint fit, built from ``cv2.projectPoints`` Jacobians,
   ``sigma^2`` the residual variance per image coordinate. Its extrinsic block therefore
   includes the propagated intrinsic uncertainty and its correlations; its diagonal equals
   OpenCV's ``stdDeviationsIntrinsics`` / ``stdDeviationsExtrinsics``.

Frames and conventions (archive-v1): target point ``X_target`` on the plate, plate pose in
the module frame ``X_module = R_f @ X_target + t_f``, camera extrinsics
``X_cam = R @ X_module + t``; pixel coordinates follow OpenCV (origin at the centre of the
top-left pixel, x right, y down).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np
from scipy.spatial import cKDTree

from inspection.weld.camera import Camera, rotation_from_rvec, rvec_from_rotation

__all__ = [
    "CalibrationError",
    "CameraCalibrationResult",
    "CircleGrid",
    "GridDetection",
    "GridNotFoundError",
    "ParameterSigmas",
    "ViewResult",
    "calibrate_camera",
    "calibration_covariance",
    "canonical_grid_order",
    "detect_circle_grid",
    "detect_views",
    "dot_centroid_bias",
    "fixture_points",
    "grid_points",
    "pooled_pixel_sigma",
    "refine_dot_centres",
    "station_calibration_dict",
]

#: Intrinsic parameters in the order of ``cv2.projectPoints``' Jacobian columns 6..14.
INTRINSIC_NAMES = ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3")
#: Longest image side at which blobs are detected; larger frames are pyramid-reduced first.
DETECT_MAX_SIDE = 1400
_CRITERIA = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 200, 1e-14)


class GridNotFoundError(ValueError):
    """The circle grid was not found in one image (the message says why)."""


class CalibrationError(ValueError):
    """A camera cannot be calibrated from the views given (too few grids, no fixture view)."""


# --------------------------------------------------------------------------- the target
@dataclass(frozen=True)
class CircleGrid:
    """A planar circle-grid target (archive-v1 ``dots/target.json``).

    Parameters
    ----------
    rows, cols : int
        Dots per column and per row (OpenCV ``patternSize = (cols, rows)``).
    spacing_mm : float
        Symmetric grid: centre distance of neighbouring dots. Asymmetric grid: OpenCV's
        ``squareSize`` (see :func:`grid_points`).
    symmetric : bool
    dot_diameter_mm : float, optional
        Printed dot diameter; enables the perspective centroid correction.

    Raises
    ------
    ValueError
        Fewer than 2 rows or columns, a non-positive spacing, or a dot diameter outside
        ``(0, spacing_mm)``.
    """

    rows: int
    cols: int
    spacing_mm: float
    symmetric: bool = True
    dot_diameter_mm: float | None = None

    def __post_init__(self) -> None:
        if int(self.rows) < 2 or int(self.cols) < 2:
            raise ValueError(
                f"circle grid needs rows >= 2 and cols >= 2, got {self.rows} x {self.cols}"
            )
        if not np.isfinite(self.spacing_mm) or self.spacing_mm <= 0:
            raise ValueError(
                f"circle grid spacing_mm must be a positive number, got {self.spacing_mm}"
            )
        d = self.dot_diameter_mm
        if d is not None and not (np.isfinite(d) and 0 < d < self.spacing_mm):
            raise ValueError(
                f"dot_diameter_mm must lie between 0 and spacing_mm ({self.spacing_mm}), got {d}"
            )
        object.__setattr__(self, "rows", int(self.rows))
        object.__setattr__(self, "cols", int(self.cols))
        object.__setattr__(self, "spacing_mm", float(self.spacing_mm))

    @property
    def pattern_size(self) -> tuple[int, int]:
        """OpenCV's ``patternSize``: ``(cols, rows)``."""
        return (self.cols, self.rows)

    @property
    def size(self) -> int:
        """Number of dots."""
        return self.rows * self.cols


def grid_points(grid: CircleGrid) -> np.ndarray:
    """Dot centres in the target frame.

    Dot ``(r, c)`` has index ``r * cols + c``. A symmetric grid has it at
    ``[c * s, r * s, 0]`` (the simulator's convention); an asymmetric grid at
    ``[(2 c + r mod 2) * s, r * s, 0]`` (OpenCV's samples), ``s = spacing_mm``.

    Parameters
    ----------
    grid : CircleGrid

    Returns
    -------
    (rows * cols, 3) float64, target frame, mm
    """
    r, c = np.mgrid[0 : grid.rows, 0 : grid.cols]
    r, c = r.ravel().astype(np.float64), c.ravel().astype(np.float64)
    x = c if grid.symmetric else 2 * c + r % 2
    return np.column_stack([x * grid.spacing_mm, r * grid.spacing_mm, np.zeros(r.size)])


def fixture_points(grid: CircleGrid, R: Any, t: Any) -> np.ndarray:
    """Module-frame dot centres of a target at a known fixture pose.

    Parameters
    ----------
    grid : CircleGrid
    R : (3, 3) float
        Target-to-module rotation, ``X_module = R @ X_target + t``.
    t : (3,) float, mm

    Returns
    -------
    (rows * cols, 3) float64, module frame, mm
    """
    R = np.asarray(R, dtype=np.float64).reshape(3, 3)
    t = np.asarray(t, dtype=np.float64).reshape(3)
    return grid_points(grid) @ R.T + t


# --------------------------------------------------------------------------- detection
def _gray(image: Any) -> np.ndarray:
    """(H, W) uint8 of an (H, W) or (H, W, 3) RGB 8-bit image (converted once, on entry)."""
    img = np.asarray(image)
    if img.dtype != np.uint8:
        raise ValueError(f"dot images must be 8-bit (uint8), got {img.dtype}")
    if img.ndim == 3 and img.shape[2] == 3:
        return cv2.cvtColor(np.ascontiguousarray(img), cv2.COLOR_RGB2GRAY)
    if img.ndim == 2:
        return np.ascontiguousarray(img)
    raise ValueError(f"dot images must be (H, W) or (H, W, 3) RGB, got shape {img.shape}")


def _blob_detector(shape: tuple[int, int], grid: CircleGrid) -> cv2.SimpleBlobDetector:
    """OpenCV's blob detector tuned to the image scale: dark dots from ~2 px up to one cell."""
    h, w = shape
    p = cv2.SimpleBlobDetector_Params()
    p.filterByColor = True
    p.blobColor = 0
    p.filterByArea = True
    p.minArea = 3.0
    p.maxArea = float(w * h) / grid.size  # a dot is smaller than its grid cell
    p.minDistBetweenBlobs = 1.0
    p.filterByConvexity = True
    p.minConvexity = 0.8
    p.filterByInertia = True
    p.minInertiaRatio = 0.05  # ellipses up to a ~4.5:1 aspect (steeply tilted targets)
    p.filterByCircularity = False
    return cv2.SimpleBlobDetector_create(p)


def canonical_grid_order(centres: Any, grid: CircleGrid) -> np.ndarray:
    """Relabel detected centres so that dot ``i`` is always the same physical dot.

    ``cv2.findCirclesGrid`` may return a grid in any labeling the pattern allows (a
    symmetric ``7 x 9`` grid looks the same turned by 180 degrees; a square one also by
    90). Among the relabelings that map the target's points onto themselves, this keeps
    those that see the printed face (the target's x and y axes keep the image's
    orientation, so its z axis points away from the camera) and picks the one whose dot 0
    is nearest the image's top-left corner (smallest ``x + y``). A fixture pose in
    ``target.json`` refers to this labeling.

    Parameters
    ----------
    centres : (rows * cols, 2) float
        Image points in OpenCV's order, pixels.
    grid : CircleGrid

    Returns
    -------
    (rows * cols, 2) float64
        ``out[j]`` is the image of target point ``grid_points(grid)[j]``.
    """
    d = np.asarray(centres, dtype=np.float64).reshape(-1, 2)
    if len(d) != grid.size:
        raise ValueError(
            f"expected {grid.size} centres for a {grid.rows} x {grid.cols} grid, got {len(d)}"
        )
    obj = grid_points(grid)[:, :2]
    mean = obj.mean(axis=0)
    tree = cKDTree(obj)
    best: tuple[float, np.ndarray] | None = None
    for k in range(4):
        c, s = np.cos(k * np.pi / 2), np.sin(k * np.pi / 2)
        for mirror in (1.0, -1.0):
            T = np.array([[c, -s], [s, c]]) @ np.diag([mirror, 1.0])
            moved = (obj - mean) @ T.T + mean
            dist, perm = tree.query(moved)
            if dist.max() > 1e-6 * grid.spacing_mm or len(set(perm.tolist())) != grid.size:
                continue  # not a symmetry of this pattern
            q = np.empty_like(d)
            q[perm] = d  # detected point i is target point perm[i]
            A = np.linalg.lstsq(np.column_stack([obj - mean, np.ones(len(obj))]), q, rcond=None)[0]
            if np.linalg.det(A[:2].T) <= 0:
                continue  # would be the plate seen from behind
            score = float(q[0, 0] + q[0, 1])
            if best is None or score < best[0]:
                best = (score, q)
    if best is None:  # pragma: no cover - the identity is always a symmetry
        raise ValueError("no proper labeling of the detected grid (is the target mirrored?)")
    return best[1]


def _plane_background(xs: np.ndarray, ys: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Least-squares plane ``a + b x + c y`` through ring pixels, one 3-sigma rejection pass."""
    A = np.column_stack([np.ones_like(xs), xs, ys])
    coef = np.linalg.lstsq(A, values, rcond=None)[0]
    res = values - A @ coef
    mad = np.median(np.abs(res - np.median(res))) * 1.4826
    keep = np.abs(res) <= 3 * max(mad, 0.5)
    if keep.sum() >= 3 and not keep.all():
        coef = np.linalg.lstsq(A[keep], values[keep], rcond=None)[0]
    return coef


def refine_dot_centres(image: Any, centres: Any, *, iterations: int = 3) -> np.ndarray:
    """Sub-pixel dot centres: the darkness-weighted centroid of each dot.

    Around each centre, a disc of radius ``rho``, half the distance to the nearest other
    dot, is examined. The plate brightness ``B(x, y)`` is a plane fitted to the ring
    ``0.8 rho .. rho`` around the starting centre; the weights are the relative darkness
    ``max(0, 1 - I / B)`` inside ``0.8 rho``, which cancels uneven lighting and vignetting
    (both multiply the image, before and after the sensor gamma alike), and the centroid is
    ``cv2.moments`` of those weights. The disc is re-centred on the centroid up to
    ``iterations`` times. Blur is symmetric, so it does not move a centroid;
    the result is the centre of the dot's image (see :func:`dot_centroid_bias` for how
    that differs from the image of the dot's centre). ``cv2.cornerSubPix`` is meant for
    corners, and OpenCV has no grey-level blob refinement, hence this function.

    Parameters
    ----------
    image : (H, W) or (H, W, 3) uint8
        Dark dots on a light plate; colour images are RGB.
    centres : (n, 2) float
        Approximate centres, pixels (within about a third of the dot radius).
    iterations : int

    Returns
    -------
    (n, 2) float64, pixels
        Refined centres; a dot whose window leaves the image keeps its input centre.
    """
    gray = _gray(image).astype(np.float64)
    pts = np.asarray(centres, dtype=np.float64).reshape(-1, 2)
    if len(pts) < 2:
        raise ValueError("refine_dot_centres needs at least two centres (to size the windows)")
    h, w = gray.shape
    nn = cKDTree(pts).query(pts, k=2)[0][:, 1]
    out = pts.copy()
    for i, (radius, start) in enumerate(zip(0.5 * nn, pts, strict=True)):
        half = 1.1 * radius + 2.0  # room for the window to move while re-centring
        x0, y0 = int(np.floor(start[0] - half)), int(np.floor(start[1] - half))
        x1, y1 = int(np.ceil(start[0] + half)), int(np.ceil(start[1] + half))
        if x0 < 0 or y0 < 0 or x1 >= w or y1 >= h:
            continue
        patch = gray[y0 : y1 + 1, x0 : x1 + 1]
        ys, xs = np.mgrid[0 : y1 - y0 + 1, 0 : x1 - x0 + 1].astype(np.float64)
        c = start - [x0, y0]  # patch coordinates
        r2 = (xs - c[0]) ** 2 + (ys - c[1]) ** 2
        ring = (r2 >= (0.8 * radius) ** 2) & (r2 <= radius**2)
        if ring.sum() < 8:
            continue
        a, b, cc = _plane_background(xs[ring], ys[ring], patch[ring])
        background = np.maximum(a + b * xs + cc * ys, 1.0)
        darkness = np.clip(1.0 - patch / background, 0.0, None).astype(np.float32)
        for _ in range(iterations):
            if np.abs(c - (start - [x0, y0])).max() > half - radius:
                break  # moved too far for this patch: keep the last centre
            inner = ((xs - c[0]) ** 2 + (ys - c[1]) ** 2) < (0.8 * radius) ** 2
            m = cv2.moments(np.where(inner, darkness, np.float32(0.0)))
            if m["m00"] <= 0:
                break
            new = np.array([m["m10"] / m["m00"], m["m01"] / m["m00"]])
            done = np.hypot(*(new - c)) < 1e-4
            c = new
            if done:
                break
        out[i] = c + [x0, y0]
    return out


def detect_circle_grid(image: Any, grid: CircleGrid, *, refine: bool = True) -> np.ndarray:
    """Find the circle grid of ``grid`` in one image.

    ``cv2.findCirclesGrid`` (symmetric or asymmetric per ``grid``) with a
    ``SimpleBlobDetector`` tuned to the image (:func:`_blob_detector`); frames whose
    longer side exceeds ``DETECT_MAX_SIDE`` are searched on a ``cv2.pyrDown`` copy. The
    centres are then refined at full resolution (:func:`refine_dot_centres`) and put in
    canonical order (:func:`canonical_grid_order`).

    Parameters
    ----------
    image : (H, W) or (H, W, 3) uint8
        A raw camera frame (not undistorted); colour images are RGB.
    grid : CircleGrid
    refine : bool
        Refine the blob centres (default); ``False`` returns OpenCV's blob centres.

    Returns
    -------
    (rows * cols, 2) float64, raw pixels
        ``out[i]`` is the image of ``grid_points(grid)[i]``.

    Raises
    ------
    GridNotFoundError
        The grid was not found; the message gives the number of dark blobs seen.
    """
    gray = _gray(image)
    small, level = gray, 0
    while max(small.shape) > DETECT_MAX_SIDE:
        small = cv2.pyrDown(small)
        level += 1
    detector = _blob_detector(small.shape, grid)
    flags = cv2.CALIB_CB_SYMMETRIC_GRID if grid.symmetric else cv2.CALIB_CB_ASYMMETRIC_GRID
    found, centres = cv2.findCirclesGrid(
        small, grid.pattern_size, flags=flags, blobDetector=detector
    )
    if not found:
        found, centres = cv2.findCirclesGrid(
            small, grid.pattern_size, flags=flags | cv2.CALIB_CB_CLUSTERING, blobDetector=detector
        )
    if not found or centres is None:
        blobs = len(detector.detect(small))
        kind = "symmetric" if grid.symmetric else "asymmetric"
        raise GridNotFoundError(
            f"no {kind} {grid.cols} x {grid.rows} circle grid found ({blobs} dark blobs detected, "
            f"{grid.size} expected; is the whole target in view and in focus?)"
        )
    pts = centres.reshape(-1, 2).astype(np.float64) * (2.0**level)  # pyrDown keeps pixel 2i
    if refine:
        pts = refine_dot_centres(gray, pts)
    return canonical_grid_order(pts, grid)


@dataclass(frozen=True, eq=False)
class GridDetection:
    """The result of looking for the grid in one named image.

    Attributes
    ----------
    name : str
        Image name (the ``dots/`` file stem, e.g. ``"top_3"``).
    centres : (rows * cols, 2) float64 or None
        Raw pixel centres in canonical order; None when not found.
    reason : str
        Why the grid was not found (empty when found).
    image_size : (width, height)
    """

    name: str
    centres: np.ndarray | None
    reason: str
    image_size: tuple[int, int]

    @property
    def found(self) -> bool:
        """The grid was found."""
        return self.centres is not None


def detect_views(
    images: Sequence[Any], names: Sequence[str], grid: CircleGrid
) -> list[GridDetection]:
    """Run :func:`detect_circle_grid` on each image; a failure is recorded, not raised.

    Parameters
    ----------
    images : sequence of (H, W) or (H, W, 3) uint8
    names : sequence of str
        One name per image.
    grid : CircleGrid

    Returns
    -------
    list of GridDetection, in input order
    """
    if len(images) != len(names):
        raise ValueError(f"{len(images)} images but {len(names)} names")
    out = []
    for image, name in zip(images, names, strict=True):
        arr = np.asarray(image)
        size = (int(arr.shape[1]), int(arr.shape[0])) if arr.ndim >= 2 else (0, 0)
        try:
            out.append(GridDetection(name, detect_circle_grid(arr, grid), "", size))
        except ValueError as exc:  # GridNotFoundError, or an image of the wrong kind
            out.append(GridDetection(name, None, str(exc), size))
    return out


# --------------------------------------------------------------------------- bias
def dot_centroid_bias(
    grid: CircleGrid, K: Any, dist: Any, rvec: Any, tvec: Any, *, samples: int = 96
) -> np.ndarray:
    """Offset of each dot's image centroid from the image of its centre, pixels.

    A circle seen in perspective images to an ellipse whose centre is not the image of the
    circle's centre; the shift grows with the dot size and the tilt (Heikkila 2000, "Geometric
    camera calibration using circular control points", IEEE TPAMI 22(10)). The dot's
    boundary is projected (``cv2.projectPoints``, distortion included) as a ``samples``-gon
    and its area centroid compared with the projected centre. Subtracting the result from
    measured centroids gives the images of the dot centres.

    Parameters
    ----------
    grid : CircleGrid
        Needs ``dot_diameter_mm``.
    K : (3, 3) float
    dist : (5,) float
    rvec, tvec : (3,) float
        Target-to-camera pose, ``X_cam = R(rvec) @ X_target + tvec``, mm.
    samples : int

    Returns
    -------
    (rows * cols, 2) float64, pixels
        ``centroid - projected centre`` per dot.
    """
    if grid.dot_diameter_mm is None:
        raise ValueError("dot_centroid_bias needs the grid's dot_diameter_mm")
    centres = grid_points(grid)
    th = np.linspace(0.0, 2 * np.pi, samples, endpoint=False)
    ring = 0.5 * grid.dot_diameter_mm * np.column_stack([np.cos(th), np.sin(th), np.zeros(samples)])
    boundary = (centres[:, None, :] + ring[None]).reshape(-1, 3)
    K = np.asarray(K, dtype=np.float64)
    dist = np.asarray(dist, dtype=np.float64)
    rv = np.asarray(rvec, dtype=np.float64).reshape(3)
    tv = np.asarray(tvec, dtype=np.float64).reshape(3)
    poly = cv2.projectPoints(boundary, rv, tv, K, dist)[0].reshape(len(centres), samples, 2)
    proj = cv2.projectPoints(centres, rv, tv, K, dist)[0].reshape(-1, 2)
    x, y = poly[..., 0] - proj[:, None, 0], poly[..., 1] - proj[:, None, 1]
    xn, yn = np.roll(x, -1, axis=1), np.roll(y, -1, axis=1)
    cross = x * yn - xn * y
    area = cross.sum(axis=1) / 2
    cx = ((x + xn) * cross).sum(axis=1) / (6 * area)
    cy = ((y + yn) * cross).sum(axis=1) / (6 * area)
    return np.column_stack([cx, cy])


# --------------------------------------------------------------------------- results
@dataclass(frozen=True)
class ViewResult:
    """What happened to one calibration image.

    Attributes
    ----------
    name : str
    status : str
        ``"used"``, ``"rejected"`` (outlier view) or ``"not_found"`` (no grid).
    fixture : bool
        The image shows the target at a known fixture pose.
    rms_px : float or None
        RMS reprojection error of its dots in the final fit (for rejected views: when
        rejected), pixels.
    reason : str
    """

    name: str
    status: str
    fixture: bool
    rms_px: float | None = None
    reason: str = ""


@dataclass(frozen=True)
class ParameterSigmas:
    """1-sigma uncertainties of one camera's parameters.

    Attributes
    ----------
    fx, fy, cx, cy : float
        Pixels.
    dist : (5,) float64
        ``[k1, k2, p1, p2, k3]`` (0 for a coefficient held fixed).
    rvec : (3,) float64
        Rotation vector of ``R`` (module to camera), radians, per component.
    t_mm : (3,) float64
        Translation ``t``, mm, per component.
    center_mm : (3,) float64
        Camera centre ``-R.T @ t`` in the module frame, mm, per component.
    """

    fx: float
    fy: float
    cx: float
    cy: float
    dist: np.ndarray
    rvec: np.ndarray
    t_mm: np.ndarray
    center_mm: np.ndarray

    def to_archive_dict(self) -> dict[str, float]:
        """archive-v1 ``uncertainty.camera_sigma.<camera>``: the largest sigma of each group."""
        return {
            "f": float(max(self.fx, self.fy)),
            "c": float(max(self.cx, self.cy)),
            "rvec": float(np.max(self.rvec)),
            "t_mm": float(np.max(self.t_mm)),
        }

    def to_json(self) -> dict[str, Any]:
        return {
            "fx": self.fx,
            "fy": self.fy,
            "cx": self.cx,
            "cy": self.cy,
            "dist": self.dist.tolist(),
            "rvec": self.rvec.tolist(),
            "t_mm": self.t_mm.tolist(),
            "center_mm": self.center_mm.tolist(),
        }


@dataclass(frozen=True, eq=False)
class CameraCalibrationResult:
    """One calibrated camera with its uncertainty and what each image contributed.

    Attributes
    ----------
    camera : Camera
        Intrinsics, distortion and module-frame extrinsics.
    sigma : ParameterSigmas
    covariance : (P, P) float64
        Joint covariance of ``parameter_names`` (intrinsics, then the module pose).
    parameter_names : tuple of str
        ``fx fy cx cy k1 k2 p1 p2 [k3] rx ry rz tx ty tz``.
    rms_px : float
        RMS reprojection error per dot (OpenCV's definition), used views, final fit.
    pixel_sigma : float
        Residual standard deviation per image coordinate, ``sqrt(SSE / (2 N - P))``.
    sse : float
        Sum of squared residuals (px^2).
    dof : int
        ``2 N - P``: residual degrees of freedom.
    views : tuple of ViewResult
    fixture_spread_deg, fixture_spread_mm : float
        Largest rotation angle and camera-centre distance between the joint extrinsics and
        those from any single fixture image (0 with one fixture image): a check that the
        fixture poses and the labeling agree.
    bias_corrected : bool
        The perspective centroid correction was applied (the dot diameter was known).
    warnings : tuple of str
    """

    camera: Camera
    sigma: ParameterSigmas
    covariance: np.ndarray
    parameter_names: tuple[str, ...]
    rms_px: float
    pixel_sigma: float
    sse: float
    dof: int
    views: tuple[ViewResult, ...]
    fixture_spread_deg: float
    fixture_spread_mm: float
    bias_corrected: bool
    warnings: tuple[str, ...] = field(default=())

    @property
    def used(self) -> list[str]:
        """Names of the views in the final fit."""
        return [v.name for v in self.views if v.status == "used"]

    @property
    def rejected(self) -> list[str]:
        """Names of the views left out (outliers and images without a grid)."""
        return [v.name for v in self.views if v.status != "used"]

    def to_json(self) -> dict[str, Any]:
        """A JSON-ready report (the command's ``--json``)."""
        cam = self.camera
        return {
            "camera": cam.name,
            "image_size": list(cam.image_size),
            "K": cam.K.tolist(),
            "dist": cam.dist.tolist(),
            "R": cam.R.tolist(),
            "t": cam.t.tolist(),
            "center_mm": cam.center.tolist(),
            "rms_px": self.rms_px,
            "pixel_sigma": self.pixel_sigma,
            "sigma": self.sigma.to_json(),
            "views": [
                {
                    "name": v.name,
                    "status": v.status,
                    "fixture": v.fixture,
                    "rms_px": v.rms_px,
                    "reason": v.reason,
                }
                for v in self.views
            ],
            "fixture_spread_deg": self.fixture_spread_deg,
            "fixture_spread_mm": self.fixture_spread_mm,
            "bias_corrected": self.bias_corrected,
            "warnings": list(self.warnings),
        }


# --------------------------------------------------------------------------- fitting
def _flags(fix_k3: bool) -> int:
    return cv2.CALIB_FIX_K3 if fix_k3 else 0


def _fit(
    name: str,
    objects: list[np.ndarray],
    images: list[np.ndarray],
    size: tuple[int, int],
    fix_k3: bool,
    K0: np.ndarray | None = None,
    dist0: np.ndarray | None = None,
) -> tuple[float, np.ndarray, np.ndarray, list[np.ndarray], list[np.ndarray], np.ndarray]:
    """``cv2.calibrateCameraExtended``: rms, K, dist (5,), rvecs, tvecs, per-view RMS."""
    flags = _flags(fix_k3)
    if K0 is not None:
        flags |= cv2.CALIB_USE_INTRINSIC_GUESS
        K0, dist0 = K0.copy(), dist0.copy()
    try:
        rms, K, dist, rvecs, tvecs, _, _, per_view = cv2.calibrateCameraExtended(
            [o.astype(np.float64) for o in objects],
            [i.astype(np.float64) for i in images],
            size,
            K0,
            dist0,
            flags=flags,
            criteria=_CRITERIA,
        )
    except cv2.error as exc:  # degenerate views (all alike, too few points)
        raise CalibrationError(f"camera {name!r}: OpenCV's calibration failed: {exc.err}") from None
    d = np.zeros(5)
    d[: min(5, dist.size)] = dist.ravel()[:5]
    return (
        float(rms),
        K,
        d,
        [np.asarray(r, dtype=np.float64).reshape(3) for r in rvecs],
        [np.asarray(t, dtype=np.float64).reshape(3) for t in tvecs],
        np.asarray(per_view, dtype=np.float64).ravel(),
    )


def calibration_covariance(
    objects: Sequence[Any],
    images: Sequence[Any],
    K: Any,
    dist: Any,
    rvecs: Sequence[Any],
    tvecs: Sequence[Any],
    *,
    fix_k3: bool = False,
) -> tuple[np.ndarray, float, int]:
    """Gauss-Newton covariance of a multi-view camera calibration.

    With ``J`` the Jacobian of all reprojection residuals with respect to the shared
    intrinsics ``fx fy cx cy k1 k2 p1 p2 [k3]`` and each view's ``rvec, tvec`` (from
    ``cv2.projectPoints``), the covariance of the least-squares estimate is
    ``sigma^2 (J^T J)^-1`` with ``sigma^2 = SSE / (2 N - P)``, the residual variance per
    image coordinate (independent, equal-variance pixel noise; first order). This is the
    estimate OpenCV's ``calibrateCameraExtended`` reports only the diagonal of; the full
    matrix is needed to propagate the intrinsics' uncertainty into the extrinsics and the
    camera centre.

    Parameters
    ----------
    objects : sequence of (n_v, 3) float
        Object points of each view (any frame; one pose per view), mm.
    images : sequence of (n_v, 2) float
        Measured raw pixels.
    K : (3, 3) float
    dist : (5,) float
    rvecs, tvecs : sequence of (3,) float
        Object-to-camera pose of each view.
    fix_k3 : bool
        ``k3`` was held fixed (its column is left out).

    Returns
    -------
    covariance : (P, P) float64
        Ordered ``fx fy cx cy k1 k2 p1 p2 [k3]`` then ``rx ry rz tx ty tz`` per view.
    sse : float
        Sum of squared residuals, px^2.
    dof : int
        ``2 N - P``.
    """
    K = np.asarray(K, dtype=np.float64)
    dist = np.asarray(dist, dtype=np.float64).reshape(5)
    n_int = 8 if fix_k3 else 9
    n_views = len(objects)
    P = n_int + 6 * n_views
    blocks, residuals = [], []
    for v, (obj, img, rv, tv) in enumerate(zip(objects, images, rvecs, tvecs, strict=True)):
        obj = np.asarray(obj, dtype=np.float64).reshape(-1, 3)
        img = np.asarray(img, dtype=np.float64).reshape(-1, 2)
        proj, jac = cv2.projectPoints(
            obj, np.asarray(rv, np.float64), np.asarray(tv, np.float64), K, dist
        )
        residuals.append((img - proj.reshape(-1, 2)).ravel())
        J = np.zeros((2 * len(obj), P))
        J[:, :n_int] = jac[:, 6 : 6 + n_int]
        J[:, n_int + 6 * v : n_int + 6 * v + 6] = jac[:, :6]
        blocks.append(J)
    J = np.vstack(blocks)
    r = np.concatenate(residuals)
    dof = int(len(r) - P)
    if dof <= 0:
        raise CalibrationError(f"{len(r) // 2} dots cannot determine {P} parameters")
    sse = float(r @ r)
    JtJ = J.T @ J
    cov = (sse / dof) * np.linalg.pinv(JtJ, rcond=1e-15, hermitian=True)
    return cov, sse, dof


def _centre_sigma(rvec: np.ndarray, t: np.ndarray, cov_pose: np.ndarray) -> np.ndarray:
    """1-sigma of the camera centre ``C = -R(rvec)^T t`` from the (6, 6) pose covariance."""
    J = np.zeros((3, 6))
    R = rotation_from_rvec(rvec)
    J[:, 3:] = -R.T
    h = 1e-7
    for k in range(3):
        dr = np.zeros(3)
        dr[k] = h
        J[:, k] = (-rotation_from_rvec(rvec + dr).T @ t + rotation_from_rvec(rvec - dr).T @ t) / (
            2 * h
        )
    return np.sqrt(np.clip(np.diag(J @ cov_pose @ J.T), 0.0, None))


def _rotation_angle_deg(Ra: np.ndarray, Rb: np.ndarray) -> float:
    return float(np.rad2deg(np.linalg.norm(rvec_from_rotation(Ra @ Rb.T))))


def _view_rms(
    obj: np.ndarray,
    img: np.ndarray,
    K: np.ndarray,
    dist: np.ndarray,
    rv: np.ndarray,
    tv: np.ndarray,
) -> float:
    proj = cv2.projectPoints(obj, rv, tv, K, dist)[0].reshape(-1, 2)
    return float(np.sqrt(np.mean(np.sum((img - proj) ** 2, axis=1))))


def calibrate_camera(
    name: str,
    detections: Sequence[GridDetection],
    grid: CircleGrid,
    fixture_poses: Mapping[str, tuple[Any, Any]],
    *,
    fix_k3: bool = False,
    min_views: int = 3,
    outlier_factor: float = 3.0,
    outlier_floor_px: float = 0.25,
    spread_warn_mm: float = 1.0,
    spread_warn_deg: float = 0.2,
) -> CameraCalibrationResult:
    """Intrinsics, distortion and module-frame extrinsics of one camera, with sigmas.

    Stages (module docstring): a per-view ``cv2.calibrateCameraExtended`` fit on every
    image with a grid; outlier views (RMS above ``outlier_factor`` times the median and
    above ``outlier_floor_px``) dropped one at a time and the fit repeated; the
    perspective centroid correction (twice) when ``grid.dot_diameter_mm`` is known; then
    the joint fit in which all fixture images share one pose, the camera's extrinsics in
    the module frame; then the covariance (:func:`calibration_covariance`).

    Parameters
    ----------
    name : str
        Camera name.
    detections : sequence of GridDetection
        All of this camera's images (same size).
    grid : CircleGrid
    fixture_poses : mapping of image name to (R (3, 3), t (3,))
        Target-to-module poses (``X_module = R @ X_target + t``, mm) of the images taken
        on the fixture; names of other cameras' images are ignored.
    fix_k3 : bool
        Hold ``k3`` at 0 (narrow lenses barely constrain it).
    min_views : int
        Fewest usable images (at least 3, one of them on the fixture).
    outlier_factor, outlier_floor_px : float
    spread_warn_mm, spread_warn_deg : float
        Warn when a single fixture image's extrinsics differ from the joint ones by more.

    Returns
    -------
    CameraCalibrationResult

    Raises
    ------
    CalibrationError
        Images of different sizes, fewer than ``min_views`` grids found, or no usable image
        at a fixture pose.
    """
    sizes = {d.image_size for d in detections}
    if len(sizes) > 1:
        raise CalibrationError(f"camera {name!r}: dot images have different sizes {sorted(sizes)}")
    if not detections:
        raise CalibrationError(f"camera {name!r}: no dot images")
    size = next(iter(sizes))
    found = [d for d in detections if d.found]
    min_views = max(int(min_views), 3)
    if len(found) < min_views:
        failures = "; ".join(f"{d.name}: {d.reason}" for d in detections if not d.found)
        raise CalibrationError(
            f"camera {name!r}: circle grid found in {len(found)} of {len(detections)} images, "
            f"need at least {min_views}" + (f" ({failures})" if failures else "")
        )
    fixture = {k: v for k, v in fixture_poses.items() if any(d.name == k for d in detections)}
    obj_t = grid_points(grid)
    centres = {d.name: np.asarray(d.centres, dtype=np.float64) for d in found}
    rejected: dict[str, tuple[float, str]] = {}

    # stage 1: per-view fit, outliers out one at a time
    while True:
        names = [d.name for d in found if d.name not in rejected]
        _, K, dist, rvecs, tvecs, per_view = _fit(
            name, [obj_t] * len(names), [centres[n] for n in names], size, fix_k3
        )
        med = float(np.median(per_view))
        worst = int(np.argmax(per_view))
        limit = max(outlier_factor * med, outlier_floor_px)
        if per_view[worst] <= limit or len(names) <= min_views:
            break
        rejected[names[worst]] = (
            float(per_view[worst]),
            f"outlier view: RMS {per_view[worst]:.3f} px > {limit:.3f} px "
            f"({outlier_factor:g} x median {med:.3f} px)",
        )

    # stage 1b: perspective centroid correction
    measured = {n: centres[n].copy() for n in names}
    corrected = dict(measured)
    bias_corrected = grid.dot_diameter_mm is not None
    if bias_corrected:
        for _ in range(2):
            corrected = {
                n: measured[n] - dot_centroid_bias(grid, K, dist, rv, tv)
                for n, rv, tv in zip(names, rvecs, tvecs, strict=True)
            }
            _, K, dist, rvecs, tvecs, per_view = _fit(
                name, [obj_t] * len(names), [corrected[n] for n in names], size, fix_k3, K, dist
            )

    # stage 2: joint fit, all fixture views share the module-frame pose
    fix_names = [n for n in names if n in fixture]
    if not fix_names:
        listed = ", ".join(sorted(fixture)) or "none of this camera's images"
        raise CalibrationError(
            f"camera {name!r}: no usable image at a known fixture pose (target.json "
            f"fixture_poses lists {listed}; usable: {', '.join(names)}), so the extrinsics "
            "in the module frame cannot be found"
        )
    free = [n for n in names if n not in fixture]
    fix_obj = np.vstack([fixture_points(grid, *fixture[n]) for n in fix_names])
    fix_img = np.vstack([corrected[n] for n in fix_names])
    objects = [obj_t] * len(free) + [fix_obj]
    images = [corrected[n] for n in free] + [fix_img]
    _, K, dist, rvecs, tvecs, per_view = _fit(name, objects, images, size, fix_k3, K, dist)
    rv_m, tv_m = rvecs[-1], tvecs[-1]

    cov, sse, dof = calibration_covariance(objects, images, K, dist, rvecs, tvecs, fix_k3=fix_k3)
    n_int = 8 if fix_k3 else 9
    m = n_int + 6 * (len(objects) - 1)  # the merged fixture view's block
    keep = list(range(n_int)) + list(range(m, m + 6))
    cov_out = cov[np.ix_(keep, keep)]
    sd = np.sqrt(np.clip(np.diag(cov_out), 0.0, None))
    sd_dist = np.zeros(5)
    sd_dist[: n_int - 4] = sd[4:n_int]
    sigma = ParameterSigmas(
        fx=float(sd[0]),
        fy=float(sd[1]),
        cx=float(sd[2]),
        cy=float(sd[3]),
        dist=sd_dist,
        rvec=sd[n_int : n_int + 3].copy(),
        t_mm=sd[n_int + 3 : n_int + 6].copy(),
        center_mm=_centre_sigma(rv_m, tv_m, cov_out[n_int:, n_int:]),
    )
    camera = Camera(name, K, dist, rotation_from_rvec(rv_m), tv_m, size)

    # per-view RMS in the final model, and the fixture consistency check
    views: list[ViewResult] = []
    spread_deg = spread_mm = 0.0
    for d in detections:
        is_fix = d.name in fixture
        if not d.found:
            views.append(ViewResult(d.name, "not_found", is_fix, None, d.reason))
        elif d.name in rejected:
            rms_r, why = rejected[d.name]
            views.append(ViewResult(d.name, "rejected", is_fix, rms_r, why))
        elif is_fix:
            obj = fixture_points(grid, *fixture[d.name])
            rms_v = _view_rms(obj, corrected[d.name], K, dist, rv_m, tv_m)
            views.append(ViewResult(d.name, "used", True, rms_v))
            if len(fix_names) > 1:
                ok, rv1, tv1 = cv2.solvePnP(
                    obj,
                    corrected[d.name],
                    K,
                    dist,
                    rv_m.copy(),
                    tv_m.copy(),
                    True,
                    cv2.SOLVEPNP_ITERATIVE,
                )
                R1 = rotation_from_rvec(rv1.ravel())
                spread_deg = max(spread_deg, _rotation_angle_deg(R1, camera.R))
                spread_mm = max(
                    spread_mm, float(np.linalg.norm(-R1.T @ tv1.ravel() - camera.center))
                )
        else:
            i = free.index(d.name)
            rms_v = _view_rms(obj_t, corrected[d.name], K, dist, rvecs[i], tvecs[i])
            views.append(ViewResult(d.name, "used", False, rms_v))
    n_pts = sum(len(i) for i in images)
    warnings = []
    if spread_mm > spread_warn_mm or spread_deg > spread_warn_deg:
        warnings.append(
            f"fixture images disagree: single-image extrinsics differ from the joint ones by up to "
            f"{spread_deg:.3f} deg and {spread_mm:.2f} mm (check target.json fixture_poses and that "
            "dot 0 is the grid corner nearest the image's top-left)"
        )
    if not bias_corrected:
        warnings.append(
            "target.json gives no dot_diameter_mm: perspective centroid shift not corrected"
        )
    return CameraCalibrationResult(
        camera=camera,
        sigma=sigma,
        covariance=cov_out,
        parameter_names=INTRINSIC_NAMES[:n_int] + ("rx", "ry", "rz", "tx", "ty", "tz"),
        rms_px=float(np.sqrt(sse / n_pts)),
        pixel_sigma=float(np.sqrt(sse / dof)),
        sse=sse,
        dof=dof,
        views=tuple(views),
        fixture_spread_deg=spread_deg,
        fixture_spread_mm=spread_mm,
        bias_corrected=bias_corrected,
        warnings=tuple(warnings),
    )


# --------------------------------------------------------------------------- output
def pooled_pixel_sigma(results: Sequence[CameraCalibrationResult]) -> float:
    """Residual standard deviation per image coordinate over all cameras, px.

    ``sqrt(sum SSE / sum dof)``: the archive-v1 ``uncertainty.pixel_sigma``.
    """
    dof = sum(r.dof for r in results)
    if dof <= 0:
        raise ValueError("no residual degrees of freedom")
    return float(np.sqrt(sum(r.sse for r in results) / dof))


def station_calibration_dict(
    results: Sequence[CameraCalibrationResult],
    *,
    calibration_id: str,
    station_id: str,
    valid_from: str | None,
    pixel_sigma: float | None = None,
) -> dict[str, Any]:
    """The archive-v1 calibration file of a station, uncertainty block included.

    ``pixel_sigma`` is the 1-sigma localisation of *defect* pixels that consumers
    propagate (archive-v1 ``uncertainty.pixel_sigma``); ``None`` writes the pooled dot
    residual instead, which is only the precision of dot centres and far smaller.

    Parameters
    ----------
    results : sequence of CameraCalibrationResult
        One per camera, in the station's camera order.
    calibration_id, station_id : str
    valid_from : str or None
        ISO 8601 UTC (``2026-11-30T06:00:00Z``).

    Returns
    -------
    dict
        JSON-ready ``stations/<station>/calibration/<calibration_id>.json`` content.
    """
    out: dict[str, Any] = {
        "schema": "linesight.calibration/1",
        "calibration_id": calibration_id,
        "station_id": station_id,
    }
    if valid_from is not None:
        out["valid_from"] = valid_from
    out["cameras"] = {r.camera.name: r.camera.to_calibration_dict() for r in results}
    out["uncertainty"] = {
        "pixel_sigma": pooled_pixel_sigma(results) if pixel_sigma is None else float(pixel_sigma),
        "camera_sigma": {r.camera.name: r.sigma.to_archive_dict() for r in results},
    }
    return out
