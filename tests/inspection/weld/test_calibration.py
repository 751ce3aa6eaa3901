"""Weld-station calibration: detection, canonical order, centroid bias, fits and sigmas."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from inspection.io.models import Calibration
from inspection.weld.calibration import (
    CalibrationError,
    CircleGrid,
    GridDetection,
    GridNotFoundError,
    calibrate_camera,
    calibration_covariance,
    canonical_grid_order,
    detect_circle_grid,
    detect_views,
    dot_centroid_bias,
    fixture_points,
    grid_points,
    pooled_pixel_sigma,
    refine_dot_centres,
    station_calibration_dict,
)
from inspection.weld.camera import Camera, look_at, rotation_from_rvec

GRID = CircleGrid(rows=7, cols=9, spacing_mm=10.0)
SIZE = (640, 480)
SUPER = 8  # supersampling of drawn test images


# --------------------------------------------------------------------------- helpers
def draw_grid(
    centres: np.ndarray,
    radius_px: float,
    size: tuple[int, int] = SIZE,
    *,
    gradient: float = 0.0,
    white: int = 200,
    black: int = 30,
    supersample: int = SUPER,
) -> np.ndarray:
    """Anti-aliased dark discs at sub-pixel ``centres`` (OpenCV pixel convention), uint8.

    Drawn ``S = supersample`` times larger with ``cv2.circle`` and reduced with
    ``INTER_AREA``: large pixel ``x`` covers small pixels ``S x .. S x + S - 1``, whose centre
    is ``S x + (S - 1) / 2``. ``gradient`` multiplies the image by a left-to-right ramp
    (uneven lighting).
    """
    w, h = size
    S = supersample
    big = np.full((h * S, w * S), float(white), dtype=np.float32)
    shift = 4
    for x, y in centres:
        cx = (x * S + (S - 1) / 2) * (1 << shift)
        cy = (y * S + (S - 1) / 2) * (1 << shift)
        cv2.circle(
            big,
            (round(cx), round(cy)),
            round(radius_px * S * (1 << shift)),
            float(black),
            -1,
            cv2.LINE_AA,
            shift,
        )
    img = cv2.resize(big, size, interpolation=cv2.INTER_AREA)
    if gradient:
        img *= (1.0 + gradient * (np.arange(w) / w - 0.5))[None, :].astype(np.float32)
    return np.clip(np.round(img), 0, 255).astype(np.uint8)


def grid_centres(origin=(112.3, 81.7), step=(49.6, 50.2), angle_deg=3.0) -> np.ndarray:
    """Image positions of a slightly rotated grid, dot (r, c) at index r * cols + c."""
    obj = grid_points(GRID)[:, :2] / GRID.spacing_mm
    a = np.deg2rad(angle_deg)
    rot = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    return (obj * np.asarray(step)) @ rot.T + np.asarray(origin)


def true_camera(size=SIZE) -> Camera:
    """A camera 300 mm from the fixture target, looking at it obliquely."""
    R, t = look_at([40.0, -120.0, 280.0], [40.0, 30.0, 0.0])
    f = 1450.0
    K = [[f, 0.0, size[0] / 2 - 3.2], [0.0, f * 1.001, size[1] / 2 + 2.1], [0.0, 0.0, 1.0]]
    return Camera("top", K, [-0.12, 0.21, 6e-4, -4e-4, 0.0], R, t, size)


FIXTURES = {
    "top_6": (rotation_from_rvec([0.05, -0.04, 0.02]), np.array([0.0, 0.0, 0.0])),
    "top_7": (rotation_from_rvec([-0.3, 0.1, 0.12]), np.array([4.0, 8.0, -3.0])),
}


def random_views(
    camera: Camera, n: int, rng: np.random.Generator
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Target-to-camera poses (rvec, tvec) with the whole grid in view."""
    out = []
    centre = grid_points(GRID).mean(axis=0)
    while len(out) < n:
        rv = rng.uniform(-0.45, 0.45, 3) * [1.0, 1.0, 0.3]
        R = rotation_from_rvec(rv)
        tv = (
            np.array([rng.uniform(-10, 10), rng.uniform(-8, 8), rng.uniform(260, 340)]) - R @ centre
        )
        px = cv2.projectPoints(grid_points(GRID), rv, tv, camera.K, camera.dist)[0].reshape(-1, 2)
        if (
            px.min() > 5
            and px[:, 0].max() < camera.width - 5
            and px[:, 1].max() < camera.height - 5
        ):
            out.append((rv, tv))
    return out


