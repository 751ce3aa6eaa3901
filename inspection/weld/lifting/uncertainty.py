"""First-order uncertainty of lifted points and curve bounds: the weld paper's Eq. (6).

The paper propagates "small perturbations in the input variables q (intrinsics,
extrinsics, image coordinates) ... through the CAD ray-mesh intersection using
first-order error propagation":

    Sigma_X = J_g Sigma_q J_g^T,                                          (Eq. 6)

with ``g`` the mapping from the inputs to the 3-D point and ``J_g`` its Jacobian. Here ``g``
is the whole lifting mapping of a point, differentiated implicitly at the solution:

* a **triangulated** point (Eq. 5) is the stationary point of the weighted reprojection
  error, ``sum_k J_k^T W_k r_k = 0``; so ``dX/du_k = H^-1 J_k^T W_k`` and
  ``dX/dtheta_k = -H^-1 J_k^T W_k (d pi_k / d theta_k)`` with ``H = sum_k J_k^T W_k J_k``
  (:func:`triangulated_jacobian`);
* a **ray-cast** point solves ``pi(X; theta) = u`` and ``n . (X - X0) = delta``: it lies on
  the pixel's ray and on the (locally planar) CAD surface displaced by ``delta`` along its
  normal ``n``. With ``A = [d pi / d X ; n^T]`` (3 x 3): ``dX/du = A^-1 [I; 0]``,
  ``dX/dtheta = -A^-1 [d pi / d theta; 0]`` and ``dX/d delta = A^-1 e_3``, which points
  along the viewing ray with length ``1 / |cos incidence|`` (:func:`ray_cast_jacobian`).

``Sigma_q`` is diagonal: the image-coordinate sigma and, per camera, the sigmas of the
focal lengths, principal point, rotation-vector and translation components, from the
calibration's archive-v1 ``uncertainty`` block (:class:`CalibrationSigma`; documented
defaults when absent), and for ray-cast points the sigma of the as-built surface's
deviation from the nominal CAD along its normal (the fixture pose and part tolerances;
:data:`DEFAULT_SURFACE_SIGMA_MM`). A triangulated point does not depend on the CAD.

Distance to a curve ignores the error along the curve, so curve bounds use the covariance
projected onto the plane normal to the curve (:func:`perpendicular_covariance`), and
:func:`distance_quantile` gives the radius that holds a given share of the error
distances of all vertices of a curve together (the metrics-v1 uncertainty coverage is a
share of all sampled points, not of curves).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from functools import cache
from typing import Any

import numpy as np

from inspection.weld.camera import Camera
from inspection.weld.lifting._arrays import as_points
from inspection.weld.lifting.projection import projection_jacobians

__all__ = [
    "DEFAULT_CAMERA_SIGMA",
    "DEFAULT_PIXEL_SIGMA",
    "DEFAULT_SURFACE_SIGMA_MM",
    "CalibrationSigma",
    "CameraSigma",
    "distance_quantile",
    "perpendicular_covariance",
    "perpendicular_sigma",
    "ray_cast_covariance",
    "ray_cast_jacobian",
    "triangulated_covariance",
    "triangulated_jacobian",
]

#: Image-coordinate 1-sigma (px) when the calibration has no ``uncertainty`` block.
DEFAULT_PIXEL_SIGMA = 0.5
#: As-built surface deviation from the nominal CAD along its normal, 1-sigma (mm): the
#: fixture's rigid pose error (0.25 mm per axis and 0.2 degrees per rotation component,
#: about the module origin) and the busbars' placement (0.12 mm) and lift (up to 0.2 mm)
#: tolerances give an RMS normal deviation of 0.49 mm over the weld area (0.51 mm far back on
#: the top face), sampled over 200 simulated modules (docs/lifting.md).
DEFAULT_SURFACE_SIGMA_MM = 0.5


@dataclass(frozen=True)
class CameraSigma:
    """1-sigma calibration uncertainty of one camera (archive-v1 ``camera_sigma``).

    Attributes
    ----------
    f : float
        Focal lengths ``fx`` and ``fy``, px (each).
    c : float
        Principal point ``cx`` and ``cy``, px (each).
    rvec : float
        Each rotation-vector component, rad.
    t_mm : float
        Each translation component, mm.
    """

    f: float = 3.0
    c: float = 1.0
    rvec: float = 5e-4
    t_mm: float = 0.2

    def __post_init__(self) -> None:
        for name in ("f", "c", "rvec", "t_mm"):
            v = float(getattr(self, name))
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"camera sigma {name} must be a finite number >= 0, got {v}")

    def variances(self) -> np.ndarray:
        """(10,) float64 variances in :data:`~inspection.weld.lifting.projection.CAMERA_PARAMETERS` order."""
        s = np.array(
            [self.rvec] * 3 + [self.t_mm] * 3 + [self.f] * 2 + [self.c] * 2, dtype=np.float64
        )
        return s * s


#: Per-camera sigmas used when the calibration names none for a camera: the archive-v1
#: example values (full-size 2592 x 1944 pixels).
DEFAULT_CAMERA_SIGMA = CameraSigma()


@dataclass(frozen=True)
class CalibrationSigma:
    """The uncertainty inputs of Eq. (6): image coordinates and per-camera calibration.

    Attributes
    ----------
    pixel_sigma : float
        1-sigma of an image coordinate, px (applies to each of x and y).
    cameras : mapping of str to CameraSigma
        Per camera name; a camera not listed uses :data:`DEFAULT_CAMERA_SIGMA`.
    surface_sigma_mm : float
        As-built surface deviation from the nominal CAD along its normal, 1-sigma, mm.
    """

    pixel_sigma: float = DEFAULT_PIXEL_SIGMA
    cameras: Mapping[str, CameraSigma] = field(default_factory=dict)
    surface_sigma_mm: float = DEFAULT_SURFACE_SIGMA_MM

    def __post_init__(self) -> None:
        for name in ("pixel_sigma", "surface_sigma_mm"):
            v = float(getattr(self, name))
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {v}")

    def camera(self, name: str) -> CameraSigma:
        """The sigmas of one camera (the default when the calibration lists none)."""
        return self.cameras.get(name, DEFAULT_CAMERA_SIGMA)

    @classmethod
    def from_calibration(
        cls, calibration: Any, *, surface_sigma_mm: float = DEFAULT_SURFACE_SIGMA_MM
    ) -> CalibrationSigma:
        """From an archive-v1 calibration (:class:`inspection.io.models.Calibration`).

        Without an ``uncertainty`` block: :data:`DEFAULT_PIXEL_SIGMA` and
        :data:`DEFAULT_CAMERA_SIGMA` for every camera.
        """
        unc = getattr(calibration, "uncertainty", None)
        if unc is None:
            return cls(DEFAULT_PIXEL_SIGMA, {}, surface_sigma_mm)
        cams = {
            name: CameraSigma(float(s.f), float(s.c), float(s.rvec), float(s.t_mm))
            for name, s in unc.camera_sigma.items()
        }
        return cls(float(unc.pixel_sigma), cams, surface_sigma_mm)


# --------------------------------------------------------------------------- Jacobians
def triangulated_jacobian(
    points_mm: Any, cameras: Sequence[Camera], information: Sequence[Any]
) -> np.ndarray:
    """Jacobian of a triangulated point (Eq. 5) with respect to its inputs, for Eq. (6).

    Parameters
    ----------
    points_mm : (n, 3) float
        The triangulated points (at the minimum of Eq. 5).
    cameras : sequence of v Camera
    information : sequence of v (n, 2, 2) float
        The ``W_k`` the points were triangulated with.

    Returns
    -------
    (n, 3, 12 v) float64
        Columns per camera k, in order: the two image coordinates of observation k, then
        the 10 camera parameters of :data:`~inspection.weld.lifting.projection.CAMERA_PARAMETERS`.
    """
    X = as_points(points_mm, 3, "points_mm")
    n = len(X)
    Js, Jts, Ws = [], [], []
    H = np.zeros((n, 3, 3))
    for cam, w in zip(cameras, information, strict=True):
        _, J, Jt = projection_jacobians(X, cam)
        W = np.broadcast_to(np.asarray(w, dtype=np.float64), (n, 2, 2))
        H += np.einsum("nia,nij,njb->nab", J, W, J)
        Js.append(J)
        Jts.append(Jt)
        Ws.append(W)
    Hinv = np.linalg.pinv(H)
    blocks = []
    for J, Jt, W in zip(Js, Jts, Ws, strict=True):
        d_u = np.einsum("nab,nib,nij->naj", Hinv, J, W)  # H^-1 J^T W, (n, 3, 2)
        d_theta = -np.einsum("naj,njp->nap", d_u, Jt)
        blocks += [d_u, d_theta]
    return np.concatenate(blocks, axis=2)


def ray_cast_jacobian(points_mm: Any, normals: Any, camera: Camera) -> np.ndarray:
    """Jacobian of a ray-cast point (ray of a pixel meets the CAD surface) for Eq. (6).

    Parameters
    ----------
    points_mm : (n, 3) float
        Hit points on the surface, module frame.
    normals : (n, 3) float
        Unit surface normals at the hits.
    camera : Camera

    Returns
    -------
    (n, 3, 13) float64
        Columns: the two image coordinates, the 10 camera parameters, and the surface
        offset ``delta`` along the normal (mm).
    """
    X = as_points(points_mm, 3, "points_mm")
    nrm = as_points(normals, 3, "normals")
    _, J, Jt = projection_jacobians(X, camera)
    A = np.concatenate([J, nrm[:, None, :]], axis=1)  # (n, 3, 3)
    Ainv = np.linalg.pinv(A)
    d_u = Ainv[:, :, :2]
    d_theta = -np.einsum("naj,njp->nap", d_u, Jt)
    d_delta = Ainv[:, :, 2:3]
    return np.concatenate([d_u, d_theta, d_delta], axis=2)


def _input_variances(cam_sigma: CameraSigma, pixel_sigma: float) -> np.ndarray:
    return np.r_[np.full(2, pixel_sigma**2), cam_sigma.variances()]


def triangulated_covariance(
    points_mm: Any,
    cameras: Sequence[Camera],
    information: Sequence[Any],
    sigma: CalibrationSigma,
) -> np.ndarray:
    """Eq. (6) for triangulated points: ``J Sigma_q J^T`` over pixels and both calibrations.

    Parameters
    ----------
    points_mm : (n, 3) float
    cameras : sequence of Camera
    information : sequence of (n, 2, 2) float
        As used for triangulating.
    sigma : CalibrationSigma

    Returns
    -------
    (n, 3, 3) float64, mm^2, module frame
    """
    J = triangulated_jacobian(points_mm, cameras, information)
    var = np.concatenate(
        [_input_variances(sigma.camera(c.name), sigma.pixel_sigma) for c in cameras]
    )
    return np.einsum("nap,p,nbp->nab", J, var, J)


def ray_cast_covariance(
    points_mm: Any,
    normals: Any,
    camera: Camera,
    sigma: CalibrationSigma,
    surface_sigma_mm: Any | None = None,
) -> np.ndarray:
    """Eq. (6) for ray-cast points: pixel, calibration and CAD-surface terms.

    Parameters
    ----------
    points_mm, normals : (n, 3) float
    camera : Camera
    sigma : CalibrationSigma
    surface_sigma_mm : float or (n,) float, optional
        1-sigma of the surface position along its normal; default ``sigma.surface_sigma_mm``
        (the nominal CAD). Smaller where the surface was re-anchored to triangulated points.

    Returns
    -------
    (n, 3, 3) float64, mm^2
        The CAD term lies along the viewing ray, growing as ``1 / cos(incidence)``.
    """
    J = ray_cast_jacobian(points_mm, normals, camera)
    n = J.shape[0]
    s_cad = sigma.surface_sigma_mm if surface_sigma_mm is None else surface_sigma_mm
    s_cad = np.broadcast_to(np.asarray(s_cad, dtype=np.float64), (n,))
    base = _input_variances(sigma.camera(camera.name), sigma.pixel_sigma)
    var = np.concatenate([np.broadcast_to(base, (n, len(base))), (s_cad**2)[:, None]], axis=1)
    return np.einsum("nap,np,nbp->nab", J, var, J)


# --------------------------------------------------------------------------- curve bounds
def perpendicular_covariance(covariances: Any, tangents: Any) -> np.ndarray:
    """Covariances projected onto the plane normal to the curve, ``P C P`` with ``P = I - t t^T``.

    Parameters
    ----------
    covariances : (n, 3, 3) float
    tangents : (n, 3) float
        Curve directions (need not be unit length).

    Returns
    -------
    (n, 3, 3) float64
    """
    C = np.asarray(covariances, dtype=np.float64)
    t = as_points(tangents, 3, "tangents")
    if C.shape != (len(t), 3, 3):
        raise ValueError(f"covariances must have shape ({len(t)}, 3, 3), got {C.shape}")
    norm = np.linalg.norm(t, axis=1, keepdims=True)
    t = np.divide(t, norm, out=np.zeros_like(t), where=norm > 0)
    P = np.eye(3) - t[:, :, None] * t[:, None, :]
    return P @ C @ P


def perpendicular_sigma(covariances: Any) -> np.ndarray:
    """Per-axis 1-sigma of a point's distance from its curve, ``sqrt(trace(C) / 2)`` (mm).

    For a covariance projected by :func:`perpendicular_covariance` (two non-zero axes).
    """
    C = np.asarray(covariances, dtype=np.float64)
    return np.sqrt(np.maximum(np.trace(C, axis1=-2, axis2=-1), 0.0) / 2.0)


@cache
def _standard_normal_samples(m: int = 12) -> np.ndarray:
    """2**m scrambled-Sobol standard normal triples (deterministic), (2**m, 3)."""
    from scipy.stats import norm, qmc

    u = qmc.Sobol(d=3, scramble=True, seed=20261201).random_base2(m)
    z = norm.ppf(np.clip(u, 1e-12, 1 - 1e-12))
    z.setflags(write=False)
    return z


def distance_quantile(covariances: Any, level: float = 0.95) -> float:
    """Radius holding ``level`` of the error distances of a set of points together.

    Each point's error is zero-mean Gaussian with its covariance; the result is the
    ``level`` quantile of the mixture of their distance distributions (the norm of the
    error), i.e. the ``b`` with ``mean_i P(|e_i| <= b) = level``. It is evaluated on a
    fixed set of 4096 scrambled-Sobol normal samples per point (deterministic; the
    quantile is within about 0.3 % of the exact one for 1-, 2- and 3-D errors), using each covariance's eigenvalues (the norm of a
    Gaussian vector depends only on them).

    Parameters
    ----------
    covariances : (n, 3, 3) float
        Symmetric positive semi-definite, mm^2 (e.g. projected perpendicular to a curve).
    level : float
        In (0, 1).

    Returns
    -------
    float, mm (0 for an empty set)
    """
    if not 0.0 < level < 1.0:
        raise ValueError(f"level must be in (0, 1), got {level}")
    C = np.asarray(covariances, dtype=np.float64)
    if C.ndim != 3 or C.shape[1:] != (3, 3):
        raise ValueError(f"covariances must have shape (n, 3, 3), got {C.shape}")
    if len(C) == 0:
        return 0.0
    lam = np.maximum(np.linalg.eigvalsh(0.5 * (C + np.swapaxes(C, 1, 2))), 0.0)  # (n, 3)
    z2 = _standard_normal_samples() ** 2  # (m, 3)
    r = np.sqrt(lam @ z2.T)  # (n, m)
    return float(np.quantile(r, level))
