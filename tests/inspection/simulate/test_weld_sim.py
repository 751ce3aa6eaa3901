"""The dual-view weld simulator: station geometry, truth consistency, rendering, dots."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from inspection.io.models import Calibration, WeldLabels
from inspection.simulate.weld import (
    FULL_SIZE,
    make_station,
    render_capture_views,
    simulate_capture,
)
from inspection.simulate.weld_defects import random_scratch, seam_tracks
from inspection.simulate.weld_dots import DotTargetSpec, dot_calibration_set, target_points
from inspection.simulate.weld_render import Optics
from inspection.weld.camera import project_points

SIZE = (324, 243)  # the sensor binned 8x


@pytest.fixture(scope="module")
def station():
    return make_station(np.random.default_rng(11), size=SIZE)


@pytest.fixture(scope="module")
def capture(station):
    return simulate_capture(
        np.random.default_rng(5),
        station,
        capture_id="MOD-000001-080000",
        kind="both",
        n_scratches=3,
        n_missing=2,
    )


def test_station_geometry_follows_the_paper(station):
    top, edge = station.cameras["top"], station.cameras["edge"]
    angle = np.degrees(np.arccos(top.optical_axis @ edge.optical_axis))
    assert angle == pytest.approx(60.0, abs=1.5)
    assert np.linalg.norm(top.center - edge.center) == pytest.approx(300.0, abs=10.0)
    scale = SIZE[0] / FULL_SIZE[0]
    assert top.K[0, 0] == pytest.approx(
        16.0 / 0.0022 * scale, rel=0.02
    )  # 16 mm lens, 2.2 um pixels
    assert top.image_size == SIZE and np.any(top.dist != 0)
    # the top camera looks down, the edge camera at the front face
    assert top.optical_axis[2] < -0.9 and edge.optical_axis[1] > 0.9


def test_estimated_calibration_is_the_truth_within_its_uncertainty(station):
    sig = station.uncertainty["camera_sigma"]
    for name, true in station.cameras.items():
        est = station.calibration[name]
        s = sig[name]
        assert 0 < abs(est.K[0, 0] - true.K[0, 0]) < 5 * s["f"]
        assert abs(est.K[0, 2] - true.K[0, 2]) < 5 * s["c"]
        assert np.abs(est.rvec - true.rvec).max() < 5 * s["rvec"]
        assert 0 < np.abs(est.t - true.t).max() < 5 * s["t_mm"]
        np.testing.assert_array_equal(est.dist, true.dist)
    cal = Calibration.model_validate(station.calibration_dict("2026-11-30T06:00:00Z"))
    assert cal.uncertainty.camera_sigma["top"].f == pytest.approx(3.0 * SIZE[0] / FULL_SIZE[0])
    truth = station.calibration_dict(truth=True)
    assert truth["truth"] is True
    np.testing.assert_array_equal(truth["cameras"]["top"]["K"], station.cameras["top"].K)


def test_capture_is_deterministic():
    tiny = make_station(np.random.default_rng(11), size=(108, 81))
    a = simulate_capture(
        np.random.default_rng(9), tiny, capture_id="a", kind="scratch", n_scratches=1
    )
    b = simulate_capture(
        np.random.default_rng(9), tiny, capture_id="a", kind="scratch", n_scratches=1
    )
    c = simulate_capture(
        np.random.default_rng(10), tiny, capture_id="a", kind="scratch", n_scratches=1
    )
    for name in tiny.cameras:
        np.testing.assert_array_equal(a.views[name].image, b.views[name].image)
        np.testing.assert_array_equal(a.views[name].mask, b.views[name].mask)
        assert np.abs(a.views[name].image.astype(int) - c.views[name].image).mean() > 0.5
    np.testing.assert_array_equal(a.defects[0].polyline_mm, b.defects[0].polyline_mm)


def test_views_have_the_archive_shapes(capture):
    for v in capture.views.values():
        w, h = SIZE
        assert v.image.shape == (h, w, 3) and v.image.dtype == np.uint8
        assert v.mask.shape == (h, w) and v.mask.dtype == np.uint8
        assert set(np.unique(v.mask)) <= {0, 1, 2}
        assert v.depth_mm.shape == (h, w) and v.depth_mm.dtype == np.float32
        assert v.hit_mm.shape == (h, w, 3) and v.face_id.dtype == np.int32
        miss = v.face_id < 0
        assert np.isnan(v.depth_mm[miss]).all() and np.isfinite(v.depth_mm[~miss]).all()
        assert (v.mask[miss] == 0).all()


def test_depth_and_hits_agree_with_the_true_camera(station, capture):
    surf = capture.as_built.cad.surface
    for name, cam in station.cameras.items():
        v = capture.views[name]
        ys, xs = np.nonzero(v.face_id >= 0)
        pick = np.random.default_rng(0).choice(len(xs), 400, replace=False)
        x, y = xs[pick], ys[pick]
        hit = v.hit_mm[y, x].astype(np.float64)
        depth = (hit - cam.center) @ cam.R[2]
        np.testing.assert_allclose(v.depth_mm[y, x], depth, rtol=1e-6, atol=1e-3)
        np.testing.assert_allclose(project_points(hit, cam), np.column_stack([x, y]), atol=2e-3)
        _, dist, tri = surf.closest(hit)
        assert dist.max() < 1e-3  # on the as-built surface (float32 storage)
        assert np.mean(capture.as_built.cad.triangle_face[tri] == v.face_id[y, x]) > 0.97


def test_masks_agree_with_projecting_the_truth_through_the_true_camera(station, capture):
    cls_value = {"scratch": 1, "missing_weld": 2}
    checked = 0
    for d in capture.defects:
        for name in capture.visible_in[d.defect_id]:
            cam, v = station.cameras[name], capture.views[name]
            px = project_points(d.dense_mm, cam)
            w, h = cam.image_size
            xi, yi = np.round(px[:, 0]).astype(int), np.round(px[:, 1]).astype(int)
            inside = (xi >= 0) & (xi < w) & (yi >= 0) & (yi < h)
            xi, yi, pts = xi[inside], yi[inside], d.dense_mm[inside]
            # samples not hidden behind something nearer to the camera
            depth = (pts - cam.center) @ cam.R[2]
            seen = np.abs(v.depth_mm[yi, xi] - depth) < 1.0
            if seen.sum() < 5:
                continue
            near = cv2.dilate(
                (v.mask == cls_value[d.defect_class]).astype(np.uint8), np.ones((3, 3), np.uint8)
            )
            share = near[yi[seen], xi[seen]].mean()
            assert share > 0.9, (d.defect_id, d.defect_class, name, share)
            checked += 1
    assert checked >= 3


def test_visible_in_matches_the_masks_and_labels_validate(capture):
    n = len(capture.defects)
    assert n == 5
    for name, v in capture.views.items():
        counts = v.defect_pixels(n)
        for k, d in enumerate(capture.defects):
            assert (counts[k] > 0) == (name in capture.visible_in[d.defect_id])
    labels = WeldLabels.model_validate(
        capture.labels_dict({"top": "top_mask.png", "edge": "edge_mask.png"})
    )
    assert {d.class_ for d in labels.defects} == {"scratch", "missing_weld"}
    surf = capture.as_built.cad.surface
    for d in capture.defects:
        assert d.cad_faces and all(f in capture.as_built.cad.face_names for f in d.cad_faces)
        _, dist, _ = surf.closest(d.polyline_mm)
        assert dist.max() < 0.01  # on the as-built surface
        steps = np.linalg.norm(np.diff(d.polyline_mm, axis=0), axis=1)
        assert steps.max() <= 0.26


def test_missing_welds_are_stretches_of_their_seam_and_some_cross_the_bend(station):
    from inspection.simulate.weld_defects import missing_weld
    from inspection.weld.cad import as_built

    built = as_built(station.cad, np.random.default_rng(1))
    tracks = {t.seam_id: t for t in seam_tracks(built.cad)}
    rng = np.random.default_rng(3)
    taken: dict = {}
    crossing = 0
    for k in range(12):
        d, (s0, s1) = missing_weld(
            built.cad, rng, defect_id=f"d{k}", tracks=list(tracks.values()), taken=taken
        )
        track = tracks[d.seam_id]
        gap = np.min(np.linalg.norm(d.dense_mm[:, None] - track.points_mm[None], axis=2), axis=1)
        assert gap.max() < 0.05 and d.width_mm == built.cad.seam(d.seam_id).width_mm
        assert d.length_mm == pytest.approx(s1 - s0, rel=0.02)
        crossing += len(d.cad_faces) > 1
    assert crossing >= 1
    for spans in taken.values():  # missing stretches of one seam do not overlap
        spans = sorted(spans)
        assert all(b0 > a1 for (_, a1), (b0, _) in zip(spans, spans[1:], strict=False))


def test_scratch_changes_the_image_only_around_its_footprint(station):
    from inspection.weld.cad import as_built

    built = as_built(station.cad, np.random.default_rng(2))
    tracks = seam_tracks(built.cad)
    scratch = random_scratch(
        built.cad, np.random.default_rng(4), defect_id="d1", tracks=tracks, region="edge"
    )
    assert len(scratch.cad_faces) >= 2  # from the top over the edge
    optics = Optics(glare=0.0)  # bloom would spread any change over the whole frame
    plain = render_capture_views(
        station, built, [], tracks, {}, None, texture_seed=1, optics=optics
    )
    marked = render_capture_views(
        station, built, [scratch], tracks, {}, None, texture_seed=1, optics=optics
    )
    changed = False
    for name in station.cameras:
        diff = np.abs(plain[name].image.astype(int) - marked[name].image).max(axis=2)
        near = cv2.dilate((marked[name].mask > 0).astype(np.uint8), np.ones((9, 9), np.uint8))
        assert (diff[near == 0] == 0).all()
        changed |= bool(diff.max() > 0)
        assert (plain[name].mask == 0).all()
    assert changed


def test_render_view_rejects_a_wrong_face_table(station, capture):
    from inspection.simulate.weld_render import Scene, render_view

    cad = capture.as_built.cad
    scene = Scene(face_materials=(), beads=(), scratches=(), screws=(), lighting=station.lighting)
    with pytest.raises(ValueError, match="triangle_face"):
        render_view(cad.mesh, cad.triangle_face[:-1], station.cameras["top"], scene)
    with pytest.raises(ValueError, match="one material per face"):
        render_view(cad.mesh, cad.triangle_face, station.cameras["top"], scene)


def test_dot_images_are_found_by_opencv_where_the_camera_puts_the_dots(station):
    spec = DotTargetSpec()
    images, fixture, truth = dot_calibration_set(
        np.random.default_rng(1), station.cameras, station.aim_mm, n_intrinsic=2
    )
    assert sorted(fixture) == ["edge_2", "edge_3", "top_2", "top_3"]
    assert len(images) == 8
    grid = target_points(spec)
    for key, img in images.items():
        gray = cv2.cvtColor(img, cv2.COLOR_RGB2GRAY)
        ok, centers = cv2.findCirclesGrid(
            gray, (spec.cols, spec.rows), flags=cv2.CALIB_CB_SYMMETRIC_GRID
        )
        assert ok, key
        cam = station.cameras[key.split("_")[0]]
        R, t = np.asarray(truth[key]["R"]), np.asarray(truth[key]["t"])
        expected = project_points(grid @ R.T + t, cam)
        found = centers.reshape(-1, 2)
        err = np.linalg.norm(found[:, None] - expected[None], axis=2).min(axis=1)
        assert np.median(err) < 0.3 and err.max() < 1.0, key
    for key, pose in fixture.items():
        np.testing.assert_allclose(pose["R"], truth[key]["R"])


def _hidden_side_scratch(cad):
    """A scratch on busbar_4's top that runs over its +x edge and down the side face
    there, which faces away from both cameras (they sit near x = 100 mm). The hidden
    stretch ends 0.9 mm above the housing, so no pixel of the housing lies within the
    scratch's footprint; the old line rule (hits within 1 mm) labelled some."""
    side = np.flatnonzero(np.asarray(cad.face_names) == "busbar_4_side")[0]
    tri = np.flatnonzero(np.asarray(cad.triangle_face) == side)
    v = cad.mesh.vertices[cad.mesh.faces[tri]].reshape(-1, 3)
    x1, z0, z1 = v[:, 0].max(), v[:, 2].min(), v[:, 2].max()
    top = np.column_stack(
        [np.linspace(x1 - 6.0, x1 - 0.2, 117), np.full(117, 30.0), np.full(117, z1)]
    )
    down = np.linspace(0.0, 1.0, 201)
    hidden = np.column_stack(
        [np.full(201, x1), 30.0 - 10.0 * down, z1 - 0.1 - (z1 - z0 - 0.9) * down]
    )
    return top, hidden


