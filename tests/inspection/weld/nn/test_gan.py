"""Patch conditional GAN: networks, losses and the training step."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from inspection.weld.nn import (
    GanBatch,
    PatchDiscriminator,
    PatchGenerator,
    discriminator_loss,
    gan_train_step,
    generate_defect,
    generator_adversarial_loss,
    low_frequency_l1,
    outside_mask_l1,
)


def _batch(size: int = 32, n: int = 2, seed: int = 0) -> GanBatch:
    g = torch.Generator().manual_seed(seed)
    yy, xx = torch.meshgrid(torch.linspace(0, 1, size), torch.linspace(0, 1, size), indexing="ij")
    shading = (0.3 + 0.4 * xx * yy).expand(n, 3, size, size)
    clean = (shading + 0.02 * torch.randn(n, 3, size, size, generator=g)).clamp(0, 1)
    mask = torch.zeros(n, 1, size, size)
    mask[:, :, size // 2 - 1 : size // 2 + 2, 4:-4] = 1.0
    real = clean.clone()
    real[:, :, size // 2 - 1 : size // 2 + 2, 4:-4] += 0.3
    return GanBatch(clean, mask, real.clamp(0, 1), mask.clone())


@pytest.mark.parametrize("size", [32, 64, 37])
def test_generator_starts_as_identity_and_keeps_range(size):
    torch.manual_seed(0)
    batch = _batch(size)
    with torch.no_grad():
        out = PatchGenerator(width=8)(batch.clean, batch.mask)
    assert out.shape == batch.clean.shape
    assert float(out.min()) > 0 and float(out.max()) < 1
    torch.testing.assert_close(out, batch.clean.clamp(1e-3, 1 - 1e-3), atol=1e-5, rtol=1e-5)


@pytest.mark.parametrize(("size", "cells"), [(32, 6), (64, 14)])
def test_discriminator_patch_grid(size, cells):
    batch = _batch(size)
    logits = PatchDiscriminator(width=8)(batch.real, batch.real_mask)
    assert logits.shape == (2, 1, cells, cells)
    with pytest.raises(ValueError, match="16x16"):
        PatchDiscriminator(width=8)(batch.real[..., :8, :8], batch.real_mask[..., :8, :8])


def test_adversarial_losses_known_values():
    real, fake = torch.tensor([2.0, 0.5]), torch.tensor([-2.0, 0.0])
    assert float(discriminator_loss(real, fake, "hinge")) == pytest.approx(0.25 + 0.5)
    assert float(discriminator_loss(real, fake, "lsgan")) == pytest.approx(0.5 * (0.625 + 2.0))
    assert float(generator_adversarial_loss(fake, "hinge")) == pytest.approx(1.0)
    assert float(generator_adversarial_loss(fake, "lsgan")) == pytest.approx(0.5 * 5.0)
    with pytest.raises(ValueError, match="hinge, lsgan"):
        discriminator_loss(real, fake, "wgan")


def test_outside_and_low_frequency_terms():
    batch = _batch(32)
    changed = batch.clean.clone()
    changed[:, :, 15:18, 4:-4] = 1.0  # only under the mask
    assert float(outside_mask_l1(changed, batch.clean, batch.mask)) == 0.0
    shifted = batch.clean + 0.1
    assert float(outside_mask_l1(shifted, batch.clean, batch.mask)) == pytest.approx(0.1, abs=1e-5)
    g = torch.Generator().manual_seed(1)
    fine = batch.clean + 0.1 * torch.randn(batch.clean.shape, generator=g)
    assert float(low_frequency_l1(fine, batch.clean)) < 0.2 * float(
        low_frequency_l1(shifted, batch.clean)
    )


@pytest.mark.parametrize("kind", ["hinge", "lsgan"])
def test_train_step_changes_both_networks(kind):
    torch.manual_seed(0)
    gen, disc = PatchGenerator(width=8), PatchDiscriminator(width=8)
    opt_g = torch.optim.Adam(gen.parameters(), lr=1e-3)
    opt_d = torch.optim.Adam(disc.parameters(), lr=1e-3)
    g_before = [p.detach().clone() for p in gen.parameters()]
    d_before = [p.detach().clone() for p in disc.parameters()]
    losses = gan_train_step(gen, disc, opt_g, opt_d, _batch(32), kind=kind)
    assert set(losses) == {"d_loss", "g_loss", "g_adv", "g_outside", "g_low"}
    assert all(np.isfinite(v) for v in losses.values())
    assert any(not torch.equal(a, b) for a, b in zip(g_before, gen.parameters(), strict=True))
    assert any(not torch.equal(a, b) for a, b in zip(d_before, disc.parameters(), strict=True))


def test_generate_defect_on_an_image_region():
    gen = PatchGenerator(width=8)
    clean = np.random.default_rng(0).integers(20, 230, (50, 70, 3), dtype=np.uint8)
    mask = np.zeros((50, 70), bool)
    mask[20:23, 5:60] = True
    out = generate_defect(gen, clean, mask)
    assert out.shape == clean.shape and out.dtype == np.uint8
    assert np.abs(out.astype(int) - clean).max() <= 1  # untrained generator = identity
    assert gen.training
    with pytest.raises(ValueError, match="mask has shape"):
        generate_defect(gen, clean, mask[:10])
