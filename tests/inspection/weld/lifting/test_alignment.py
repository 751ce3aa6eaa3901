"""Per-view CAD alignment: recovering a known as-built pose from rendered images, falling back
to the nominal CAD when the images show nothing, and its use in :func:`lift_defects`."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from inspection.metrics.weld3d import point_to_polyline_distance
from inspection.weld.camera import rotation_from_rvec
from inspection.weld.lifting import LiftingSettings, ViewInput, lift_defects
from inspection.weld.lifting.alignment import (
    AlignmentSettings,
    CadPose,
    align_views,
    aligned_ray_cast_covariance,
    pose_prior,
    posed_hits,
)
from inspection.weld.lifting.edges import cad_edges, edge_candidates, gray_image
from inspection.weld.lifting.pipeline import aligned_views
from inspection.weld.lifting.uncertainty import CalibrationSigma, CameraSigma
from tests.inspection.weld.lifting.scene import (
    BOX,
    draw_mask,
    make_camera,
    module_surface,
    moved_surface,
    render_view,
)

SIGMA = CalibrationSigma()
#: The as-built module of the tests: about 2 fixture sigmas off the nominal CAD.
R_TRUE = rotation_from_rvec(np.deg2rad([0.1, -0.15, 0.1]))
T_TRUE = np.array([0.3, -0.25, 0.35])
#: Probe points on the top face (normal +z) and the front face (normal -y).
PROBES = np.array(
    [[x, y, BOX[2]] for x in (25.0, 40.0) for y in (15.0, 25.0)]
    + [[x, 0.0, z] for x in (25.0, 50.0, 75.0) for z in (20.0, 35.0)]
)
NORMALS = np.array([[0.0, 0.0, 1.0]] * 4 + [[0.0, -1.0, 0.0]] * 6)


@pytest.fixture(scope="module")
def scene():
    nominal = module_surface()
    built = moved_surface(nominal, R_TRUE, T_TRUE)
    cams = {"top": make_camera("top", 15.0), "edge": make_camera("edge", 75.0)}
    images = {n: render_view(built, c, seed=i) for i, (n, c) in enumerate(cams.items())}
    return nominal, built, cams, images


def _normal_error(pose, probes=PROBES, normals=NORMALS):
    """Signed distance of the aligned CAD from the as-built surface along the normal, mm."""
    moved = probes if pose is None else pose.apply(probes)
    return np.sum((moved - (probes @ R_TRUE.T + T_TRUE)) * normals, axis=1)


def test_the_scene_has_two_parts_and_edges_of_both(scene):
    nominal, _, cams, _ = scene
    assert np.bincount(nominal.triangle_body).tolist()[1] > 0
    for cam in cams.values():
        em = cad_edges(nominal, cam)
        assert len(em) > 300
        assert set(np.unique(em.body)) == {0, 1}
        assert np.allclose(np.linalg.norm(em.normals_px, axis=1), 1.0)
        assert cad_edges(nominal, cam) is em  # computed once per (CAD, camera)


def test_edge_candidates_find_a_known_step():
    img = np.zeros((40, 60), np.float32)
    img[:, 31:] = 1.0  # a step between columns 30 and 31: at x = 30.5
    g = gray_image((img * 255).astype(np.uint8), blur_px=1.0)
    off, strength = edge_candidates(
        g,
        np.array([[28.0, 20.0], [33.0, 20.0]]),
        np.array([[1.0, 0.0], [-1.0, 0.0]]),
        half_window_px=6.0,
    )
    assert off[:, 0] == pytest.approx([2.5, 2.5], abs=0.1)
    assert np.all(strength[:, 0] > 0)
    flat = np.full((40, 60), 0.5, np.float32)
    off, _ = edge_candidates(flat, [[28.0, 20.0]], [[1.0, 0.0]], half_window_px=6.0)
    assert np.isnan(off).all()


def test_alignment_recovers_a_known_pose_of_the_module(scene):
    nominal, _, cams, images = scene
    grays = {n: gray_image(im) for n, im in images.items()}
    edges = {n: cad_edges(nominal, c) for n, c in cams.items()}
    res = align_views(grays, cams, edges, nominal, SIGMA, AlignmentSettings().scaled(480 / 2592))
    before = np.abs(_normal_error(None))
    for name, r in res.items():
        assert r.reason == "" and r.pose is not None, r.reason
        assert r.n_inliers > 0.8 * r.n_edges
        err = np.abs(_normal_error(r.pose))
        sig = r.pose.normal_sigma(r.pose.apply(PROBES), NORMALS)
        # Each view pins down the face it sees obliquely (the one a grazing single-view
        # ray needs) to a third of the pose error or better, within 3.5 of its own sigmas.
        grazing = slice(4, None) if name == "top" else slice(0, 4)
        assert err[grazing].max() < 0.35 * before[grazing].min()
        assert np.all(err <= 3.5 * sig + 0.03)


def test_no_evidence_keeps_the_nominal_cad(scene):
    nominal, built, cams, _ = scene
    blank = np.full((cams["top"].image_size[1], cams["top"].image_size[0], 3), 90, np.uint8)
    grays = {n: gray_image(blank) for n in cams}
    edges = {n: cad_edges(nominal, c) for n, c in cams.items()}
    res = align_views(grays, cams, edges, nominal, SIGMA, AlignmentSettings().scaled(480 / 2592))
    assert all(r.pose is None and r.reason for r in res.values())
    # ... and lift_defects gives exactly what it gives without images.
    truth = np.array([[35.0 + s, 17.0 + 0.6 * s, BOX[2]] for s in np.arange(0.0, 12.0, 0.1)])
    truth = truth @ R_TRUE.T + T_TRUE
    masks = {n: draw_mask(c, [(1, truth)], surface=built) for n, c in cams.items()}
    assert all(m.any() for m in masks.values())
    plain = lift_defects({n: ViewInput(c, masks[n]) for n, c in cams.items()}, nominal, SIGMA)
    blind = lift_defects(
        {n: ViewInput(c, masks[n], image=blank) for n, c in cams.items()}, nominal, SIGMA
    )
    assert len(plain) == len(blind) == 1
    assert np.array_equal(plain[0].polyline_mm, blind[0].polyline_mm)
    assert plain[0].bound95_mm == blind[0].bound95_mm


def test_single_view_points_land_on_the_aligned_cad(scene):
    nominal, built, cams, images = scene
    truth = np.array([[35.0 + s, 17.0 + 0.6 * s, BOX[2]] for s in np.arange(0.0, 12.0, 0.1)])
    truth = truth @ R_TRUE.T + T_TRUE  # drawn on the module as built
    seen = {"top": draw_mask(cams["top"], [(1, truth)], surface=built)}
    seen["edge"] = np.zeros_like(seen["top"])  # only the top view sees the scratch
    nominal_views = {n: ViewInput(c, seen[n]) for n, c in cams.items()}
    image_views = {n: ViewInput(c, seen[n], image=images[n]) for n, c in cams.items()}
    off = lift_defects(image_views, nominal, SIGMA, LiftingSettings(align_cad=False))
    plain = lift_defects(nominal_views, nominal, SIGMA)
    aligned = lift_defects(image_views, nominal, SIGMA)
    assert len(plain) == len(aligned) == len(off) == 1
    assert np.array_equal(off[0].polyline_mm, plain[0].polyline_mm)  # the switch works
    assert set(aligned[0].point_source) == {"ray_cast"}
    e_plain = point_to_polyline_distance(plain[0].polyline_mm, truth).mean()
    e_aligned = point_to_polyline_distance(aligned[0].polyline_mm, truth).mean()
    assert e_plain > 0.3  # the fixture error along the ray
    assert e_aligned < 0.4 * e_plain
    # Its uncertainty is the alignment's, smaller than the nominal CAD's full tolerance.
    assert aligned[0].bound95_mm < plain[0].bound95_mm


def test_a_clean_module_is_not_aligned(scene):
    nominal, _, cams, images = scene
    w, h = cams["top"].image_size
    views = {n: ViewInput(c, np.zeros((h, w), np.uint8), image=images[n]) for n, c in cams.items()}
    out, tried = aligned_views(views, nominal, SIGMA, LiftingSettings())
    assert tried == {} and all(out[n].cad_pose is None for n in cams)


def test_image_of_the_wrong_size_is_refused(scene):
    _, _, cams, _ = scene
    w, h = cams["top"].image_size
    with pytest.raises(ValueError, match="image of view 'top'"):
        ViewInput(cams["top"], np.zeros((h, w), np.uint8), image=np.zeros((h // 2, w, 3), np.uint8))


def test_identity_pose_casts_like_the_nominal_cad_and_a_shift_like_the_moved_mesh(scene):
    nominal, _, cams, _ = scene
    cam = cams["top"]
    px = np.array([[100.0, 120.0], [240.0, 180.0], [400.0, 250.0]])
    B = int(nominal.triangle_body.max()) + 1
    cov = np.eye(6 + 3 * B) * 1e-4
    ident = CadPose(np.eye(3), np.zeros(3), np.zeros(3), np.zeros((B, 3)), cov)
    h0 = nominal.cast_from_camera(px, cam)
    h1 = posed_hits(nominal, px, cam, ident)
    assert np.allclose(h0.points_mm, h1.points_mm, atol=1e-9)
    R = rotation_from_rvec(np.deg2rad([0.2, 0.0, -0.1]))
    t = np.array([0.2, -0.4, 0.3])
    pose = CadPose(R, t, np.zeros(3), np.zeros((B, 3)), cov)
    moved = moved_surface(nominal, R, t).cast_from_camera(px, cam)
    got = posed_hits(nominal, px, cam, pose)
    assert np.array_equal(got.hit, moved.hit)
    assert np.allclose(got.points_mm[got.hit], moved.points_mm[moved.hit], atol=1e-6)


def test_aligned_covariance_is_symmetric_and_grows_with_the_surface_sigma(scene):
    nominal, _, cams, _ = scene
    cam = cams["edge"]
    h = nominal.cast_from_camera(np.array([[240.0, 250.0], [200.0, 300.0]]), cam)
    assert h.hit.all()
    C0 = aligned_ray_cast_covariance(h.points_mm, h.normals, cam, SIGMA, 0.0)
    C1 = aligned_ray_cast_covariance(h.points_mm, h.normals, cam, SIGMA, 0.2)
    assert np.allclose(C0, np.swapaxes(C0, 1, 2))
    assert np.all(np.linalg.eigvalsh(C0) > -1e-12)
    assert np.all(np.trace(C1, axis1=1, axis2=2) > np.trace(C0, axis1=1, axis2=2))
    # With a perfect calibration and no surface term only the pixel noise remains: a
    # covariance of rank 2 (the ray's direction is fixed by the surface).
    exact = replace(SIGMA, cameras={"edge": CameraSigma(0.0, 0.0, 0.0, 0.0)})
    Cp = aligned_ray_cast_covariance(h.points_mm, h.normals, cam, exact, 0.0)
    ev = np.linalg.eigvalsh(Cp)
    assert np.all(ev[:, 0] < 1e-9 * ev[:, 2])


def test_the_prior_shares_the_fixture_between_views(scene):
    _, _, cams, _ = scene
    P = pose_prior(cams, np.array([50.0, 5.0, 40.0]), 2, 0, SIGMA, AlignmentSettings())
    assert P.shape == (12 + 6, 12 + 6)
    assert np.allclose(P, P.T) and np.all(np.linalg.eigvalsh(P) > 0)
    cross = P[0:6, 6:12]
    assert np.allclose(cross, cross.T) and np.abs(cross).max() > 0  # common fixture pose
    assert P[12, 12] < 1e-6 < P[15, 15]  # the main part holds still, the busbar does not


def test_alignment_settings_from_the_weld_table():
    s = LiftingSettings.from_weld_settings(
        {
            "lifting_params": {
                "align_cad": False,
                "alignment": {"search_px": 30, "windows_px": [8, 4]},
            }
        }
    )
    assert s.align_cad is False
    assert s.alignment.search_px == 30 and s.alignment.windows_px == (8.0, 4.0)
    with pytest.raises(ValueError, match=r"weld.lifting_params.alignment \['serch_px'\]"):
        LiftingSettings.from_weld_settings({"lifting_params": {"alignment": {"serch_px": 3}}})


def test_one_aligned_view_and_one_nominal_view_still_triangulate(scene):
    nominal, built, cams, images = scene
    truth = np.array([[35.0 + s, 17.0 + 0.6 * s, BOX[2]] for s in np.arange(0.0, 12.0, 0.1)])
    truth = truth @ R_TRUE.T + T_TRUE
    masks = {n: draw_mask(c, [(1, truth)], surface=built) for n, c in cams.items()}
    both = {n: ViewInput(c, masks[n], image=images[n]) for n, c in cams.items()}
    mixed = {
        "top": ViewInput(cams["top"], masks["top"], image=images["top"]),
        "edge": ViewInput(cams["edge"], masks["edge"]),
    }
    out, tried = aligned_views(mixed, nominal, SIGMA, LiftingSettings())
    assert set(tried) == {"top"} and out["top"].cad_pose is not None
    assert out["edge"].cad_pose is None
    d_mixed = lift_defects(mixed, nominal, SIGMA)
    d_both = lift_defects(both, nominal, SIGMA)
    assert len(d_mixed) == len(d_both) == 1
    assert "triangulated" in d_mixed[0].point_source  # the pair is not both aligned
    assert "triangulated" not in d_both[0].point_source  # two aligned ray casts instead
    assert set(d_both[0].views) == {"top", "edge"}
    for d in (d_mixed[0], d_both[0]):
        assert point_to_polyline_distance(d.polyline_mm, truth).mean() < 0.25
