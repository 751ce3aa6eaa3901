"""Inference: class probabilities, label masks and relative depth for weld ROIs.

The network sees each view's weld-centred ROI resized by the model's ``input_scale``
(:func:`~inspection.weld.nn.preprocess.resize_rgb`, the same resizing training uses);
logits are upsampled back bilinearly to the ROI size before the softmax. Several views
(the top and edge ROIs of one capture) are batched into one forward pass when they have
the same size; with ``tile_size`` every image is cut
into overlapping tiles that are batched across views and blended back with a weight that
ramps down over the overlap, which bounds memory for any ROI size.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
import torch
import torch.nn.functional as F

from inspection.weld.nn.model import WeldNet
from inspection.weld.nn.preprocess import image_to_tensor, resize_rgb

__all__ = ["Prediction", "predict", "predict_mask", "predict_proba"]


class Prediction(NamedTuple):
    """Network output for one image, at the image's own resolution.

    proba : ndarray of shape (C, H, W), float32
        Softmax class probabilities (0 background, 1 scratch, 2 missing weld); sums to 1.
    depth : ndarray of shape (H, W), float32, or None
        Relative (affine-invariant) depth; anchor it with
        :func:`inspection.weld.nn.depth.align_scale_shift`. None without a depth head.
    """

    proba: np.ndarray
    depth: np.ndarray | None


def _check_image(image: np.ndarray, index: int) -> np.ndarray:
    image = np.asarray(image)
    if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
        raise ValueError(
            f"images[{index}] must be an (H, W, 3) uint8 RGB array, got shape {image.shape} dtype {image.dtype}"
        )
    if min(image.shape[:2]) < 1:
        raise ValueError(f"images[{index}] is empty (shape {image.shape})")
    return image


def _starts(length: int, tile: int, overlap: int) -> list[int]:
    if length <= tile:
        return [0]
    step = tile - overlap
    starts = list(range(0, length - tile, step))
    return [*starts, length - tile]


def _ramp(length: int, overlap: int) -> torch.Tensor:
    """Blending weight along one tile axis: rises over ``overlap`` px from each edge, > 0."""
    i = torch.arange(length, dtype=torch.float32)
    return torch.minimum(torch.minimum(i + 1, length - i), torch.tensor(float(overlap + 1))) / (
        overlap + 1
    )


def _forward(model: WeldNet, batch: list[torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor | None]:
    out = model(torch.stack(batch))
    return out.logits.float(), None if out.depth is None else out.depth.float()


def predict(
    model: WeldNet,
    images: Sequence[np.ndarray],
    *,
    scale: float | None = None,
    tile_size: tuple[int, int] | None = None,
    tile_overlap: int = 32,
    batch_size: int = 4,
    priors: Sequence[np.ndarray] | None = None,
) -> list[Prediction]:
    """Class probabilities (and depth) for several RGB images, e.g. the two views' ROIs.

    Parameters
    ----------
    model : WeldNet
        Put in eval mode for the call (its mode is restored afterwards).
    images : sequence of ndarray of shape (H, W, 3), uint8
        RGB images; sizes may differ.
    scale : float in (0, 1], optional
        Resize factor before the network; ``model.input_scale`` when omitted.
    tile_size : (int, int), optional
        (rows, cols) of the tiles, in network-input pixels (after ``scale``). None: whole
        images.
    tile_overlap : int
        Overlap of neighbouring tiles, px (after ``scale``); must be < both tile sizes.
    batch_size : int
        Most images or tiles per forward pass.
    priors : sequence of ndarray of shape (P, h, w) or (h, w), float, optional
        One per image, for a model with ``prior_channels = P > 0`` (and only then): the
        prior maps in [0, 1] on the network's input grid, i.e. ``(h, w)`` =
        ``scaled_shape(image.shape[:2], scale)``
        (:func:`inspection.weld.training.geometry.seam_proximity`).

    Returns
    -------
    list of Prediction
        One per image, at the image's full resolution.
    """
    checked = [_check_image(image, i) for i, image in enumerate(images)]
    scale = model.input_scale if scale is None else float(scale)
    if not 0.0 < scale <= 1.0:
        raise ValueError(f"scale must be in (0, 1], got {scale}")
    if tile_size is not None and not (0 <= tile_overlap < min(tile_size)):
        raise ValueError(
            f"tile_overlap {tile_overlap} must be >= 0 and smaller than tile_size {tile_size}"
        )
    if batch_size < 1:
        raise ValueError(f"batch_size must be >= 1, got {batch_size}")

    inputs = [image_to_tensor(resize_rgb(image, scale)) for image in checked]
    n_prior = model.prior_channels
    if n_prior and priors is None:
        raise ValueError(
            f"the model takes {n_prior} prior map(s) after RGB (the CAD seam prior); pass priors="
        )
    if priors is not None:
        if not n_prior:
            raise ValueError("priors given, but the model takes RGB only (prior_channels = 0)")
        if len(priors) != len(inputs):
            raise ValueError(f"{len(priors)} priors for {len(inputs)} images")
        for index, (x, prior) in enumerate(zip(inputs, priors, strict=True)):
            p = np.asarray(prior, dtype=np.float32)
            p = p[None] if p.ndim == 2 else p
            if p.shape != (n_prior, *x.shape[-2:]):
                raise ValueError(
                    f"priors[{index}] has shape {np.asarray(prior).shape}; the network input of "
                    f"images[{index}] at scale {scale} needs ({n_prior}, {x.shape[-2]}, {x.shape[-1]})"
                )
            inputs[index] = torch.cat([x, torch.from_numpy(np.ascontiguousarray(p))], dim=0)

    # Work items: (image index, row, col, rows, cols); grouped by size so they stack.
    items: dict[tuple[int, int], list[tuple[int, int, int]]] = defaultdict(list)
    for index, x in enumerate(inputs):
        h, w = x.shape[-2:]
        if tile_size is None:
            items[(h, w)].append((index, 0, 0))
            continue
        th, tw = min(tile_size[0], h), min(tile_size[1], w)
        for r in _starts(h, th, tile_overlap):
            for c in _starts(w, tw, tile_overlap):
                items[(th, tw)].append((index, r, c))

    num_classes = len(model.class_names)
    has_depth = model.depth_head is not None
    logit_sum = [torch.zeros(num_classes, *x.shape[-2:]) for x in inputs]
    depth_sum = [torch.zeros(1, *x.shape[-2:]) for x in inputs] if has_depth else None
    weight_sum = [torch.zeros(1, *x.shape[-2:]) for x in inputs]

    was_training = model.training
    model.eval()
    try:
        with torch.inference_mode():
            for (th, tw), work in items.items():
                if tile_size is None:
                    window = torch.ones(1, th, tw)
                else:
                    window = (_ramp(th, tile_overlap)[:, None] * _ramp(tw, tile_overlap)[None, :])[
                        None
                    ]
                for start in range(0, len(work), batch_size):
                    chunk = work[start : start + batch_size]
                    logits, depth = _forward(
                        model, [inputs[i][:, r : r + th, c : c + tw] for i, r, c in chunk]
                    )
                    for k, (i, r, c) in enumerate(chunk):
                        logit_sum[i][:, r : r + th, c : c + tw] += logits[k] * window
                        weight_sum[i][:, r : r + th, c : c + tw] += window
                        if depth_sum is not None and depth is not None:
                            depth_sum[i][:, r : r + th, c : c + tw] += depth[k] * window
            results = []
            for i, image in enumerate(checked):
                full = image.shape[:2]
                logits = (logit_sum[i] / weight_sum[i])[None]
                if logits.shape[-2:] != full:
                    logits = F.interpolate(logits, size=full, mode="bilinear", align_corners=False)
                proba = logits[0].softmax(dim=0).numpy().astype(np.float32)
                depth_map = None
                if depth_sum is not None:
                    d = (depth_sum[i] / weight_sum[i])[None]
                    if d.shape[-2:] != full:
                        d = F.interpolate(d, size=full, mode="bilinear", align_corners=False)
                    depth_map = d[0, 0].numpy().astype(np.float32)
                results.append(Prediction(proba, depth_map))
    finally:
        model.train(was_training)
    return results


def predict_proba(model: WeldNet, image_rgb_uint8: np.ndarray, **options) -> np.ndarray:
    """Class probabilities of one image, (C, H, W) float32; options as :func:`predict`."""
    return predict(model, [image_rgb_uint8], **options)[0].proba


def predict_mask(model: WeldNet, image_rgb_uint8: np.ndarray, **options) -> np.ndarray:
    """Most probable class per pixel, (H, W) uint8 (0 background, 1 scratch, 2 missing weld)."""
    return predict_proba(model, image_rgb_uint8, **options).argmax(axis=0).astype(np.uint8)
