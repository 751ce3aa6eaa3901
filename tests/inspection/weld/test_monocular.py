"""Monocular depth: per-image alignment to the CAD, 3-D points, the single-view lifter."""

from __future__ import annotations

import numpy as np
import pytest

from inspection.weld.camera import Camera, look_at, pixel_rays, points_to_camera, project_points
from inspection.weld.lifting.raycast import RayHits
from inspection.weld.lifting.uncertainty import CalibrationSigma
from inspection.weld.monocular import (
    MonocularAlignment,
    MonocularLifter,
    MonocularView,
    align_monocular_depth,
    align_monocular_depth_local,
    monocular_points,
    reliable_cad_weight,
)

SIZE = (64, 64)


def _camera(dist=(0.0, 0.0, 0.0, 0.0, 0.0)) -> Camera:
    R, t = look_at(np.array([0.0, -100.0, 250.0]), np.array([0.0, 0.0, 0.0]))
    K = np.array([[300.0, 0.0, 31.5], [0.0, 300.0, 31.5], [0.0, 0.0, 1.0]])
    return Camera("top", K, np.asarray(dist, dtype=float), R, t, SIZE)


def _plane_depth(camera: Camera) -> tuple[np.ndarray, np.ndarray]:
    """Camera-frame depth of the plane z = 0 at every pixel, and the hit points."""
    w, h = camera.image_size
    uu, vv = np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float))
    o, d = pixel_rays(np.column_stack([uu.ravel(), vv.ravel()]), camera)
    lam = -o[:, 2] / d[:, 2]
    X = o + lam[:, None] * d
    return points_to_camera(X, camera)[:, 2].reshape(h, w), X.reshape(h, w, 3)


def test_alignment_recovers_a_known_scale_and_shift():
    rng = np.random.default_rng(0)
    ref = 250.0 + rng.uniform(-10, 10, (40, 50))
    pred = (ref - 180.0) / 3.5 + rng.normal(0, 0.002, ref.shape)  # relative: ref = 3.5 pred + 180
    pred[:5, :5] += 40.0  # a screw the CAD does not know
    weight = np.ones_like(ref)
    fit = align_monocular_depth(pred, ref, weight, huber_mm=0.2)
    assert fit.valid
    assert fit.scale == pytest.approx(3.5, rel=1e-3) and fit.shift == pytest.approx(180.0, abs=0.2)
    assert fit.sigma_mm < 0.02  # the robust residual ignores the outliers
    np.testing.assert_allclose(fit.depth_mm[10:, 10:], ref[10:, 10:], atol=0.05)


def test_alignment_is_invalid_without_enough_anchor_pixels():
    ref = np.full((10, 10), 250.0)
    fit = align_monocular_depth(np.zeros((10, 10)), ref, np.ones((10, 10)))  # constant prediction
    assert not fit.valid and np.isnan(fit.depth_mm).all()
    few = np.zeros((10, 10))
    few[0, :3] = 1.0
    assert not align_monocular_depth(
        np.random.default_rng(0).random((10, 10)), ref, few, min_pixels=5
    ).valid


def test_reliable_weight_excludes_misses_oblique_hits_and_defects():
    depth = np.array([[250.0, np.nan, 250.0, 250.0]])
    cos = np.array([[1.0, 1.0, np.cos(np.deg2rad(70)), 0.9]])
    background = np.array([[0.99, 0.99, 0.99, 0.2]])
    w = reliable_cad_weight(depth, cos, background, max_incidence_deg=60.0)
    np.testing.assert_allclose(w, [[1.0, 0.0, 0.0, 0.0]])
    with pytest.raises(ValueError, match="cos_incidence has shape"):
        reliable_cad_weight(depth, cos[:, :2])


def test_monocular_points_lie_on_the_rays_at_their_depth():
    cam = _camera()
    depth, X = _plane_depth(cam)
    px = np.array([[10.0, 12.0], [31.5, 31.5], [50.25, 40.75], [-3.0, 5.0]])
    pts, lam, valid = monocular_points(px, depth, cam)
    assert valid.tolist() == [True, True, True, False]
    np.testing.assert_allclose(project_points(pts[:3], cam), px[:3], atol=1e-6)
    np.testing.assert_allclose(pts[:3, 2], 0.0, atol=0.05)  # on the plane (bilinear depth)


def _hits(X: np.ndarray, normal=(0.0, 0.0, 1.0), cos=0.9, hit=True) -> RayHits:
    n = len(X)
    tri = np.zeros(n, dtype=np.int64) if hit else np.full(n, -1)
    nan = np.full((n, 3), np.nan)
    return RayHits(
        X if hit else nan,
        tri,
        np.full(n, 250.0) if hit else np.full(n, np.nan),
        np.tile(normal, (n, 1)) if hit else nan,
        np.full(n, cos) if hit else np.full(n, np.nan),
    )


