"""The station-level extrinsics check: each camera's mean aligned pose over many captures."""

from __future__ import annotations

import numpy as np
import pytest

from inspection.weld.camera import Camera, project_points, rotation_from_rvec
from inspection.weld.lifting import (
    CadPose,
    CalibrationSigma,
    CameraSigma,
    corrected_calibration,
    estimate_station_offsets,
)
from inspection.weld.lifting.alignment import rvec_module_twist_matrix

CENTER = np.array([100.0, 10.0, 100.0])


def _camera(name: str = "top") -> Camera:
    K = np.array([[7000.0, 0, 1296], [0, 7000.0, 972], [0, 0, 1]])
    R = rotation_from_rvec([np.pi - 0.25, 0.0, 0.0])
    C = np.array([100.0, -70.0, 400.0])  # camera centre, module frame
    return Camera(name, K, np.zeros(5), R, -R @ C, (2592, 1944))


def _captures(error, n, rng, fixture=(0.0035, 0.25)):
    """Poses E G_i of one camera: a fixed error E, random fixture poses G_i (rad, mm)."""
    E_w, E_t = np.asarray(error[:3]), np.asarray(error[3:])
    out = []
    for _ in range(n):
        g_w = rng.normal(0.0, fixture[0], 3)
        g_t = rng.normal(0.0, fixture[1], 3)
        R = rotation_from_rvec(E_w) @ rotation_from_rvec(g_w)
        # compose the twists about CENTER: X = c + R (Y - c) + tau
        tau = E_t + rotation_from_rvec(E_w) @ g_t
        out.append(CadPose(R, CENTER - R @ CENTER + tau, CENTER, np.zeros((0, 3)), np.eye(6)))
    return out


def test_the_mean_pose_recovers_a_known_calibration_error():
    rng = np.random.default_rng(0)
    error = np.array([4e-4, -3e-4, 2e-4, 0.3, -0.4, 0.2])
    offs = estimate_station_offsets({"top": _captures(error, 200, rng)}, min_captures=10)
    off = offs["top"]
    assert off.n_captures == 200 and off.n_rejected == 0
    sig = np.sqrt(np.diag(off.covariance))
    assert np.all(np.abs(off.twist - error) <= 4 * sig)
    # the mean's uncertainty is the single captures' spread over sqrt(n)
    assert sig[3:] == pytest.approx([0.25 / np.sqrt(200)] * 3, rel=0.25)
    assert off.spread[3:] == pytest.approx([0.25] * 3, rel=0.2)


def test_a_wrong_registration_is_left_out_and_few_poses_give_nothing():
    rng = np.random.default_rng(1)
    error = np.array([0, 0, 0, 0.2, 0.0, -0.1])
    poses = _captures(error, 40, rng)
    wild = _captures(np.array([0.02, 0, 0, 5.0, 0, 0]), 1, rng)
    offs = estimate_station_offsets({"top": poses + wild, "edge": poses[:5]}, min_captures=10)
    assert set(offs) == {"top"}  # the edge camera has too few poses
    assert offs["top"].n_rejected == 1 and offs["top"].n_captures == 40
    sig = np.sqrt(np.diag(offs["top"].covariance))
    assert np.all(np.abs(offs["top"].twist - error) <= 4 * sig)
    with pytest.raises(ValueError, match="min_captures"):
        estimate_station_offsets({"top": poses}, min_captures=1)


