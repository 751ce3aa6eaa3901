"""The rectified weld window: its camera, the crop and the map back to raw pixels."""

from __future__ import annotations

import numpy as np
import pytest

from inspection.weld.camera import project_points
from inspection.weld.training import rectified_roi
from tests.inspection.weld.training.scene import SEAM, make_camera


def test_window_is_a_multiple_inside_the_image(rois, cameras):
    for name, roi in rois.items():
        w, h = cameras[name].image_size
        assert roi.width % 4 == 0 and roi.height % 4 == 0
        assert roi.x0 >= 0 and roi.x0 + roi.width <= w
        assert roi.y0 >= 0 and roi.y0 + roi.height <= h


def test_window_camera_projects_where_the_raw_camera_does(rois, cameras):
    pts = SEAM[::4] + np.array([0.0, 1.0, 0.0])
    for name, roi in rois.items():
        raw = project_points(pts, cameras[name])
        via_window = roi.raw_to_window(raw)
        direct = project_points(pts, roi.roi_camera)
        np.testing.assert_allclose(via_window, direct, atol=1e-6)


def test_rectify_samples_the_raw_image_at_the_map(rois, cameras):
    roi = rois["top"]
    w, h = cameras["top"].image_size
    xx, yy = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    plane = (0.7 * xx + 0.3 * yy).astype(np.float32)  # bilinear interpolation is exact on it
    out = roi.rectify(plane)
    inside = roi.valid()
    np.testing.assert_allclose(out[inside], (0.7 * roi.map_x + 0.3 * roi.map_y)[inside], atol=1e-3)


def test_to_raw_inverts_rectify_for_smooth_values(rois, cameras):
    roi = rois["edge"]
    uu, vv = np.meshgrid(
        np.arange(roi.width, dtype=np.float32), np.arange(roi.height, dtype=np.float32)
    )
    raw = roi.to_raw(np.stack([uu, vv]), fill=(-1.0, -1.0))
    assert raw.shape == (2, cameras["edge"].height, cameras["edge"].width)
    x0, y0, x1, y1 = roi.raw_box
    cols, rows = np.meshgrid(np.arange(x0, x1 + 1), np.arange(y0, y1 + 1))
    window = roi.raw_to_window(np.column_stack([cols.ravel(), rows.ravel()]).astype(float))
    inner = (window[:, 0] > 1) & (window[:, 0] < roi.width - 2)
    inner &= (window[:, 1] > 1) & (window[:, 1] < roi.height - 2)
    r, c = rows.ravel()[inner], cols.ravel()[inner]
    # cv2.remap resolves positions to 1/32 px
    np.testing.assert_allclose(raw[0, r, c], window[inner, 0], atol=0.05)
    np.testing.assert_allclose(raw[1, r, c], window[inner, 1], atol=0.05)
    assert np.all(raw[:, :, : max(0, x0 - 1)] == -1.0)  # left of the window: the fill value


def test_probabilities_stay_probabilities_on_the_raw_grid(rois):
    roi = rois["top"]
    rng = np.random.default_rng(0)
    p = rng.random((3, roi.height, roi.width)).astype(np.float32)
    p /= p.sum(axis=0, keepdims=True)
    raw = roi.to_raw(p, fill=(1.0, 0.0, 0.0))
    np.testing.assert_allclose(raw.sum(axis=0), 1.0, atol=1e-5)


def test_to_raw_box_is_to_raw_inside_the_box_and_the_decision_matches(rois):
    from linesight.weld_model import class_decision, raw_class_decision

    roi = rois["top"]
    rng = np.random.default_rng(1)
    p = rng.random((3, roi.height, roi.width)).astype(np.float32)
    p /= p.sum(axis=0, keepdims=True)
    fill = (1.0, 0.0, 0.0)
    full = roi.to_raw(p, fill=fill)
    box = roi.to_raw_box(p, fill=fill)
    x0, y0, x1, y1 = roi.raw_box
    assert box.shape == (3, y1 - y0 + 1, x1 - x0 + 1)
    np.testing.assert_array_equal(full[:, y0 : y1 + 1, x0 : x1 + 1], box)
    outside = np.ones(full.shape[1:], bool)
    outside[y0 : y1 + 1, x0 : x1 + 1] = False
    assert (full[0][outside] == 1.0).all() and (full[1:, outside] == 0.0).all()
    m = (1.0, 2.5, 1.5)
    want_mask, want_conf = class_decision(full, m)
    mask, conf = raw_class_decision(roi, p, m)
    np.testing.assert_array_equal(mask, want_mask)
    np.testing.assert_array_equal(conf, want_conf)
    assert mask.any()  # the multipliers make some pixels defect classes
    # The component filter acts on the raw box as it would on the full frame.
    from linesight.weld_model import ComponentFilter, drop_weak_components

    rule = ComponentFilter((0.0, 3.0, 2.0), (0.0, 0.5, 0.6))
    want_mask, want_conf = drop_weak_components(want_mask, want_conf, full, rule)
    mask, conf = raw_class_decision(roi, p, m, components=rule)
    np.testing.assert_array_equal(mask, want_mask)
    np.testing.assert_array_equal(conf, want_conf)
    assert 0 < np.count_nonzero(mask) < np.count_nonzero(class_decision(full, m)[0])


def test_bad_inputs_name_the_problem(rois, cameras):
    with pytest.raises(ValueError, match="camera 'top'.*image_size is 160x120"):
        rois["top"].rectify(np.zeros((10, 10, 3), np.uint8))
    with pytest.raises(ValueError, match="window"):
        rois["top"].to_raw(np.zeros((3, 5, 5), np.float32))
    far = SEAM + np.array([0.0, 0.0, -5000.0])  # behind the camera
    with pytest.raises(ValueError, match="no CAD weld seam projects"):
        rectified_roi(cameras["top"], [far])


def test_no_distortion_gives_an_identity_crop():
    cam = make_camera("top", 15.0, dist=(0.0, 0.0, 0.0, 0.0, 0.0))
    roi = rectified_roi(cam, [SEAM], widths_mm=[2.5])
    uu, vv = np.meshgrid(np.arange(roi.width), np.arange(roi.height))
    np.testing.assert_allclose(roi.map_x, uu + roi.x0, atol=1e-3)
    np.testing.assert_allclose(roi.map_y, vv + roi.y0, atol=1e-3)