def synthetic_detections(
    camera: Camera,
    n_free: int,
    rng: np.random.Generator,
    *,
    noise_px: float = 0.0,
    fixtures: dict = FIXTURES,
    grid: CircleGrid = GRID,
) -> list[GridDetection]:
    """Exact (or noisy) projections of the grid: free views plus the fixture views."""
    dets = []
    for k, (rv, tv) in enumerate(random_views(camera, n_free, rng)):
        px = cv2.projectPoints(grid_points(grid), rv, tv, camera.K, camera.dist)[0].reshape(-1, 2)
        dets.append(
            GridDetection(f"top_{k}", px + rng.normal(0, noise_px, px.shape), "", camera.image_size)
        )
    for name, (R, t) in fixtures.items():
        X = fixture_points(grid, R, t)
        px = cv2.projectPoints(X, camera.rvec, camera.t, camera.K, camera.dist)[0].reshape(-1, 2)
        dets.append(
            GridDetection(name, px + rng.normal(0, noise_px, px.shape), "", camera.image_size)
        )
    return dets


# --------------------------------------------------------------------------- target
def test_grid_points_known_layout():
    pts = grid_points(CircleGrid(2, 3, 5.0))
    np.testing.assert_array_equal(
        pts, [[0, 0, 0], [5, 0, 0], [10, 0, 0], [0, 5, 0], [5, 5, 0], [10, 5, 0]]
    )
    asym = grid_points(CircleGrid(2, 2, 5.0, symmetric=False))
    np.testing.assert_array_equal(asym[:, :2], [[0, 0], [10, 0], [5, 5], [15, 5]])


def test_fixture_points_apply_the_pose():
    R = rotation_from_rvec([0.0, 0.0, np.pi / 2])
    X = fixture_points(GRID, R, [1.0, 2.0, 3.0])
    np.testing.assert_allclose(X[1], [1.0, 12.0, 3.0], atol=1e-12)  # dot (0, 1): +x -> +y


@pytest.mark.parametrize(
    "kwargs",
    [
        dict(rows=1, cols=9, spacing_mm=10.0),
        dict(rows=7, cols=9, spacing_mm=0.0),
        dict(rows=7, cols=9, spacing_mm=10.0, dot_diameter_mm=12.0),
    ],
)
def test_circle_grid_rejects_bad_targets(kwargs):
    with pytest.raises(ValueError):
        CircleGrid(**kwargs)


# --------------------------------------------------------------------------- detection
def test_detects_drawn_grid_within_a_tenth_of_a_pixel():
    centres = grid_centres()
    img = draw_grid(centres, radius_px=12.0)
    found = detect_circle_grid(img, GRID)
    assert found.shape == (GRID.size, 2)
    assert np.abs(found - centres).max() < 0.1


def test_refinement_beats_blob_centres_under_uneven_lighting():
    centres = grid_centres(origin=(101.37, 77.81))
    img = draw_grid(centres, radius_px=11.3, gradient=0.4)
    blob = detect_circle_grid(img, GRID, refine=False)
    refined = detect_circle_grid(img, GRID)
    err_blob = np.sqrt(np.mean(np.sum((blob - centres) ** 2, axis=1)))
    err_ref = np.sqrt(np.mean(np.sum((refined - centres) ** 2, axis=1)))
    assert err_ref < 0.05 and err_ref < err_blob


def test_rgb_and_grey_give_the_same_centres():
    img = draw_grid(grid_centres(), radius_px=12.0)
    rgb = np.repeat(img[..., None], 3, axis=2)
    np.testing.assert_allclose(
        detect_circle_grid(rgb, GRID), detect_circle_grid(img, GRID), atol=1e-9
    )


def test_canonical_order_on_a_target_turned_upside_down():
    centres = grid_centres()
    turned = np.array(SIZE, dtype=float) - 1 - centres  # the image rotated by 180 degrees
    found = detect_circle_grid(draw_grid(turned, radius_px=12.0), GRID)
    # same physical labeling rule: dot 0 is the corner nearest the top-left
    np.testing.assert_allclose(found, turned[::-1], atol=0.1)
    assert found[0].sum() == pytest.approx(turned.sum(axis=1).min(), abs=0.2)


