"""U-Net decoder (Ronneberger et al. 2015) over the :class:`ResNetEncoder` feature pyramid."""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import nn

__all__ = ["UNetDecoder", "DecoderBlock"]


def _conv_bn_relu(in_ch: int, out_ch: int, relu: bool = True) -> nn.Sequential:
    layers: list[nn.Module] = [
        nn.Conv2d(in_ch, out_ch, 3, padding=1, bias=False),
        nn.BatchNorm2d(out_ch),
    ]
    if relu:
        layers.append(nn.ReLU(inplace=True))
    return nn.Sequential(*layers)


class DecoderBlock(nn.Module):
    """Upsample x2 (bilinear), concatenate the skip feature, two 3x3 conv-BN-ReLU.

    ``output_relu = False`` leaves out the last ReLU (conv-BN-ReLU, conv-BN), see
    :class:`UNetDecoder`.
    """

    def __init__(
        self, in_channels: int, skip_channels: int, out_channels: int, *, output_relu: bool = True
    ) -> None:
        super().__init__()
        self.conv1 = _conv_bn_relu(in_channels + skip_channels, out_channels)
        self.conv2 = _conv_bn_relu(out_channels, out_channels, relu=output_relu)

    def forward(self, x: torch.Tensor, skip: torch.Tensor) -> torch.Tensor:
        x = F.interpolate(x, size=skip.shape[-2:], mode="bilinear", align_corners=False)
        return self.conv2(self.conv1(torch.cat([x, skip], dim=1)))


class UNetDecoder(nn.Module):
    """Decode the deepest feature back to stride 1, one :class:`DecoderBlock` per skip.

    Parameters
    ----------
    encoder_channels : sequence of int
        The encoder's ``out_channels``, shallowest (stride 1) first.
    decoder_channels : sequence of int
        Output channels of each block, deepest first; one per encoder stage
        (``len(encoder_channels) - 1``).
    output_relu : bool
        End the last block with a ReLU (True, the plain U-Net) or with its batch norm
        (False). The heads are linear in this feature; after a ReLU a narrow last block
        (8 channels in ``resnet-tiny``) can only say "scratch" by switching every channel
        off, which caps the scratch probability at the softmax of the head's bias (measured
        on weld-net-6522e82bf14c: 8 features 80-98 % zero on scratch pixels, scratch
        probability never above 0.365 = softmax(bias)). A signed last feature removes that
        cap.

    Notes
    -----
    ``forward(features)`` takes the encoder's list and returns ``(B, decoder_channels[-1],
    H, W)`` at the stride-1 (network input) resolution.
    """

    def __init__(
        self,
        encoder_channels: Sequence[int],
        decoder_channels: Sequence[int],
        *,
        output_relu: bool = True,
    ) -> None:
        super().__init__()
        if len(decoder_channels) != len(encoder_channels) - 1:
            raise ValueError(
                f"decoder_channels needs one entry per encoder stage "
                f"({len(encoder_channels) - 1}), got {tuple(decoder_channels)}"
            )
        skips = list(encoder_channels[:-1])[::-1]
        blocks = []
        previous = encoder_channels[-1]
        last = len(decoder_channels) - 1
        for k, (skip, out) in enumerate(zip(skips, decoder_channels, strict=True)):
            relu = output_relu or k < last
            blocks.append(DecoderBlock(previous, skip, out, output_relu=relu))
            previous = out
        self.blocks = nn.ModuleList(blocks)
        self.out_channels: int = int(decoder_channels[-1])

    def forward(self, features: list[torch.Tensor]) -> torch.Tensor:
        x = features[-1]
        for block, skip in zip(self.blocks, features[-2::-1], strict=True):
            x = block(x, skip)
        return x
