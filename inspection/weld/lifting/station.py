"""Station-level extrinsics check: each camera's calibration error from many captures.

Per capture, :func:`.alignment.align_views` finds the pose ``H_k`` at which camera ``k``
sees the module: ``H_k = E_k G``, the fixture pose ``G`` of that capture seen through the
camera's calibration error ``E_k``. One capture cannot tell the two apart -- the error
common to both cameras looks exactly like a fixture error -- so every point the station
measures carries ``E_k`` (a few tenths of a mm, drawn once per calibration) and all of
them shift together. Over many captures ``G`` varies about the nominal fixture pose (the
module frame is defined by it) while ``E_k`` stays: the mean of the aligned poses of
camera ``k`` over ``n`` captures estimates ``E_k`` to about ``sigma(G) / sqrt(n)``.

:func:`estimate_station_offsets` computes that mean per camera (robustly: poses far from
the median are left out) with the covariance of the mean; :class:`StationOffset` turns it
together with the file's own uncertainty into the camera's posterior calibration error:
the corrected camera and its remaining uncertainty (:meth:`StationOffset.corrected`),
which Eq. (6) then uses in place of the file's.

Assumption (documented in docs/lifting.md): the fixture pose error has mean zero over the
captures used, i.e. the module frame the calibration is expressed in is the fixture's
nominal pose. A systematic fixture offset would be taken for a calibration error and the
records would move with it into the fixture's mean pose.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from inspection.weld.camera import Camera, rotation_from_rvec, rvec_from_rotation
from inspection.weld.lifting.alignment import CadPose, _skew, rvec_module_twist_matrix
from inspection.weld.lifting.uncertainty import CalibrationSigma, CameraSigma

__all__ = [
    "RECALIBRATE_CHI2",
    "StationOffset",
    "corrected_calibration",
    "estimate_station_offsets",
    "recalibration_notice",
]

#: 99.9th percentile of chi-square with 6 degrees of freedom: a station check whose
#: :meth:`StationOffset.file_consistency` exceeds it contradicts the calibration file.
RECALIBRATE_CHI2 = 22.458


@dataclass(frozen=True, eq=False)
class StationOffset:
    """The mean pose at which one camera sees the module over a station's captures.

    ``X = R Y + t`` (module frame, mm), the mean of the captures' aligned rigid poses;
    part offsets are per capture and not part of it.

    Attributes
    ----------
    camera : str
    rotation : (3, 3) float64
    translation_mm : (3,) float64
    center_mm : (3,) float64
        Reference point of ``covariance`` (the mean of the poses' centres).
    covariance : (6, 6) float64
        Of the mean's twist ``(omega (rad), tau (mm))`` about ``center_mm``.
    spread : (6,) float64
        Standard deviation of the single captures' twists about ``center_mm`` (the fixture
        repeatability plus the alignment's own error).
    n_captures : int
        Poses the mean rests on (after the robust cut).
    n_rejected : int
        Poses left out as too far from the median.
    """

    camera: str
    rotation: np.ndarray
    translation_mm: np.ndarray
    center_mm: np.ndarray
    covariance: np.ndarray
    spread: np.ndarray
    n_captures: int
    n_rejected: int = 0

    @property
    def twist(self) -> np.ndarray:
        """``(omega, tau)`` (6,) of the mean pose about ``center_mm``."""
        c = self.center_mm
        return np.r_[rvec_from_rotation(self.rotation), self.rotation @ c + self.translation_mm - c]

    def posterior(self, camera: Camera, base: CameraSigma) -> tuple[np.ndarray, np.ndarray]:
        """The camera's calibration error given the file and the captures (Eq. 6 inputs).

        The file states ``E ~ N(0, S_file)`` (:func:`_file_twist_covariance`: its ``rvec``
        and ``t_mm`` sigmas as Eq. 6 and :func:`.alignment.pose_prior` use them, plus the
        rigid moves its ``f`` and ``c`` errors look like at the module, since a mean pose
        absorbs those too); the captures measure ``E`` as the mean twist with covariance
        ``S_mean``. The posterior is the usual product of the two Gaussians, taken in
        twist coordinates about ``center_mm``: ``S = (S_file^-1 + S_mean^-1)^-1``,
        ``mean = S S_mean^-1 twist``. The rotation matters here: 0.2 degrees of fixture
        repeatability over 30 captures leave the mean's rotation about as uncertain as a
        typical file's, so neither alone is the best estimate.

        Returns
        -------
        twist : (6,) float64
            Posterior mean ``(omega, tau)`` about ``center_mm``.
        covariance : (6, 6) float64
        """
        S_file = _file_twist_covariance(camera, base, self.center_mm)
        info_mean = np.linalg.inv(self.covariance + 1e-18 * np.eye(6))
        S = np.linalg.inv(np.linalg.inv(S_file) + info_mean)
        S = 0.5 * (S + S.T)
        return S @ info_mean @ self.twist, S

    def file_consistency(self, camera: Camera, base: CameraSigma) -> float:
        """How far the captures put the camera from where its calibration file says.

        The squared Mahalanobis distance of the mean twist under the hypothesis that the
        file is right: the true error ``E ~ N(0, S_file)`` (:meth:`posterior`) measured
        with the mean's own covariance, ``d^2 = twist^T (S_file + S_mean)^-1 twist``,
        chi-square with 6 degrees of freedom when the file's sigmas hold (mean 6; its
        99.9th percentile is :data:`RECALIBRATE_CHI2`). A larger value says the station
        moved or the file understates its error: re-calibrate.

        Returns
        -------
        float
            ``d^2``.
        """
        S = _file_twist_covariance(camera, base, self.center_mm) + self.covariance
        tw = self.twist
        return float(tw @ np.linalg.solve(S, tw))

    def corrected(self, camera: Camera, base: CameraSigma) -> tuple[Camera, CameraSigma]:
        """The camera with the station's calibration error taken out, and its sigmas.

        The camera's rays meet the nominal CAD where the file's camera meets the module
        at the posterior pose (``X_cam = R_c (R Y + t) + t_c``, :meth:`posterior`). Its
        extrinsic sigmas become the posterior's (largest axis of the rotation, mapped back
        to the Rodrigues vector, and of the translation about ``center_mm``, where Eq. 6
        turns the module about the frame's origin: this over-states the rotation's share a
        little), never above the file's; the intrinsic sigmas stay as the file states them.

        Parameters
        ----------
        camera : Camera
            The file's camera.
        base : CameraSigma
            The file's sigmas of that camera.
        """
        twist, S = self.posterior(camera, base)
        c = self.center_mm
        R = rotation_from_rvec(twist[:3])
        t = c + twist[3:] - R @ c
        Wi = np.linalg.inv(rvec_module_twist_matrix(camera))
        s_r = float(np.sqrt(max(np.linalg.eigvalsh(Wi @ S[:3, :3] @ Wi.T).max(), 0.0)))
        s_t = float(np.sqrt(max(np.linalg.eigvalsh(S[3:, 3:]).max(), 0.0)))
        sigma = CameraSigma(base.f, base.c, min(s_r, base.rvec), min(s_t, base.t_mm))
        return camera.with_pose(camera.R @ R, camera.R @ t + camera.t), sigma


def _file_twist_covariance(camera: Camera, base: CameraSigma, center: np.ndarray) -> np.ndarray:
    """Covariance (6, 6) of the rigid module move, twist about ``center``, that a camera's
    stated calibration errors look like at the module.

    ``rvec`` (``t`` held) turns the module about the frame's origin (``W``,
    :func:`.alignment.rvec_module_twist_matrix`), ``t_mm`` moves it; a focal-length error
    scales the image about the principal point, which at the module's depth ``d`` looks
    like a move along the optical axis of ``d f_sigma / f``; a principal-point error
    shifts the image, which looks like the camera turned about its own centre by
    ``c_sigma / f`` about its x and y axes.
    """
    W = rvec_module_twist_matrix(camera)
    S0 = np.zeros((6, 6))
    S0[:3, :3] = base.rvec**2 * W @ W.T
    S0[3:, 3:] = base.t_mm**2 * np.eye(3)
    A = np.eye(6)  # twist about the origin -> about the centre: tau_c = tau + omega x c
    A[3:, :3] = -_skew(center)
    S = A @ S0 @ A.T
    R = camera.R
    origin = -R.T @ camera.t  # camera centre, module frame
    f = float(np.mean([camera.K[0, 0], camera.K[1, 1]]))
    axis = R.T @ np.array([0.0, 0.0, 1.0])
    depth = float(axis @ (center - origin))
    v = np.r_[np.zeros(3), axis]
    S += (depth * base.f / f) ** 2 * np.outer(v, v)
    for k in (0, 1):
        e = R.T @ np.eye(3)[k]
        v = np.r_[e, np.cross(e, center - origin)]  # turn about the camera centre
        S += (base.c / f) ** 2 * np.outer(v, v)
    return S + 1e-18 * np.eye(6)


def _twist_about(pose: CadPose, center: np.ndarray) -> np.ndarray:
    R = np.asarray(pose.rotation)
    return np.r_[rvec_from_rotation(R), R @ center + np.asarray(pose.translation_mm) - center]


def estimate_station_offsets(
    poses: Mapping[str, Sequence[CadPose]],
    *,
    min_captures: int = 10,
    cut_sigmas: float = 4.0,
) -> dict[str, StationOffset]:
    """The mean aligned pose of each camera over many captures (see the module docstring).

    Parameters
    ----------
    poses : mapping of camera name to sequence of CadPose
        The rigid poses :func:`.alignment.align_views` found for that camera, one per
        capture where it was aligned (views that were not aligned are simply absent).
    min_captures : int
        A camera with fewer poses (after the robust cut) gets no offset.
    cut_sigmas : float
        Poses whose twist lies farther than this many robust sigmas (1.4826 MAD, per
        component) from the median are left out: a wrong registration, a module not seated.

    Returns
    -------
    dict of camera name to StationOffset
        Only the cameras with enough poses.
    """
    if min_captures < 2:
        raise ValueError(f"min_captures must be >= 2, got {min_captures}")
    out: dict[str, StationOffset] = {}
    for name in sorted(poses):
        items = list(poses[name])
        if len(items) < min_captures:
            continue
        center = np.mean([np.asarray(p.center_mm) for p in items], axis=0)
        T = np.array([_twist_about(p, center) for p in items])
        med = np.median(T, axis=0)
        mad = 1.4826 * np.median(np.abs(T - med), axis=0)
        scale = np.where(mad > 0, mad, np.inf)
        keep = np.all(np.abs(T - med) <= cut_sigmas * scale, axis=1)
        T = T[keep]
        n = len(T)
        if n < min_captures:
            continue
        mean = T.mean(axis=0)
        cov = np.cov(T, rowvar=False) / n
        R = rotation_from_rvec(mean[:3])
        t = center + mean[3:] - R @ center
        out[name] = StationOffset(
            camera=name,
            rotation=R,
            translation_mm=t,
            center_mm=center,
            covariance=cov,
            spread=T.std(axis=0, ddof=1),
            n_captures=n,
            n_rejected=int(len(keep) - n),
        )
    return out


def recalibration_notice(
    offset: StationOffset, camera: Camera, base: CameraSigma, *, where: str = ""
) -> str | None:
    """A message for the plant when the station check contradicts the calibration file.

    None when :meth:`StationOffset.file_consistency` is at most :data:`RECALIBRATE_CHI2`
    (the file's stated uncertainty explains the captures); otherwise one line naming the
    camera, how far the captures move it (translation of the module's reference point,
    mm, and rotation, degrees), the chi-square and that the records carry the check's
    correction meanwhile.
    """
    d2 = offset.file_consistency(camera, base)
    if d2 <= RECALIBRATE_CHI2:
        return None
    tw = offset.twist
    mm = float(np.linalg.norm(tw[3:]))
    deg = float(np.degrees(np.linalg.norm(tw[:3])))
    prefix = f"{where}: " if where else ""
    return (
        f"{prefix}camera {offset.camera!r}: {offset.n_captures} captures put it {mm:.2f} mm "
        f"and {deg:.3f} deg from its calibration file (chi-square {d2:.1f} on 6 degrees of "
        f"freedom against the file's stated uncertainty; > {RECALIBRATE_CHI2:.1f} happens by "
        "chance once in 1000): re-calibrate the station; records carry the station check's "
        "correction meanwhile"
    )


def corrected_calibration(
    cameras: Mapping[str, Camera],
    sigma: CalibrationSigma,
    offsets: Mapping[str, StationOffset],
) -> tuple[dict[str, Camera], CalibrationSigma]:
    """The cameras and Eq. (6) sigmas after the station check.

    Cameras without an offset are returned unchanged, with their file sigmas.

    Parameters
    ----------
    cameras : mapping of camera name to Camera
        The file's calibrated cameras.
    sigma : CalibrationSigma
        The file's uncertainty inputs.
    offsets : mapping of camera name to StationOffset
        From :func:`estimate_station_offsets`.

    Returns
    -------
    cameras : dict of camera name to Camera
    sigma : CalibrationSigma
    """
    cams: dict[str, Camera] = {}
    cam_sigma: dict[str, Any] = dict(sigma.cameras)
    for name, cam in cameras.items():
        off = offsets.get(name)
        if off is None:
            cams[name] = cam
            continue
        cams[name], cam_sigma[name] = off.corrected(cam, sigma.camera(name))
    return cams, CalibrationSigma(sigma.pixel_sigma, cam_sigma, sigma.surface_sigma_mm)