@pytest.mark.parametrize("grid", [GRID, CircleGrid(5, 5, 10.0)])
def test_canonical_order_undoes_every_symmetry(grid):
    obj = grid_points(grid)[:, :2]
    img = obj * 4.0 + [50.0, 40.0] + 0.3 * np.sin(obj)  # a slightly warped, upright view
    idx = np.arange(grid.size).reshape(grid.rows, grid.cols)
    relabelings = [idx[::-1, ::-1], idx[:, ::-1], idx[::-1, :]]
    if grid.rows == grid.cols:
        relabelings += [np.rot90(idx), np.rot90(idx, 3), idx.T]
    for perm in relabelings:
        np.testing.assert_allclose(canonical_grid_order(img[perm.ravel()], grid), img)


def test_missing_grid_is_a_clear_error_and_detect_views_goes_on():
    blank = np.full((SIZE[1], SIZE[0]), 200, dtype=np.uint8)
    with pytest.raises(GridNotFoundError, match="0 dark blobs detected, 63 expected"):
        detect_circle_grid(blank, GRID)
    good = draw_grid(grid_centres(), radius_px=12.0)
    dets = detect_views([blank, good], ["top_0", "top_1"], GRID)
    assert [d.found for d in dets] == [False, True]
    assert "no symmetric 9 x 7 circle grid" in dets[0].reason and dets[1].reason == ""


def test_large_frames_are_searched_reduced_and_refined_at_full_size():
    centres = grid_centres(origin=(400.4, 300.6), step=(200.3, 199.1), angle_deg=-2.0)
    img = draw_grid(centres, radius_px=48.0, size=(2400, 1700), supersample=2)
    found = detect_circle_grid(img, GRID)
    assert np.abs(found - centres).max() < 0.1


def test_refine_needs_two_centres():
    with pytest.raises(ValueError, match="at least two"):
        refine_dot_centres(np.zeros((10, 10), np.uint8), [[5.0, 5.0]])


# --------------------------------------------------------------------------- centroid bias
def _ellipse_centre(grid: CircleGrid, K, rvec, tvec) -> np.ndarray:
    """Centre of each dot's image conic (no distortion): ``C' = H^-T C H^-1``."""
    R = rotation_from_rvec(rvec)
    H = np.asarray(K) @ np.column_stack([R[:, 0], R[:, 1], tvec])
    Hi = np.linalg.inv(H)
    r = grid.dot_diameter_mm / 2
    out = []
    for x, y, _ in grid_points(grid):
        C = np.array([[1, 0, -x], [0, 1, -y], [-x, -y, x * x + y * y - r * r]])
        Q = Hi.T @ C @ Hi
        out.append(-np.linalg.solve(Q[:2, :2], Q[:2, 2]))
    return np.array(out)


def test_centroid_bias_matches_the_image_conic():
    grid = CircleGrid(7, 9, 10.0, dot_diameter_mm=5.0)
    K = np.array([[1500.0, 0, 320], [0, 1500.0, 240], [0, 0, 1]])
    rvec, tvec = np.array([0.5, -0.3, 0.1]), np.array([-40.0, -30.0, 300.0])
    bias = dot_centroid_bias(grid, K, np.zeros(5), rvec, tvec, samples=2048)
    proj = cv2.projectPoints(grid_points(grid), rvec, tvec, K, np.zeros(5))[0].reshape(-1, 2)
    np.testing.assert_allclose(proj + bias, _ellipse_centre(grid, K, rvec, tvec), atol=1e-4)
    assert np.abs(bias).max() > 0.02  # tilted: a real shift (~0.05 px here)


def test_centroid_bias_vanishes_face_on_and_grows_with_the_dot():
    K = np.array([[1500.0, 0, 320], [0, 1500.0, 240], [0, 0, 1]])
    small = CircleGrid(7, 9, 10.0, dot_diameter_mm=2.0)
    big = CircleGrid(7, 9, 10.0, dot_diameter_mm=4.0)
    face_on = dot_centroid_bias(big, K, np.zeros(5), np.zeros(3), [-40.0, -30.0, 300.0])
    assert np.abs(face_on).max() < 1e-9
    rv, tv = np.array([0.6, 0.2, 0.0]), np.array([-40.0, -30.0, 300.0])
    b_small = dot_centroid_bias(small, K, np.zeros(5), rv, tv)
    b_big = dot_centroid_bias(big, K, np.zeros(5), rv, tv)
    ratio = np.linalg.norm(b_big, axis=1) / np.linalg.norm(b_small, axis=1)
    np.testing.assert_allclose(ratio, 4.0, rtol=0.02)  # second order in the dot radius