def test_the_corrected_camera_sees_the_nominal_cad_where_the_file_camera_sees_the_pose():
    rng = np.random.default_rng(2)
    cam = _camera()
    error = np.array([3e-4, 1e-4, -2e-4, 0.3, 0.1, -0.2])
    off = estimate_station_offsets({"top": _captures(error, 30, rng)})["top"]
    base = CameraSigma(3.0, 1.0, 5e-4, 0.2)
    twist, S = off.posterior(cam, base)
    fixed, _ = off.corrected(cam, base)
    R = rotation_from_rvec(twist[:3])
    t = CENTER + twist[3:] - R @ CENTER
    Y = rng.uniform([50, -5, 60], [150, 20, 110], (20, 3))
    a = project_points(Y, fixed)
    b = project_points(Y @ R.T + t, cam)
    assert np.abs(a - b).max() < 1e-6
    assert np.allclose(fixed.K, cam.K) and np.allclose(fixed.dist, cam.dist)
    # the file's prior pulls the mean towards zero (in the prior's own metric: the
    # posterior mean minimises m' A m + (m - x)' B (m - x), so m' A m <= x' A x)
    A = np.linalg.inv(np.linalg.inv(np.linalg.inv(S) - np.linalg.inv(off.covariance)))
    assert twist @ A @ twist < off.twist @ A @ off.twist
    assert np.all(np.diag(S) <= np.diag(off.covariance) + 1e-15)
    # a file that knows nothing (huge sigmas) leaves the captures' mean
    loose, _ = off.posterior(cam, CameraSigma(3.0, 1.0, 1.0, 1e3))
    assert loose == pytest.approx(off.twist, abs=1e-6)


def test_corrected_sigmas_are_the_posterior_uncertainty():
    rng = np.random.default_rng(3)
    cam, other = _camera("top"), _camera("edge")
    offs = estimate_station_offsets({"top": _captures(np.zeros(6), 50, rng)})
    base = CalibrationSigma(0.5, {"top": CameraSigma(3.0, 1.0, 5e-4, 0.2)}, 0.5)
    cams, sig = corrected_calibration({"top": cam, "edge": other}, base, offs)
    top = sig.camera("top")
    assert (top.f, top.c) == (3.0, 1.0)  # intrinsics as the file states them
    _, S = offs["top"].posterior(cam, base.camera("top"))
    assert top.t_mm == pytest.approx(np.sqrt(np.linalg.eigvalsh(S[3:, 3:]).max()))
    assert 0 < top.t_mm < 0.2 / 2  # far below the file's 0.2 mm per axis
    assert 0 < top.rvec <= 5e-4
    W = rvec_module_twist_matrix(cam)
    assert np.linalg.matrix_rank(W) == 3
    # a camera without an offset keeps its camera and its file sigmas
    assert cams["edge"] is other and sig.camera("edge") == base.camera("edge")
    assert sig.pixel_sigma == 0.5 and sig.surface_sigma_mm == 0.5


def test_a_station_check_that_contradicts_the_file_asks_for_a_recalibration():
    from inspection.weld.lifting.station import RECALIBRATE_CHI2, recalibration_notice

    cam = _camera()
    base = CameraSigma(3.0, 1.0, 5e-4, 0.2)
    # an error the file's sigmas explain (0.2 mm per axis stated): no notice
    within = np.array([2e-4, -1e-4, 1e-4, 0.15, -0.1, 0.1])
    off = estimate_station_offsets({"top": _captures(within, 30, np.random.default_rng(4))})["top"]
    assert off.file_consistency(cam, base) < RECALIBRATE_CHI2
    assert recalibration_notice(off, cam, base) is None
    # the station moved 1.5 mm: named, with the size of the move and what to do
    moved = np.array([2e-4, -1e-4, 1e-4, 1.5, 0.0, 0.0])
    off = estimate_station_offsets({"top": _captures(moved, 30, np.random.default_rng(5))})["top"]
    assert off.file_consistency(cam, base) > 2 * RECALIBRATE_CHI2  # about (1.5 / 0.2)^2
    msg = recalibration_notice(off, cam, base, where="station weld-01, calibration c1")
    assert msg is not None
    assert msg.startswith("station weld-01, calibration c1: camera 'top': 30 captures")
    assert "1.5" in msg and "re-calibrate" in msg
    # the same move within a file that states 1 mm per axis is explained
    assert recalibration_notice(off, cam, CameraSigma(3.0, 1.0, 5e-4, 1.0)) is None
