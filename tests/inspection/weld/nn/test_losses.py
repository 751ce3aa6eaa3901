"""Eq. 3 cross-entropy and Eq. 4 cross-view KL consistency."""

from __future__ import annotations

import pytest
import torch

from inspection.weld.nn import (
    CrossViewKL,
    PixelCrossEntropy,
    cross_view_kl,
    identity_grid,
    pixel_cross_entropy,
    pixel_to_grid,
    segmentation_objective,
    soft_dice_loss,
    warp_to_view,
)


def _two_views(seed: int) -> tuple[torch.Tensor, ...]:
    """Logits and labels of two 2 x 6 x 6 views: la, lb, ta, tb."""
    g = torch.Generator().manual_seed(seed)
    la, lb = torch.randn(2, 3, 6, 6, generator=g), torch.randn(2, 3, 6, 6, generator=g)
    ta = torch.randint(0, 3, (2, 6, 6), generator=g)
    tb = torch.randint(0, 3, (2, 6, 6), generator=g)
    return la, lb, ta, tb


def _probs(*shape: int, seed: int = 0, dtype=torch.float32) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return torch.randn(*shape, generator=g, dtype=dtype).mul(2).softmax(dim=1)


# --- Eq. 3 -----------------------------------------------------------------------------


def test_cross_entropy_equals_definition():
    g = torch.Generator().manual_seed(0)
    logits = torch.randn(2, 3, 5, 7, generator=g)
    target = torch.randint(0, 3, (2, 5, 7), generator=g)
    log_p = logits.log_softmax(dim=1).gather(1, target[:, None])[:, 0]
    torch.testing.assert_close(pixel_cross_entropy(logits, target), -log_p.mean())


def test_weighted_cross_entropy_with_ignored_pixels():
    g = torch.Generator().manual_seed(1)
    logits = torch.randn(2, 3, 4, 6, generator=g)
    target = torch.randint(0, 3, (2, 4, 6), generator=g)
    target[0, 0, :3] = 255
    weights = torch.tensor([0.2, 3.0, 5.0])
    keep = target != 255
    safe = torch.where(keep, target, torch.zeros_like(target))
    nll = -logits.log_softmax(dim=1).gather(1, safe[:, None])[:, 0]
    w = weights[safe] * keep
    expected = (w * nll).sum() / w.sum()
    torch.testing.assert_close(pixel_cross_entropy(logits, target, class_weights=weights), expected)
    module = PixelCrossEntropy(class_weights=weights)
    torch.testing.assert_close(module(logits, target), expected)
    torch.testing.assert_close(
        pixel_cross_entropy(logits, target, class_weights=weights),
        torch.nn.functional.cross_entropy(logits, target, weight=weights, ignore_index=255),
    )


def test_cross_entropy_bad_input():
    with pytest.raises(TypeError, match="integer"):
        pixel_cross_entropy(torch.zeros(1, 3, 2, 2), torch.zeros(1, 2, 2))
    with pytest.raises(ValueError, match="disagree"):
        pixel_cross_entropy(torch.zeros(1, 3, 2, 2), torch.zeros(1, 2, 3, dtype=torch.long))


# --- grids -----------------------------------------------------------------------------


def test_pixel_centres_sample_exact_values():
    image = torch.arange(12.0).view(1, 1, 3, 4)
    uv = torch.tensor([[[[3.0, 2.0], [0.0, 0.0], [1.0, 2.0]]]])  # (u, v) = (col, row)
    values = warp_to_view(image, pixel_to_grid(uv, 3, 4))
    torch.testing.assert_close(values.flatten(), torch.tensor([11.0, 0.0, 9.0]), atol=1e-5, rtol=0)


def test_identity_grid_reproduces_the_view():
    probs = _probs(2, 3, 6, 9)
    torch.testing.assert_close(warp_to_view(probs, identity_grid(2, 6, 9)), probs)


# --- Eq. 4 -----------------------------------------------------------------------------


def test_kl_is_zero_for_consistent_views_under_identity():
    probs = _probs(2, 3, 8, 8)
    visible = torch.ones(2, 8, 8, dtype=torch.bool)
    for symmetric in (False, True):
        loss = cross_view_kl(
            probs, probs.clone(), identity_grid(2, 8, 8), visible, symmetric=symmetric
        )
        assert abs(float(loss)) < 1e-6