# --------------------------------------------------------------------------- fitting
def test_noise_free_calibration_recovers_the_camera():
    cam = true_camera()
    res = calibrate_camera(
        "top", synthetic_detections(cam, 6, np.random.default_rng(1)), GRID, FIXTURES
    )
    got = res.camera
    np.testing.assert_allclose(got.K, cam.K, rtol=1e-7, atol=1e-6)
    np.testing.assert_allclose(got.dist, cam.dist, atol=1e-6)
    np.testing.assert_allclose(got.R, cam.R, atol=1e-9)
    np.testing.assert_allclose(got.t, cam.t, atol=1e-6)
    assert res.rms_px < 1e-6 and res.fixture_spread_mm < 1e-6
    assert [v.status for v in res.views] == ["used"] * 8
    assert [v.fixture for v in res.views] == [False] * 6 + [True] * 2


def test_moving_the_fixture_moves_the_camera_by_the_same_amount():
    """The extrinsics are relative to the fixture: the same images with the fixture said to
    be ``d`` further along put the camera ``d`` further along, turned the same way."""
    cam = true_camera()
    d = np.array([5.0, -3.0, 2.0])
    dets = synthetic_detections(cam, 6, np.random.default_rng(2))
    shifted = {k: (R, t + d) for k, (R, t) in FIXTURES.items()}
    res = calibrate_camera("top", dets, GRID, shifted)
    np.testing.assert_allclose(res.camera.center, cam.center + d, atol=1e-6)
    np.testing.assert_allclose(res.camera.R, cam.R, atol=1e-9)


def test_sigmas_shrink_with_more_views():
    cam = true_camera()
    few = calibrate_camera(
        "top", synthetic_detections(cam, 3, np.random.default_rng(3), noise_px=0.1), GRID, FIXTURES
    )
    many = calibrate_camera(
        "top", synthetic_detections(cam, 14, np.random.default_rng(3), noise_px=0.1), GRID, FIXTURES
    )
    for attr in ("fx", "fy", "cx", "cy"):
        assert getattr(many.sigma, attr) < 0.8 * getattr(few.sigma, attr)
    assert np.all(many.sigma.dist[:2] < few.sigma.dist[:2])
    assert 0.08 < many.pixel_sigma < 0.12  # the residuals estimate the noise


def test_covariance_diagonal_equals_opencv_std_deviations():
    cam = true_camera()
    rng = np.random.default_rng(4)
    views = random_views(cam, 5, rng)
    obj = grid_points(GRID)
    imgs = [
        cv2.projectPoints(obj, rv, tv, cam.K, cam.dist)[0].reshape(-1, 2)
        + rng.normal(0, 0.2, (GRID.size, 2))
        for rv, tv in views
    ]
    _, K, dist, rvs, tvs, sd_int, sd_ext, _ = cv2.calibrateCameraExtended(
        [obj] * 5, imgs, SIZE, None, None
    )
    cov, sse, dof = calibration_covariance(
        [obj] * 5, imgs, K, dist.ravel()[:5], [r.ravel() for r in rvs], [t.ravel() for t in tvs]
    )
    sd = np.sqrt(np.diag(cov))
    ref = np.concatenate([sd_int.ravel()[:9], sd_ext.ravel()])
    # Intrinsics order fx, fy, cx, cy, k1, k2, p1, p2, k3. The radial block k1, k2, k3 is
    # ill-conditioned (sigma(k3) ~ 46 with 5 views): there the two computations (ours:
    # Jacobian by hand, inverse in float64; OpenCV's own) agree to about 1e-5 (1.1e-5
    # measured on OpenCV 5.1.0 / numpy 2.4.6, the same with 1, 2 or 4 OpenCV threads and
    # with a tighter LM stop), so that block is compared to 1e-4. Every other sigma
    # agrees within 5e-7 and is compared to 1e-6 (was 1e-5 for all).
    radial = np.zeros(len(ref), bool)
    radial[[4, 5, 8]] = True
    np.testing.assert_allclose(sd[~radial], ref[~radial], rtol=1e-6)
    np.testing.assert_allclose(sd[radial], ref[radial], rtol=1e-4)
    assert dof == 2 * 5 * GRID.size - (9 + 30) and sse > 0


