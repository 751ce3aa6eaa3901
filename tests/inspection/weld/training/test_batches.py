"""Paired crops of both views with their CAD correspondence, and epoch batches."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from inspection.weld.nn import SegmentationBatch, warp_to_view
from inspection.weld.training import (
    PairGeometry,
    TrainingSample,
    TrainingView,
    cast_window,
    crop_pair,
    epoch_batches,
    view_correspondence,
)

CENTRE = np.array([50.0, 6.0, 40.0])


@pytest.fixture(scope="module")
def geometry_and_sample(rois, surface):
    hits = {n: cast_window(r, surface) for n, r in rois.items()}
    corr = {
        ("top", "edge"): view_correspondence(hits["top"], rois["edge"], surface),
        ("edge", "top"): view_correspondence(hits["edge"], rois["top"], surface),
    }
    rng = np.random.default_rng(0)
    views = {}
    for n, h in hits.items():
        labels = (np.linalg.norm(h.points_mm - CENTRE, axis=-1) < 2.5).astype(np.uint8) * 2
        image = rng.integers(0, 255, (*h.shape, 3), dtype=np.uint8)
        views[n] = TrainingView(image, labels, h.depth_mm.copy())
    return PairGeometry(("top", "edge"), corr), TrainingSample("C1", "g", views)


def test_crop_pair_shapes_and_types(geometry_and_sample):
    geom, sample = geometry_and_sample
    item = crop_pair(sample, geom, np.random.default_rng(0), crop=(32, 48))
    assert item["image"].shape == (3, 32, 48) and item["image"].dtype == torch.float32
    assert item["mask"].shape == (32, 48) and item["mask"].dtype == torch.int64
    assert item["grid_b_to_a"].shape == (32, 48, 2)
    assert item["visible_b"].dtype == torch.bool
    assert item["depth"].shape == (1, 32, 48) and item["depth_mask"].any()
    assert item["image"].min() >= 0.0 and item["image"].max() <= 1.0


def test_crops_reaching_past_the_window_are_padded_and_ignored(geometry_and_sample):
    geom, sample = geometry_and_sample
    item = crop_pair(sample, geom, np.random.default_rng(0), crop=(80, 160))  # window is 52 x 116
    assert (item["mask"] == 255).any() and (item["mask_b"] == 255).any()
    assert not item["visible_b"][item["mask_b"] == 255].any()


def test_crop_grid_warps_the_labels_of_a_into_b(geometry_and_sample):
    geom, sample = geometry_and_sample
    rng = np.random.default_rng(3)
    checked = 0
    for _ in range(10):
        it = crop_pair(sample, geom, rng, crop=(32, 64), defect_bias=1.0)
        vis = it["visible_b"]
        if vis.sum() < 50:
            continue
        onehot = (
            torch.nn.functional.one_hot(it["mask"].clamp(0, 2), 3).permute(2, 0, 1)[None].float()
        )
        warped = warp_to_view(onehot, it["grid_b_to_a"][None])[0].argmax(0)
        assert (warped == it["mask_b"])[vis].float().mean() > 0.97
        checked += 1
    assert checked >= 3


def test_defect_bias_centres_crops_on_defects(geometry_and_sample):
    geom, sample = geometry_and_sample
    rng = np.random.default_rng(1)

    def defect_share(bias):
        hits = 0
        for _ in range(40):
            it = crop_pair(sample, geom, rng, crop=(16, 32), defect_bias=bias, swap=False)
            hits += int((it["mask"] == 2).any() or (it["mask_b"] == 2).any())
        return hits / 40

    assert defect_share(1.0) > defect_share(0.0) + 0.3


def test_epoch_batches_stack_and_drop_the_correspondence_without_cross_view(geometry_and_sample):
    geom, sample = geometry_and_sample

    def batches_of(**kw):
        return epoch_batches(
            [sample],
            {"g": geom},
            np.random.default_rng(0),
            batch_size=3,
            crops_per_sample=5,
            crop=(32, 48),
            **kw,
        )

    batches = batches_of()
    assert [b.image.shape[0] for b in batches] == [3, 2]
    assert isinstance(batches[0], SegmentationBatch) and batches[0].grid_b_to_a.shape == (
        3,
        32,
        48,
        2,
    )
    plain = batches_of(cross_view=False)
    assert (
        plain[0].grid_b_to_a is None and plain[0].visible_b is None and plain[0].image_b is not None
    )
    again = batches_of()
    assert all(
        torch.equal(a.image, b.image) and torch.equal(a.grid_b_to_a, b.grid_b_to_a)
        for a, b in zip(batches, again, strict=True)
    )
    with pytest.raises(KeyError, match="no geometry"):
        epoch_batches([sample], {}, np.random.default_rng(0))


def test_training_view_checks_its_arrays():
    with pytest.raises(ValueError, match="image must be"):
        TrainingView(
            np.zeros((4, 4, 3), np.float32),
            np.zeros((4, 4), np.uint8),
            np.zeros((4, 4), np.float32),
        )
    with pytest.raises(ValueError, match="depth_mm"):
        TrainingView(
            np.zeros((4, 4, 3), np.uint8), np.zeros((4, 4), np.uint8), np.zeros((3, 4), np.float32)
        )


def test_prior_maps_ride_along_as_a_fourth_channel_without_jitter(geometry_and_sample):
    geom, sample = geometry_and_sample
    priors = {
        n: np.linspace(0.0, 1.0, v.labels.size, dtype=np.float32).reshape(v.labels.shape)
        for n, v in sample.views.items()
    }
    with_prior = PairGeometry(geom.cameras, geom.correspondences, priors)
    plain = crop_pair(sample, geom, np.random.default_rng(4), crop=(32, 48), jitter=0.3)
    item = crop_pair(sample, with_prior, np.random.default_rng(4), crop=(32, 48), jitter=0.3)
    assert item["image"].shape == (4, 32, 48) and item["image_b"].shape == (4, 32, 48)
    # same draws: the RGB channels and labels are those of the prior-less crop
    torch.testing.assert_close(item["image"][:3], plain["image"])
    torch.testing.assert_close(item["mask"], plain["mask"])
    # the fourth channel is the prior itself, cropped at the same place (no gain, no offset)
    values = item["image"][3].numpy()
    flat = priors["top"].ravel()
    assert np.isin(values, flat).all() or np.isin(values, priors["edge"].ravel()).all()
    bad = PairGeometry(geom.cameras, geom.correspondences, {n: p[:-1] for n, p in priors.items()})
    with pytest.raises(ValueError, match="prior map"):
        crop_pair(sample, bad, np.random.default_rng(4), crop=(32, 48))
