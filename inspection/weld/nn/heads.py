"""Output heads on the shared decoder feature: class logits and single-image depth."""

from __future__ import annotations

from torch import nn

__all__ = ["SegmentationHead", "DepthHead"]


class SegmentationHead(nn.Sequential):
    """3x3 convolution to ``num_classes`` logits (background, scratch, missing weld)."""

    def __init__(self, in_channels: int, num_classes: int = 3) -> None:
        super().__init__(nn.Conv2d(in_channels, num_classes, 3, padding=1))


class DepthHead(nn.Sequential):
    """3x3 conv-ReLU then 1x1 conv to one channel of relative (affine-invariant) depth.

    The output has no fixed scale or offset: monocular depth is only defined up to an affine
    map, which :func:`inspection.weld.nn.depth.align_scale_shift` fixes against the CAD
    ray-cast depth. It is therefore linear (no softplus): a sign or offset would be arbitrary.
    """

    def __init__(self, in_channels: int, hidden: int = 16) -> None:
        super().__init__(
            nn.Conv2d(in_channels, hidden, 3, padding=1),
            nn.ReLU(inplace=True),
            nn.Conv2d(hidden, 1, 1),
        )
