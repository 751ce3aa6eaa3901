"""The parametric module CAD: faces, seams on the surface, PLY/JSON export, as-built copies."""

from __future__ import annotations

import io

import numpy as np
import pytest
import trimesh

from inspection.io.models import CadInfo
from inspection.weld.cad import (
    BusbarSpec,
    ModuleParams,
    as_built,
    default_module_params,
    make_module_cad,
)


@pytest.fixture(scope="module")
def cad():
    return make_module_cad()


def test_every_triangle_has_a_face_and_every_face_is_used(cad):
    assert cad.triangle_face.shape == (len(cad.faces),)
    used = np.bincount(cad.triangle_face, minlength=len(cad.face_names))
    assert np.all(used > 0), [n for n, u in zip(cad.face_names, used, strict=True) if u == 0]
    assert len(cad.faces) < 50_000
    for name in (
        "top",
        "front",
        "back",
        "left",
        "right",
        "busbar_1",
        "busbar_2_front",
        "busbar_1_side",
        "screw_1",
    ):
        assert name in cad.face_names
    assert all(isinstance(n, str) for n in cad.face_names)


def test_housing_is_closed_and_smooth_over_its_edges(cad):
    sel = cad.vertex_body == cad.body_names.index("housing")
    idx = np.flatnonzero(sel)
    faces = cad.faces[np.all(np.isin(cad.faces, idx), axis=1)]
    remap = np.full(len(cad.vertices), -1)
    remap[idx] = np.arange(len(idx))
    housing = trimesh.Trimesh(cad.vertices[idx], remap[faces], process=False)
    assert housing.is_watertight and housing.is_winding_consistent
    # rounded box: volume slightly less than the sharp box, by the fillet corners only
    p = cad.params
    box = p.length_mm * p.depth_mm * p.height_mm
    assert 0.995 * box < housing.volume < box


def test_vertex_normals_are_unit_and_agree_with_the_triangles(cad):
    np.testing.assert_allclose(np.linalg.norm(cad.vertex_normals, axis=1), 1.0, atol=1e-9)
    tri_n = cad.mesh.face_normals
    avg = cad.vertex_normals[cad.faces].mean(axis=1)
    avg /= np.linalg.norm(avg, axis=1, keepdims=True)
    assert np.einsum("nd,nd->n", tri_n, avg).min() > 0.95  # outward, consistent winding


def test_seams_lie_on_the_surface(cad):
    assert len(cad.seams) >= 6
    for seam in cad.seams:
        _, dist, _ = cad.surface.closest(seam.polyline_mm)
        assert dist.max() < 0.01, seam.seam_id
        assert seam.width_mm > 0 and len(seam.polyline_mm) >= 2


def test_wrapping_seams_run_over_the_edge_from_the_top_onto_the_front(cad):
    crossing = [s for s in cad.seams if len(s.cad_faces) >= 2]
    assert len(crossing) >= 2
    for seam in crossing:
        top, front = seam.cad_faces[0], seam.cad_faces[-1]
        assert front == f"{top}_front"
        _, _, tri = cad.surface.closest(seam.polyline_mm[[0, -1]])
        assert [cad.face_names[cad.triangle_face[t]] for t in tri] == [top, front]
        start, end = seam.polyline_mm[0], seam.polyline_mm[-1]
        assert start[2] > end[2] + 10 and start[1] > end[1] + 10  # from the top, down the front


def test_cad_json_validates_and_matches_the_ply(cad):
    info = CadInfo.model_validate(cad.to_cad_dict())
    assert info.face_names == list(cad.face_names)
    mesh = trimesh.load(io.BytesIO(cad.to_ply()), file_type="ply", process=False)
    assert len(mesh.faces) == len(info.triangle_face)
    np.testing.assert_array_equal(mesh.faces, cad.faces)
    np.testing.assert_allclose(mesh.vertices, cad.vertices, atol=1e-5)
    assert [s.seam_id for s in info.weld_seams] == [s.seam_id for s in cad.seams]


def test_face_lookup_errors_list_the_faces(cad):
    assert len(cad.triangles_of("top")) > 0
    with pytest.raises(KeyError, match="faces are"):
        cad.face_index("lid")
    with pytest.raises(KeyError, match="seams are"):
        cad.seam("S99")


def test_as_built_is_a_small_rigid_motion_plus_busbar_tolerances(cad):
    built = as_built(cad, np.random.default_rng(5))
    R, t = built.pose_R, built.pose_t
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    angle = np.degrees(np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1)))
    assert 0 < angle < 1.5 and 0 < np.linalg.norm(t) < 1.5
    housing = cad.vertex_body == cad.body_names.index("housing")
    np.testing.assert_allclose(
        built.cad.vertices[housing], cad.vertices[housing] @ R.T + t, atol=1e-9
    )
    for bus in cad.params.busbars:
        off = built.body_offsets_mm[bus.name]
        assert np.all(np.abs(off[:2]) < 0.6) and 0.0 <= off[2] <= 0.2
        sel = cad.vertex_body == cad.body_names.index(bus.name)
        np.testing.assert_allclose(
            built.cad.vertices[sel], (cad.vertices[sel] + off) @ R.T + t, atol=1e-9
        )
    # seams move with their busbar
    for nominal, moved in zip(cad.seams, built.cad.seams, strict=True):
        off = built.body_offsets_mm[nominal.body]
        np.testing.assert_allclose(
            moved.polyline_mm, (nominal.polyline_mm + off) @ R.T + t, atol=1e-9
        )
    np.testing.assert_array_equal(built.cad.faces, cad.faces)
    assert built.cad.cad_id == cad.cad_id


def test_as_built_is_deterministic_per_seed(cad):
    a = as_built(cad, np.random.default_rng(1)).cad.vertices
    b = as_built(cad, np.random.default_rng(1)).cad.vertices
    c = as_built(cad, np.random.default_rng(2)).cad.vertices
    np.testing.assert_array_equal(a, b)
    assert np.abs(a - c).max() > 1e-3


def test_moved_composes_the_pose(cad):
    built = as_built(cad, np.random.default_rng(3), pose_sigma_mm=0.0, pose_sigma_deg=0.0)
    np.testing.assert_allclose(built.pose_R, np.eye(3))
    R = trimesh.transformations.rotation_matrix(0.01, [0, 0, 1])[:3, :3]
    moved = built.moved(R, [1.0, 0.0, 0.0])
    np.testing.assert_allclose(
        moved.cad.vertices, built.cad.vertices @ R.T + [1.0, 0.0, 0.0], atol=1e-9
    )
    np.testing.assert_allclose(moved.pose_t, [1.0, 0.0, 0.0])


def test_parameters_that_do_not_fit_are_rejected():
    p = default_module_params()
    bad = ModuleParams(
        busbars=(BusbarSpec("busbar_1", 5.0, 14.0, y_back_mm=50.0, y_front_mm=6.0),), seams=()
    )
    with pytest.raises(ValueError, match="does not fit"):
        make_module_cad(bad)
    from dataclasses import replace

    from inspection.weld.cad import SeamSpec

    with pytest.raises(ValueError, match="unknown busbar"):
        make_module_cad(replace(p, seams=(SeamSpec("S1", "busbar_9", ((0, 1), (0, 5)), 2.0),)))
