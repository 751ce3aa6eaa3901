"""First-order uncertainty (weld paper Eq. 6), curve bounds and re-anchoring."""

from __future__ import annotations

import numpy as np
import pytest

from inspection.io.models import Calibration
from inspection.weld.camera import pixel_rays, project_points
from inspection.weld.lifting.anchoring import estimate_surface_shift, shift_ray_cast_points
from inspection.weld.lifting.fusion import curve_bound
from inspection.weld.lifting.projection import camera_with_offsets
from inspection.weld.lifting.triangulation import triangulate_points
from inspection.weld.lifting.uncertainty import (
    DEFAULT_CAMERA_SIGMA,
    DEFAULT_PIXEL_SIGMA,
    CalibrationSigma,
    CameraSigma,
    distance_quantile,
    perpendicular_covariance,
    ray_cast_covariance,
    ray_cast_jacobian,
    triangulated_covariance,
    triangulated_jacobian,
)

X0 = np.array([[48.0, 4.0, 40.0], [55.0, 0.0, 33.0]])
STEPS = [0.05, 0.05] + [1e-6] * 3 + [1e-4] * 3 + [1e-2] * 4  # pixel, rvec, t, f, c


def _triangulate(cams, a, b, W):
    return triangulate_points([a, b], cams, W, iterations=30, tolerance_mm=1e-13).points_mm


def test_triangulated_jacobian_matches_finite_differences(cameras):
    cams = [cameras["top"], cameras["edge"]]
    a, b = (project_points(X0, c) for c in cams)
    # A point observation in A and a curve observation in B (a horizontal image curve).
    nb = np.array([[0.0, 1.0]] * len(X0))
    W = [np.broadcast_to(np.eye(2) * 4.0, (2, 2, 2)), nb[:, :, None] * nb[:, None, :] * 4.0]
    J = triangulated_jacobian(X0, cams, W)
    assert J.shape == (2, 3, 24)
    col = 0
    for k in range(2):
        for p, h in enumerate(STEPS):

            def run(sign, k=k, p=p, h=h):
                px = [a.copy(), b.copy()]
                cs = list(cams)
                if p < 2:
                    px[k][:, p] += sign * h
                else:
                    e = np.zeros(10)
                    e[p - 2] = sign * h
                    cs[k] = camera_with_offsets(cams[k], e)
                return _triangulate(cs, px[0], px[1], W)

            num = (run(1) - run(-1)) / (2 * h)
            assert np.allclose(J[:, :, col], num, rtol=2e-3, atol=1e-7 / h * 1e-3 + 1e-6), (k, p)
            col += 1


def _ray_cast_plane(cam, px, normal, point_on_plane):
    o, d = pixel_rays(px, cam)
    lam = ((point_on_plane - o) @ normal) / (d @ normal)
    return o + lam[:, None] * d


def test_ray_cast_jacobian_matches_finite_differences(cameras):
    cam = cameras["edge"]
    n = np.array([0.0, -1.0, 0.0])  # the front face
    X = np.array([[52.0, 0.0, 30.0], [45.0, 0.0, 36.0]])
    px = project_points(X, cam)
    J = ray_cast_jacobian(X, np.tile(n, (2, 1)), cam)
    assert J.shape == (2, 3, 13)
    for p, h in enumerate(STEPS):

        def run(sign, p=p, h=h):
            q = px.copy()
            c = cam
            if p < 2:
                q[:, p] += sign * h
            else:
                e = np.zeros(10)
                e[p - 2] = sign * h
                c = camera_with_offsets(cam, e)
            return _ray_cast_plane(c, q, n, X[0])

        num = (run(1) - run(-1)) / (2 * h)
        assert np.allclose(J[:, :, p], num, rtol=1e-3, atol=1e-6), p
    # The surface offset moves the point along the ray by 1 / cos(incidence) per mm.
    d = pixel_rays(px, cam)[1]
    moved = _ray_cast_plane(cam, px, n, X[0] + 1e-3 * n) - X
    assert np.allclose(J[:, :, 12] * 1e-3, moved, atol=1e-9)
    assert np.allclose(np.linalg.norm(J[:, :, 12], axis=1), 1.0 / np.abs(d @ n))


