"""Camera model: projection, undistortion and rays against each other and a hand formula."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from inspection.io.models import CameraCalibration
from inspection.weld.camera import (
    Camera,
    cameras_from_calibration,
    look_at,
    pixel_rays,
    points_to_camera,
    project_points,
    rotation_from_rvec,
    rvec_from_rotation,
    undistort_maps,
    undistort_pixels,
)

W, H = 2592, 1944
DIST = (-0.11, 0.18, 4e-4, -3e-4, -0.05)


def make_camera(dist=DIST, size=(W, H)) -> Camera:
    R, t = look_at([100.0, -77.6, 397.8], [100.0, 10.0, 108.0])
    K = [[7272.7, 0.0, 1290.3], [0.0, 7270.1, 975.8], [0.0, 0.0, 1.0]]
    return Camera("top", K, dist, R, t, size)


def points_in_view(camera: Camera, n: int, rng: np.random.Generator) -> np.ndarray:
    """Module-frame points that project into the image (depth 250-400 mm)."""
    px = rng.uniform([0, 0], camera.image_size, size=(n, 2))
    origins, dirs = pixel_rays(px, camera)
    return origins + rng.uniform(250.0, 400.0, (n, 1)) * dirs


def hand_projection(points: np.ndarray, cam: Camera) -> np.ndarray:
    """OpenCV's pinhole + [k1, k2, p1, p2, k3] model, written out independently."""
    Xc = points @ cam.R.T + cam.t
    x, y = Xc[:, 0] / Xc[:, 2], Xc[:, 1] / Xc[:, 2]
    k1, k2, p1, p2, k3 = cam.dist
    r2 = x**2 + y**2
    radial = 1 + k1 * r2 + k2 * r2**2 + k3 * r2**3
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x**2)
    yd = y * radial + p1 * (r2 + 2 * y**2) + 2 * p2 * x * y
    return np.column_stack([cam.K[0, 0] * xd + cam.K[0, 2], cam.K[1, 1] * yd + cam.K[1, 2]])


def test_projection_agrees_with_hand_written_distortion_formula():
    cam = make_camera()
    pts = points_in_view(cam, 500, np.random.default_rng(0))
    np.testing.assert_allclose(project_points(pts, cam), hand_projection(pts, cam), atol=1e-8)


def test_project_undistort_ray_passes_through_the_point():
    cam = make_camera()
    pts = points_in_view(cam, 1000, np.random.default_rng(1))
    origins, dirs = pixel_rays(project_points(pts, cam), cam)
    np.testing.assert_allclose(np.linalg.norm(dirs, axis=1), 1.0, atol=1e-12)
    rel = pts - origins
    lam = np.einsum("nd,nd->n", rel, dirs)
    assert np.all(lam > 0)  # in front of the camera
    miss = np.linalg.norm(rel - lam[:, None] * dirs, axis=1)
    assert miss.max() < 1e-6  # mm


def test_round_trip_holds_with_strong_distortion_in_the_corners():
    cam = make_camera(dist=(-0.45, 0.7, 2e-3, -2e-3, -0.6))
    corners = np.array([[0.0, 0.0], [W - 1, 0.0], [0.0, H - 1], [W - 1, H - 1], [W / 2, H / 2]])
    o, d = pixel_rays(corners, cam)
    np.testing.assert_allclose(project_points(o + 300.0 * d, cam), corners, atol=1e-6)


def test_undistort_pixels_gives_the_ideal_pinhole_pixel():
    cam = make_camera()
    pts = points_in_view(cam, 300, np.random.default_rng(2))
    Xc = points_to_camera(pts, cam)
    ideal = Xc[:, :2] / Xc[:, 2:] @ np.diag([cam.K[0, 0], cam.K[1, 1]]) + cam.K[:2, 2]
    np.testing.assert_allclose(undistort_pixels(project_points(pts, cam), cam), ideal, atol=1e-7)


def test_without_distortion_undistortion_is_the_identity():
    cam = make_camera(dist=(0, 0, 0, 0, 0))
    px = np.random.default_rng(3).uniform(0, [W, H], (50, 2))
    np.testing.assert_allclose(undistort_pixels(px, cam), px, atol=1e-9)


def test_centre_and_optical_axis():
    cam = make_camera()
    np.testing.assert_allclose(cam.center, [100.0, -77.6, 397.8], atol=1e-9)
    # the look-at target lies on the optical axis: it projects onto the principal point
    # (up to distortion, which is zero on the axis)
    np.testing.assert_allclose(
        project_points([100.0, 10.0, 108.0], cam)[0], cam.K[:2, 2], atol=1e-9
    )
    # image x follows module x
    right = project_points([[101.0, 10.0, 108.0]], cam)[0]
    assert right[0] > cam.K[0, 2] and abs(right[1] - cam.K[1, 2]) < 1.0


