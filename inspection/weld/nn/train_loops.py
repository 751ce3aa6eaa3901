"""Generic, deterministic training loops over iterables of tensor batches.

The archive-to-tensor data pipeline lives elsewhere; these loops only need batches:
:class:`SegmentationBatch` for the segmenter (one or two views, optional correspondence and
depth) and :class:`~inspection.weld.nn.gan.GanBatch` for the patch GAN. ``batches`` is
iterated once per epoch, so pass a list (or any re-iterable) for more than one epoch.

Determinism: :func:`deterministic` seeds torch, turns on deterministic algorithms (warn-only
where an op has none) and optionally limits torch to one thread (float sums then run in a
fixed order); it restores the previous settings and RNG state afterwards. Build the model
inside ``with deterministic(seed):`` too, so its initial weights are reproducible.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Mapping
from contextlib import contextmanager
from typing import Any, NamedTuple

import torch
from tqdm.auto import tqdm

from inspection.weld.nn._checks import check_same_batch, check_shape
from inspection.weld.nn.depth import aligned_depth_l1
from inspection.weld.nn.gan import (
    GanBatch,
    GanLoss,
    PatchDiscriminator,
    PatchGenerator,
    gan_train_step,
)
from inspection.weld.nn.losses import IGNORE_INDEX, segmentation_objective
from inspection.weld.nn.model import WeldNet

__all__ = ["SegmentationBatch", "deterministic", "train_patch_gan", "train_segmenter"]


class SegmentationBatch(NamedTuple):
    """One segmenter training batch; only ``image`` and ``mask`` are required.

    image : (B, 3, H, W) float in [0, 1] -- view A (e.g. ``top``) ROIs (B, 3 + P, H, W with
        P prior maps after RGB, for a network with ``prior_channels = P``).
    mask : (B, H, W) int64 -- labels of view A (0, 1, 2, or 255 = not annotated).
    image_b : (B, 3, Hb, Wb) float, optional -- the other view of the same captures.
    mask_b : (B, Hb, Wb) int64, optional -- its labels (None: only Eq. 4 supervises it).
    grid_b_to_a : (B, Hb, Wb, 2) float, optional -- CAD correspondence B -> A
        (see :mod:`inspection.weld.nn.losses`).
    visible_b : (B, Hb, Wb) bool or float, optional -- mutual visibility in B.
    depth : (B, 1, H, W) float, optional -- known depth of view A (CAD ray-cast), NaN
        allowed outside ``depth_mask``.
    depth_mask : (B, 1, H, W) bool or float, optional -- where ``depth`` is trusted.
    """

    image: torch.Tensor
    mask: torch.Tensor
    image_b: torch.Tensor | None = None
    mask_b: torch.Tensor | None = None
    grid_b_to_a: torch.Tensor | None = None
    visible_b: torch.Tensor | None = None
    depth: torch.Tensor | None = None
    depth_mask: torch.Tensor | None = None


@contextmanager
def deterministic(seed: int, *, single_thread: bool = False) -> Iterator[None]:
    """Seed torch and enable deterministic algorithms for the ``with`` block."""
    previous = (
        torch.get_rng_state(),
        torch.are_deterministic_algorithms_enabled(),
        torch.is_deterministic_algorithms_warn_only_enabled(),
        torch.get_num_threads(),
    )
    torch.manual_seed(seed)
    torch.use_deterministic_algorithms(True, warn_only=True)
    if single_thread:
        torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_rng_state(previous[0])
        torch.use_deterministic_algorithms(previous[1], warn_only=previous[2])
        torch.set_num_threads(previous[3])


def _epochs(batches: Iterable[Any], epochs: int) -> None:
    if epochs < 1:
        raise ValueError(f"epochs must be >= 1, got {epochs}")
    if epochs > 1 and iter(batches) is batches:
        raise ValueError(
            "batches is a one-shot iterator; pass a list or another re-iterable for epochs > 1"
        )


def _as_segmentation_batch(batch: Any, step: int) -> SegmentationBatch:
    if isinstance(batch, SegmentationBatch):
        result = batch
    elif isinstance(batch, Mapping):
        unknown = set(batch) - set(SegmentationBatch._fields)
        if unknown:
            raise ValueError(
                f"batch {step} has unknown keys {sorted(unknown)}; valid: {SegmentationBatch._fields}"
            )
        result = SegmentationBatch(**batch)
    elif isinstance(batch, tuple | list) and len(batch) == 2:
        result = SegmentationBatch(batch[0], batch[1])
    else:
        raise TypeError(
            f"batch {step} must be a SegmentationBatch, a dict of its fields or (image, mask), got {type(batch).__name__}"
        )
    # C = 3 (RGB), or more with prior maps; the model checks its own channel count.
    sizes = check_shape(
        result.image, f"batch {step} image", "B C H W", "float RGB in [0, 1] (then prior maps)"
    )
    msizes = check_shape(result.mask, f"batch {step} mask", "B H W", "integer class labels")
    check_same_batch({"image": sizes, "mask": msizes}, "B H W")
    if result.image_b is None and any(
        v is not None for v in (result.mask_b, result.grid_b_to_a, result.visible_b)
    ):
        raise ValueError(f"batch {step} has second-view labels or correspondence but no image_b")
    if (result.depth is None) != (result.depth_mask is None):
        raise ValueError(f"batch {step}: depth and depth_mask must be given together")
    return result


def train_segmenter(
    batches: Iterable[
        SegmentationBatch | Mapping[str, torch.Tensor] | tuple[torch.Tensor, torch.Tensor]
    ],
    model: WeldNet,
    *,
    epochs: int = 1,
    lr: float = 2e-3,
    weight_decay: float = 1e-4,
    lambda_cv: float = 0.1,
    lambda_depth: float = 0.5,
    lambda_dice: float = 0.0,
    class_weights: torch.Tensor | None = None,
    ignore_index: int = IGNORE_INDEX,
    optimizer: torch.optim.Optimizer | None = None,
    seed: int = 0,
    single_thread: bool = False,
    progress: bool = True,
) -> list[dict[str, float]]:
    """Train a :class:`WeldNet` with ``L = L_seg + lambda_cv L_cv + lambda_dice L_dice +
    lambda_depth L_depth``.

    ``L_seg``, ``L_cv`` and ``L_dice`` as in :func:`~inspection.weld.nn.losses.segmentation_objective`
    (Eq. 3 and Eq. 4); ``L_depth`` is :func:`~inspection.weld.nn.depth.aligned_depth_l1` for
    batches with depth when the model has a depth head.

    Parameters
    ----------
    batches : iterable
        :class:`SegmentationBatch` items (or dicts of its fields, or ``(image, mask)``).
    model : WeldNet
        Trained in place; left in eval mode.
    epochs : int
    lr, weight_decay : float
        AdamW settings (ignored when ``optimizer`` is given).
    lambda_cv, lambda_depth, lambda_dice : float
    class_weights : Tensor of shape (C,), optional
    ignore_index : int
    optimizer : torch.optim.Optimizer, optional
        To continue a run; AdamW over ``model.parameters()`` by default.
    seed : int
    single_thread : bool
        One torch thread: bit-identical runs across machines with the same torch build.
    progress : bool
        Show a tqdm progress bar.

    Returns
    -------
    list of dict
        One entry per step: ``epoch``, ``step``, ``loss``, ``ce``, ``cv``, ``dice``, ``depth``.
    """
    _epochs(batches, epochs)
    history: list[dict[str, float]] = []
    with deterministic(seed, single_thread=single_thread):
        opt = optimizer or torch.optim.AdamW(model.parameters(), lr=lr, weight_decay=weight_decay)
        model.train()
        step = 0
        for epoch in range(epochs):
            bar = tqdm(
                batches,
                desc=f"segmenter epoch {epoch + 1}/{epochs}",
                disable=not progress,
                leave=False,
            )
            for raw in bar:
                batch = _as_segmentation_batch(raw, step)
                out_a = model(batch.image)
                out_b = model(batch.image_b) if batch.image_b is not None else None
                terms = segmentation_objective(
                    out_a.logits,
                    batch.mask,
                    None if out_b is None else out_b.logits,
                    batch.mask_b,
                    batch.grid_b_to_a,
                    batch.visible_b,
                    lambda_cv=lambda_cv,
                    lambda_dice=lambda_dice,
                    class_weights=class_weights,
                    ignore_index=ignore_index,
                )
                depth_loss = terms.total.new_zeros(())
                if batch.depth is not None and out_a.depth is not None:
                    depth_loss = aligned_depth_l1(out_a.depth, batch.depth, batch.depth_mask)
                total = terms.total + lambda_depth * depth_loss
                opt.zero_grad(set_to_none=True)
                total.backward()
                opt.step()
                record = {
                    "epoch": epoch,
                    "step": step,
                    "loss": float(total.detach()),
                    "ce": float(terms.ce.detach()),
                    "cv": float(terms.cv.detach()),
                    "dice": 0.0 if terms.dice is None else float(terms.dice.detach()),
                    "depth": float(depth_loss.detach()),
                }
                history.append(record)
                bar.set_postfix(loss=f"{record['loss']:.4f}")
                step += 1
        model.eval()
    if not history:
        raise ValueError("batches yielded no batch")
    return history


def train_patch_gan(
    batches: Iterable[GanBatch],
    generator: PatchGenerator,
    discriminator: PatchDiscriminator,
    *,
    epochs: int = 1,
    lr_g: float = 2e-4,
    lr_d: float = 2e-4,
    betas: tuple[float, float] = (0.5, 0.999),
    kind: GanLoss = "hinge",
    lambda_outside: float = 10.0,
    lambda_low: float = 10.0,
    seed: int = 0,
    single_thread: bool = False,
    progress: bool = True,
) -> list[dict[str, float]]:
    """Train the patch GAN with Adam (Radford et al. 2016 betas); see :func:`gan_train_step`.

    Returns
    -------
    list of dict
        One entry per step: ``epoch``, ``step`` and the losses of :func:`gan_train_step`.
        Both networks are left in eval mode.
    """
    _epochs(batches, epochs)
    history: list[dict[str, float]] = []
    with deterministic(seed, single_thread=single_thread):
        opt_g = torch.optim.Adam(generator.parameters(), lr=lr_g, betas=betas)
        opt_d = torch.optim.Adam(discriminator.parameters(), lr=lr_d, betas=betas)
        step = 0
        for epoch in range(epochs):
            bar = tqdm(
                batches,
                desc=f"patch GAN epoch {epoch + 1}/{epochs}",
                disable=not progress,
                leave=False,
            )
            for raw in bar:
                batch = raw if isinstance(raw, GanBatch) else GanBatch(*raw)
                losses = gan_train_step(
                    generator,
                    discriminator,
                    opt_g,
                    opt_d,
                    batch,
                    kind=kind,
                    lambda_outside=lambda_outside,
                    lambda_low=lambda_low,
                )
                history.append({"epoch": epoch, "step": step, **losses})
                bar.set_postfix(d=f"{losses['d_loss']:.3f}", g=f"{losses['g_loss']:.3f}")
                step += 1
    generator.eval()
    discriminator.eval()
    if not history:
        raise ValueError("batches yielded no batch")
    return history
