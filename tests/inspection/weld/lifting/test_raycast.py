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


# --------------------------------------------------------------------------- rims
def _rim_scene():
    from tests.inspection.weld.lifting.scene import BUSBAR_HI, make_camera, module_surface

    surface = module_surface()
    camera = make_camera("top", 15.0, dist=(0.0, 0.0, 0.0, 0.0, 0.0))
    return surface, camera, BUSBAR_HI


def test_snap_to_rims_moves_a_ray_past_a_busbar_edge_onto_its_rim():
    from inspection.weld.camera import project_points
    from inspection.weld.lifting.rims import snap_to_rims

    surface, camera, hi = _rim_scene()
    x1, top = hi[0], hi[2]  # the busbar's +x edge, 2 mm above the box top

    def cast(px):
        return surface.cast_from_camera(px, camera)

    # the camera sits at x = 50 mm: the busbar's +x side faces away, its top edge occludes
    # the box top beyond it. A ray 0.15 mm past the rim lands there, 2 mm lower.
    beyond = np.array([x1 + 0.15 + 2.0 * (x1 - 50.0) / 290.0, 8.0, top - 2.0])
    pts = np.array([beyond, [x1 + 5.0, 8.0, top - 2.0], [60.0, 8.0, top], [50.0, 0.0, 30.0]])
    px = project_points(pts, camera)
    hits = cast(px)
    np.testing.assert_allclose(hits.points_mm[0], beyond, atol=0.02)  # on the box top
    out, snapped = snap_to_rims(cast, px, hits, camera, surface.triangle_body, reach_mm=0.4)
    assert snapped.tolist() == [True, False, False, False]
    # the point is on its own ray, at the rim's depth: within the reach of the edge line
    p = out.points_mm[0]
    assert abs(p[2] - top) < 0.3 and abs(p[0] - x1) < 0.4
    assert surface.face_names[surface.triangle_face[out.triangle_ids[0]]] == "busbar"
    ray = (beyond - camera.center) / np.linalg.norm(beyond - camera.center)
    np.testing.assert_allclose(np.cross(p - camera.center, ray), 0.0, atol=1e-6)
    assert out.cos_incidence[0] == pytest.approx(abs(ray @ out.normals[0]))
    for k in (1, 2, 3):  # far from edges, on the busbar, on the front face at grazing
        np.testing.assert_array_equal(out.points_mm[k], hits.points_mm[k])
    # reach 0 casts each ray alone
    assert not snap_to_rims(cast, px, hits, camera, surface.triangle_body, reach_mm=0.0)[1].any()


def test_snap_to_rims_keeps_the_housing_in_front_of_a_busbar_face():
    """A concave corner: the busbar's front face stands on the box top. A ray landing on
    the box just in front of that face has neighbours that hit the face, nearer to the
    camera and on another part, but its hit lies in front of the face: kept."""
    from inspection.weld.camera import project_points
    from inspection.weld.lifting.rims import snap_to_rims

    surface, camera, hi = _rim_scene()
    from tests.inspection.weld.lifting.scene import BUSBAR_LO

    front = np.array([[45.0, BUSBAR_LO[1] - d, BUSBAR_LO[2]] for d in (0.05, 0.15, 0.3)])
    px = project_points(front, camera)

    def cast(q):
        return surface.cast_from_camera(q, camera)

    hits = cast(px)
    np.testing.assert_allclose(hits.points_mm, front, atol=0.02)
    _, snapped = snap_to_rims(cast, px, hits, camera, surface.triangle_body, reach_mm=0.6)
    assert not snapped.any()


def test_snap_to_rims_on_a_chain_moves_only_runs_that_go_on_on_the_rims_part():
    """Ordered pixels: a run of rim pixels moves only where the chain goes on, next to it,
    on the part it would move onto (a scratch over the busbar's edge), not where the chain
    runs on the box top beside the busbar (a scratch there stays there)."""
    from inspection.weld.camera import project_points
    from inspection.weld.lifting.rims import snap_to_rims

    surface, camera, hi = _rim_scene()
    x1, top = hi[0], hi[2]

    def cast(px):
        return surface.cast_from_camera(px, camera)

    lean = 2.0 * (x1 - 50.0) / 290.0  # how far past the rim a ray lands on the box top
    on_bar = [[x1 - 1.0 + 0.2 * q, 8.0, top] for q in range(4)]  # up to the edge
    past = [[x1 + 0.1 + lean + 0.02 * q, 8.0 - 0.2 * q, top - 2.0] for q in range(4)]
    on_box = [[x1 + 3.0 + 0.2 * q, 8.0, top - 2.0] for q in range(4)]  # away from the edge
    for chain, moves in ((on_bar + past, True), (on_box[::-1] + past[::-1], False)):
        px = project_points(np.array(chain), camera)
        hits = cast(px)
        _, snapped = snap_to_rims(
            cast, px, hits, camera, surface.triangle_body, reach_mm=0.3, ordered=True
        )
        rim = slice(4, 8)
        assert snapped[rim].all() == moves and not snapped[:4].any()
        unordered = snap_to_rims(cast, px, hits, camera, surface.triangle_body, reach_mm=0.3)
        assert unordered[1][rim].all()


def test_snap_to_rims_walks_only_pixels_whose_neighbourhood_leaves_their_part():
    """The screening cast: a pixel whose eight rays at the full reach all land on its own
    part costs eight rays, not the whole walk; a pixel by the rim is walked and moved."""
    from inspection.weld.camera import project_points
    from inspection.weld.lifting.rims import snap_to_rims

    surface, camera, hi = _rim_scene()
    x1, top = hi[0], hi[2]
    cast_sizes: list[int] = []

    def cast(px):
        cast_sizes.append(len(px))
        return surface.cast_from_camera(px, camera)

    far = np.array([[x1 + 5.0 + 0.3 * q, 8.0, top - 2.0] for q in range(5)])  # box top
    beyond = np.array([[x1 + 0.15 + 2.0 * (x1 - 50.0) / 290.0, 8.0, top - 2.0]])
    px = project_points(far, camera)
    hits = cast(px)
    cast_sizes.clear()
    _, snapped = snap_to_rims(cast, px, hits, camera, surface.triangle_body, reach_mm=0.3)
    assert not snapped.any() and cast_sizes == [8 * len(far)]
    px = project_points(np.vstack([far, beyond]), camera)
    hits = cast(px)
    cast_sizes.clear()
    _, snapped = snap_to_rims(cast, px, hits, camera, surface.triangle_body, reach_mm=0.3)
    assert snapped.tolist() == [False] * len(far) + [True]
    assert cast_sizes == [8 * (len(far) + 1), 8 * 6]  # screening, then one pixel's walk
