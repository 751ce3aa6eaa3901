"""Overlay images for people."""

from __future__ import annotations

import numpy as np
import pytest

from inspection.paint import SegmentDefect, overlay_detections


def _det(conf=0.9):
    return SegmentDefect(
        centroid_px=(20.0, 15.0), bbox_px=(15, 10, 25, 20), area_px=60, confidence=conf, score=12.0
    )


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16, np.float32])
def test_overlay_is_rgb_uint8_and_marks_the_box(dtype):
    image = np.full((40, 50), 100, dtype)
    out = overlay_detections(image, [_det()])
    assert out.shape == (40, 50, 3) and out.dtype == np.uint8
    # box drawn 2 px outside bbox_px, in colour (red channel dominant)
    edge = out[8, 13:28]
    assert (edge[:, 0] > edge[:, 2]).all()
    # far from the detection the image stays grey
    assert (out[35, 45] == out[35, 45, 0]).all()


def test_no_detections_gives_the_grey_image():
    image = (np.arange(30 * 40) % 256).astype(np.uint8).reshape(30, 40)
    out = overlay_detections(image, [])
    np.testing.assert_array_equal(out[..., 0], image)
    np.testing.assert_array_equal(out[..., 1], image)


def test_colour_follows_confidence():
    image = np.zeros((40, 50), np.uint8)
    weak = overlay_detections(image, [_det(0.5)])[8, 20]
    strong = overlay_detections(image, [_det(1.0)])[8, 20]
    assert weak[1] > strong[1]  # yellow (high green) at the threshold, red when certain


def test_bad_image():
    with pytest.raises(ValueError, match="one-channel"):
        overlay_detections(np.zeros((4, 4, 3), np.uint8), [])