def _view(cam: Camera, depth: np.ndarray, sigma: float = 0.1) -> MonocularView:
    alignment = MonocularAlignment(depth.astype(np.float32), 1.0, 0.0, True, sigma, depth.size)
    return MonocularView.from_alignment(cam, cam, (0.0, 0.0), alignment, None)


def test_lifter_without_cad_hits_uses_the_monocular_point():
    cam = _camera(dist=(-0.05, 0.0, 0.0, 0.0, 0.0))
    ideal = cam.with_intrinsics(cam.K, np.zeros(5))
    depth, X = _plane_depth(ideal)
    truth = X[[20, 30, 44], [15, 31, 50]]
    raw = project_points(truth, cam)  # the lifting stage gives raw (distorted) pixels
    lifter = MonocularLifter({"top": _view(cam, depth)})
    pts, cov, ok = lifter.lift("top", cam, raw, _hits(truth, hit=False), CalibrationSigma())
    assert ok.all()
    np.testing.assert_allclose(pts, truth, atol=0.05)
    assert np.all(np.linalg.eigvalsh(cov) > 0)
    assert lifter.source == "monocular"


def test_lifter_fuses_the_cad_hit_and_weights_confident_samples():
    cam = _camera()
    depth, X = _plane_depth(cam)
    truth = X[[20, 40], [20, 40]]
    px = project_points(truth, cam)
    shifted = truth + np.array([0.0, 0.0, 0.5])  # the CAD is 0.5 mm off the part here
    d = pixel_rays(px, cam)[1]
    cad = truth + d * (0.5 / d[:, 2:3])  # nominal hit along the same rays, on z = 0.5
    sigma = CalibrationSigma(surface_sigma_mm=0.45)
    precise = MonocularLifter({"top": _view(cam, depth, sigma=0.01)}, min_sigma_mm=0.01)
    pts, _, ok = precise.lift("top", cam, px, _hits(cad), sigma)
    assert ok.all()
    assert np.linalg.norm(pts - truth, axis=1).max() < 0.05  # a sharp monocular depth wins
    vague = MonocularLifter({"top": _view(cam, depth, sigma=50.0)})
    pts2, _, _ = vague.lift("top", cam, px, _hits(cad), sigma)
    assert np.linalg.norm(pts2 - cad, axis=1).max() < 0.01  # a vague one leaves the CAD hit
    assert shifted.shape == truth.shape


def test_sources_fall_back_to_ray_cast_where_monocular_cannot_serve():
    cam = _camera()
    depth, X = _plane_depth(cam)
    depth[:, 32:] = np.nan  # no monocular depth on the right half
    truth = X[[20, 20], [10, 50]]
    px = project_points(truth, cam)
    lifter = MonocularLifter({"top": _view(cam, depth)})
    pts, _, ok, sources = lifter.lift_with_sources("top", cam, px, _hits(truth), CalibrationSigma())
    assert sources.tolist() == ["monocular", "ray_cast"] and ok.all()
    _, _, mono_ok = lifter.lift("top", cam, px, _hits(truth), CalibrationSigma())
    assert mono_ok.tolist() == [True, False]
    _, _, none_ok = MonocularLifter({}).lift("top", cam, px, _hits(truth), CalibrationSigma())
    assert not none_ok.any()


def test_local_alignment_follows_a_varying_affine_map():
    """A prediction right only locally (scale and shift drift across the image)."""
    rows, cols = np.mgrid[0:60, 0:90].astype(float)
    ref = 250.0 + 0.05 * cols + 2.0 * np.sin(rows / 6.0) * np.cos(cols / 7.0)
    scale = 2.0 + cols / 180.0  # drifts from 2 to 2.5
    shift = 200.0 + rows / 30.0 + (cols / 30.0) ** 2 / 10.0
    pred = (ref - shift) / scale
    weight = np.ones_like(ref)
    weight[25:35, 40:50] = 0.0  # a defect: no anchors there
    local = align_monocular_depth_local(pred, ref, weight, radius_px=6)
    image = align_monocular_depth(pred, ref, weight)
    inner = np.zeros_like(ref, dtype=bool)
    inner[8:-8, 8:-8] = True
    err_local = np.abs(local.depth_mm - ref)[inner & local.valid]
    err_image = np.abs(image.depth_mm - ref)[inner]
    assert np.median(err_local) < 0.2 * np.median(err_image)
    assert (
        np.abs(local.depth_mm - ref)[30, 45] < np.abs(image.depth_mm - ref)[30, 45]
    )  # no anchor there
    assert local.valid[inner].all()
    none = align_monocular_depth_local(pred, ref, np.zeros_like(ref), radius_px=6)
    assert not none.valid.any() and np.isnan(none.depth_mm).all()
