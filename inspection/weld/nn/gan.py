"""Patch-based conditional GAN for synthetic weld-defect appearance (weld paper, Section 3).

"The generator takes the clean metal patch and its binary defect mask, and produces a new
patch that preserves background illumination and large-scale shading while replacing
high-frequency structure along the mask with realistic scratch or missing-weld texture."

- :class:`PatchGenerator` -- a small U-Net on (clean RGB, mask). Its output is the clean
  patch plus a residual in logit space, ``sigmoid(logit(clean) + delta)``, with the last
  layer zero-initialised: it starts as the identity, and the shading is preserved by
  construction unless the losses ask otherwise.
- :class:`PatchDiscriminator` -- a PatchGAN (Isola et al. 2017) with spectral norm
  (Miyato et al. 2018), conditioned on the mask: it judges (patch, mask) pairs.
- Losses: hinge (default) or least-squares adversarial terms, an L1 term that keeps pixels
  outside the (dilated) mask equal to the clean patch, and an L1 term between the low-pass
  filtered output and clean patch that keeps the large-scale shading everywhere.
- :func:`gan_train_step` -- one discriminator and one generator update.

Patches are float RGB in [0, 1], (B, 3, h, w) with h, w typically 32 or 64; masks are
(B, 1, h, w) in {0, 1}.
"""

from __future__ import annotations

import math
from typing import Literal, NamedTuple

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn
from torch.nn.utils.parametrizations import spectral_norm

from inspection.weld.nn._checks import check_same_batch, check_shape

__all__ = [
    "GanBatch",
    "PatchDiscriminator",
    "PatchGenerator",
    "discriminator_loss",
    "gan_train_step",
    "generate_defect",
    "generator_adversarial_loss",
    "low_frequency_l1",
    "outside_mask_l1",
]

GanLoss = Literal["hinge", "lsgan"]
_PATCH_HINT = "patches are float RGB (B, 3, h, w) in [0, 1] and masks (B, 1, h, w) in {0, 1}"


def _check_patch_pair(rgb: torch.Tensor, mask: torch.Tensor, rgb_name: str, mask_name: str) -> None:
    sizes = check_shape(rgb, rgb_name, "B 3 h w", _PATCH_HINT)
    msizes = check_shape(mask, mask_name, "B 1 h w", _PATCH_HINT)
    check_same_batch({rgb_name: sizes, mask_name: msizes}, "B h w")


def _norm_act(channels: int) -> list[nn.Module]:
    return [nn.InstanceNorm2d(channels, affine=True), nn.LeakyReLU(0.2, inplace=True)]


