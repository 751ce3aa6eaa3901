"""Multi-view triangulation: the weld paper's Eq. (5).

Where both views observe the same defect point, the paper combines their rays into one
3-D point "by minimizing the reprojection error across views",

    X* = argmin_X  sum_k (pi_k(X) - u_k)^T Sigma_k^{-1} (pi_k(X) - u_k),      (Eq. 5)

with ``pi_k`` the projection of camera k (Eq. 1, lens distortion included, so residuals
are in raw pixels) and ``Sigma_k`` the pixel-noise covariance of observation k.
:func:`triangulate_points` solves it for many points at once: a linear (DLT) estimate on
undistorted normalised coordinates, then Gauss-Newton on Eq. (5) with step halving. The
information matrices ``W_k = Sigma_k^{-1}`` may be singular: a point matched on a curve in
view k is only known *across* the curve, ``W_k = n n^T / sigma^2`` (``n`` the curve's unit
normal), and the triangulated point may slide along it.

:func:`triangulation_angle` is the conditioning measure COLMAP uses (the angle between the
rays at the point).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from inspection.weld.camera import Camera, undistort_pixels
from inspection.weld.lifting._arrays import as_points, unit
from inspection.weld.lifting.projection import projection_jacobians

__all__ = [
    "Triangulation",
    "reprojection_cost",
    "triangulate_linear",
    "triangulate_points",
    "triangulation_angle",
]


@dataclass(frozen=True)
class Triangulation:
    """Result of :func:`triangulate_points`.

    Attributes
    ----------
    points_mm : (n, 3) float64, module frame
    cost : (n,) float64
        Eq. (5) at the solution: ``sum_k r_k^T W_k r_k`` (dimensionless when ``W_k`` are
        inverse pixel covariances).
    initial_cost : (n,) float64
        Eq. (5) at the linear estimate.
    normal_matrix : (n, 3, 3) float64
        ``H = sum_k J_k^T W_k J_k`` at the solution (``J_k = d pi_k / d X``); its inverse is
        the pixel-noise covariance of the point when ``W_k`` are inverse covariances.
    iterations : int
        Gauss-Newton iterations run.
    """

    points_mm: np.ndarray
    cost: np.ndarray
    initial_cost: np.ndarray
    normal_matrix: np.ndarray
    iterations: int


def _views(pixels: Sequence[Any], cameras: Sequence[Camera]) -> list[np.ndarray]:
    if len(pixels) != len(cameras) or len(cameras) < 2:
        raise ValueError(
            f"need one (n, 2) pixel array per camera and at least two cameras, "
            f"got {len(pixels)} pixel arrays for {len(cameras)} cameras"
        )
    px = [as_points(p, 2, f"pixels[{k}]") for k, p in enumerate(pixels)]
    n = {len(p) for p in px}
    if len(n) != 1:
        raise ValueError(f"every view needs the same number of points, got {[len(p) for p in px]}")
    return px


def _information(information: Sequence[Any] | None, n: int, v: int) -> list[np.ndarray]:
    if information is None:
        return [np.broadcast_to(np.eye(2), (n, 2, 2)) for _ in range(v)]
    if len(information) != v:
        raise ValueError(f"information needs one entry per camera ({v}), got {len(information)}")
    out = []
    for k, w in enumerate(information):
        a = np.asarray(w, dtype=np.float64)
        if a.shape == (2, 2):
            a = np.broadcast_to(a, (n, 2, 2))
        if a.shape != (n, 2, 2):
            raise ValueError(
                f"information[{k}] must have shape (2, 2) or ({n}, 2, 2), got {a.shape}"
            )
        if not np.all(np.isfinite(a)):
            raise ValueError(f"information[{k}] holds non-finite values")
        out.append(a)
    return out


def triangulate_linear(pixels: Sequence[Any], cameras: Sequence[Camera]) -> np.ndarray:
    """Linear (DLT) triangulation of corresponding raw pixels.

    Each raw pixel is undistorted exactly (:func:`inspection.weld.camera.undistort_pixels`)
    to normalised coordinates ``(x, y)``; each view adds the rows ``x P_3 - P_1`` and
    ``y P_3 - P_2`` of ``P = [R | t]``; the point is the right singular vector of the
    smallest singular value.

    Parameters
    ----------
    pixels : sequence of (n, 2) float
        Raw pixels of the same n points, one array per camera.
    cameras : sequence of Camera

    Returns
    -------
    (n, 3) float64, module frame, mm
    """
    px = _views(pixels, cameras)
    n = len(px[0])
    if n == 0:
        return np.zeros((0, 3))
    rows = []
    for p, cam in zip(px, cameras, strict=True):
        ideal = undistort_pixels(p, cam)
        x = (ideal[:, 0] - cam.K[0, 2]) / cam.K[0, 0]
        y = (ideal[:, 1] - cam.K[1, 2]) / cam.K[1, 1]
        P = np.hstack([cam.R, cam.t[:, None]])
        rows.append(x[:, None] * P[2] - P[0])
        rows.append(y[:, None] * P[2] - P[1])
    A = np.stack(rows, axis=1)  # (n, 2v, 4)
    A /= np.maximum(np.linalg.norm(A, axis=2, keepdims=True), 1e-300)
    _, _, vt = np.linalg.svd(A)
    h = vt[:, -1, :]
    return h[:, :3] / h[:, 3:4]


def reprojection_cost(
    points_mm: Any,
    pixels: Sequence[Any],
    cameras: Sequence[Camera],
    information: Sequence[Any] | None = None,
) -> np.ndarray:
    """Eq. (5) of the weld paper at given points: ``sum_k r_k^T W_k r_k``, (n,) float64."""
    px = _views(pixels, cameras)
    X = as_points(points_mm, 3, "points_mm")
    W = _information(information, len(X), len(cameras))
    cost = np.zeros(len(X))
    for p, cam, w in zip(px, cameras, W, strict=True):
        r = projection_jacobians(X, cam)[0] - p
        cost += np.einsum("ni,nij,nj->n", r, w, r)
    return cost


def triangulate_points(
    pixels: Sequence[Any],
    cameras: Sequence[Camera],
    information: Sequence[Any] | None = None,
    *,
    initial_mm: Any | None = None,
    iterations: int = 10,
    tolerance_mm: float = 1e-9,
) -> Triangulation:
    """Triangulate corresponding raw pixels by minimising Eq. (5) of the weld paper.

    Parameters
    ----------
    pixels : sequence of (n, 2) float
        Raw (distorted) pixels of the same n points, one array per camera (at least two).
    cameras : sequence of Camera
    information : sequence of (n, 2, 2) or (2, 2) float, optional
        ``W_k``, the inverse pixel covariance of each observation (px^-2); may be
        singular (a curve observation known only across the curve). Default identity
        (unweighted reprojection error).
    initial_mm : (n, 3) float, optional
        Start of the Gauss-Newton iterations; default :func:`triangulate_linear`.
    iterations : int
        Most Gauss-Newton iterations.
    tolerance_mm : float
        Stop when no point moves more than this.

    Returns
    -------
    Triangulation
    """
    px = _views(pixels, cameras)
    n = len(px[0])
    W = _information(information, n, len(cameras))
    if n == 0:
        z = np.zeros(0)
        return Triangulation(np.zeros((0, 3)), z, z, np.zeros((0, 3, 3)), 0)
    X = (
        triangulate_linear(px, cameras)
        if initial_mm is None
        else as_points(initial_mm, 3, "initial_mm").copy()
    )
    if len(X) != n:
        raise ValueError(f"initial_mm has {len(X)} points for {n} observations")

    def evaluate(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        cost = np.zeros(n)
        H = np.zeros((n, 3, 3))
        g = np.zeros((n, 3))
        for p, cam, w in zip(px, cameras, W, strict=True):
            proj, J, _ = projection_jacobians(points, cam)
            r = proj - p
            Wr = np.einsum("nij,nj->ni", w, r)
            cost += np.einsum("ni,ni->n", r, Wr)
            H += np.einsum("nia,nij,njb->nab", J, w, J)
            g += np.einsum("nia,ni->na", J, Wr)
        return cost, H, g

    cost, H, g = evaluate(X)
    initial_cost = cost.copy()
    done = 0
    for it in range(iterations):
        done = it + 1
        damp = 1e-12 * np.trace(H, axis1=1, axis2=2)[:, None, None] * np.eye(3)
        step = -np.linalg.solve(H + damp, g[..., None])[..., 0]
        step[~np.all(np.isfinite(step), axis=1)] = 0.0
        scale = np.ones(n)
        active = np.ones(n, dtype=bool)
        new_X = X.copy()
        new_cost = cost.copy()
        for _ in range(6):  # step halving where the cost would rise
            trial = X[active] + scale[active, None] * step[active]
            c_trial = _cost_only(trial, [p[active] for p in px], cameras, [w[active] for w in W])
            better = c_trial <= cost[active] * (1 + 1e-12) + 1e-18
            idx = np.flatnonzero(active)
            new_X[idx[better]] = trial[better]
            new_cost[idx[better]] = c_trial[better]
            active[idx[better]] = False
            scale[active] *= 0.5
            if not active.any():
                break
        moved = np.linalg.norm(new_X - X, axis=1)
        X = new_X
        cost, H, g = evaluate(X)
        if moved.max() <= tolerance_mm:
            break
    return Triangulation(X, cost, initial_cost, H, done)


def _cost_only(
    X: np.ndarray, px: list[np.ndarray], cameras: Sequence[Camera], W: list[np.ndarray]
) -> np.ndarray:
    cost = np.zeros(len(X))
    for p, cam, w in zip(px, cameras, W, strict=True):
        r = projection_jacobians(X, cam)[0] - p
        cost += np.einsum("ni,nij,nj->n", r, w, r)
    return cost


def triangulation_angle(points_mm: Any, centers_mm: Sequence[Any]) -> np.ndarray:
    """Largest angle between the viewing rays of two cameras at each point (radians).

    Parameters
    ----------
    points_mm : (n, 3) float, module frame
    centers_mm : sequence of (3,) float
        Camera centres (at least two).

    Returns
    -------
    (n,) float64 in [0, pi]; near 0 the depth along the rays is ill-conditioned.
    """
    X = as_points(points_mm, 3, "points_mm")
    if len(centers_mm) < 2:
        raise ValueError("triangulation_angle needs at least two camera centres")
    rays = [unit(X - np.asarray(c, dtype=np.float64)) for c in centers_mm]
    best = np.zeros(len(X))
    for i in range(len(rays)):
        for j in range(i + 1, len(rays)):
            cos = np.clip(np.einsum("ij,ij->i", rays[i], rays[j]), -1.0, 1.0)
            best = np.maximum(best, np.arccos(cos))
    return best
