"""Segmentation training losses of the weld paper: Eq. 3 (per-view cross-entropy) and
Eq. 4 (cross-view KL consistency through the CAD correspondence).

Conventions
-----------
- ``logits`` are raw network scores (B, C, H, W); ``probs`` are their softmax over C.
- A *correspondence grid* ``grid_b_to_a`` (B, Hb, Wb, 2) gives, for every pixel of view B,
  where the same surface point appears in view A, in the normalised coordinates of
  :func:`torch.nn.functional.grid_sample` with ``align_corners=False``: x (column) first,
  -1 at the left edge of the first pixel and +1 at the right edge of the last. Build it
  from pixel coordinates with :func:`pixel_to_grid`, in the pixels of the image the
  probabilities of A were computed on (the ROI: subtract its crop offset; rectified or raw
  as that image is). Normalised coordinates do not change when both views are resized, so
  one grid serves any processing scale.
- ``visible_b`` (B, Hb, Wb) marks pixels of B whose surface point is also seen, unoccluded,
  by A (the mutually visible region V of Eq. 4). It may be bool or a float weight in [0, 1].
"""

from __future__ import annotations

from typing import NamedTuple

import torch
import torch.nn.functional as F
from torch import nn

from inspection.weld.nn._checks import check_same_batch, check_shape

__all__ = [
    "CrossViewKL",
    "LossTerms",
    "PixelCrossEntropy",
    "cross_view_kl",
    "identity_grid",
    "pixel_cross_entropy",
    "pixel_to_grid",
    "segmentation_objective",
    "soft_dice_loss",
    "warp_to_view",
]

#: Label value that is skipped by :func:`pixel_cross_entropy`: what an 8-bit label PNG can
#: carry for "not annotated" without colliding with the classes 0, 1, 2.
IGNORE_INDEX = 255


def _check_logits_and_labels(logits: torch.Tensor, target: torch.Tensor) -> dict[str, int]:
    """Check (B, C, H, W) logits against (B, H, W) integer labels; return the sizes."""
    sizes = check_shape(logits, "logits", "B C H W")
    check_same_batch(
        {
            "logits": sizes,
            "target": check_shape(target, "target", "B H W", "labels are (B, H, W) class indices"),
        },
        "B H W",
    )
    if target.is_floating_point():
        raise TypeError(f"target must be an integer class-index tensor, got dtype {target.dtype}")
    return sizes


def pixel_cross_entropy(
    logits: torch.Tensor,
    target: torch.Tensor,
    *,
    class_weights: torch.Tensor | None = None,
    ignore_index: int = IGNORE_INDEX,
) -> torch.Tensor:
    """Per-pixel cross-entropy of one view, weld paper Eq. (3).

    ``L_seg = -(1 / N) sum_(i,j) w[y_ij] log P(y_ij | I)_ij`` with ``N = sum_(i,j) w[y_ij]``
    over pixels whose label is not ``ignore_index`` (the plain mean when unweighted).

    Parameters
    ----------
    logits : Tensor of shape (B, C, H, W), float
    target : Tensor of shape (B, H, W), integer
        Class index per pixel (0 background, 1 scratch, 2 missing weld) or ``ignore_index``.
    class_weights : Tensor of shape (C,), optional
        Per-class weights (defects are < 1 % of pixels; weights counter the imbalance).
    ignore_index : int
        Label that contributes nothing.

    Returns
    -------
    Tensor of shape (), float
        NaN when every pixel is ignored (as :func:`torch.nn.functional.cross_entropy`).

    Notes
    -----
    Computed by :func:`torch.nn.functional.cross_entropy` (fused log-softmax, stable).
    """
    sizes = _check_logits_and_labels(logits, target)
    if class_weights is not None:
        check_shape(class_weights, "class_weights", str(sizes["C"]))
        class_weights = class_weights.to(logits.dtype)
    return F.cross_entropy(logits, target.long(), weight=class_weights, ignore_index=ignore_index)