class PatchGenerator(nn.Module):
    """Small U-Net: (clean RGB, mask) -> defect RGB; two downsamplings, any patch size.

    Parameters
    ----------
    width : int
        Channels of the first level (then 2x, 4x).
    """

    def __init__(self, width: int = 32) -> None:
        super().__init__()
        w = width
        self.enc0 = nn.Sequential(nn.Conv2d(4, w, 3, padding=1), nn.LeakyReLU(0.2, inplace=True))
        self.enc1 = nn.Sequential(nn.Conv2d(w, 2 * w, 4, stride=2, padding=1), *_norm_act(2 * w))
        self.enc2 = nn.Sequential(
            nn.Conv2d(2 * w, 4 * w, 4, stride=2, padding=1), *_norm_act(4 * w)
        )
        self.mid = nn.Sequential(nn.Conv2d(4 * w, 4 * w, 3, padding=1), *_norm_act(4 * w))
        self.dec1 = nn.Sequential(nn.Conv2d(4 * w + 2 * w, 2 * w, 3, padding=1), *_norm_act(2 * w))
        self.dec0 = nn.Sequential(
            nn.Conv2d(2 * w + w, w, 3, padding=1), nn.LeakyReLU(0.2, inplace=True)
        )
        self.out = nn.Conv2d(w, 3, 3, padding=1)
        nn.init.zeros_(self.out.weight)
        nn.init.zeros_(self.out.bias)

    def forward(self, clean: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """Defect patch for a clean patch and its mask.

        Parameters
        ----------
        clean : Tensor of shape (B, 3, h, w), float in [0, 1]
        mask : Tensor of shape (B, 1, h, w), float in {0, 1}

        Returns
        -------
        Tensor of shape (B, 3, h, w), float in (0, 1)
        """
        _check_patch_pair(clean, mask, "clean", "mask")
        h, w = clean.shape[-2:]
        pad_h, pad_w = (-h) % 4, (-w) % 4
        x = torch.cat([clean, mask.to(clean.dtype)], dim=1)
        if pad_h or pad_w:
            x = F.pad(x, (0, pad_w, 0, pad_h), mode="replicate")
        e0 = self.enc0(x)
        e1 = self.enc1(e0)
        e2 = self.mid(self.enc2(e1))
        d1 = self.dec1(
            torch.cat(
                [F.interpolate(e2, size=e1.shape[-2:], mode="bilinear", align_corners=False), e1], 1
            )
        )
        d0 = self.dec0(
            torch.cat(
                [F.interpolate(d1, size=e0.shape[-2:], mode="bilinear", align_corners=False), e0], 1
            )
        )
        delta = self.out(d0)[..., :h, :w]
        return torch.sigmoid(torch.logit(clean.clamp(1e-3, 1 - 1e-3)) + delta)


class PatchDiscriminator(nn.Module):
    """PatchGAN on (RGB, mask): one real/fake logit per ~34 px receptive field.

    Parameters
    ----------
    width : int
        Channels of the first layer (then 2x, 4x).

    Notes
    -----
    ``forward(rgb (B,3,h,w), mask (B,1,h,w)) -> (B, 1, h/4 - 2, w/4 - 2)`` logits for
    h, w >= 16 (6x6 for 32x32 patches, 14x14 for 64x64).
    """

    def __init__(self, width: int = 32) -> None:
        super().__init__()
        w = width
        self.layers = nn.Sequential(
            spectral_norm(nn.Conv2d(4, w, 4, stride=2, padding=1)),
            nn.LeakyReLU(0.2, inplace=True),
            spectral_norm(nn.Conv2d(w, 2 * w, 4, stride=2, padding=1)),
            nn.LeakyReLU(0.2, inplace=True),
            spectral_norm(nn.Conv2d(2 * w, 4 * w, 4, stride=1, padding=1)),
            nn.LeakyReLU(0.2, inplace=True),
            spectral_norm(nn.Conv2d(4 * w, 1, 4, stride=1, padding=1)),
        )

    def forward(self, rgb: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        _check_patch_pair(rgb, mask, "rgb", "mask")
        if min(rgb.shape[-2:]) < 16:
            raise ValueError(
                f"PatchDiscriminator needs patches of at least 16x16, got {tuple(rgb.shape[-2:])}"
            )
        return self.layers(torch.cat([rgb, mask.to(rgb.dtype)], dim=1))


def discriminator_loss(
    real_logits: torch.Tensor, fake_logits: torch.Tensor, kind: GanLoss = "hinge"
) -> torch.Tensor:
    """Discriminator loss: hinge ``E[relu(1 - D(real))] + E[relu(1 + D(fake))]`` or
    least squares ``0.5 (E[(D(real) - 1)^2] + E[D(fake)^2])`` (Mao et al. 2017)."""
    if kind == "hinge":
        return F.relu(1.0 - real_logits).mean() + F.relu(1.0 + fake_logits).mean()
    if kind == "lsgan":
        return 0.5 * ((real_logits - 1.0).square().mean() + fake_logits.square().mean())
    raise ValueError(f"unknown GAN loss {kind!r}; valid: hinge, lsgan")


def generator_adversarial_loss(fake_logits: torch.Tensor, kind: GanLoss = "hinge") -> torch.Tensor:
    """Generator's adversarial term: hinge ``-E[D(fake)]`` or least squares
    ``0.5 E[(D(fake) - 1)^2]``."""
    if kind == "hinge":
        return -fake_logits.mean()
    if kind == "lsgan":
        return 0.5 * (fake_logits - 1.0).square().mean()
    raise ValueError(f"unknown GAN loss {kind!r}; valid: hinge, lsgan")


def outside_mask_l1(
    generated: torch.Tensor, clean: torch.Tensor, mask: torch.Tensor, *, margin_px: int = 2
) -> torch.Tensor:
    """Mean absolute difference outside the mask dilated by ``margin_px`` (a square).

    Parameters
    ----------
    generated, clean : Tensor of shape (B, 3, h, w)
    mask : Tensor of shape (B, 1, h, w)
    margin_px : int
        The defect may change pixels this close to the mask (soft edges).

    Returns
    -------
    Tensor of shape (); 0 when the dilated mask covers everything.
    """
    _check_patch_pair(generated, mask, "generated", "mask")
    _check_patch_pair(clean, mask, "clean", "mask")
    grown = (
        F.max_pool2d(mask.to(generated.dtype), 2 * margin_px + 1, stride=1, padding=margin_px)
        if margin_px > 0
        else mask.to(generated.dtype)
    )
    outside = 1.0 - grown
    denom = outside.sum() * 3
    return ((generated - clean).abs() * outside).sum() / denom.clamp_min(1.0)


def _gaussian_blur(x: torch.Tensor, sigma: float) -> torch.Tensor:
    """Separable Gaussian blur with replicate borders (kornia is not available here)."""
    radius = max(1, math.ceil(3 * sigma))
    t = torch.arange(-radius, radius + 1, dtype=x.dtype, device=x.device)
    kernel = torch.exp(-0.5 * (t / sigma) ** 2)
    kernel = kernel / kernel.sum()
    c = x.shape[1]
    x = F.pad(x, (radius, radius, radius, radius), mode="replicate")
    x = F.conv2d(x, kernel.view(1, 1, 1, -1).expand(c, 1, 1, -1), groups=c)
    return F.conv2d(x, kernel.view(1, 1, -1, 1).expand(c, 1, -1, 1), groups=c)


def low_frequency_l1(
    generated: torch.Tensor, clean: torch.Tensor, *, sigma_px: float = 4.0
) -> torch.Tensor:
    """Mean absolute difference of Gaussian-low-passed patches (keeps large-scale shading).

    Parameters
    ----------
    generated, clean : Tensor of shape (B, 3, h, w)
    sigma_px : float
        Gaussian sigma; structure finer than about this (the defect texture) is free.
    """
    check_shape(generated, "generated", "B 3 h w", _PATCH_HINT)
    check_shape(clean, "clean", "B 3 h w", _PATCH_HINT)
    return (_gaussian_blur(generated, sigma_px) - _gaussian_blur(clean, sigma_px)).abs().mean()


class GanBatch(NamedTuple):
    """One patch-GAN training batch.

    clean : (B, 3, h, w) float in [0, 1] -- defect-free patches to paint defects onto.
    mask : (B, 1, h, w) float {0, 1} -- the defect masks to paint (rasterised curves).
    real : (B', 3, h, w) float in [0, 1] -- real defect patches.
    real_mask : (B', 1, h, w) float {0, 1} -- their annotated masks.
    """

    clean: torch.Tensor
    mask: torch.Tensor
    real: torch.Tensor
    real_mask: torch.Tensor


def gan_train_step(
    generator: PatchGenerator,
    discriminator: PatchDiscriminator,
    opt_g: torch.optim.Optimizer,
    opt_d: torch.optim.Optimizer,
    batch: GanBatch,
    *,
    kind: GanLoss = "hinge",
    lambda_outside: float = 10.0,
    lambda_low: float = 10.0,
    margin_px: int = 2,
    sigma_px: float = 4.0,
) -> dict[str, float]:
    """One discriminator update, then one generator update.

    Generator objective: ``adv + lambda_outside * outside_mask_l1 + lambda_low *
    low_frequency_l1``.

    Returns
    -------
    dict
        ``d_loss``, ``g_loss`` (total), ``g_adv``, ``g_outside``, ``g_low`` as floats.
    """
    _check_patch_pair(batch.clean, batch.mask, "batch.clean", "batch.mask")
    _check_patch_pair(batch.real, batch.real_mask, "batch.real", "batch.real_mask")
    generator.train()
    discriminator.train()
    fake = generator(batch.clean, batch.mask)

    opt_d.zero_grad(set_to_none=True)
    d_loss = discriminator_loss(
        discriminator(batch.real, batch.real_mask), discriminator(fake.detach(), batch.mask), kind
    )
    d_loss.backward()
    opt_d.step()

    opt_g.zero_grad(set_to_none=True)
    adv = generator_adversarial_loss(discriminator(fake, batch.mask), kind)
    outside = outside_mask_l1(fake, batch.clean, batch.mask, margin_px=margin_px)
    low = low_frequency_l1(fake, batch.clean, sigma_px=sigma_px)
    g_loss = adv + lambda_outside * outside + lambda_low * low
    g_loss.backward()
    opt_g.step()
    return {
        "d_loss": float(d_loss.detach()),
        "g_loss": float(g_loss.detach()),
        "g_adv": float(adv.detach()),
        "g_outside": float(outside.detach()),
        "g_low": float(low.detach()),
    }


def generate_defect(generator: PatchGenerator, clean: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Run a trained generator on one image region (any size; the generator is convolutional).

    Parameters
    ----------
    clean : ndarray of shape (H, W, 3), uint8
        Clean RGB region.
    mask : ndarray of shape (H, W), bool or {0, 1}
        Defect mask.

    Returns
    -------
    ndarray of shape (H, W, 3), uint8
        The generated appearance, to be blended in with
        :func:`inspection.weld.nn.appearance.blend_defect`.
    """
    clean = np.asarray(clean)
    mask = np.asarray(mask)
    if clean.ndim != 3 or clean.shape[2] != 3 or clean.dtype != np.uint8:
        raise ValueError(
            f"clean must be an (H, W, 3) uint8 RGB array, got shape {clean.shape} dtype {clean.dtype}"
        )
    if mask.shape != clean.shape[:2]:
        raise ValueError(f"mask has shape {mask.shape}, expected {clean.shape[:2]}")
    was_training = generator.training
    generator.eval()
    try:
        with torch.inference_mode():
            x = torch.from_numpy(clean).permute(2, 0, 1)[None].float() / 255.0
            m = torch.from_numpy(mask.astype(np.float32))[None, None]
            y = generator(x, m)[0].permute(1, 2, 0).numpy()
    finally:
        generator.train(was_training)
    return np.clip(np.rint(y * 255.0), 0, 255).astype(np.uint8)
