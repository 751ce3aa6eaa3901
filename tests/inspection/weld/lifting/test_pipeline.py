"""The lifting stage end to end on the synthetic box scene: fusion, baseline, robustness."""

from __future__ import annotations

import numpy as np
import pytest

from inspection.metrics.weld3d import point_to_polyline_distance, polyline_length_mm
from inspection.weld.camera import Camera, look_at
from inspection.weld.lifting import LiftingSettings, ViewInput, lift_defects
from inspection.weld.lifting.fusion import (
    PointSet,
    cluster_point_sets,
    fuse_curve,
    order_along_curve,
)
from inspection.weld.lifting.uncertainty import CalibrationSigma
from tests.inspection.weld.lifting.scene import BOX, draw_mask, edge_curve

SIGMA = CalibrationSigma(surface_sigma_mm=0.2)


def _views(cameras, curves, surface, width=3):
    return {
        n: ViewInput(c, draw_mask(c, curves, width_px=width, surface=surface))
        for n, c in cameras.items()
    }


def test_a_scratch_over_the_edge_becomes_one_record_with_both_faces_in_order(surface, cameras):
    truth = edge_curve()
    defects = lift_defects(_views(cameras, [(1, truth)], surface), surface, SIGMA)
    assert len(defects) == 1
    d = defects[0]
    assert d.class_name == "scratch" and d.confidence == 1.0
    assert d.cad_faces in (("top", "front"), ("front", "top"))
    first_face = (
        "top"
        if np.linalg.norm(d.polyline_mm[0] - truth[0])
        < np.linalg.norm(d.polyline_mm[0] - truth[-1])
        else "front"
    )
    assert d.cad_faces[0] == first_face
    assert set(d.views) == {"top", "edge"}
    err = point_to_polyline_distance(d.polyline_mm, truth)
    assert err.mean() < 0.1 and err.max() < 0.35
    assert d.length_mm == pytest.approx(polyline_length_mm(truth), rel=0.04)
    # Records-v1 shapes: one sigma and one source per vertex, vertices <= 0.5 mm apart.
    assert len(d.sigma_mm) == len(d.point_source) == len(d.polyline_mm)
    assert np.linalg.norm(np.diff(d.polyline_mm, axis=0), axis=1).max() <= 0.5 + 1e-9
    assert set(d.point_source) <= {"triangulated", "ray_cast"}
    assert 0.0 < d.bound95_mm < 2.0


def test_the_baseline_splits_at_the_edge_and_drops_single_view_points(surface, cameras):
    truth = edge_curve()
    views = _views(cameras, [(1, truth)], surface)
    base = lift_defects(views, surface, SIGMA, LiftingSettings(method="baseline"))
    hyb = lift_defects(views, surface, SIGMA)
    assert all(len(d.cad_faces) == 1 for d in base)  # no cross-face fusion
    assert all(set(d.point_source) == {"triangulated"} for d in base)
    assert len(hyb) == 1 and len(hyb[0].cad_faces) == 2
    assert sum(d.length_mm for d in base) < hyb[0].length_mm
    # A defect only one view sees: the hybrid ray-casts it, the baseline has nothing.
    only_top = {
        "top": views["top"],
        "edge": ViewInput(cameras["edge"], np.zeros_like(views["edge"].mask)),
    }
    assert lift_defects(only_top, surface, SIGMA, LiftingSettings(method="baseline")) == []
    single = lift_defects(only_top, surface, SIGMA)
    assert (
        len(single) == 1
        and set(single[0].point_source) == {"ray_cast"}
        and single[0].views == ("top",)
    )


def test_two_classes_and_two_defects_stay_apart(surface, cameras):
    scratch = np.array([[35.0 + 0.1 * k, 20.0 - 0.05 * k, BOX[2]] for k in range(120)])
    gap = np.array([[60.0, 15.0 - 0.1 * k, BOX[2]] for k in range(60)])
    out = lift_defects(_views(cameras, [(1, scratch), (2, gap)], surface, width=4), surface, SIGMA)
    assert sorted(d.class_name for d in out) == ["missing_weld", "scratch"]
    for d, truth in zip(sorted(out, key=lambda d: d.class_name), [gap, scratch], strict=True):
        assert point_to_polyline_distance(d.polyline_mm, truth).mean() < 0.15


def test_same_input_same_records(surface, cameras):
    views = _views(cameras, [(1, edge_curve())], surface)
    a = lift_defects(views, surface, SIGMA)
    b = lift_defects(views, surface, SIGMA)
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        assert np.array_equal(x.polyline_mm, y.polyline_mm)
        assert np.array_equal(x.sigma_mm, y.sigma_mm) and x.bound95_mm == y.bound95_mm