def soft_dice_loss(
    logits: torch.Tensor,
    target: torch.Tensor,
    *,
    classes: tuple[int, ...] = (1, 2),
    ignore_index: int = IGNORE_INDEX,
    smooth: float = 1.0,
) -> torch.Tensor:
    """Soft Dice loss of the defect classes (not in the paper; an overlap term beside Eq. 3).

    ``L_dice = mean_c [1 - (2 sum_i p_ic g_ic + s) / (sum_i p_ic + sum_i g_ic + s)]`` over the
    classes ``c`` of ``classes`` that occur in ``target`` (sums over the whole batch, pixels
    labelled ``ignore_index`` left out; ``p`` = softmax probabilities, ``g`` = one-hot
    labels, ``s`` = ``smooth``). Classes absent from the batch contribute nothing, as in
    segmentation_models_pytorch's multiclass ``DiceLoss``. Cross-entropy scores every pixel
    alone, so a one-pixel-wide scratch costs little there; the Dice term scores the class's
    overlap as a whole, which is what IoU measures.

    Parameters
    ----------
    logits : Tensor of shape (B, C, H, W), float
    target : Tensor of shape (B, H, W), integer
    classes : tuple of int
        Class indices scored (default: the two defect classes).
    ignore_index : int
    smooth : float
        Additive smoothing (> 0 keeps the gradient finite on empty predictions).

    Returns
    -------
    Tensor of shape (), float in [0, 1)
        0 when no scored class occurs in ``target``.
    """
    _check_logits_and_labels(logits, target)
    if smooth <= 0:
        raise ValueError(f"smooth must be > 0, got {smooth}")
    valid = (target != ignore_index).to(logits.dtype)
    probs = logits.softmax(dim=1)
    losses = []
    for c in classes:
        g = (target == c).to(logits.dtype)
        if not bool(g.any()):
            continue
        p = probs[:, c] * valid
        inter = (p * g).sum()
        losses.append(1.0 - (2.0 * inter + smooth) / (p.sum() + g.sum() + smooth))
    if not losses:
        return logits.new_zeros(())
    return torch.stack(losses).mean()


def pixel_to_grid(uv_px: torch.Tensor, height: int, width: int) -> torch.Tensor:
    """Pixel coordinates in view A -> ``grid_sample`` coordinates (``align_corners=False``).

    Parameters
    ----------
    uv_px : Tensor of shape (..., 2), float
        (u, v) = (column, row) in view A's pixels, OpenCV convention: integer values are
        pixel centres, (0, 0) the centre of the top-left pixel.
    height, width : int
        Size of view A's image (at the resolution ``uv_px`` refers to).

    Returns
    -------
    Tensor of shape (..., 2), float
        ``(2 u + 1) / width - 1`` and ``(2 v + 1) / height - 1``.
    """
    if not isinstance(uv_px, torch.Tensor) or uv_px.ndim < 1 or uv_px.shape[-1] != 2:
        shape = tuple(uv_px.shape) if isinstance(uv_px, torch.Tensor) else type(uv_px).__name__
        raise ValueError(
            f"uv_px must be a float tensor of shape (..., 2) holding (u, v), got {shape}"
        )
    scale = uv_px.new_tensor([2.0 / width, 2.0 / height])
    return (uv_px + 0.5) * scale - 1.0


def identity_grid(
    batch: int, height: int, width: int, dtype: torch.dtype = torch.float32
) -> torch.Tensor:
    """The correspondence grid of a view onto itself, (batch, height, width, 2)."""
    rows, cols = torch.meshgrid(
        torch.arange(height, dtype=dtype), torch.arange(width, dtype=dtype), indexing="ij"
    )
    uv = torch.stack([cols, rows], dim=-1)
    return pixel_to_grid(uv, height, width).expand(batch, height, width, 2).clone()


def warp_to_view(values_a: torch.Tensor, grid_b_to_a: torch.Tensor) -> torch.Tensor:
    """Resample per-pixel values of view A at the pixels of view B.

    Parameters
    ----------
    values_a : Tensor of shape (B, C, Ha, Wa), float
        E.g. class probabilities of view A.
    grid_b_to_a : Tensor of shape (B, Hb, Wb, 2), float
        See the module notes. Points outside A are clamped to A's border (and should be
        outside the visibility mask).

    Returns
    -------
    Tensor of shape (B, C, Hb, Wb)
        Bilinear interpolation; a convex combination, so probabilities stay probabilities.
    """
    sizes_a = check_shape(values_a, "values_a", "B C Ha Wa")
    sizes_g = check_shape(
        grid_b_to_a, "grid_b_to_a", "B Hb Wb 2", "one (x, y) in [-1, 1] per pixel of view B"
    )
    check_same_batch({"values_a": sizes_a, "grid_b_to_a": sizes_g})
    return F.grid_sample(
        values_a,
        grid_b_to_a.to(values_a.dtype),
        mode="bilinear",
        padding_mode="border",
        align_corners=False,
    )


