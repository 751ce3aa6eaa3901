"""Rays onto the CAD mesh (weld paper Eq. 2), visibility, ROI."""

from __future__ import annotations

import numpy as np
import pytest

from inspection.weld.camera import pixel_rays, project_points
from inspection.weld.lifting import CadSurface, weld_roi
from inspection.weld.lifting.raycast import CadSeam
from tests.inspection.weld.lifting.scene import BOX, edge_curve


def _points_on(face: str, n: int, rng: np.random.Generator) -> np.ndarray:
    u = rng.uniform(5.0, 35.0, n)
    v = rng.uniform(2.0, 30.0, n)
    if face == "top":
        return np.column_stack([30.0 + u, v, np.full(n, BOX[2])])
    return np.column_stack([30.0 + u, np.zeros(n), BOX[2] - v])


@pytest.mark.parametrize("face", ["top", "front"])
def test_rays_through_projected_points_hit_them_on_the_right_face(surface, cameras, face):
    rng = np.random.default_rng(3)
    X = _points_on(face, 50, rng)
    for cam in cameras.values():
        hits = surface.cast_from_camera(project_points(X, cam), cam)
        assert hits.hit.all()
        assert np.abs(hits.points_mm - X).max() < 1e-6
        names = {surface.face_names[surface.triangle_face[t]] for t in hits.triangle_ids}
        assert names == {face}
        # Distance along the unit ray, incidence in [0, 1].
        assert np.allclose(hits.distance_mm, np.linalg.norm(X - cam.center, axis=1))
        assert np.all((hits.cos_incidence > 0) & (hits.cos_incidence <= 1))
        # The outward normal of the face.
        want = [0, 0, 1] if face == "top" else [0, -1, 0]
        assert np.allclose(hits.normals, want)


def test_the_top_camera_sees_the_top_more_squarely_than_the_edge_camera(surface, cameras):
    X = _points_on("top", 10, np.random.default_rng(1))
    cos = {
        n: surface.cast_from_camera(project_points(X, c), c).cos_incidence.mean()
        for n, c in cameras.items()
    }
    assert cos["top"] > 0.9 > cos["edge"]


def test_rays_that_miss_the_mesh_are_marked():
    s = CadSurface([[0, 0, 0], [10, 0, 0], [0, 10, 0]], [[0, 1, 2]], [0], ["plate"], cad_id="plate")
    hits = s.cast([[2.0, 2.0, 5.0], [20.0, 20.0, 5.0]], [[0, 0, -1], [0, 0, -1]])
    assert hits.hit.tolist() == [True, False]
    assert np.allclose(hits.points_mm[0], [2.0, 2.0, 0.0])
    assert np.isnan(hits.points_mm[1]).all() and hits.triangle_ids[1] == -1
    assert s.cast(np.zeros((0, 3)), np.zeros((0, 3))).hit.shape == (0,)


def test_visibility_detects_occlusion_by_another_part(surface, cameras):
    # A point on the front face, seen from a camera above the top face behind the box: hidden.
    behind = np.array([50.0, 80.0, 200.0])
    front_pt = np.array([[50.0, 0.0, 20.0]])
    assert not surface.visible_from(front_pt, behind)[0]
    assert surface.visible_from(front_pt, cameras["edge"].center)[0]
    # The rays through a camera's pixels of visible points come back to those points.
    cam = cameras["top"]
    o, d = pixel_rays(project_points(front_pt, cam), cam)
    assert np.allclose(o[0] + np.linalg.norm(front_pt - o) * d[0], front_pt[0], atol=1e-6)


def test_bad_meshes_are_refused_with_the_field_named():
    with pytest.raises(ValueError, match="triangle_face has 2 entries for 1 triangles"):
        CadSurface([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]], [0, 0], ["a"])
    with pytest.raises(ValueError, match="indices must lie in 0..0"):
        CadSurface([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]], [1], ["a"])
    with pytest.raises(ValueError, match="faces index vertices"):
        CadSurface([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 3]], [0], ["a"])
    with pytest.raises(ValueError, match="non-finite"):
        CadSurface([[0, 0, np.nan], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]], [0], ["a"])


def test_faces_along_a_curve_over_the_edge_are_in_order(surface):
    assert surface.faces_along(edge_curve()) == ["top", "front"]
    assert surface.faces_along(edge_curve()[::-1]) == ["front", "top"]


def test_weld_roi_covers_the_projected_seams_with_a_margin(cameras):
    seam = np.array([[40.0, 10.0, BOX[2]], [40.0, 0.0, BOX[2]], [40.0, 0.0, BOX[2] - 8.0]])
    cam = cameras["top"]
    roi = weld_roi(cam, [seam], widths_mm=[2.5], margin_mm=1.0)
    px = project_points(seam, cam)
    assert not roi.empty
    assert roi.x0 <= px[:, 0].min() - 10 and roi.x1 >= px[:, 0].max() + 10  # 2.25 mm ~ 18 px
    assert roi.y0 <= px[:, 1].min() and roi.y1 >= px[:, 1].max()
    rows, cols = roi.slices()
    assert rows.stop - rows.start == roi.height and cols.stop - cols.start == roi.width
    wider = weld_roi(cam, [seam], widths_mm=[2.5], margin_mm=3.0)
    assert wider.width > roi.width and wider.height > roi.height
    # A seam behind the camera or far outside the image gives an empty ROI.
    far = seam + np.array([500.0, 0.0, 0.0])
    assert weld_roi(cam, [far]).empty
    assert weld_roi(cam, []).empty


def test_seams_are_kept_on_the_surface_object():
    s = CadSurface(
        [[0, 0, 0], [10, 0, 0], [0, 10, 0]],
        [[0, 1, 2]],
        [0],
        ["plate"],
        seams=[CadSeam("S1", np.array([[1.0, 1.0, 0.0], [5.0, 1.0, 0.0]]), 2.0)],
    )
    assert s.seams[0].seam_id == "S1" and s.seams[0].polyline_mm.shape == (2, 3)