def test_kl_is_zero_for_consistent_views_under_a_known_warp():
    # View B is view A mirrored left-right and shifted down by one row.
    probs_a = _probs(1, 3, 6, 10, seed=3)
    probs_b = torch.zeros(1, 3, 6, 10)
    probs_b[:, :, 1:, :] = probs_a[:, :, :-1, :].flip(-1)
    probs_b[:, :, 0, :] = 1.0 / 3.0
    rows, cols = torch.meshgrid(torch.arange(6.0), torch.arange(10.0), indexing="ij")
    uv_in_a = torch.stack([9.0 - cols, rows - 1.0], dim=-1)[None]
    grid = pixel_to_grid(uv_in_a, 6, 10)
    visible = torch.ones(1, 6, 10)
    loss = cross_view_kl(probs_a, probs_b, grid, visible)  # row 0 maps outside A: excluded
    assert abs(float(loss)) < 1e-6
    wrong = cross_view_kl(probs_a, probs_a, grid, visible)
    assert float(wrong) > 0.01


def test_kl_is_positive_for_inconsistent_views():
    a, b = _probs(2, 3, 5, 5, seed=1), _probs(2, 3, 5, 5, seed=2)
    loss = cross_view_kl(a, b, identity_grid(2, 5, 5), torch.ones(2, 5, 5))
    assert float(loss) > 0.0
    expected = (a * (a.log() - b.log())).sum(dim=1).mean()
    torch.testing.assert_close(loss, expected, rtol=1e-4, atol=1e-6)


def test_masked_pixels_do_not_contribute():
    a, b = _probs(1, 3, 6, 6, seed=4), _probs(1, 3, 6, 6, seed=5)
    visible = torch.zeros(1, 6, 6, dtype=torch.bool)
    visible[:, :3] = True
    grid = identity_grid(1, 6, 6)
    before = cross_view_kl(a, b, grid, visible)
    changed = b.clone()
    changed[:, :, 3:] = _probs(1, 3, 3, 6, seed=9)
    assert torch.equal(cross_view_kl(a, changed, grid, visible), before)
    nothing = cross_view_kl(a, b, grid, torch.zeros(1, 6, 6))
    assert float(nothing) == 0.0


