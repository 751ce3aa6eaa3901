"""Per-channel RGB normalisation with training statistics (weld paper, Section 3).

The paper normalises "input pixel intensities per channel using the mean and standard
deviation computed over the training area of interest", with no gamma correction. Float
images in this package are RGB in [0, 1] (``uint8 / 255``); the statistics are in the same
units. :class:`Normalize` keeps them as buffers, so they travel in every checkpoint.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np
import torch
from torch import nn

from inspection.weld.nn._checks import check_shape

__all__ = ["Normalize", "channel_stats", "normalize_rgb"]

_RGB_HINT = "pass RGB images as a float tensor (B, 3, H, W) with values in [0, 1]"


def channel_stats(
    images: Iterable[np.ndarray], masks: Iterable[np.ndarray] | None = None
) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """Mean and standard deviation of each RGB channel over training regions of interest.

    Parameters
    ----------
    images : iterable of ndarray of shape (H, W, 3), uint8
        Training ROIs, RGB. Sizes may differ between images.
    masks : iterable of ndarray of shape (H, W), bool, optional
        Pixels to count in each image (e.g. the weld-centred area of interest). All pixels
        when omitted.

    Returns
    -------
    mean, std : tuple of 3 float
        Per-channel statistics in [0, 1] units (intensity / 255), population std.

    Notes
    -----
    Streams the images with float64 sums, so it can run over a whole training set.
    """
    total = np.zeros(3, dtype=np.float64)
    total_sq = np.zeros(3, dtype=np.float64)
    count = 0
    mask_iter = iter(masks) if masks is not None else None
    for index, image in enumerate(images):
        image = np.asarray(image)
        if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
            raise ValueError(
                f"images[{index}] must be an (H, W, 3) uint8 RGB array, "
                f"got shape {image.shape} dtype {image.dtype}"
            )
        pixels = image.reshape(-1, 3)
        if mask_iter is not None:
            try:
                mask = np.asarray(next(mask_iter), dtype=bool)
            except StopIteration:
                raise ValueError(
                    f"masks has fewer entries than images (none for {index})"
                ) from None
            if mask.shape != image.shape[:2]:
                raise ValueError(
                    f"masks[{index}] has shape {mask.shape}, expected {image.shape[:2]}"
                )
            pixels = pixels[mask.ravel()]
        values = pixels.astype(np.float64) / 255.0
        total += values.sum(axis=0)
        total_sq += np.square(values).sum(axis=0)
        count += values.shape[0]
    if count == 0:
        raise ValueError("channel_stats needs at least one pixel (no images, or empty masks)")
    mean = total / count
    std = np.sqrt(np.maximum(total_sq / count - mean**2, 0.0))
    if np.any(std <= 0):
        raise ValueError(f"a channel is constant over the training pixels (std {std.tolist()})")
    return tuple(float(v) for v in mean), tuple(float(v) for v in std)  # type: ignore[return-value]


def normalize_rgb(rgb: torch.Tensor, mean: torch.Tensor, std: torch.Tensor) -> torch.Tensor:
    """``(rgb - mean) / std`` per channel.

    Parameters
    ----------
    rgb : Tensor of shape (B, 3, H, W), float
        RGB in [0, 1].
    mean, std : Tensor of shape (3,), float
        Per-channel statistics in [0, 1] units, e.g. from :func:`channel_stats`.

    Returns
    -------
    Tensor of shape (B, 3, H, W), same dtype as ``rgb``
    """
    check_shape(rgb, "rgb", "B 3 H W", _RGB_HINT)
    check_shape(mean, "mean", "3")
    check_shape(std, "std", "3")
    return (rgb - mean.to(rgb.dtype).view(1, 3, 1, 1)) / std.to(rgb.dtype).view(1, 3, 1, 1)


class Normalize(nn.Module):
    """:func:`normalize_rgb` with the statistics stored as (persistent) buffers.

    Parameters
    ----------
    mean, std : sequence of 3 float
        Per-channel statistics in [0, 1] units. The defaults (0.5, 0.25) are placeholders for
        an untrained model; set the training statistics with :meth:`set_stats`.
    """

    def __init__(
        self,
        mean: tuple[float, float, float] = (0.5, 0.5, 0.5),
        std: tuple[float, float, float] = (0.25, 0.25, 0.25),
    ) -> None:
        super().__init__()
        self.register_buffer("mean", torch.zeros(3))
        self.register_buffer("std", torch.ones(3))
        self.set_stats(mean, std)

    def set_stats(self, mean: Iterable[float], std: Iterable[float]) -> None:
        """Replace the statistics (e.g. with :func:`channel_stats` of the training set)."""
        mean_t = torch.as_tensor(list(mean), dtype=torch.float32)
        std_t = torch.as_tensor(list(std), dtype=torch.float32)
        if mean_t.shape != (3,) or std_t.shape != (3,):
            raise ValueError(
                f"mean and std need 3 values each, got {mean_t.tolist()}, {std_t.tolist()}"
            )
        if not torch.all(torch.isfinite(mean_t)) or not torch.all(std_t > 0):
            raise ValueError(
                f"mean must be finite and std positive, got {mean_t.tolist()}, {std_t.tolist()}"
            )
        self.mean.copy_(mean_t)
        self.std.copy_(std_t)

    def forward(self, rgb: torch.Tensor) -> torch.Tensor:
        return normalize_rgb(rgb, self.mean, self.std)