def test_uncertainty_grows_with_the_pixel_sigma_and_the_calibration_sigmas(cameras):
    cams = [cameras["top"], cameras["edge"]]
    W = [np.eye(2)] * 2
    traces = []
    for px_sigma in (0.2, 0.5, 1.0):
        sig = CalibrationSigma(px_sigma, {c.name: CameraSigma(0, 0, 0, 0) for c in cams})
        C = triangulated_covariance(X0, cams, [np.broadcast_to(w, (2, 2, 2)) for w in W], sig)
        traces.append(np.trace(C, axis1=1, axis2=2))
    assert np.all(np.diff(np.array(traces), axis=0) > 0)
    # Pixel noise only: the covariance scales with sigma^2.
    assert np.allclose(traces[2] / traces[0], 25.0)
    base = CalibrationSigma(0.5)
    more = CalibrationSigma(0.5, {c.name: CameraSigma(6.0, 2.0, 1e-3, 0.4) for c in cams})
    w2 = [np.broadcast_to(np.eye(2), (2, 2, 2))] * 2
    assert np.all(
        np.trace(triangulated_covariance(X0, cams, w2, more), axis1=1, axis2=2)
        > np.trace(triangulated_covariance(X0, cams, w2, base), axis1=1, axis2=2)
    )


def test_ray_cast_covariance_has_the_cad_term_along_the_ray(cameras):
    cam = cameras["top"]
    n = np.tile([0.0, 0.0, 1.0], (1, 1))
    X = np.array([[50.0, 5.0, 40.0]])
    no_cad = ray_cast_covariance(X, n, cam, CalibrationSigma(surface_sigma_mm=0.0))
    with_cad = ray_cast_covariance(X, n, cam, CalibrationSigma(surface_sigma_mm=0.5))
    extra = with_cad[0] - no_cad[0]
    d = (X[0] - cam.center) / np.linalg.norm(X[0] - cam.center)
    w, v = np.linalg.eigh(extra)
    assert abs(v[:, -1] @ d) == pytest.approx(1.0, abs=1e-9)  # along the viewing ray
    assert np.sqrt(w[-1]) == pytest.approx(0.5 / abs(d @ n[0]), rel=1e-6)


def test_distance_quantile_known_answers():
    one_d = np.zeros((1, 3, 3))
    one_d[0, 0, 0] = 1.0
    assert distance_quantile(one_d, 0.95) == pytest.approx(1.96, abs=0.02)
    two_d = np.diag([1.0, 1.0, 0.0])[None] * 0.25
    assert distance_quantile(two_d, 0.95) == pytest.approx(
        0.5 * np.sqrt(-2 * np.log(0.05)), rel=0.01
    )
    three_d = np.eye(3)[None]
    assert distance_quantile(three_d, 0.95) == pytest.approx(np.sqrt(7.8147), rel=0.01)
    # A mixture: the quantile lies between those of its parts.
    mix = np.concatenate([two_d, two_d * 16.0])
    q = distance_quantile(mix, 0.95)
    assert distance_quantile(two_d) < q < distance_quantile(two_d * 16.0)
    assert distance_quantile(np.zeros((0, 3, 3))) == 0.0
    with pytest.raises(ValueError, match="level"):
        distance_quantile(three_d, 1.5)


def test_curve_bound_ignores_the_error_along_the_curve():
    line = np.column_stack([np.linspace(0, 10, 21), np.zeros(21), np.zeros(21)])
    along = np.zeros((21, 3, 3))
    along[:, 0, 0] = 1.0  # 1 mm sigma along x, the curve's direction
    sigma, bound = curve_bound(line, along)
    assert np.allclose(sigma[1:-1], 0.0)
    # Only the two end vertices carry their along-curve error.
    assert 0.0 < bound < 1.96
    across = np.zeros((21, 3, 3))
    across[:, 1, 1] = across[:, 2, 2] = 0.04  # 0.2 mm sigma across
    s2, b2 = curve_bound(line, across)
    assert np.allclose(s2, 0.2) and b2 == pytest.approx(0.2 * 2.4477, rel=0.02)
    P = perpendicular_covariance(across + along, np.tile([1.0, 0, 0], (21, 1)))
    assert np.allclose(P[:, 0, :], 0.0)