def test_kl_gradcheck_and_stop_gradient():
    a = _probs(1, 3, 3, 4, seed=6, dtype=torch.float64).requires_grad_()
    b = _probs(1, 3, 3, 4, seed=7, dtype=torch.float64).requires_grad_()
    grid = identity_grid(1, 3, 4, dtype=torch.float64) * 0.9
    visible = torch.rand(1, 3, 4, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    for symmetric in (False, True):
        assert torch.autograd.gradcheck(
            lambda pa, pb, s=symmetric: cross_view_kl(
                pa, pb, grid, visible, symmetric=s, stop_gradient=False
            ),
            (a, b),
        )
    # Eq. 4 with a stop-gradient: only view B is pulled; symmetric: both are.
    grad_a, grad_b = torch.autograd.grad(
        cross_view_kl(a, b, grid, visible), (a, b), allow_unused=True
    )
    assert grad_a is None and torch.count_nonzero(grad_b) > 0
    grad_a, grad_b = torch.autograd.grad(cross_view_kl(a, b, grid, visible, symmetric=True), (a, b))
    assert torch.count_nonzero(grad_a) > 0 and torch.count_nonzero(grad_b) > 0


def test_kl_module_matches_function():
    a, b = _probs(2, 3, 5, 5, seed=1), _probs(2, 3, 5, 5, seed=2)
    grid, visible = identity_grid(2, 5, 5), torch.ones(2, 5, 5)
    torch.testing.assert_close(
        CrossViewKL(symmetric=True)(a, b, grid, visible),
        cross_view_kl(a, b, grid, visible, symmetric=True),
    )


def test_kl_views_of_different_size():
    a, b = _probs(1, 3, 8, 12), _probs(1, 3, 4, 6)
    loss = cross_view_kl(a, b, identity_grid(1, 4, 6), torch.ones(1, 4, 6))
    assert torch.isfinite(loss) and float(loss) > 0


def test_kl_bad_shapes_name_the_argument():
    a = _probs(1, 3, 4, 4)
    with pytest.raises(ValueError, match="grid_b_to_a"):
        cross_view_kl(a, a, torch.zeros(1, 4, 4, 3), torch.ones(1, 4, 4))
    with pytest.raises(ValueError, match="visible_b: 5"):
        cross_view_kl(a, a, identity_grid(1, 4, 4), torch.ones(1, 4, 5))
    with pytest.raises(ValueError, match="classes"):
        cross_view_kl(a, _probs(1, 2, 4, 4), identity_grid(1, 4, 4), torch.ones(1, 4, 4))


def test_total_objective_is_ce_plus_lambda_kl():
    la, lb, ta, tb = _two_views(seed=2)
    grid, visible = identity_grid(2, 6, 6), torch.ones(2, 6, 6)
    terms = segmentation_objective(la, ta, lb, tb, grid, visible, lambda_cv=0.7)
    ce = 0.5 * (pixel_cross_entropy(la, ta) + pixel_cross_entropy(lb, tb))
    cv = cross_view_kl(la.softmax(1), lb.softmax(1), grid, visible, symmetric=True)
    torch.testing.assert_close(terms.ce, ce)
    torch.testing.assert_close(terms.cv, cv)
    torch.testing.assert_close(terms.total, ce + 0.7 * cv)
    single = segmentation_objective(la, ta)
    assert float(single.cv) == 0.0
    with pytest.raises(ValueError, match="together"):
        segmentation_objective(la, ta, lb, tb, grid, None)


# --- Dice term (not in the paper) --------------------------------------------------------


def _confident_logits(labels: torch.Tensor, margin: float = 30.0) -> torch.Tensor:
    return torch.nn.functional.one_hot(labels, 3).permute(0, 3, 1, 2).float() * margin


def test_soft_dice_known_answers():
    target = torch.zeros(1, 4, 4, dtype=torch.long)
    target[0, 1, 1:3] = 1  # 2 scratch pixels
    target[0, 3, 0] = 2  # 1 missing-weld pixel
    # a perfect, confident prediction: 1 - (2n + 1) / (2n + 1) = 0 for both classes
    assert float(soft_dice_loss(_confident_logits(target), target)) == pytest.approx(0.0, abs=1e-6)
    # predicting background everywhere: 1 - 1 / (n + 1) per class, mean of 2/3 and 1/2
    none = _confident_logits(torch.zeros_like(target))
    assert float(soft_dice_loss(none, target)) == pytest.approx((2 / 3 + 1 / 2) / 2, abs=1e-6)
    # with smooth -> 0 the loss is 1 - 2|P n G| / (|P| + |G|): half the scratch found
    half = target.clone()
    half[0, 1, 2] = 0
    loss = soft_dice_loss(_confident_logits(half), target, classes=(1,), smooth=1e-9)
    assert float(loss) == pytest.approx(1 - 2 * 1 / (1 + 2), abs=1e-6)


def test_soft_dice_skips_absent_classes_and_ignored_pixels():
    target = torch.zeros(1, 3, 3, dtype=torch.long)
    assert float(soft_dice_loss(torch.randn(1, 3, 3, 3), target)) == 0.0
    target[0, 0, 0] = 1
    logits = _confident_logits(target)
    logits[0, 1, 2, 2] = 60.0  # a confident false scratch pixel ...
    wrong = float(soft_dice_loss(logits, target, classes=(1,)))
    assert wrong > 0.2
    ignored = target.clone()
    ignored[0, 2, 2] = 255  # ... on a pixel nobody labelled costs nothing
    assert float(soft_dice_loss(logits, ignored, classes=(1,))) == pytest.approx(0.0, abs=1e-6)
    with pytest.raises(TypeError, match="integer"):
        soft_dice_loss(logits, target.float())


def test_soft_dice_gradient_raises_missed_class():
    target = torch.zeros(1, 5, 5, dtype=torch.long)
    target[0, 2, :] = 1
    logits = torch.zeros(1, 3, 5, 5, requires_grad=True)
    soft_dice_loss(logits, target).backward()
    # descending the loss raises the scratch logit on scratch pixels, lowers it elsewhere
    assert bool((logits.grad[0, 1, 2] < 0).all())
    assert bool((logits.grad[0, 1, 0] > 0).all())


def test_objective_adds_weighted_dice_only_when_asked():
    la, lb, ta, tb = _two_views(seed=3)
    plain = segmentation_objective(la, ta, lb, tb, lambda_cv=0.0)
    assert plain.dice is None
    terms = segmentation_objective(la, ta, lb, tb, lambda_cv=0.0, lambda_dice=0.5)
    dice = 0.5 * (soft_dice_loss(la, ta) + soft_dice_loss(lb, tb))
    torch.testing.assert_close(terms.dice, dice)
    torch.testing.assert_close(terms.total, plain.total + 0.5 * dice)