def test_visible_points_sees_the_busbar_top_not_the_side_turned_away(station):
    from trimesh.ray.ray_pyembree import RayMeshIntersector

    from inspection.simulate.weld_render import visible_points

    cad = station.cad
    top, hidden = _hidden_side_scratch(cad)
    ray = RayMeshIntersector(cad.mesh)
    for name in ("top", "edge"):
        cam = station.cameras[name]
        assert visible_points(cad.mesh, ray, cam, top).all()
        # below the rounded top edge the side face is out of sight
        below = hidden[:, 2] < hidden[0, 2] - 0.6
        assert not visible_points(cad.mesh, ray, cam, hidden[below]).any()
    # a point under the busbar is hidden, empty input gives an empty answer
    under = [[top[0, 0], 30.0, top[0, 2] - 1.0]]
    assert not visible_points(cad.mesh, ray, station.cameras["top"], under).any()
    assert visible_points(cad.mesh, ray, station.cameras["top"], np.zeros((0, 3))).shape == (0,)


def test_scratch_on_a_hidden_face_is_not_drawn_beyond_the_edge(station):
    """Masks are occlusion-aware: a pixel next to the busbar's edge sees the surface
    there, so the part of a scratch on the face behind that edge labels no pixel (the
    grazing-incidence line rule used to label pixels up to 1 mm from the line)."""
    from inspection.simulate.weld import _face_materials
    from inspection.simulate.weld_render import (
        Overlay,
        Scene,
        camera_rays,
        default_materials,
        render_view,
    )

    cad = station.cad
    top, hidden = _hidden_side_scratch(cad)
    line = np.vstack([top, hidden])
    scene = Scene(
        face_materials=_face_materials(cad, default_materials()),
        beads=(),
        scratches=(Overlay("scratch", line, 0.3, 0, contrast=0.3),),
        screws=(),
        lighting=station.lighting,
    )
    for name in ("top", "edge"):
        cam = station.cameras[name]
        view = render_view(cad.mesh, cad.triangle_face, cam, scene)
        ys, xs = np.nonzero(view.mask == 1)
        assert len(ys) > 0  # the visible stretch on the busbar top is drawn
        c, dirs = camera_rays(cam)
        d = dirs[ys * cam.image_size[0] + xs]
        hit = c + (view.depth_mm[ys, xs] / (d @ cam.R[2]))[:, None] * d
        to_line = np.min(np.linalg.norm(hit[:, None, :] - line[None, :, :], axis=2), axis=1)
        rho = view.depth_mm[ys, xs] / cam.K[0, 0]  # pixel footprint, mm
        # every labelled pixel sees the scratch's footprint (half width + the pixel's)
        assert (to_line <= 0.15 + 2.0 * rho).all(), name