def _kl(target: torch.Tensor, pred: torch.Tensor, eps: float) -> torch.Tensor:
    """Per-pixel KL(target || pred) over dim 1, (B, C, H, W) -> (B, H, W)."""
    pred = pred.clamp_min(eps)
    pred = pred / pred.sum(dim=1, keepdim=True)
    return (torch.xlogy(target, target) - target * torch.log(pred)).sum(dim=1)


def cross_view_kl(
    probs_a: torch.Tensor,
    probs_b: torch.Tensor,
    grid_b_to_a: torch.Tensor,
    visible_b: torch.Tensor,
    *,
    symmetric: bool = False,
    stop_gradient: bool = True,
    eps: float = 1e-6,
) -> torch.Tensor:
    """Cross-view consistency penalty in the mutually visible region, weld paper Eq. (4).

    ``L_cv = (1 / |V|) sum_((i,j) in V) KL( P_hat_(A->B)(i,j) || P_B(i,j) )`` where
    ``P_hat_(A->B) = warp_to_view(P_A, grid_b_to_a)`` is view A's prediction projected
    through the CAD into view B and V is ``visible_b`` (weighted mean when it is a float
    weight) restricted to grid points inside A.

    Parameters
    ----------
    probs_a : Tensor of shape (B, C, Ha, Wa), float
        Softmax class probabilities of view A.
    probs_b : Tensor of shape (B, C, Hb, Wb), float
        Softmax class probabilities of view B.
    grid_b_to_a : Tensor of shape (B, Hb, Wb, 2), float
        Where each pixel of B lies in A (see the module notes, :func:`pixel_to_grid`).
    visible_b : Tensor of shape (B, Hb, Wb), bool or float in [0, 1]
        Mutual-visibility mask (or weight) in B's pixels.
    symmetric : bool
        False: Eq. (4) as written, A's projected prediction is the target for B.
        True: ``0.5 * (KL(P_hat || P_B) + KL(P_B || P_hat))``, both views are pulled towards
        each other (both receive gradients, see ``stop_gradient``).
    stop_gradient : bool
        Detach the distribution that plays the target in each KL term (default). The term
        then moves the *prediction* towards the other view, never the other view towards it;
        without it the cheapest way for two free predictions to agree is for both to drift
        to the majority class (background) wherever they disagree, which erases thin
        defects seen clearly in one view only -- the opposite of what Eq. (4) is for.
        With ``symmetric=False`` and a stop-gradient only B's network output gets a
        gradient from this term; with ``symmetric=True`` both do (A's through the warp).
    eps : float
        Floor of the predicted probabilities inside the logarithm.

    Returns
    -------
    Tensor of shape (), float
        0 when no pixel is visible (still connected to the graph).
    """
    sizes_a = check_shape(probs_a, "probs_a", "B C Ha Wa", "pass softmax probabilities, not logits")
    sizes_b = check_shape(probs_b, "probs_b", "B C Hb Wb", "pass softmax probabilities, not logits")
    sizes_g = check_shape(grid_b_to_a, "grid_b_to_a", "B Hb Wb 2")
    sizes_v = check_shape(
        visible_b, "visible_b", "B Hb Wb", "one mutual-visibility flag per pixel of view B"
    )
    check_same_batch(
        {"probs_a": sizes_a, "probs_b": sizes_b, "grid_b_to_a": sizes_g, "visible_b": sizes_v}
    )
    check_same_batch({"probs_b": sizes_b, "grid_b_to_a": sizes_g, "visible_b": sizes_v}, "Hb Wb")
    if sizes_a["C"] != sizes_b["C"]:
        raise ValueError(f"probs_a has {sizes_a['C']} classes and probs_b {sizes_b['C']}")
    warped = warp_to_view(probs_a, grid_b_to_a)
    inside = (grid_b_to_a.abs() <= 1.0).all(dim=-1)
    weight = visible_b.to(probs_b.dtype) * inside.to(probs_b.dtype)

    def target(p: torch.Tensor) -> torch.Tensor:
        return p.detach() if stop_gradient else p

    per_pixel = _kl(target(warped), probs_b, eps)
    if symmetric:
        per_pixel = 0.5 * (per_pixel + _kl(target(probs_b), warped, eps))
    total_weight = weight.sum()
    if total_weight <= 0:
        return (per_pixel * weight).sum()
    return (per_pixel * weight).sum() / total_weight