def test_points_behind_the_camera_have_no_image():
    cam = make_camera()
    behind = cam.center - 50.0 * cam.optical_axis
    assert np.all(np.isnan(project_points(behind, cam)))


def test_calibration_round_trip_through_the_archive_model():
    cam = make_camera()
    model = CameraCalibration.model_validate(cam.to_calibration_dict())
    back = Camera.from_calibration("top", model)
    for a in ("K", "dist", "R", "t"):
        np.testing.assert_array_equal(getattr(back, a), getattr(cam, a))
    assert back.image_size == cam.image_size


def test_cameras_from_calibration():
    from inspection.io.models import Calibration

    cam = make_camera()
    cal = Calibration.model_validate(
        {
            "schema": "linesight.calibration/1",
            "calibration_id": "c",
            "station_id": "s",
            "cameras": {"top": cam.to_calibration_dict(), "edge": cam.to_calibration_dict()},
        }
    )
    cams = cameras_from_calibration(cal)
    assert sorted(cams) == ["edge", "top"] and cams["edge"].name == "edge"


def test_resized_camera_sees_the_same_rays():
    cam = make_camera()
    small = cam.resized((W // 8, H // 8))
    pts = points_in_view(cam, 100, np.random.default_rng(4))
    full = project_points(pts, cam)
    np.testing.assert_allclose(project_points(pts, small), (full + 0.5) / 8 - 0.5, atol=1e-9)
    with pytest.raises(ValueError, match="aspect ratio"):
        cam.resized((300, 300))


def test_undistort_maps_invert_the_distortion():
    cam = make_camera().resized((648, 486))
    map1, map2 = undistort_maps(cam)
    assert map1.shape == (486, 648) and map1.dtype == np.float32
    ys, xs = np.mgrid[10:480:37, 10:640:53]
    raw = np.column_stack([map1[ys, xs].ravel(), map2[ys, xs].ravel()]).astype(np.float64)
    ideal = undistort_pixels(raw, cam)
    np.testing.assert_allclose(ideal, np.column_stack([xs.ravel(), ys.ravel()]), atol=2e-3)
    # remap of a raw image: a raw dot at the projection of P lands at P's ideal pixel
    raw_img = np.zeros((486, 648), np.float32)
    p_raw = np.array([[600.0, 60.0]])
    cv2.circle(raw_img, (600, 60), 3, 1.0, -1)
    ideal_img = cv2.remap(raw_img, map1, map2, cv2.INTER_LINEAR)
    yy, xx = np.nonzero(ideal_img > 0.5)
    np.testing.assert_allclose([xx.mean(), yy.mean()], undistort_pixels(p_raw, cam)[0], atol=0.5)


def test_rodrigues_helpers_round_trip():
    rv = np.array([0.1, -0.2, 0.3])
    R = rotation_from_rvec(rv)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(rvec_from_rotation(R), rv, atol=1e-12)
    np.testing.assert_allclose(make_camera().rvec, rvec_from_rotation(make_camera().R))


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("K", np.eye(2), r"K must have shape \(3, 3\)"),
        ("K", [[1, 0.1, 0], [0, 1, 0], [0, 0, 1]], "no skew"),
        ("dist", [0.0, 0.0], r"dist must have shape \(5,\)"),
        ("R", np.diag([1.0, 1.0, 2.0]), "not a rotation"),
        ("R", np.diag([1.0, 1.0, -1.0]), "not a rotation"),
        ("t", [0.0, np.nan, 1.0], "non-finite"),
        ("image_size", (0, 10), "image_size"),
    ],
)
def test_bad_camera_parameters_are_named(field, value, message):
    good = make_camera()
    args = {
        "name": "edge",
        "K": good.K,
        "dist": good.dist,
        "R": good.R,
        "t": good.t,
        "image_size": good.image_size,
    }
    args[field] = value
    with pytest.raises(ValueError, match=message) as err:
        Camera(**args)
    assert "'edge'" in str(err.value)


def test_bad_point_arrays_say_how_to_fix_them():
    cam = make_camera()
    with pytest.raises(ValueError, match=r"points_mm must be an array of shape \(n, 3\)"):
        project_points(np.zeros((4, 2)), cam)
    with pytest.raises(ValueError, match=r"pixels must be an array of shape \(n, 2\)"):
        pixel_rays(np.zeros((4, 3)), cam)
    assert project_points(np.zeros((0, 3)), cam).shape == (0, 2)


def test_look_at_rejects_degenerate_input():
    with pytest.raises(ValueError, match="equals center"):
        look_at([0, 0, 0], [0, 0, 0])
    with pytest.raises(ValueError, match="parallel"):
        look_at([0, 0, 0], [1, 0, 0], right_hint=(1, 0, 0))