def test_in_view_length_leaves_out_the_stretch_outside_the_frame(station):
    """A stretch no camera's frame holds is not in view: with the top camera's frame cut
    off (its width reduced, K kept) where the line's projection passes its middle, only
    the part projected inside counts."""
    import dataclasses

    from inspection.simulate.weld import in_view_length
    from inspection.simulate.weld_defects import TruthDefect, polyline_length
    from inspection.weld.camera import project_points

    cad = station.cad
    top, _ = _hidden_side_scratch(cad)
    cam = station.cameras["top"]
    d = TruthDefect("d1", "scratch", top, top, 0.3, ("busbar_4",))
    assert in_view_length(cad.mesh, [cam], [d])["d1"] == pytest.approx(polyline_length(top))
    u = project_points(top, cam)[:, 0]
    cut = int(np.floor(np.median(u)))
    narrow = dataclasses.replace(cam, image_size=(cut, cam.image_size[1]))
    inside = top[u < cut]
    got = in_view_length(cad.mesh, [narrow], [d])["d1"]
    assert 0.0 < got < 0.8 * polyline_length(top)
    assert got == pytest.approx(polyline_length(inside), abs=0.3)


def test_in_view_length_leaves_out_the_stretch_behind_the_edge(station, capture):
    from inspection.simulate.weld import in_view_length
    from inspection.simulate.weld_defects import TruthDefect, polyline_length

    cad = station.cad
    top, hidden = _hidden_side_scratch(cad)
    line = np.vstack([top, hidden])
    d = TruthDefect("d1", "scratch", line, line, 0.3, ("busbar_4", "busbar_4_side"))
    got = in_view_length(cad.mesh, list(station.cameras.values()), [d])["d1"]
    # the stretch on the busbar top, and at most the sliver just below its rounded edge
    sliver = hidden[hidden[:, 2] >= hidden[0, 2] - 0.6]
    assert polyline_length(top) <= got <= polyline_length(top) + polyline_length(sliver) + 0.3
    assert got < 0.75 * polyline_length(line)
    # the simulated labels carry it, equal to the length where the whole defect is in view
    labels = capture.labels_dict({"top": "top_mask.png", "edge": "edge_mask.png"})
    for entry in labels["defects"]:
        assert 0.0 <= entry["in_view_length_mm"] <= entry["length_mm"] + 1e-6
