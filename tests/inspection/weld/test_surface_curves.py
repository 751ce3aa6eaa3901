"""Curves on a mesh: closest points, B-spline curves that follow the surface over edges."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from inspection.weld.cad import make_module_cad
from inspection.weld.surface_curves import (
    MeshSurface,
    faces_crossed,
    polyline_length,
    resample_polyline,
    sample_surface_curve,
)


@pytest.fixture(scope="module")
def cad():
    return make_module_cad()


@pytest.fixture(scope="module")
def plane():
    """A 100 x 100 mm square in z = 0, as a 20 x 20 grid of quads."""
    xs = np.linspace(0, 100, 21)
    gx, gy = np.meshgrid(xs, xs, indexing="ij")
    v = np.column_stack([gx.ravel(), gy.ravel(), np.zeros(gx.size)])
    n = 21
    i, j = np.meshgrid(np.arange(n - 1), np.arange(n - 1), indexing="ij")
    a = (i * n + j).ravel()
    f = np.concatenate(
        [np.column_stack([a, a + n, a + n + 1]), np.column_stack([a, a + n + 1, a + 1])]
    )
    return MeshSurface(trimesh.Trimesh(v, f, process=False))


def test_closest_points_match_brute_force():
    mesh = trimesh.creation.icosphere(subdivisions=3, radius=10.0)
    surf = MeshSurface(mesh)
    pts = np.random.default_rng(0).normal(scale=8.0, size=(200, 3))
    foot, dist, tri = surf.closest(pts)
    tris = mesh.triangles
    brute = np.array(
        [
            np.linalg.norm(
                trimesh.triangles.closest_point(tris, np.repeat(p[None], len(tris), 0)) - p, axis=1
            ).min()
            for p in pts
        ]
    )
    np.testing.assert_allclose(dist, brute, atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(foot - pts, axis=1), dist, atol=1e-9)
    # the reported triangle holds the foot point
    on_tri = trimesh.triangles.closest_point(tris[tri], foot)
    np.testing.assert_allclose(on_tri, foot, atol=1e-9)


def test_curve_on_a_plane_has_the_requested_length_and_turn(plane):
    rng = np.random.default_rng(1)
    curve = sample_surface_curve(
        plane,
        rng,
        length_mm=30.0,
        curvature=0.03,
        start=[20.0, 50.0, 0.0],
        direction=[1.0, 0.0, 0.0],
    )
    pts = curve.points_mm
    np.testing.assert_allclose(pts[:, 2], 0.0, atol=1e-12)
    assert polyline_length(pts) == pytest.approx(30.0, abs=0.05)
    steps = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    assert steps.max() <= 0.051
    # heading turns by about curvature * length, counter-clockwise seen from +z
    t0 = pts[5] - pts[0]
    t1 = pts[-1] - pts[-6]
    turn = np.arctan2(np.cross(t0, t1)[2], t0 @ t1)
    assert turn == pytest.approx(0.03 * 30.0, rel=0.25)


def test_straight_curve_stays_straight(plane):
    curve = sample_surface_curve(
        plane,
        np.random.default_rng(2),
        length_mm=40.0,
        curvature=0.0,
        start=[10.0, 10.0, 0.0],
        direction=[1.0, 1.0, 0.0],
    )
    pts = curve.points_mm
    d = (pts[-1] - pts[0]) / np.linalg.norm(pts[-1] - pts[0])
    off = np.linalg.norm(np.cross(pts - pts[0], d), axis=1)
    assert off.max() < 1e-6


def test_curve_follows_the_surface_over_the_top_front_edge(cad):
    H = cad.params.height_mm
    start = [40.0, 4.0, H]  # housing top, 4 mm behind the front edge, beside the busbars
    curve = sample_surface_curve(
        cad.surface,
        np.random.default_rng(3),
        length_mm=12.0,
        curvature=0.0,
        start=start,
        direction=[0.0, -1.0, 0.0],
    )
    _, dist, _ = cad.surface.closest(curve.points_mm)
    assert dist.max() < 1e-6
    assert faces_crossed(
        curve.points_mm, curve.triangle_ids, cad.triangle_face, cad.face_names
    ) == ["top", "front"]
    end = curve.points_mm[-1]
    assert abs(end[1]) < 1e-6 and end[2] < H - 5.0  # well down the front face
    assert polyline_length(curve.points_mm) == pytest.approx(12.0, abs=0.05)


def test_curves_never_run_under_a_busbar(cad):
    rng = np.random.default_rng(4)
    H = cad.params.height_mm
    # head from the housing top straight at busbar_1's side wall (x = 55)
    curve = sample_surface_curve(
        cad.surface,
        rng,
        length_mm=20.0,
        curvature=0.0,
        start=[45.0, 30.0, H],
        direction=[1.0, 0.0, 0.0],
    )
    normals = cad.surface.normals_at(curve.points_mm, curve.triangle_ids)
    assert not cad.surface.covered(curve.points_mm, normals).any()
    assert polyline_length(curve.points_mm) < 20.0  # it stopped at the busbar


def test_random_curves_are_deterministic_and_on_the_mesh(cad):
    top = cad.triangles_of("top", "busbar_2", "busbar_3")
    a = sample_surface_curve(
        cad.surface, np.random.default_rng(7), length_mm=8.0, curvature=0.05, triangles=top
    )
    b = sample_surface_curve(
        cad.surface, np.random.default_rng(7), length_mm=8.0, curvature=0.05, triangles=top
    )
    c = sample_surface_curve(
        cad.surface, np.random.default_rng(8), length_mm=8.0, curvature=0.05, triangles=top
    )
    np.testing.assert_array_equal(a.points_mm, b.points_mm)
    assert not np.array_equal(a.points_mm[0], c.points_mm[0])
    assert len(a.triangle_ids) == len(a.points_mm)
    _, dist, _ = cad.surface.closest(a.points_mm)
    assert dist.max() < 1e-6


def test_faces_crossed_drops_short_excursions():
    pts = np.column_stack([np.arange(0, 5.05, 0.05), np.zeros(101), np.zeros(101)])
    tri = np.zeros(101, dtype=int)
    tri[40:42] = 1  # a 0.1 mm graze of face 1
    tri[70:] = 2
    face_of_tri = np.array([0, 1, 2])
    assert faces_crossed(pts, tri, face_of_tri, ["a", "b", "c"]) == ["a", "c"]
    assert faces_crossed(pts, tri, face_of_tri, ["a", "b", "c"], min_run_mm=0.0) == [
        "a",
        "b",
        "a",
        "c",
    ]


def test_resample_polyline_keeps_endpoints_and_steps():
    pts = np.array([[0.0, 0, 0], [1.0, 0, 0], [1.0, 2.0, 0]])
    out = resample_polyline(pts, 0.4)
    np.testing.assert_allclose(out[[0, -1]], pts[[0, -1]])
    steps = np.linalg.norm(np.diff(out, axis=0), axis=1)
    assert steps.max() <= 0.4 + 1e-9 and np.ptp(steps) < 0.1


def test_bad_arguments(plane):
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="length_mm"):
        sample_surface_curve(plane, rng, length_mm=0.0, curvature=0.0)
    with pytest.raises(ValueError, match="normal to the surface"):
        sample_surface_curve(
            plane, rng, length_mm=5.0, curvature=0.0, start=[50, 50, 0], direction=[0, 0, 1]
        )
    with pytest.raises(ValueError, match=r"shape \(n, 3\)"):
        plane.closest(np.zeros((3, 2)))
