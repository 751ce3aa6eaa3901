"""Monocular depth anchoring, its loss and the 3-D sample weights."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from inspection.weld.nn import align_scale_shift, aligned_depth_l1, depth_sample_weight


def _depth_pair(seed: int = 0):
    rng = np.random.default_rng(seed)
    pred = rng.uniform(-1.0, 1.0, (2, 12, 16))
    scales, shifts = np.array([120.0, -35.0]), np.array([310.0, 280.5])
    reference = scales[:, None, None] * pred + shifts[:, None, None]
    return pred, reference, scales, shifts


def test_alignment_recovers_known_scale_and_shift_exactly():
    pred, reference, scales, shifts = _depth_pair()
    fit = align_scale_shift(pred, reference, np.ones_like(pred))
    assert isinstance(fit.scale, np.ndarray)
    np.testing.assert_allclose(fit.scale, scales, rtol=1e-12)
    np.testing.assert_allclose(fit.shift, shifts, rtol=1e-12)
    np.testing.assert_allclose(fit.aligned, reference, rtol=1e-12)
    assert fit.valid.all()


def test_alignment_ignores_masked_outliers():
    pred, reference, scales, shifts = _depth_pair(1)
    corrupted = reference.copy()
    weight = np.ones_like(pred)
    corrupted[:, :3, :5] = 1e4  # e.g. a screw the CAD does not have
    corrupted[0, 5, 5] = np.nan  # and a ray that missed the mesh
    weight[:, :3, :5] = 0.0
    weight[0, 5, 5] = 0.0
    fit = align_scale_shift(pred, corrupted, weight)
    np.testing.assert_allclose(fit.scale, scales, rtol=1e-12)
    np.testing.assert_allclose(fit.shift, shifts, rtol=1e-12)


def test_huber_reweighting_resists_unmasked_outliers():
    pred, reference, scales, shifts = _depth_pair(2)
    corrupted = reference.copy()
    corrupted[:, :2, :4] += 80.0
    weight = np.ones_like(pred)
    plain = align_scale_shift(pred, corrupted, weight)
    robust = align_scale_shift(pred, corrupted, weight, huber_mm=1.0, iterations=30)
    plain_err = np.abs(plain.shift - shifts)
    robust_err = np.abs(robust.shift - shifts)
    assert np.all(robust_err < 0.2 * plain_err)


def test_weights_are_a_weighted_least_squares():
    rng = np.random.default_rng(3)
    pred = rng.normal(size=(1, 50))
    reference = 2.0 * pred + 1.0 + rng.normal(scale=0.1, size=(1, 50))
    weight = rng.uniform(0.1, 1.0, (1, 50))
    fit = align_scale_shift(pred, reference, weight)
    sw = np.sqrt(weight[0])
    design = np.stack([pred[0], np.ones(50)], axis=1) * sw[:, None]
    (scale, shift), *_ = np.linalg.lstsq(design, reference[0] * sw, rcond=None)
    np.testing.assert_allclose([fit.scale[0], fit.shift[0]], [scale, shift], rtol=1e-10)


def test_degenerate_alignment_is_flagged_not_raised():
    pred = np.full((2, 4, 4), 0.3)
    reference = np.full((2, 4, 4), 300.0)
    weight = np.ones_like(pred)
    weight[1] = 0.0
    fit = align_scale_shift(pred, reference, weight)
    assert not fit.valid.any()
    assert fit.scale.tolist() == [1.0, 1.0]
    np.testing.assert_allclose(fit.shift, [299.7, 0.0])


def test_alignment_bad_input():
    with pytest.raises(ValueError, match="shapes must match"):
        align_scale_shift(np.zeros((1, 3)), np.zeros((1, 4)), np.ones((1, 3)))
    with pytest.raises(ValueError, match=">= 0"):
        align_scale_shift(np.zeros((1, 3)), np.zeros((1, 3)), -np.ones((1, 3)))
    with pytest.raises(ValueError, match="batch"):
        align_scale_shift(np.zeros(3), np.zeros(3), np.ones(3))
    with pytest.raises(ValueError, match="finite"):
        align_scale_shift(np.zeros((1, 3)), np.array([[1.0, np.nan, 2.0]]), np.ones((1, 3)))


def test_aligned_l1_is_invariant_to_scale_shift_and_units():
    g = torch.Generator().manual_seed(0)
    target = 300.0 + 5.0 * torch.rand(2, 1, 8, 8, generator=g, dtype=torch.float64)
    mask = torch.ones(2, 1, 8, 8)
    exact = aligned_depth_l1(0.01 * target - 2.0, target, mask)
    assert float(exact) < 1e-9
    noisy = target + torch.randn(2, 1, 8, 8, generator=g, dtype=torch.float64)
    loss = aligned_depth_l1(noisy, target, mask)
    assert float(loss) > 0.01
    torch.testing.assert_close(aligned_depth_l1(noisy / 1000, target / 1000, mask), loss)
    torch.testing.assert_close(aligned_depth_l1(-3 * noisy + 7, target, mask), loss)


def test_aligned_l1_masks_and_gradients():
    g = torch.Generator().manual_seed(1)
    target = torch.rand(1, 1, 6, 6, generator=g)
    target_nan = target.clone()
    target_nan[..., :2, :] = float("nan")
    mask = torch.ones(1, 1, 6, 6)
    mask[..., :2, :] = 0
    pred = torch.rand(1, 1, 6, 6, generator=g, requires_grad=True)
    loss = aligned_depth_l1(pred, target_nan, mask)
    torch.testing.assert_close(loss, aligned_depth_l1(pred, target, mask))
    loss.backward()
    assert torch.isfinite(pred.grad).all()
    assert torch.count_nonzero(pred.grad[..., 2:, :]) > 0
    assert torch.count_nonzero(pred.grad[..., :2, :]) == 0
    empty = aligned_depth_l1(pred, target, torch.zeros_like(mask))
    assert float(empty.detach()) == 0.0 and empty.requires_grad


def test_sample_weight_factors():
    c = np.array([1.0, 0.5, 1.0, 1.0, 1.0])
    theta = np.deg2rad([0.0, 0.0, 60.0, 85.0, 0.0])
    kappa = np.array([1.0, 1.0, 1.0, 1.0, 2.0])
    w = depth_sample_weight(c, theta, kappa)
    np.testing.assert_allclose(w, [1.0, 0.5, 0.25, 0.0, 0.25], atol=1e-12)
    assert depth_sample_weight(c, theta).tolist()[4] == 1.0  # no triangulation: factor 1
    gated = depth_sample_weight(c, theta, min_confidence=0.6)
    assert gated[1] == 0.0
    as_tensor = depth_sample_weight(
        torch.tensor(c, dtype=torch.float32), torch.tensor(theta, dtype=torch.float32)
    )
    assert as_tensor.dtype == torch.float32


def test_sample_weight_is_monotone_and_bounded():
    rng = np.random.default_rng(4)
    c = rng.uniform(0, 1, 200)
    theta = rng.uniform(0, np.pi / 2, 200)
    kappa = rng.uniform(1, 20, 200)
    w = depth_sample_weight(c, theta, kappa)
    assert np.all((w >= 0) & (w <= 1))
    assert np.all(depth_sample_weight(np.minimum(c + 0.1, 1), theta, kappa) >= w)
    assert np.all(depth_sample_weight(c, theta, kappa * 2) <= w)
    assert np.all(depth_sample_weight(c, np.minimum(theta + 0.1, np.pi / 2), kappa) <= w + 1e-12)


def test_sample_weight_bad_input():
    with pytest.raises(ValueError, match="confidence"):
        depth_sample_weight(np.array([1.5]), np.array([0.0]))
    with pytest.raises(ValueError, match="condition_number"):
        depth_sample_weight(np.array([0.5]), np.array([0.0]), np.array([0.5]))
    with pytest.raises(ValueError, match="shapes"):
        depth_sample_weight(np.array([0.5, 0.5]), np.array([0.0]))
