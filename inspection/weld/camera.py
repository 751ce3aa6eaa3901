"""Calibrated pinhole cameras of the dual-view weld station (archive-v1 camera model).

The model is OpenCV's: a pinhole with intrinsic matrix ``K`` and lens distortion
``[k1, k2, p1, p2, k3]``; the extrinsics map the module (part) frame to the camera frame,
``X_cam = R @ X_module + t``, so the camera centre is ``-R.T @ t`` (archive-v1,
"Conventions"). Pixel coordinates follow OpenCV: the origin is the centre of the top-left
pixel, x to the right, y down.

Two kinds of pixel coordinates appear in linesight and every function says which one it
takes:

* **raw** pixels: where a point appears in the image the camera wrote (lens distortion
  included). Archive images and label masks are raw.
* **ideal** pixels: the same ray under the distortion-free pinhole with the same ``K``.
  ``undistort_pixels`` maps raw to ideal; ``undistort_maps`` resamples a whole raw image.

The weld paper (Sec. 3) writes the projection as its Eq. (1), ``s [u, v, 1]^T = K (R X + t)``,
and the back-projected ray of a pixel as its Eq. (2), ``X(lambda) = C + lambda d``. Here
Eq. (1) is :func:`project_points` (with distortion: the paper rectifies first) and Eq. (2)
is :func:`pixel_rays`. Both use OpenCV (``cv2.projectPoints`` and ``cv2.undistortPoints``
iterated to convergence) rather than hand-written distortion code.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from inspection.io.models import Calibration, CameraCalibration

__all__ = [
    "Camera",
    "cameras_from_calibration",
    "look_at",
    "pixel_rays",
    "points_to_camera",
    "project_points",
    "rotation_from_rvec",
    "rvec_from_rotation",
    "undistort_maps",
    "undistort_pixels",
]

# cv2.undistortPoints iterates a fixed 5 times unless given a criterion; iterate to
# convergence so that project -> undistort round trips hold to ~1e-12 px.
_UNDISTORT_CRITERIA = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 100, 1e-14)
_FAST_CRITERIA = (cv2.TERM_CRITERIA_COUNT, 5, 0.0)
_RESIDUAL_PX = 1e-7
_ROTATION_TOL = 1e-6


def _matrix(value: Any, shape: tuple[int, ...], name: str) -> np.ndarray:
    """Convert once to a finite float64 array of ``shape``; the error names the field."""
    arr = np.array(value, dtype=np.float64)
    if arr.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} holds non-finite values: {arr.tolist()}")
    arr.setflags(write=False)
    return arr


def _points(value: Any, dim: int, name: str) -> np.ndarray:
    """Points as an ``(n, dim)`` float64 array; a single point ``(dim,)`` becomes ``(1, dim)``."""
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim == 1 and arr.shape[0] == dim:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != dim:
        raise ValueError(
            f"{name} must be an array of shape (n, {dim}), got shape {arr.shape}; "
            f"stack points as rows, e.g. np.asarray(points).reshape(-1, {dim})"
        )
    return arr


def rotation_from_rvec(rvec: Any) -> np.ndarray:
    """Rotation matrix of a Rodrigues rotation vector.

    Parameters
    ----------
    rvec : (3,) float
        Axis times angle, radians.

    Returns
    -------
    R : (3, 3) float64
    """
    r = _matrix(rvec, (3,), "rvec")
    return cv2.Rodrigues(r)[0]


def rvec_from_rotation(R: Any) -> np.ndarray:
    """Rodrigues rotation vector of a rotation matrix.

    Parameters
    ----------
    R : (3, 3) float
        A rotation (orthonormal, determinant +1).

    Returns
    -------
    rvec : (3,) float64
        Axis times angle, radians, angle in [0, pi].
    """
    m = _matrix(R, (3, 3), "R")
    return cv2.Rodrigues(m)[0].ravel()


def look_at(
    center_mm: Any, target_mm: Any, right_hint: Any = (1.0, 0.0, 0.0)
) -> tuple[np.ndarray, np.ndarray]:
    """Extrinsics of a camera at ``center_mm`` whose optical axis passes through ``target_mm``.

    Parameters
    ----------
    center_mm, target_mm : (3,) float, module frame, mm
    right_hint : (3,) float
        Direction the image x axis should follow as closely as possible (it is made
        perpendicular to the optical axis). Must not be parallel to the optical axis.

    Returns
    -------
    R : (3, 3) float64
        Rows are the camera x (right), y (down) and z (forward) axes in the module frame.
    t : (3,) float64
        So that ``X_cam = R @ X_module + t``.
    """
    c = _matrix(center_mm, (3,), "center_mm")
    z = _matrix(target_mm, (3,), "target_mm") - c
    if np.linalg.norm(z) == 0:
        raise ValueError("look_at: target_mm equals center_mm; the optical axis is undefined")
    z = z / np.linalg.norm(z)
    hint = _matrix(right_hint, (3,), "right_hint")
    x = hint - (hint @ z) * z
    if np.linalg.norm(x) < 1e-9:
        raise ValueError("look_at: right_hint is parallel to the optical axis; pick another")
    x = x / np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z])
    return R, -R @ c


@dataclass(frozen=True, eq=False)
class Camera:
    """One calibrated camera (archive-v1 camera model).

    Parameters
    ----------
    name : str
        Camera name as in ``station.json`` (e.g. ``"top"``, ``"edge"``).
    K : (3, 3) float64
        Intrinsic matrix ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`` in raw-image pixels.
    dist : (5,) float64
        OpenCV distortion ``[k1, k2, p1, p2, k3]``.
    R : (3, 3) float64
        Rotation, module frame to camera frame (``X_cam = R @ X_module + t``).
    t : (3,) float64
        Translation, mm.
    image_size : (width, height) int
        Raw image size in pixels.

    Raises
    ------
    ValueError
        Wrong shapes, non-finite numbers, ``R`` not a rotation, ``K`` not an upper-triangular
        pinhole matrix with positive focal lengths, or a non-positive image size.
    """

    name: str
    K: np.ndarray
    dist: np.ndarray
    R: np.ndarray
    t: np.ndarray
    image_size: tuple[int, int]

    def __post_init__(self) -> None:
        where = f"camera {self.name!r}"
        K = _matrix(self.K, (3, 3), f"{where}: K")
        zero = (K[0, 1], K[1, 0], K[2, 0], K[2, 1])
        if K[0, 0] <= 0 or K[1, 1] <= 0 or any(zero) or K[2, 2] != 1.0:
            raise ValueError(
                f"{where}: K must be [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] with fx, fy > 0 "
                f"(OpenCV's model has no skew), got {K.tolist()}"
            )
        R = _matrix(self.R, (3, 3), f"{where}: R")
        err = np.abs(R @ R.T - np.eye(3)).max()
        if err > _ROTATION_TOL or np.linalg.det(R) < 0:
            raise ValueError(
                f"{where}: R is not a rotation (|R R^T - I| = {err:.2e}, det = "
                f"{np.linalg.det(R):.6f}); it must be orthonormal with determinant +1"
            )
        size = tuple(int(v) for v in self.image_size)
        if len(size) != 2 or min(size) <= 0:
            raise ValueError(
                f"{where}: image_size must be (width, height) > 0, got {self.image_size}"
            )
        object.__setattr__(self, "K", K)
        object.__setattr__(self, "dist", _matrix(self.dist, (5,), f"{where}: dist"))
        object.__setattr__(self, "R", R)
        object.__setattr__(self, "t", _matrix(self.t, (3,), f"{where}: t"))
        object.__setattr__(self, "image_size", size)

    # ------------------------------------------------------------------ properties
    @property
    def center(self) -> np.ndarray:
        """(3,) float64: camera centre in the module frame, mm (``-R.T @ t``)."""
        return -self.R.T @ self.t

    @property
    def rvec(self) -> np.ndarray:
        """(3,) float64: Rodrigues vector of ``R``, radians."""
        return rvec_from_rotation(self.R)

    @property
    def optical_axis(self) -> np.ndarray:
        """(3,) float64: unit viewing direction (camera +z) in the module frame."""
        return self.R[2].copy()

    @property
    def width(self) -> int:
        return self.image_size[0]

    @property
    def height(self) -> int:
        return self.image_size[1]

    # ------------------------------------------------------------------ conversions
    @classmethod
    def from_calibration(cls, name: str, calibration: CameraCalibration) -> Camera:
        """Build from one camera entry of an archive-v1 calibration file.

        Parameters
        ----------
        name : str
        calibration : inspection.io.models.CameraCalibration

        Raises
        ------
        ValueError
            Naming the camera and the field when a matrix is not a valid camera.
        """
        return cls(
            name=name,
            K=calibration.K,
            dist=calibration.dist,
            R=calibration.R,
            t=calibration.t,
            image_size=tuple(calibration.image_size),
        )

    def to_calibration_dict(self) -> dict[str, Any]:
        """The archive-v1 ``cameras.<name>`` entry: plain lists, JSON-ready."""
        return {
            "image_size": [int(self.image_size[0]), int(self.image_size[1])],
            "K": self.K.tolist(),
            "dist": self.dist.tolist(),
            "R": self.R.tolist(),
            "t": self.t.tolist(),
        }

    def with_pose(self, R: Any, t: Any) -> Camera:
        """The same intrinsics with new extrinsics ``(R, t)``."""
        return Camera(self.name, self.K, self.dist, R, t, self.image_size)

    def with_intrinsics(self, K: Any, dist: Any | None = None) -> Camera:
        """The same pose with a new ``K`` (and optionally new distortion)."""
        return Camera(
            self.name, K, self.dist if dist is None else dist, self.R, self.t, self.image_size
        )

    def resized(self, image_size: tuple[int, int]) -> Camera:
        """The same camera read out at another size (sensor binning or scaling).

        The physical field of view is kept: focal lengths scale with the size and the
        principal point follows OpenCV's pixel-centre convention,
        ``c' = (c + 0.5) * s - 0.5``. Distortion coefficients act on normalised
        coordinates and do not change.

        Parameters
        ----------
        image_size : (width, height) int
            Must keep the aspect ratio within 1 %.
        """
        w, h = (int(v) for v in image_size)
        sx, sy = w / self.image_size[0], h / self.image_size[1]
        if w <= 0 or h <= 0 or abs(sx - sy) > 0.01 * max(sx, sy):
            raise ValueError(
                f"camera {self.name!r}: cannot resize {self.image_size[0]}x{self.image_size[1]} "
                f"to {w}x{h}: the aspect ratio must stay the same (scale x {sx:.4f} vs y {sy:.4f})"
            )
        K = self.K.copy()
        K[0, 0] *= sx
        K[1, 1] *= sy
        K[0, 2] = (K[0, 2] + 0.5) * sx - 0.5
        K[1, 2] = (K[1, 2] + 0.5) * sy - 0.5
        return Camera(self.name, K, self.dist, self.R, self.t, (w, h))


def cameras_from_calibration(calibration: Calibration) -> dict[str, Camera]:
    """All cameras of an archive-v1 calibration file, keyed by name.

    Parameters
    ----------
    calibration : inspection.io.models.Calibration

    Returns
    -------
    dict of str to Camera
    """
    return {name: Camera.from_calibration(name, cam) for name, cam in calibration.cameras.items()}


# ---------------------------------------------------------------------- geometry
def points_to_camera(points_mm: Any, camera: Camera) -> np.ndarray:
    """Module-frame points in the camera frame, ``X_cam = R @ X + t``.

    Parameters
    ----------
    points_mm : (n, 3) float, module frame, mm
    camera : Camera

    Returns
    -------
    (n, 3) float64, camera frame, mm; column 2 is the depth along the optical axis.
    """
    pts = _points(points_mm, 3, "points_mm")
    return pts @ camera.R.T + camera.t


def project_points(points_mm: Any, camera: Camera) -> np.ndarray:
    """Raw (distorted) pixel coordinates of module-frame points: the weld paper's Eq. (1).

    Eq. (1) of the weld paper, ``s [u, v, 1]^T = K [R | t] X``, extended by the lens
    distortion of the archive-v1 model (``cv2.projectPoints``), so that the result is
    where the point appears in the raw image the station wrote.

    Parameters
    ----------
    points_mm : (n, 3) float, module frame, mm
    camera : Camera

    Returns
    -------
    (n, 2) float64
        Raw pixel coordinates ``[x, y]``; NaN for points on or behind the camera plane
        (depth <= 0), which have no image.
    """
    pts = _points(points_mm, 3, "points_mm")
    if len(pts) == 0:
        return np.zeros((0, 2))
    px, _ = cv2.projectPoints(pts, camera.rvec, camera.t, camera.K, camera.dist)
    px = px.reshape(-1, 2)
    depth = pts @ camera.R[2] + camera.t[2]
    px[depth <= 0] = np.nan
    return px


def _distorted_pixels(xy: np.ndarray, camera: Camera) -> np.ndarray:
    """Raw pixels of normalised ideal coordinates (OpenCV's ``[k1, k2, p1, p2, k3]`` model).

    Only the convergence check of :func:`_normalized_ideal` uses this: on millions of
    points ``cv2.projectPoints`` is about ten times slower (it also builds Jacobians).
    """
    k1, k2, p1, p2, k3 = camera.dist
    x, y = xy[:, 0], xy[:, 1]
    r2 = x * x + y * y
    radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    K = camera.K
    return np.column_stack([K[0, 0] * xd + K[0, 2], K[1, 1] * yd + K[1, 2]])


def _normalized_ideal(pixels: np.ndarray, camera: Camera) -> np.ndarray:
    """Undistorted normalised coordinates ``(x, y)`` (so that the ray is ``[x, y, 1]``).

    A few fixed-point iterations first (cheap), then every point that does not reproject
    onto its pixel within ``_RESIDUAL_PX`` is iterated to convergence.
    """
    src = np.ascontiguousarray(pixels.reshape(-1, 1, 2))
    out = cv2.undistortPoints(src, camera.K, camera.dist, criteria=_FAST_CRITERIA).reshape(-1, 2)
    if not np.any(camera.dist):
        return out
    back = _distorted_pixels(out, camera)
    bad = np.flatnonzero(~(np.abs(back - pixels).max(axis=1) <= _RESIDUAL_PX))
    if len(bad):
        out[bad] = cv2.undistortPoints(
            src[bad], camera.K, camera.dist, criteria=_UNDISTORT_CRITERIA
        ).reshape(-1, 2)
    return out


def undistort_pixels(pixels: Any, camera: Camera) -> np.ndarray:
    """Ideal pinhole pixel coordinates (same ``K``) of raw pixel coordinates.

    Inverts the lens distortion with ``cv2.undistortPoints`` iterated to convergence.

    Parameters
    ----------
    pixels : (n, 2) float
        Raw (distorted) pixel coordinates ``[x, y]``.
    camera : Camera

    Returns
    -------
    (n, 2) float64
        Ideal pixel coordinates: where the same ray lands under the distortion-free
        pinhole ``K``.
    """
    px = _points(pixels, 2, "pixels")
    if len(px) == 0:
        return np.zeros((0, 2))
    xy = _normalized_ideal(px, camera)
    K = camera.K
    return np.column_stack([K[0, 0] * xy[:, 0] + K[0, 2], K[1, 1] * xy[:, 1] + K[1, 2]])


def pixel_rays(pixels: Any, camera: Camera) -> tuple[np.ndarray, np.ndarray]:
    """The module-frame ray through each raw pixel: the weld paper's Eq. (2).

    Eq. (2), ``X(lambda) = C + lambda d`` with ``C = -R^T t`` the camera centre and ``d``
    the unit direction obtained by inverting the projection (distortion included).

    Parameters
    ----------
    pixels : (n, 2) float
        Raw (distorted) pixel coordinates ``[x, y]``.
    camera : Camera

    Returns
    -------
    origins : (n, 3) float64, module frame, mm
        The camera centre, repeated.
    directions : (n, 3) float64, module frame
        Unit vectors; ``origins + lam * directions`` with ``lam > 0`` is in front of the camera.
    """
    px = _points(pixels, 2, "pixels")
    xy = _normalized_ideal(px, camera) if len(px) else np.zeros((0, 2))
    d_cam = np.column_stack([xy, np.ones(len(xy))])
    d_cam /= np.linalg.norm(d_cam, axis=1, keepdims=True)
    directions = d_cam @ camera.R  # (R.T @ d)^T for every row
    origins = np.broadcast_to(camera.center, directions.shape).copy()
    return origins, directions


def undistort_maps(
    camera: Camera,
    *,
    new_K: Any | None = None,
    image_size: tuple[int, int] | None = None,
    map_type: int = cv2.CV_32FC1,
) -> tuple[np.ndarray, np.ndarray]:
    """Maps for ``cv2.remap`` that turn a raw image into an ideal pinhole image.

    ``cv2.remap(raw, map1, map2, cv2.INTER_LINEAR)`` gives the image the distortion-free
    pinhole ``new_K`` (default: the camera's own ``K``) would see; ideal pixel ``(x, y)``
    takes its value from raw pixel ``(map1[y, x], map2[y, x])`` (for ``CV_32FC1`` maps).

    Parameters
    ----------
    camera : Camera
    new_K : (3, 3) float, optional
        Intrinsics of the rectified image; default ``camera.K``.
    image_size : (width, height), optional
        Size of the rectified image; default the camera's.
    map_type : int
        ``cv2.CV_32FC1`` (default, two float maps) or ``cv2.CV_16SC2`` (fast fixed point).

    Returns
    -------
    map1, map2 : ndarray
        For ``CV_32FC1``: (H, W) float32 raw x and raw y coordinates.
    """
    K_new = camera.K if new_K is None else _matrix(new_K, (3, 3), "new_K")
    size = camera.image_size if image_size is None else tuple(int(v) for v in image_size)
    return cv2.initUndistortRectifyMap(camera.K, camera.dist, None, K_new, size, map_type)