def test_calibration_sigma_from_the_archive_block_and_defaults():
    cal = Calibration.model_validate(
        {
            "schema": "linesight.calibration/1",
            "calibration_id": "c",
            "station_id": "s",
            "cameras": {
                "top": {
                    "image_size": [10, 10],
                    "K": [[1, 0, 5], [0, 1, 5], [0, 0, 1]],
                    "dist": [0, 0, 0, 0, 0],
                    "R": [[1, 0, 0], [0, 1, 0], [0, 0, 1]],
                    "t": [0, 0, 1],
                }
            },
            "uncertainty": {
                "pixel_sigma": 0.3,
                "camera_sigma": {"top": {"f": 2.0, "c": 0.5, "rvec": 1e-4, "t_mm": 0.1}},
            },
        }
    )
    s = CalibrationSigma.from_calibration(cal)
    assert s.pixel_sigma == 0.3 and s.camera("top") == CameraSigma(2.0, 0.5, 1e-4, 0.1)
    assert s.camera("edge") == DEFAULT_CAMERA_SIGMA
    bare = CalibrationSigma.from_calibration(cal.model_copy(update={"uncertainty": None}))
    assert bare.pixel_sigma == DEFAULT_PIXEL_SIGMA and bare.camera("top") == DEFAULT_CAMERA_SIGMA
    with pytest.raises(ValueError, match="pixel_sigma"):
        CalibrationSigma(pixel_sigma=-1.0)
    assert np.allclose(
        CameraSigma(3.0, 1.0, 5e-4, 0.2).variances()[[0, 3, 6, 8]], [2.5e-7, 0.04, 9.0, 1.0]
    )


def test_surface_shift_is_recovered_and_its_uncertainty_shrinks_only_where_seen():
    rng = np.random.default_rng(0)
    D = np.array([0.1, -0.3, 0.4])
    n = np.tile([0.0, 0.0, 1.0], (40, 1))  # all anchors on a top face
    delta = n @ D + rng.normal(0.0, 0.02, 40)
    sh = estimate_surface_shift(n, delta, np.full(40, 0.02**2), prior_sigma_mm=0.5)
    assert sh.shift_mm[2] == pytest.approx(0.4, abs=0.02)
    assert abs(sh.shift_mm[0]) < 1e-6 and abs(sh.shift_mm[1]) < 1e-6  # unobserved: the prior
    assert sh.normal_sigma([[0, 0, 1.0]])[0] < 0.01
    assert sh.normal_sigma([[0, -1.0, 0]])[0] == pytest.approx(0.5)
    # A common (calibration) error does not average out however many anchors there are.
    common = np.diag([0.0, 0.0, 0.1**2])
    sh2 = estimate_surface_shift(
        n, delta, np.full(40, 0.02**2), prior_sigma_mm=0.5, common_covariance=common
    )
    assert sh2.normal_sigma([[0, 0, 1.0]])[0] == pytest.approx(
        0.5 * 0.1 / np.hypot(0.5, 0.1), rel=0.05
    )
    # One wild anchor is down-weighted.
    delta[0] = 5.0
    sh3 = estimate_surface_shift(n, delta, np.full(40, 0.02**2), prior_sigma_mm=0.5)
    assert sh3.shift_mm[2] == pytest.approx(0.4, abs=0.05)
    # Ray-cast points move along their rays onto the displaced surface.
    g = np.array([[0.0, 0.5, -2.0]])  # d / (n . d) for a ray with n . d = -0.5
    X, s = shift_ray_cast_points([[1.0, 2.0, 3.0]], [[0, 0, 1.0]], g, sh, residual_sigma_mm=0.1)
    assert np.allclose(X, [[1.0, 2.0, 3.0]] + sh.shift_mm[2] * g)
    assert s[0] == pytest.approx(np.hypot(sh.normal_sigma([[0, 0, 1.0]])[0], 0.1))
