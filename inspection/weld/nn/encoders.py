"""ResNet-style encoder built from BasicBlocks (He et al. 2016), written in plain torch.

torchvision and timm are not available in the plant image and no pretrained weights exist,
so the encoder is defined here. It differs from torchvision's ResNet in one deliberate way:
the stem is a stride-1 3x3 convolution instead of a stride-2 7x7 convolution and max-pool.
Scratches are 2-10 px wide at full resolution and the network sees the ROI at a reduced
scale, so the first skip connection must keep full (network input) resolution; a narrow
stride-1 stem is cheap enough to afford that.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from inspection.weld.nn._checks import check_shape

__all__ = ["BasicBlock", "ResNetEncoder"]


def _conv_bn(in_ch: int, out_ch: int, kernel: int, stride: int) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(in_ch, out_ch, kernel, stride=stride, padding=kernel // 2, bias=False),
        nn.BatchNorm2d(out_ch),
    )


class BasicBlock(nn.Module):
    """Two 3x3 conv-BN layers with an identity (or projection) shortcut.

    A downsampling block's shortcut is 2x2 average pooling then a 1x1 conv-BN ("ResNet-D",
    He et al. 2019, Bag of Tricks) instead of a stride-2 1x1 conv: the strided 1x1 conv reads
    only one pixel in four, so a 1 px scratch can fall between its samples. (It also avoids
    a crash of torch 2.13's CPU backward for stride-2 1x1 convolutions on channels-last
    tensors.)

    Parameters
    ----------
    in_channels, out_channels : int
    stride : int
        1, or 2 for the first block of a stage (halves H and W).
    """

    def __init__(self, in_channels: int, out_channels: int, stride: int = 1) -> None:
        super().__init__()
        self.conv1 = _conv_bn(in_channels, out_channels, 3, stride)
        self.conv2 = _conv_bn(out_channels, out_channels, 3, 1)
        self.act = nn.ReLU(inplace=True)
        if stride != 1 or in_channels != out_channels:
            pool: list[nn.Module] = []
            if stride != 1:
                pool = [nn.AvgPool2d(stride, stride, ceil_mode=True, count_include_pad=False)]
            self.shortcut: nn.Module = nn.Sequential(
                *pool, _conv_bn(in_channels, out_channels, 1, 1)
            )
        else:
            self.shortcut = nn.Identity()
        # Zero-init the last BN of the residual branch (Goyal et al. 2017): each block starts
        # as the identity, which makes small from-scratch networks train faster and steadier.
        nn.init.zeros_(self.conv2[1].weight)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.act(self.conv2(self.act(self.conv1(x))) + self.shortcut(x))


class ResNetEncoder(nn.Module):
    """Stride-1 stem followed by stages of BasicBlocks, each stage halving the resolution.

    Parameters
    ----------
    in_channels : int
        3 for RGB.
    stem_width : int
        Channels of the stride-1 stem.
    widths : sequence of int
        Channels of each stage.
    depths : sequence of int
        BasicBlocks per stage (same length as ``widths``).

    Notes
    -----
    ``forward`` takes ``(B, in_channels, H, W)`` with H and W multiples of
    :attr:`output_stride` (the model pads to it) and returns the list of feature maps
    ``[stem (stride 1), stage 1 (stride 2), ..., stage n (stride 2**n)]`` with channels
    :attr:`out_channels`.
    """

    def __init__(
        self,
        in_channels: int = 3,
        stem_width: int = 8,
        widths: Sequence[int] = (16, 32, 64, 96),
        depths: Sequence[int] = (1, 1, 1, 1),
    ) -> None:
        super().__init__()
        if len(widths) != len(depths) or not widths:
            raise ValueError(
                f"widths {tuple(widths)} and depths {tuple(depths)} must be non-empty and the same length"
            )
        if min(depths) < 1 or min(widths) < 1 or stem_width < 1:
            raise ValueError(
                f"widths, depths and stem_width must be positive, got {tuple(widths)}, {tuple(depths)}, {stem_width}"
            )
        self.stem = nn.Sequential(_conv_bn(in_channels, stem_width, 3, 1), nn.ReLU(inplace=True))
        stages = []
        previous = stem_width
        for width, depth in zip(widths, depths, strict=True):
            blocks = [BasicBlock(previous, width, stride=2)]
            blocks += [BasicBlock(width, width) for _ in range(depth - 1)]
            stages.append(nn.Sequential(*blocks))
            previous = width
        self.stages = nn.ModuleList(stages)
        self.in_channels = in_channels
        self.out_channels: tuple[int, ...] = (stem_width, *widths)
        self.output_stride: int = 2 ** len(widths)
        for module in self.modules():
            if isinstance(module, nn.Conv2d):
                nn.init.kaiming_normal_(module.weight, mode="fan_out", nonlinearity="relu")

    def forward(self, x: torch.Tensor) -> list[torch.Tensor]:
        sizes = check_shape(x, "x", "B C H W")
        if (
            sizes["C"] != self.in_channels
            or sizes["H"] % self.output_stride
            or sizes["W"] % self.output_stride
        ):
            raise ValueError(
                f"encoder input must be (B, {self.in_channels}, H, W) with H, W multiples of "
                f"{self.output_stride}, got {tuple(x.shape)}; call the model, which pads"
            )
        features = [self.stem(x)]
        for stage in self.stages:
            features.append(stage(features[-1]))
        return features
