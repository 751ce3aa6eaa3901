"""The weld segmentation network, its registry/factory and self-contained checkpoints.

``WeldNet`` is a U-Net-style encoder-decoder with a ResNet-style encoder (weld paper,
Section 4: "a lightweight U-Net-style architecture with a ResNet-based encoder"), a 3-class
segmentation head and an optional single-image depth head on the same decoder feature::

    rgb (B,3,H,W) in [0,1] -> Normalize -> pad to stride -> encoder -> decoder -> heads -> crop

Models are built by name from :data:`ARCHITECTURES` with :func:`create_model`. A checkpoint
is a plain dict (:func:`save_checkpoint`) that ``torch.load(..., weights_only=True)`` can read
and :func:`load_model` turns back into a model.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import torch
import torch.nn.functional as F
from torch import nn

from inspection.weld.nn._checks import check_shape
from inspection.weld.nn.decoders import UNetDecoder
from inspection.weld.nn.encoders import ResNetEncoder
from inspection.weld.nn.heads import DepthHead, SegmentationHead
from inspection.weld.nn.normalize import Normalize

__all__ = [
    "ARCHITECTURES",
    "CHECKPOINT_FORMAT",
    "CLASS_NAMES",
    "Architecture",
    "NetworkOutput",
    "WeldNet",
    "available_architectures",
    "create_model",
    "load_model",
    "save_checkpoint",
]

#: Class index -> name; the indices are those of archive-v1 label masks and records-v1 masks.
CLASS_NAMES: tuple[str, ...] = ("background", "scratch", "missing_weld")
#: ``format`` value of every checkpoint dict this module writes.
CHECKPOINT_FORMAT = "linesight.weld-net/1"


@dataclass(frozen=True)
class Architecture:
    """One registry entry: encoder/decoder sizes and the default ROI processing scale."""

    stem_width: int
    widths: tuple[int, ...]
    depths: tuple[int, ...]
    decoder_channels: tuple[int, ...]
    input_scale: float
    description: str
    decoder_output_relu: bool = True

    def kwargs(self) -> dict[str, Any]:
        return {
            "stem_width": self.stem_width,
            "widths": list(self.widths),
            "depths": list(self.depths),
            "decoder_channels": list(self.decoder_channels),
            "input_scale": self.input_scale,
            "decoder_output_relu": self.decoder_output_relu,
        }


#: Registered architectures. ``input_scale`` is the factor the ROI is resized by before the
#: network (logits are upsampled back); see docs/network.md for the measured speeds.
ARCHITECTURES: dict[str, Architecture] = {
    "resnet-tiny": Architecture(
        stem_width=8,
        widths=(16, 32, 64, 96),
        depths=(1, 1, 1, 1),
        decoder_channels=(64, 32, 16, 8),
        input_scale=0.5,
        description="default: 4 stages of 1 BasicBlock, ~0.3 M parameters",
        decoder_output_relu=False,
    ),
    "resnet-small": Architecture(
        stem_width=16,
        widths=(24, 48, 96, 192),
        depths=(2, 2, 2, 2),
        decoder_channels=(96, 48, 24, 16),
        input_scale=0.5,
        description="4 stages of 2 BasicBlocks, ~1.7 M parameters, roughly 3x slower",
        decoder_output_relu=False,
    ),
}


def available_architectures() -> list[str]:
    """Registered architecture names, sorted."""
    return sorted(ARCHITECTURES)


class NetworkOutput(NamedTuple):
    """What :class:`WeldNet` returns.

    logits : Tensor of shape (B, num_classes, H, W), float32
        Unnormalised class scores at the input resolution.
    depth : Tensor of shape (B, 1, H, W), float32, or None
        Relative (affine-invariant) depth, or None without a depth head.
    """

    logits: torch.Tensor
    depth: torch.Tensor | None


class WeldNet(nn.Module):
    """U-Net with a ResNet-style encoder; ``forward = heads(decoder(encoder(normalize(x))))``.

    Parameters
    ----------
    stem_width, widths, depths :
        Encoder sizes, see :class:`~inspection.weld.nn.encoders.ResNetEncoder`.
    decoder_channels : sequence of int
        One per encoder stage, deepest first.
    num_classes : int
        Segmentation classes; 3 for the weld (background, scratch, missing weld).
    depth_head : bool
        Add the single-image depth head (for ``point_source: monocular``).
    class_names : sequence of str
        ``num_classes`` names, index order.
    input_scale : float in (0, 1]
        Resize factor applied to the ROI by the predictors in :mod:`inspection.weld.nn.infer`
        (the network itself runs at whatever size it is given).
    mean, std : sequence of 3 float
        Training RGB statistics in [0, 1] units (stored as buffers).
    architecture : str
        Registry name the sizes came from, kept for the model card (``"custom"`` otherwise).
    decoder_output_relu : bool
        End the decoder with a ReLU (True: the default of a plain U-Net, and of every
        checkpoint written before this option existed) or with a batch norm (False, the
        registry's choice: a signed feature into the linear heads, see
        :class:`~inspection.weld.nn.decoders.UNetDecoder`).
    prior_channels : int >= 0
        Extra input channels after RGB, each a map in [0, 1] that depends only on the
        calibration and the CAD (the CAD seam prior,
        :func:`inspection.weld.training.geometry.seam_proximity`); fed to the encoder as
        ``2 p - 1``. 0 (every checkpoint written before this option): RGB only.
    """

    def __init__(
        self,
        *,
        stem_width: int,
        widths: Sequence[int],
        depths: Sequence[int],
        decoder_channels: Sequence[int],
        num_classes: int = 3,
        depth_head: bool = False,
        class_names: Sequence[str] = CLASS_NAMES,
        input_scale: float = 1.0,
        mean: Sequence[float] = (0.5, 0.5, 0.5),
        std: Sequence[float] = (0.25, 0.25, 0.25),
        architecture: str = "custom",
        decoder_output_relu: bool = True,
        prior_channels: int = 0,
    ) -> None:
        super().__init__()
        if len(class_names) != num_classes:
            raise ValueError(
                f"class_names {tuple(class_names)} must have num_classes={num_classes} entries"
            )
        if not (0.0 < float(input_scale) <= 1.0):
            raise ValueError(f"input_scale must be in (0, 1], got {input_scale}")
        if int(prior_channels) < 0:
            raise ValueError(f"prior_channels must be >= 0, got {prior_channels}")
        self.prior_channels = int(prior_channels)
        self.normalize = Normalize(tuple(mean), tuple(std))  # type: ignore[arg-type]
        self.encoder = ResNetEncoder(3 + self.prior_channels, stem_width, widths, depths)
        self.decoder = UNetDecoder(
            self.encoder.out_channels, decoder_channels, output_relu=bool(decoder_output_relu)
        )
        self.segmentation_head = SegmentationHead(self.decoder.out_channels, num_classes)
        self.depth_head = DepthHead(self.decoder.out_channels) if depth_head else None
        self.architecture = architecture
        self.class_names: tuple[str, ...] = tuple(class_names)
        self.input_scale = float(input_scale)
        #: Constructor arguments other than the statistics, as plain values (for checkpoints).
        self.config: dict[str, Any] = {
            "stem_width": int(stem_width),
            "widths": [int(w) for w in widths],
            "depths": [int(d) for d in depths],
            "decoder_channels": [int(c) for c in decoder_channels],
            "num_classes": int(num_classes),
            "depth_head": bool(depth_head),
            "class_names": list(self.class_names),
            "input_scale": self.input_scale,
            "decoder_output_relu": bool(decoder_output_relu),
            "prior_channels": self.prior_channels,
        }

    @property
    def output_stride(self) -> int:
        """H and W are padded internally to a multiple of this."""
        return self.encoder.output_stride

    @property
    def in_channels(self) -> int:
        """Input channels: 3 (RGB) + :attr:`prior_channels`."""
        return 3 + self.prior_channels

    def forward(self, rgb: torch.Tensor) -> NetworkOutput:
        """Class logits (and depth) for a batch of RGB images of any size.

        Parameters
        ----------
        rgb : Tensor of shape (B, 3 + prior_channels, H, W), float32
            RGB in [0, 1] (``uint8 / 255``), then the prior maps in [0, 1]. H and W are
            arbitrary (>= 1).

        Returns
        -------
        NetworkOutput
            ``logits`` (B, num_classes, H, W) and ``depth`` (B, 1, H, W) or None.
        """
        check_shape(
            rgb,
            "rgb",
            f"B {self.in_channels} H W",
            "pass a float tensor of RGB images in [0, 1]"
            + (f" followed by {self.prior_channels} prior map(s)" if self.prior_channels else "")
            + "; for (H, W, 3) uint8 arrays use inspection.weld.nn.infer.predict_proba",
        )
        if not rgb.is_floating_point():
            raise TypeError(
                f"rgb must be a float tensor in [0, 1], got dtype {rgb.dtype}; divide uint8 by 255"
            )
        height, width = rgb.shape[-2:]
        stride = self.output_stride
        pad_h = math.ceil(height / stride) * stride - height
        pad_w = math.ceil(width / stride) * stride - width
        # contiguous(): images converted from (H, W, 3) arrays arrive as channels-last views.
        x = self.normalize(rgb[:, :3].contiguous())
        if self.prior_channels:
            x = torch.cat([x, 2.0 * rgb[:, 3:] - 1.0], dim=1)
        if pad_h or pad_w:
            # Replicate (not reflect): reflect needs the pad to be smaller than the image.
            x = F.pad(x, (0, pad_w, 0, pad_h), mode="replicate")
        decoded = self.decoder(self.encoder(x))
        logits = self.segmentation_head(decoded)[..., :height, :width]
        depth = None
        if self.depth_head is not None:
            depth = self.depth_head(decoded)[..., :height, :width]
        return NetworkOutput(logits, depth)


def create_model(
    name: str = "resnet-tiny",
    *,
    depth_head: bool = False,
    mean: Sequence[float] = (0.5, 0.5, 0.5),
    std: Sequence[float] = (0.25, 0.25, 0.25),
    class_names: Sequence[str] = CLASS_NAMES,
    prior_channels: int = 0,
    **overrides: Any,
) -> WeldNet:
    """Build a :class:`WeldNet` from a registry name.

    Parameters
    ----------
    name : str
        One of :func:`available_architectures`.
    depth_head : bool
        Add the monocular depth head.
    mean, std : sequence of 3 float
        Training RGB statistics in [0, 1] units (see
        :func:`~inspection.weld.nn.normalize.channel_stats`).
    class_names : sequence of str
        Defaults to :data:`CLASS_NAMES`; its length sets the number of classes.
    prior_channels : int
        Extra input maps after RGB (:class:`WeldNet`); 1 for the CAD seam prior.
    **overrides
        Replace registry sizes: ``stem_width``, ``widths``, ``depths``,
        ``decoder_channels``, ``input_scale``, ``decoder_output_relu``.

    Raises
    ------
    KeyError
        For an unknown name; the message lists the valid names.
    """
    if name not in ARCHITECTURES:
        raise KeyError(
            f"unknown weld network architecture {name!r}; valid names: {', '.join(available_architectures())}"
        )
    kwargs = ARCHITECTURES[name].kwargs()
    unknown = set(overrides) - set(kwargs)
    if unknown:
        raise TypeError(
            f"create_model got unknown overrides {sorted(unknown)}; valid: {sorted(kwargs)}"
        )
    kwargs.update(overrides)
    return WeldNet(
        **kwargs,
        num_classes=len(class_names),
        depth_head=depth_head,
        class_names=class_names,
        mean=mean,
        std=std,
        architecture=name,
        prior_channels=prior_channels,
    )


_PLAIN = (str, int, float, bool, type(None))
_REQUIRED = (
    "format",
    "architecture",
    "kwargs",
    "class_names",
    "normalization",
    "state_dict",
    "model_card",
)


def _check_plain(value: Any, where: str) -> None:
    """Only values ``torch.load(weights_only=True)`` accepts without allow-listing."""
    if isinstance(value, _PLAIN):
        return
    if isinstance(value, list | tuple):
        for index, item in enumerate(value):
            _check_plain(item, f"{where}[{index}]")
        return
    if isinstance(value, Mapping):
        for key, item in value.items():
            if not isinstance(key, str):
                raise TypeError(f"{where} has a non-string key {key!r}")
            _check_plain(item, f"{where}.{key}")
        return
    raise TypeError(
        f"{where} must hold only str/int/float/bool/None, lists and dicts, got {type(value).__name__}"
    )


def save_checkpoint(
    model: WeldNet, *, model_card: Mapping[str, Any] | None = None
) -> dict[str, Any]:
    """A self-contained checkpoint dict of plain values and tensors.

    Parameters
    ----------
    model : WeldNet
    model_card : mapping, optional
        Plain values describing the model; merged over the default slots
        ``{"version": None, "data": {}, "metrics": {}, "notes": ""}``.

    Returns
    -------
    dict
        ``format``, ``architecture``, ``kwargs`` (constructor arguments), ``class_names``,
        ``normalization`` (``{"mean": [3 floats], "std": [3 floats]}``, a readable copy of the
        buffers), ``state_dict`` (name -> CPU tensor) and ``model_card``. Write it with
        ``torch.save``; read it with ``torch.load(f, weights_only=True)`` and
        :func:`load_model`.
    """
    card: dict[str, Any] = {"version": None, "data": {}, "metrics": {}, "notes": ""}
    card.update(dict(model_card or {}))
    _check_plain(card, "model_card")
    return {
        "format": CHECKPOINT_FORMAT,
        "architecture": model.architecture,
        "kwargs": {
            k: (list(v) if isinstance(v, list | tuple) else v) for k, v in model.config.items()
        },
        "class_names": list(model.class_names),
        "normalization": {
            "mean": [float(v) for v in model.normalize.mean],
            "std": [float(v) for v in model.normalize.std],
        },
        "state_dict": {k: v.detach().cpu().clone() for k, v in model.state_dict().items()},
        "model_card": card,
    }


def load_model(state: Mapping[str, Any]) -> WeldNet:
    """Rebuild the model a :func:`save_checkpoint` dict describes, in eval mode.

    Parameters
    ----------
    state : mapping
        As returned by :func:`save_checkpoint` (or ``torch.load(..., weights_only=True)`` of
        a saved one).

    Returns
    -------
    WeldNet
        With ``model.model_card`` set to the checkpoint's model card.

    Raises
    ------
    ValueError
        If the dict is not a weld-network checkpoint, is missing a field, or its tensors do
        not fit the architecture it declares.
    """
    if not isinstance(state, Mapping):
        raise ValueError(f"checkpoint must be a dict, got {type(state).__name__}")
    if state.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(
            f"checkpoint format is {state.get('format')!r}, expected {CHECKPOINT_FORMAT!r}"
        )
    missing = [key for key in _REQUIRED if key not in state]
    if missing:
        raise ValueError(f"checkpoint is missing field(s) {missing}")
    kwargs = dict(state["kwargs"])
    if list(kwargs.get("class_names", [])) != list(state["class_names"]):
        raise ValueError(
            f"checkpoint class_names {state['class_names']} disagree with kwargs.class_names {kwargs.get('class_names')}"
        )
    try:
        model = WeldNet(**kwargs, architecture=str(state["architecture"]))
    except TypeError as exc:
        raise ValueError(f"checkpoint kwargs do not fit WeldNet: {exc}") from None
    try:
        model.load_state_dict(dict(state["state_dict"]), strict=True)
    except RuntimeError as exc:
        raise ValueError(
            f"checkpoint state_dict does not fit architecture {state['architecture']!r}: {exc}"
        ) from None
    norm = state["normalization"]
    for key in ("mean", "std"):
        stored = torch.as_tensor(norm[key], dtype=torch.float32)
        if not torch.allclose(stored, getattr(model.normalize, key)):
            raise ValueError(
                f"checkpoint normalization.{key} {norm[key]} disagrees with the stored buffer "
                f"{getattr(model.normalize, key).tolist()}"
            )
    model.model_card = dict(state["model_card"])
    return model.eval()
