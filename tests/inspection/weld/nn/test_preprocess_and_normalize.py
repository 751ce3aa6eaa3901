"""Resizing shared by training and inference; per-channel normalisation."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch
from skimage.measure import label

from inspection.weld.nn import (
    Normalize,
    channel_stats,
    downscale_labels,
    image_to_tensor,
    normalize_rgb,
    resize_rgb,
)


def test_resize_and_tensor_contract():
    image = np.random.default_rng(0).integers(0, 256, (401, 2199, 3), dtype=np.uint8)
    small = resize_rgb(image, 0.5)
    assert small.shape == (200, 1100, 3) and small.dtype == np.uint8
    assert resize_rgb(image, 1.0) is image
    t = image_to_tensor(small)
    assert t.shape == (3, 200, 1100) and t.dtype == torch.float32 and t.is_contiguous()
    assert float(t.max()) <= 1.0
    with pytest.raises(ValueError, match="scale"):
        resize_rgb(image, 0.0)
    with pytest.raises(ValueError, match="uint8"):
        resize_rgb(image.astype(np.float32), 0.5)


@pytest.mark.parametrize("width", [2, 3, 5])
def test_thin_defect_labels_stay_connected_at_half_scale(width):
    labels = np.zeros((120, 400), np.uint8)
    cv2.line(labels, (10, 20), (390, 95), 1, width)
    small = downscale_labels(labels, 0.5)
    assert small.shape == (60, 200)
    assert label(small == 1, connectivity=2).max() == 1
    nearest = cv2.resize(labels, (200, 60), interpolation=cv2.INTER_NEAREST)
    assert (small == 1).sum() >= (nearest == 1).sum()


def test_label_priority_and_ignore():
    labels = np.zeros((8, 8), np.uint8)
    labels[0:2, 0:2] = 255
    labels[4:6, 4] = 1
    labels[4:6, 5] = 2
    labels[6, 6] = 2
    small = downscale_labels(labels, 0.5)
    assert small[0, 0] == 255
    assert small[2, 2] in (1, 2)
    assert small[3, 3] == 2  # a quarter of the footprint is enough for a defect
    with pytest.raises(ValueError, match=r"values \[7\]"):
        downscale_labels(np.full((4, 4), 7, np.uint8), 0.5)


def test_channel_stats_match_numpy_and_respect_masks():
    rng = np.random.default_rng(1)
    images = [
        rng.integers(0, 256, (10, 12, 3), dtype=np.uint8),
        rng.integers(0, 256, (7, 5, 3), dtype=np.uint8),
    ]
    masks = [np.ones((10, 12), bool), np.zeros((7, 5), bool)]
    masks[1][2:4, 1:3] = True
    mean, std = channel_stats(images, masks)
    pixels = np.concatenate([images[0].reshape(-1, 3), images[1][masks[1]]]) / 255.0
    np.testing.assert_allclose(mean, pixels.mean(axis=0), rtol=1e-12)
    np.testing.assert_allclose(std, pixels.std(axis=0), rtol=1e-9)
    with pytest.raises(ValueError, match=r"images\[0\]"):
        channel_stats([np.zeros((4, 4), np.uint8)])
    with pytest.raises(ValueError, match="constant"):
        channel_stats([np.zeros((4, 4, 3), np.uint8)])


def test_normalize_module_matches_function_and_checks_shape():
    x = torch.rand(2, 3, 5, 6)
    module = Normalize((0.1, 0.2, 0.3), (0.5, 0.6, 0.7))
    expected = (x - torch.tensor([0.1, 0.2, 0.3]).view(1, 3, 1, 1)) / torch.tensor(
        [0.5, 0.6, 0.7]
    ).view(1, 3, 1, 1)
    torch.testing.assert_close(module(x), expected)
    torch.testing.assert_close(normalize_rgb(x, module.mean, module.std), module(x))
    with pytest.raises(ValueError, match=r"\(B, 3, H, W\).*\[0, 1\]"):
        module(torch.rand(3, 5, 6))
    with pytest.raises(ValueError, match="std positive"):
        module.set_stats((0, 0, 0), (1, 0, 1))
