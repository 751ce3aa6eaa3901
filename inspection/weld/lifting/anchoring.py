"""Re-anchoring the nominal CAD to triangulated points, for the single-view (ray-cast) points.

A ray cast onto the *nominal* CAD lands where the nominal surface is; the module in the
fixture is where it is *as built*: the fixture's rigid pose error and the busbars'
placement and lift tolerances move the real surface by a few tenths of a millimetre, and
the ray-cast point carries that error along the viewing ray, growing as
``1 / cos(incidence)``. Triangulated points (Eq. 5) do not depend on the CAD, so where a
defect has any, they measure the real surface: each gives the signed offset
``delta_i = n_i . (X_i - X~_i)`` of the real surface from the nominal one along the normal
``n_i`` (``X~_i`` the nominal ray-cast hit of the same pixel).

Over the few millimetres of one defect the real surface is the nominal one moved by an
almost constant displacement ``D`` (a rigid motion: rotation errors of a few mrad change
it by well under 0.1 mm over 20 mm), so the offsets are ``delta_i = n_i . (D + e) + eps_i``
with ``eps_i`` each point's pixel noise and ``e`` the error that the calibration gives
every triangulated point alike (it does not average out).
:func:`estimate_surface_shift` solves for ``D`` in this linear-Gaussian model (prior
``D ~ N(0, sigma0^2 I)``, the nominal CAD's own uncertainty; ``e`` with the calibration
part of the triangulation covariance; Huber-reweighted against a mismatched point), which
also gives its covariance: components along normals that no triangulated point
constrains stay at the prior, and the others shrink only as far as the calibration allows. :func:`shift_ray_cast_points` then moves
each ray-cast point along its ray onto the displaced surface and gives the CAD term of its
uncertainty (:func:`~inspection.weld.lifting.uncertainty.ray_cast_covariance`) the
posterior sigma of ``n . D`` plus a residual for the displacement's variation.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from inspection.weld.lifting._arrays import as_points

__all__ = ["SurfaceShift", "estimate_surface_shift", "shift_ray_cast_points"]


@dataclass(frozen=True)
class SurfaceShift:
    """Estimated displacement of the real surface from the nominal CAD.

    Attributes
    ----------
    shift_mm : (3,) float64, module frame
    covariance : (3, 3) float64, mm^2
    n_points : int
        Triangulated points it rests on (0: the prior, no shift).
    """

    shift_mm: np.ndarray
    covariance: np.ndarray
    n_points: int

    def normal_sigma(self, normals: Any) -> np.ndarray:
        """1-sigma of ``n . D`` for unit normals (n, 3), mm."""
        n = as_points(normals, 3, "normals")
        return np.sqrt(np.maximum(np.einsum("ni,ij,nj->n", n, self.covariance, n), 0.0))


def estimate_surface_shift(
    normals: Any,
    offsets_mm: Any,
    variances_mm2: Any,
    *,
    prior_sigma_mm: float,
    common_covariance: Any | None = None,
    huber_k: float = 2.0,
    iterations: int = 4,
) -> SurfaceShift:
    """Posterior of the displacement ``D`` from offsets ``delta_i = n_i . (D + e) + eps_i``.

    ``eps_i`` is each point's own (pixel) noise, independent between points; ``e`` is an
    error common to all triangulated points of a capture (the calibration's: it moves
    every triangulated point by almost the same vector), so it does not average out
    however many points there are. Priors ``D ~ N(0, sigma0^2 I)``, ``e ~ N(0, S)``; the
    linear-Gaussian system in ``(D, e)`` is solved exactly and ``D`` marginalised.

    Parameters
    ----------
    normals : (m, 3) float
        Unit outward normals of the nominal surface at the triangulated points.
    offsets_mm : (m,) float
        Signed offsets of the triangulated points from the nominal surface along the normals.
    variances_mm2 : (m,) float
        Variances of the independent part ``eps_i`` (the pixel-noise covariance of the
        triangulated point along the normal).
    prior_sigma_mm : float
        1-sigma of each component of ``D`` before seeing any point (> 0).
    common_covariance : (3, 3) float, optional
        ``S``, the covariance of the common error ``e``, mm^2; default none.
    huber_k : float
        Residuals beyond ``k`` sigma are down-weighted (Huber).
    iterations : int
        Reweighting passes.

    Returns
    -------
    SurfaceShift
    """
    n = as_points(normals, 3, "normals")
    d = np.asarray(offsets_mm, dtype=np.float64).reshape(-1)
    v = np.asarray(variances_mm2, dtype=np.float64).reshape(-1)
    if not (len(n) == len(d) == len(v)):
        raise ValueError(
            f"normals ({len(n)}), offsets ({len(d)}) and variances ({len(v)}) differ in length"
        )
    if not prior_sigma_mm > 0:
        raise ValueError(f"prior_sigma_mm must be > 0, got {prior_sigma_mm}")
    P0 = np.eye(3) * prior_sigma_mm**2
    if len(n) == 0:
        return SurfaceShift(np.zeros(3), P0, 0)
    S = (
        np.zeros((3, 3))
        if common_covariance is None
        else np.asarray(common_covariance, dtype=np.float64)
    )
    if S.shape != (3, 3) or not np.all(np.isfinite(S)):
        raise ValueError(f"common_covariance must be a finite (3, 3) matrix, got shape {S.shape}")
    # Unknowns z = (D, e): prior information blockdiag(P0^-1, S^-1) (S may be singular:
    # regularise it with a tiny floor).
    S_inv = np.linalg.inv(0.5 * (S + S.T) + 1e-8 * np.eye(3))
    prior_info = np.zeros((6, 6))
    prior_info[:3, :3] = np.linalg.inv(P0)
    prior_info[3:, 3:] = S_inv
    A = np.hstack([n, n])  # delta_i = a_i . z
    v = np.maximum(v, 1e-8)
    w = np.ones(len(n))
    z = np.zeros(6)
    H = prior_info
    for _ in range(max(1, iterations)):
        a = w / v
        H = prior_info + np.einsum("m,mi,mj->ij", a, A, A)
        z = np.linalg.solve(H, np.einsum("m,mi,m->i", a, A, d))
        r = np.abs(d - A @ z) / np.sqrt(v + np.einsum("mi,ij,mj->m", n, S, n))
        w = np.where(r <= huber_k, 1.0, huber_k / np.maximum(r, 1e-12))
    cov = np.linalg.inv(H)
    return SurfaceShift(z[:3], cov[:3, :3], len(n))


def shift_ray_cast_points(
    points_mm: Any,
    normals: Any,
    along_ray: Any,
    shift: SurfaceShift,
    *,
    residual_sigma_mm: float = 0.0,
    max_shift_mm: float = np.inf,
) -> tuple[np.ndarray, np.ndarray]:
    """Move ray-cast points along their rays onto the displaced surface.

    Parameters
    ----------
    points_mm : (n, 3) float
        Hits on the nominal CAD.
    normals : (n, 3) float
        Unit normals there.
    along_ray : (n, 3) float
        ``dX / d delta``: the ray direction divided by ``n . d`` (how the point moves per mm
        of surface offset; :func:`~inspection.weld.lifting.uncertainty.ray_cast_jacobian`'s
        last column).
    shift : SurfaceShift
    residual_sigma_mm : float
        Added in quadrature to the shift's sigma (variation of the displacement over the part).
    max_shift_mm : float
        A point moves at most this far (near grazing incidence the move ``delta / cos`` would
        grow without bound); the part of the offset not applied is added to its sigma.

    Returns
    -------
    points : (n, 3) float64
    surface_sigma_mm : (n,) float64
        1-sigma of the remaining surface offset along each normal.
    """
    X = as_points(points_mm, 3, "points_mm")
    nrm = as_points(normals, 3, "normals")
    g = as_points(along_ray, 3, "along_ray")
    delta = nrm @ shift.shift_mm
    move = np.abs(delta) * np.linalg.norm(g, axis=1)
    f = np.minimum(1.0, max_shift_mm / np.maximum(move, 1e-12))
    sig = np.sqrt(shift.normal_sigma(nrm) ** 2 + residual_sigma_mm**2 + ((1.0 - f) * delta) ** 2)
    return X + (f * delta)[:, None] * g, sig