class PixelCrossEntropy(nn.Module):
    """:func:`pixel_cross_entropy` with fixed class weights and ignore index."""

    def __init__(
        self, class_weights: torch.Tensor | None = None, ignore_index: int = IGNORE_INDEX
    ) -> None:
        super().__init__()
        self.register_buffer(
            "class_weights",
            None if class_weights is None else torch.as_tensor(class_weights, dtype=torch.float32),
        )
        self.ignore_index = ignore_index

    def forward(self, logits: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        return pixel_cross_entropy(
            logits, target, class_weights=self.class_weights, ignore_index=self.ignore_index
        )


class CrossViewKL(nn.Module):
    """:func:`cross_view_kl` with fixed options."""

    def __init__(
        self, symmetric: bool = False, stop_gradient: bool = True, eps: float = 1e-6
    ) -> None:
        super().__init__()
        self.symmetric, self.stop_gradient, self.eps = symmetric, stop_gradient, eps

    def forward(
        self,
        probs_a: torch.Tensor,
        probs_b: torch.Tensor,
        grid_b_to_a: torch.Tensor,
        visible_b: torch.Tensor,
    ) -> torch.Tensor:
        return cross_view_kl(
            probs_a,
            probs_b,
            grid_b_to_a,
            visible_b,
            symmetric=self.symmetric,
            stop_gradient=self.stop_gradient,
            eps=self.eps,
        )


class LossTerms(NamedTuple):
    """Total objective and its parts (scalars). ``cv`` is 0 when no second view was given."""

    total: torch.Tensor
    ce: torch.Tensor
    cv: torch.Tensor
    dice: torch.Tensor | None = None


def segmentation_objective(
    logits_a: torch.Tensor,
    target_a: torch.Tensor,
    logits_b: torch.Tensor | None = None,
    target_b: torch.Tensor | None = None,
    grid_b_to_a: torch.Tensor | None = None,
    visible_b: torch.Tensor | None = None,
    *,
    lambda_cv: float = 0.1,
    lambda_dice: float = 0.0,
    class_weights: torch.Tensor | None = None,
    ignore_index: int = IGNORE_INDEX,
    symmetric: bool = True,
    stop_gradient: bool = True,
) -> LossTerms:
    """The paper's total objective ``L = L_seg + lambda * L_cv`` for one or two views, plus
    an optional ``lambda_dice * L_dice`` (:func:`soft_dice_loss`, averaged over the views
    with labels).

    ``L_seg`` is Eq. (3) averaged over the views given; ``L_cv`` is Eq. (4)
    (:func:`cross_view_kl` on the softmax of the logits), used when ``logits_b``,
    ``grid_b_to_a`` and ``visible_b`` are given. ``target_b`` may be None for a second view
    without labels (then only the consistency term supervises it).

    Parameters
    ----------
    logits_a, logits_b : Tensor of shape (B, C, H, W)
    target_a, target_b : Tensor of shape (B, H, W), integer
    grid_b_to_a : Tensor of shape (B, Hb, Wb, 2)
    visible_b : Tensor of shape (B, Hb, Wb)
    lambda_cv : float
        Weight of the consistency term (the paper does not publish its value; 0.1 keeps it
        below the CE term at initialisation).
    lambda_dice : float
        Weight of the Dice term (0: the paper's objective exactly; ``dice`` is then None).
    symmetric : bool
        Passed to :func:`cross_view_kl`; True by default here so that both views learn from
        each other in training (the paper's motivation holds for both views).
    """
    if (grid_b_to_a is None) != (visible_b is None):
        raise ValueError("grid_b_to_a and visible_b must be given together")
    if logits_b is None and (target_b is not None or grid_b_to_a is not None):
        raise ValueError("target_b, grid_b_to_a and visible_b need logits_b")
    ce = pixel_cross_entropy(
        logits_a, target_a, class_weights=class_weights, ignore_index=ignore_index
    )
    if logits_b is not None and target_b is not None:
        ce_b = pixel_cross_entropy(
            logits_b, target_b, class_weights=class_weights, ignore_index=ignore_index
        )
        ce = 0.5 * (ce + ce_b)
    dice = None
    if lambda_dice:
        dice = soft_dice_loss(logits_a, target_a, ignore_index=ignore_index)
        if logits_b is not None and target_b is not None:
            dice = 0.5 * (dice + soft_dice_loss(logits_b, target_b, ignore_index=ignore_index))
    cv = logits_a.new_zeros(())
    if logits_b is not None and grid_b_to_a is not None and visible_b is not None:
        cv = cross_view_kl(
            logits_a.softmax(dim=1),
            logits_b.softmax(dim=1),
            grid_b_to_a,
            visible_b,
            symmetric=symmetric,
            stop_gradient=stop_gradient,
        )
    total = ce + lambda_cv * cv
    if dice is not None:
        total = total + lambda_dice * dice
    return LossTerms(total, ce, cv, dice)
