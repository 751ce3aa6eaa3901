"""Triangulation (weld paper Eq. 5)."""

from __future__ import annotations

import numpy as np
import pytest

from inspection.weld.camera import project_points, undistort_pixels
from inspection.weld.lifting.projection import (
    camera_with_offsets,
    epipolar_fundamental,
    projection_jacobians,
)
from inspection.weld.lifting.triangulation import (
    reprojection_cost,
    triangulate_linear,
    triangulate_points,
    triangulation_angle,
)


@pytest.fixture(scope="module")
def points():
    rng = np.random.default_rng(7)
    return np.column_stack(
        [rng.uniform(40, 60, 40), rng.uniform(-2, 12, 40), rng.uniform(30, 41, 40)]
    )


def test_exact_projections_are_recovered_to_a_micrometre(points, cameras):
    cams = [cameras["top"], cameras["edge"]]
    px = [project_points(points, c) for c in cams]
    lin = triangulate_linear(px, cams)
    assert np.abs(lin - points).max() < 1e-6
    tri = triangulate_points(px, cams)
    assert np.abs(tri.points_mm - points).max() < 1e-6
    assert tri.cost.max() < 1e-12


def test_gauss_newton_lowers_the_reprojection_error_with_noise(points, cameras):
    rng = np.random.default_rng(2)
    cams = [cameras["top"], cameras["edge"]]
    px = [project_points(points, c) + rng.normal(0.0, 0.7, (len(points), 2)) for c in cams]
    # Unequal weights: the linear estimate ignores them, Eq. (5) does not.
    W = [np.eye(2) / 0.2**2, np.eye(2) / 1.5**2]
    tri = triangulate_points(px, cams, W)
    lin_cost = reprojection_cost(triangulate_linear(px, cams), px, cams, W)
    assert np.all(tri.cost <= lin_cost + 1e-9)
    assert np.mean(tri.cost) < 0.9 * np.mean(lin_cost)
    assert np.allclose(tri.initial_cost, lin_cost)
    # Noise of 0.7 px at 0.125 mm per px (f = 2400 px at 300 mm).
    assert np.median(np.linalg.norm(tri.points_mm - points, axis=1)) < 0.25


def test_a_curve_observation_pins_the_point_across_the_curve_only(cameras):
    # View B knows the point only across a horizontal image curve (the epipolar lines of
    # this station are nearly vertical, so the curve crosses them): moving the observation
    # along the curve changes nothing once the point is triangulated with A's point.
    X = np.array([[50.0, 5.0, 40.0]])
    a, b = (project_points(X, c) for c in (cameras["top"], cameras["edge"]))
    n = np.array([[0.0, 1.0]])  # normal of a horizontal curve in B's image
    W = [np.eye(2), n[:, :, None] * n[:, None, :]]
    t1 = triangulate_points([a, b], [cameras["top"], cameras["edge"]], W, initial_mm=X + 0.3)
    t2 = triangulate_points(
        [a, b + [5.0, 0.0]], [cameras["top"], cameras["edge"]], W, initial_mm=X + 0.3
    )
    assert np.allclose(t1.points_mm, X, atol=1e-6)
    assert np.allclose(t2.points_mm, X, atol=1e-6)


def test_projection_jacobians_match_finite_differences(points, cameras):
    cam = cameras["edge"]
    X = points[:5]
    px, dX, dcam = projection_jacobians(X, cam)
    assert np.allclose(px, project_points(X, cam))
    h = 1e-5
    for k in range(3):
        e = np.zeros(3)
        e[k] = h
        num = (project_points(X + e, cam) - project_points(X - e, cam)) / (2 * h)
        assert np.allclose(dX[:, :, k], num, rtol=1e-5, atol=1e-5)
    steps = [1e-7] * 3 + [1e-5] * 3 + [1e-3] * 4
    for k, hk in enumerate(steps):
        e = np.zeros(10)
        e[k] = hk
        num = (
            project_points(X, camera_with_offsets(cam, e))
            - project_points(X, camera_with_offsets(cam, -e))
        ) / (2 * hk)
        assert np.allclose(dcam[:, :, k], num, rtol=1e-4, atol=1e-4), k


def test_epipolar_lines_pass_through_the_corresponding_points(points, cameras):
    a, b = cameras["top"], cameras["edge"]
    F = epipolar_fundamental(a, b)
    ia = undistort_pixels(project_points(points, a), a)
    ib = undistort_pixels(project_points(points, b), b)
    lines = np.column_stack([ia, np.ones(len(ia))]) @ F.T
    d = np.abs(np.einsum("ij,ij->i", lines, np.column_stack([ib, np.ones(len(ib))])))
    d /= np.linalg.norm(lines[:, :2], axis=1)
    assert d.max() < 1e-6


def test_triangulation_angle(cameras):
    X = np.array([[50.0, 5.0, 40.0]])
    ang = triangulation_angle(X, [cameras["top"].center, cameras["edge"].center])
    assert np.degrees(ang[0]) == pytest.approx(60.0, abs=0.5)
    assert triangulation_angle(X, [np.zeros(3), np.zeros(3)])[0] == 0.0


def test_bad_inputs_are_refused(cameras):
    cams = [cameras["top"], cameras["edge"]]
    with pytest.raises(ValueError, match="at least two cameras"):
        triangulate_points([np.zeros((1, 2))], cams[:1])
    with pytest.raises(ValueError, match="same number of points"):
        triangulate_points([np.zeros((2, 2)), np.zeros((3, 2))], cams)
    with pytest.raises(ValueError, match=r"information\[1\]"):
        triangulate_points([np.zeros((2, 2))] * 2, cams, [np.eye(2), np.eye(3)])
    empty = triangulate_points([np.zeros((0, 2))] * 2, cams)
    assert empty.points_mm.shape == (0, 3)