def test_reported_sigmas_are_honest_over_repeated_calibrations():
    """Errors divided by the reported sigma have a spread near 1 (Monte Carlo, 12 runs)."""
    cam = true_camera()
    z = []
    for seed in range(12):
        res = calibrate_camera(
            "top",
            synthetic_detections(cam, 5, np.random.default_rng(100 + seed), noise_px=0.2),
            GRID,
            FIXTURES,
        )
        got, s = res.camera, res.sigma
        z += [(got.K[0, 0] - cam.K[0, 0]) / s.fx, (got.K[1, 2] - cam.K[1, 2]) / s.cy]
        z += list((got.center - cam.center) / s.center_mm)
    spread = float(np.sqrt(np.mean(np.square(z))))
    assert 0.7 < spread < 1.3


def test_an_outlier_view_is_rejected_and_the_fit_stays_good():
    cam = true_camera()
    rng = np.random.default_rng(5)
    dets = synthetic_detections(cam, 6, rng, noise_px=0.05)
    bad = dets[2]
    dets[2] = GridDetection(
        bad.name, bad.centres + rng.normal(0, 2.0, bad.centres.shape), "", bad.image_size
    )
    res = calibrate_camera("top", dets, GRID, FIXTURES)
    status = {v.name: v.status for v in res.views}
    assert status.pop("top_2") == "rejected" and set(status.values()) == {"used"}
    assert "outlier view" in res.views[2].reason
    assert abs(res.camera.K[0, 0] - cam.K[0, 0]) < 5 * res.sigma.fx


def test_too_few_grids_is_an_error_naming_the_failures():
    cam = true_camera()
    dets = synthetic_detections(cam, 1, np.random.default_rng(6))
    dets = [dets[0], GridDetection("top_1", None, "no grid here", SIZE), dets[1]]
    with pytest.raises(
        CalibrationError, match=r"found in 2 of 3 images, need at least 3 \(top_1: no grid here\)"
    ):
        calibrate_camera("top", dets, GRID, FIXTURES)


def test_no_fixture_view_is_an_error():
    cam = true_camera()
    dets = synthetic_detections(cam, 4, np.random.default_rng(7), fixtures={})
    with pytest.raises(CalibrationError, match="no usable image at a known fixture pose"):
        calibrate_camera("top", dets, GRID, FIXTURES)


def test_mixed_image_sizes_are_an_error():
    cam = true_camera()
    dets = synthetic_detections(cam, 3, np.random.default_rng(8))
    dets[0] = GridDetection(dets[0].name, dets[0].centres, "", (320, 240))
    with pytest.raises(CalibrationError, match="different sizes"):
        calibrate_camera("top", dets, GRID, FIXTURES)


def test_a_wrong_fixture_pose_is_flagged():
    cam = true_camera()
    dets = synthetic_detections(cam, 5, np.random.default_rng(9), noise_px=0.05)
    wrong = dict(FIXTURES)
    R, t = wrong["top_7"]
    wrong["top_7"] = (R, t + [3.0, 0.0, 0.0])
    res = calibrate_camera("top", dets, GRID, wrong)
    assert res.fixture_spread_mm > 1.0
    assert any("fixture images disagree" in w for w in res.warnings)


def test_fixed_k3_stays_zero():
    cam = true_camera()
    res = calibrate_camera(
        "top", synthetic_detections(cam, 5, np.random.default_rng(10)), GRID, FIXTURES, fix_k3=True
    )
    assert res.camera.dist[4] == 0.0 and res.sigma.dist[4] == 0.0
    assert "k3" not in res.parameter_names and res.covariance.shape == (14, 14)


def test_station_file_validates_and_pools_the_pixel_sigma():
    cam = true_camera()
    a = calibrate_camera(
        "top", synthetic_detections(cam, 4, np.random.default_rng(11), noise_px=0.1), GRID, FIXTURES
    )
    doc = station_calibration_dict(
        [a], calibration_id="weld-01-x", station_id="weld-01", valid_from="2026-11-30T06:00:00Z"
    )
    cal = Calibration.model_validate(doc)
    assert set(cal.cameras) == {"top"} and cal.uncertainty is not None
    sig = cal.uncertainty.camera_sigma["top"]
    assert sig.f == pytest.approx(max(a.sigma.fx, a.sigma.fy)) and sig.t_mm == pytest.approx(
        a.sigma.t_mm.max()
    )
    assert cal.uncertainty.pixel_sigma == pytest.approx(a.pixel_sigma)
    assert pooled_pixel_sigma([a, a]) == pytest.approx(a.pixel_sigma)
