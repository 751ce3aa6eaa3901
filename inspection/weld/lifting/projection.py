"""Projection with its Jacobians: the derivatives every lifting step is built on.

The weld paper's Eq. (1) maps a module-frame point to a pixel,
``s [u, v, 1]^T = K (R X + t)``, here with the archive-v1 lens distortion
(:func:`inspection.weld.camera.project_points`). Triangulation (Eq. 5) needs its
derivative with respect to the point, and the uncertainty propagation (Eq. 6) its
derivatives with respect to the calibrated camera parameters. Both come from
``cv2.projectPoints``, which returns the Jacobian with respect to the rotation vector, the
translation, the focal lengths, the principal point and the distortion; the derivative
with respect to the point follows from ``X_cam = R X + t``: ``d px / d X = (d px / d t) R``.

The camera parameters whose uncertainty archive-v1 describes, in this order
(:data:`CAMERA_PARAMETERS`): the rotation vector (3, rad), the translation (3, mm), the
focal lengths ``fx, fy`` and the principal point ``cx, cy`` (px).
"""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np

from inspection.weld.camera import Camera, rotation_from_rvec
from inspection.weld.lifting._arrays import as_points

__all__ = [
    "CAMERA_PARAMETERS",
    "N_CAMERA_PARAMETERS",
    "camera_with_offsets",
    "epipolar_fundamental",
    "projection_jacobians",
]

CAMERA_PARAMETERS = ("rvec_x", "rvec_y", "rvec_z", "t_x", "t_y", "t_z", "fx", "fy", "cx", "cy")
N_CAMERA_PARAMETERS = len(CAMERA_PARAMETERS)


def projection_jacobians(
    points_mm: Any, camera: Camera
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Raw pixels of module-frame points and the Jacobians of the projection (weld paper Eq. 1).

    Parameters
    ----------
    points_mm : (n, 3) float, module frame, mm
        Points in front of the camera.
    camera : Camera

    Returns
    -------
    pixels : (n, 2) float64
        Raw (distorted) pixel coordinates ``[x, y]``.
    d_point : (n, 2, 3) float64
        ``d pixel / d X`` (px per mm).
    d_camera : (n, 2, 10) float64
        ``d pixel / d theta`` for the parameters of :data:`CAMERA_PARAMETERS`.
    """
    pts = as_points(points_mm, 3, "points_mm")
    n = len(pts)
    if n == 0:
        return np.zeros((0, 2)), np.zeros((0, 2, 3)), np.zeros((0, 2, N_CAMERA_PARAMETERS))
    px, jac = cv2.projectPoints(pts, camera.rvec, camera.t, camera.K, camera.dist)
    jac = jac.reshape(n, 2, -1)  # rvec(3), t(3), f(2), c(2), dist(5)
    d_camera = np.ascontiguousarray(jac[:, :, :N_CAMERA_PARAMETERS])
    d_point = jac[:, :, 3:6] @ camera.R
    return px.reshape(n, 2), d_point, d_camera


def camera_with_offsets(camera: Camera, offsets: Any) -> Camera:
    """The camera with its parameters moved by ``offsets`` (for finite differences and tests).

    Parameters
    ----------
    camera : Camera
    offsets : (10,) float
        Added to the parameters of :data:`CAMERA_PARAMETERS` (rotation vector, rad;
        translation, mm; ``fx, fy, cx, cy``, px). The rotation offset is added to the
        camera's Rodrigues vector, as ``cv2.projectPoints`` differentiates it.

    Returns
    -------
    Camera
    """
    delta = np.asarray(offsets, dtype=np.float64).reshape(-1)
    if delta.shape != (N_CAMERA_PARAMETERS,):
        raise ValueError(f"offsets must have {N_CAMERA_PARAMETERS} entries, got {delta.shape}")
    R = rotation_from_rvec(camera.rvec + delta[0:3])
    K = camera.K.copy()
    K[0, 0] += delta[6]
    K[1, 1] += delta[7]
    K[0, 2] += delta[8]
    K[1, 2] += delta[9]
    return Camera(camera.name, K, camera.dist, R, camera.t + delta[3:6], camera.image_size)


def epipolar_fundamental(camera_a: Camera, camera_b: Camera) -> np.ndarray:
    """Fundamental matrix between the *ideal* (undistorted) pixels of two cameras.

    For ideal pixels ``a`` of ``camera_a`` and ``b`` of ``camera_b`` seeing the same point,
    ``[b, 1] F [a, 1]^T = 0``; ``F [a, 1]^T`` is the epipolar line of ``a`` in ``camera_b``
    (ideal pixels, coefficients ``(l1, l2, l3)`` of ``l1 x + l2 y + l3 = 0``).

    Returns
    -------
    (3, 3) float64
    """
    R_rel = camera_b.R @ camera_a.R.T
    t_rel = camera_b.t - R_rel @ camera_a.t
    tx = np.array(
        [[0.0, -t_rel[2], t_rel[1]], [t_rel[2], 0.0, -t_rel[0]], [-t_rel[1], t_rel[0], 0.0]]
    )
    E = tx @ R_rel
    return np.linalg.inv(camera_b.K).T @ E @ np.linalg.inv(camera_a.K)