def test_no_crash_on_empty_masks_blind_views_and_degenerate_chains(surface, cameras):
    empty = {n: ViewInput(c, np.zeros((c.height, c.width), np.uint8)) for n, c in cameras.items()}
    assert lift_defects(empty, surface, SIGMA) == []
    assert lift_defects(empty, surface, SIGMA, LiftingSettings(method="baseline")) == []
    # A camera looking away from the module: its rays miss everything.
    away_R, away_t = look_at([50.0, -300.0, 40.0], [50.0, -600.0, 40.0], right_hint=(1, 0, 0))
    cam = cameras["top"]
    blind = Camera("top", cam.K, cam.dist, away_R, away_t, cam.image_size)
    views = _views(cameras, [(1, edge_curve())], surface)
    views["top"] = ViewInput(blind, views["top"].mask)
    out = lift_defects(views, surface, SIGMA)
    assert len(out) == 1 and out[0].views == ("edge",)
    # Chains of one or two pixels.
    tiny = np.zeros((cam.height, cam.width), np.uint8)
    tiny[100, 100] = 1
    tiny[150, 150:152] = 2
    tiny[200:203, 200] = 1
    assert lift_defects({"top": ViewInput(cam, tiny)}, surface, SIGMA) == []


def test_a_defect_hidden_from_one_view_is_lifted_from_the_other(surface, cameras):
    # On the box top, erased from the edge view's mask (as if occluded there).
    truth = np.array([[40.0 + 0.1 * k, 15.0, BOX[2]] for k in range(100)])
    views = _views(cameras, [(1, truth)], surface)
    views["edge"] = ViewInput(cameras["edge"], np.zeros_like(views["edge"].mask))
    (d,) = lift_defects(views, surface, SIGMA)
    assert d.views == ("top",) and set(d.point_source) == {"ray_cast"}
    assert point_to_polyline_distance(d.polyline_mm, truth).mean() < 0.2


def test_mask_of_the_wrong_size_is_refused(cameras):
    with pytest.raises(ValueError, match="image_size is 480x360"):
        ViewInput(cameras["top"], np.zeros((10, 10), np.uint8))


def test_settings_from_the_weld_table():
    s = LiftingSettings.from_weld_settings(
        {"lifting": "baseline", "lifting_params": {"join_gap_mm": 2.0, "skeleton": {"spur_px": 5}}}
    )
    assert s.method == "baseline" and s.join_gap_mm == 2.0 and s.skeleton.spur_px == 5
    assert LiftingSettings.from_weld_settings({}).method == "hybrid"
    with pytest.raises(ValueError, match="unknown lifting method 'magic'"):
        LiftingSettings.from_weld_settings({"lifting": "magic"})
    with pytest.raises(ValueError, match=r"unknown weld.lifting_params \['bogus'\]"):
        LiftingSettings.from_weld_settings({"lifting_params": {"bogus": 1}})
    with pytest.raises(ValueError, match="skeleton"):
        LiftingSettings.from_weld_settings({"lifting_params": {"skeleton": {"nope": 1}}})
    assert (
        LiftingSettings.from_weld_settings({"lifting_params": {"rim_reach_mm": 0}}).rim_reach_mm
        == 0
    )
    with pytest.raises(ValueError, match="rim_reach_mm must be >= 0"):
        LiftingSettings.from_weld_settings({"lifting_params": {"rim_reach_mm": -0.1}})
    with pytest.raises(ValueError, match="rim_jump_mm must be > 0"):
        LiftingSettings(rim_jump_mm=0.0)


def test_order_along_curve_and_fusion_of_two_noisy_copies():
    rng = np.random.default_rng(4)
    s = np.linspace(0, 20, 200)
    curve = np.column_stack([s, 3 * np.sin(s / 6), np.zeros_like(s)])
    (spine,) = order_along_curve(curve[rng.permutation(len(curve))], voxel_mm=1.0)
    assert polyline_length_mm(spine) == pytest.approx(20.6, rel=0.08)
    # Two views' copies 0.6 mm apart, the second far less certain: the weighted fusion follows the first.
    good = PointSet(
        "a",
        "scratch",
        curve,
        np.broadcast_to(np.eye(3) * 0.01, (200, 3, 3)).copy(),
        ("triangulated",) * 200,
    )
    bad_pts = curve + [0.0, 0.0, 0.6]
    bad = PointSet(
        "b",
        "scratch",
        bad_pts,
        np.broadcast_to(np.eye(3) * 1.0, (200, 3, 3)).copy(),
        ("ray_cast",) * 200,
    )
    (fused,) = fuse_curve([good, bad])
    assert point_to_polyline_distance(fused.polyline_mm, curve).mean() < 0.05
    assert fused.length_mm == pytest.approx(polyline_length_mm(curve), rel=0.02)
    assert fused.views == ("a", "b") and set(fused.sources) == {"triangulated"}
    (plain,) = fuse_curve([good, bad], weighted=False)
    assert point_to_polyline_distance(plain.polyline_mm, curve).mean() == pytest.approx(
        0.3, abs=0.05
    )
    # Far apart pieces are not joined.
    far = PointSet("a", "scratch", curve + [100.0, 0, 0], good.covariances, good.sources)
    assert len(cluster_point_sets([good, far])) == 2
    assert len(cluster_point_sets([good, far], [(0, 1)])) == 1
