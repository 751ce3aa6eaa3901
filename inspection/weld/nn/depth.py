"""Single-image depth: anchoring to the CAD frame, its training loss, and sample weights.

The weld paper (Section 3) complements triangulation with "a single-image depth estimator
that has been pre-calibrated to the module geometry": the predicted depth map is aligned to
the CAD frame, and "each 3D sample is associated with a weight that depends on the
segmentation confidence, the incidence angle and the local conditioning of the
triangulation". The paper gives no formulas; the ones here are documented choices:

- Monocular depth is known only up to an affine map, so it is anchored by a weighted
  least-squares *scale and shift* (:func:`align_scale_shift`) against the CAD ray-cast depth
  on pixels where that is reliable (the same alignment as Ranftl et al. 2020, "MiDaS").
- The training loss is the L1 error *after* that alignment (:func:`aligned_depth_l1`),
  i.e. scale-and-shift invariant, so the head learns shape, which is all alignment keeps.
- :func:`depth_sample_weight` multiplies three factors, each proportional to an inverse
  variance and each in [0, 1].

All functions accept torch tensors or numpy arrays and return the same kind.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch

__all__ = ["DepthAlignment", "align_scale_shift", "aligned_depth_l1", "depth_sample_weight"]

ArrayLike = torch.Tensor | np.ndarray


def _as_tensor(value: ArrayLike, name: str) -> torch.Tensor:
    if isinstance(value, torch.Tensor):
        return value
    if isinstance(value, np.ndarray):
        return torch.from_numpy(np.ascontiguousarray(value))
    raise TypeError(f"{name} must be a torch.Tensor or numpy array, got {type(value).__name__}")


def _same_shapes(named: dict[str, torch.Tensor]) -> None:
    shapes = {name: tuple(t.shape) for name, t in named.items()}
    if len(set(shapes.values())) != 1:
        raise ValueError(f"shapes must match: {shapes}")
    first = next(iter(shapes.values()))
    if len(first) < 2:
        raise ValueError(
            f"inputs need a leading batch dimension (B, ...), got shape {first}; add [None]"
        )


class DepthAlignment(NamedTuple):
    """Per-sample affine map ``aligned = scale * pred + shift``.

    scale, shift : (B,) float
    valid : (B,) bool
        False where the weighted pixels cannot fix a scale (fewer than 2 distinct predicted
        values with positive weight); there ``scale`` is 1 and ``shift`` the mean offset
        (0 without any weighted pixel).
    aligned : (B, ...) float
        ``pred`` after the map.
    """

    scale: ArrayLike
    shift: ArrayLike
    valid: ArrayLike
    aligned: ArrayLike


def _weighted_fit(pred: torch.Tensor, ref: torch.Tensor, w: torch.Tensor):
    """Closed-form weighted least squares of ``ref ~ s * pred + t`` on (B, N) float64 rows."""
    sw = w.sum(dim=1)
    safe = sw.clamp_min(torch.finfo(w.dtype).tiny)
    p_mean = (w * pred).sum(dim=1) / safe
    r_mean = (w * ref).sum(dim=1) / safe
    dp = pred - p_mean[:, None]
    var = (w * dp * dp).sum(dim=1)
    cov = (w * dp * (ref - r_mean[:, None])).sum(dim=1)
    # A scale needs spread in the prediction: relative variance above float64 round-off.
    spread = var > 1e-12 * safe * (p_mean.abs() + 1.0) ** 2
    scale = torch.where(
        spread, cov / torch.where(spread, var, torch.ones_like(var)), torch.ones_like(var)
    )
    shift = torch.where(sw > 0, r_mean - scale * p_mean, torch.zeros_like(r_mean))
    return scale, shift, spread & (sw > 0)


def align_scale_shift(
    pred: ArrayLike,
    reference: ArrayLike,
    weight: ArrayLike,
    *,
    huber_mm: float | None = None,
    iterations: int = 10,
) -> DepthAlignment:
    """Scale and shift that map predicted depth onto reference depth, per sample.

    Minimises ``sum_i w_i (s * pred_i + t - ref_i)^2`` in closed form (weighted least
    squares). With ``huber_mm`` it runs ``iterations`` rounds of iteratively reweighted
    least squares with Huber weights ``min(1, huber_mm / |residual|)`` -- for outliers that
    no mask caught (a screw the CAD does not have).

    Parameters
    ----------
    pred : (B, ...) float
        Network depth (relative, any affine frame).
    reference : (B, ...) float
        Depth the prediction is anchored to, e.g. CAD ray-cast depth along the camera ray,
        in mm. Entries where ``weight`` is 0 are ignored (they may be NaN or inf).
    weight : (B, ...) float or bool, >= 0
        Reliability of each reference pixel (e.g. :func:`depth_sample_weight`); 0 excludes.
    huber_mm : float, optional
        Residual (reference units) above which pixels are down-weighted. None: plain LS.
    iterations : int
        IRLS rounds when ``huber_mm`` is set.

    Returns
    -------
    DepthAlignment
        Arrays of the input kind; float64 for numpy input, the dtype of ``pred`` for tensors.
        Differentiable with respect to ``pred`` (used inside :func:`aligned_depth_l1`).

    Notes
    -----
    Computed in float64 (sums over ~10^5 pixels of depths ~ 300 mm lose digits in float32).
    Written in torch rather than ``numpy.linalg.lstsq`` because the training loss needs the
    gradient through the fit, and batched because every sample has its own fit.
    """
    is_numpy = isinstance(pred, np.ndarray)
    p = _as_tensor(pred, "pred")
    r = _as_tensor(reference, "reference")
    w = _as_tensor(weight, "weight")
    _same_shapes({"pred": p, "reference": r, "weight": w})
    out_dtype = torch.float64 if is_numpy else (p.dtype if p.is_floating_point() else torch.float32)
    batch = p.shape[0]
    p64 = p.reshape(batch, -1).to(torch.float64)
    w64 = w.reshape(batch, -1).to(torch.float64)
    if torch.any(w64 < 0) or not torch.all(torch.isfinite(w64)):
        raise ValueError("weight must be finite and >= 0")
    usable = w64 > 0
    w64 = torch.where(usable, w64, torch.zeros_like(w64))
    r64 = torch.where(usable, r.reshape(batch, -1).to(torch.float64), torch.zeros_like(w64))
    if not torch.all(torch.isfinite(r64)):
        raise ValueError("reference must be finite wherever weight > 0")
    p64 = torch.where(usable, p64, torch.zeros_like(p64))
    scale, shift, valid = _weighted_fit(p64, r64, w64)
    if huber_mm is not None:
        if huber_mm <= 0:
            raise ValueError(f"huber_mm must be positive, got {huber_mm}")
        for _ in range(iterations):
            residual = (scale[:, None] * p64 + shift[:, None] - r64).abs()
            robust = w64 * torch.clamp(huber_mm / residual.clamp_min(1e-300), max=1.0)
            scale, shift, valid = _weighted_fit(p64, r64, robust)
    aligned = scale.view(batch, *([1] * (p.ndim - 1))) * p.to(torch.float64) + shift.view(
        batch, *([1] * (p.ndim - 1))
    )
    result = DepthAlignment(scale.to(out_dtype), shift.to(out_dtype), valid, aligned.to(out_dtype))
    if is_numpy:
        return DepthAlignment(*(t.detach().numpy() for t in result))
    return result


def aligned_depth_l1(pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Scale-and-shift-invariant L1 depth loss, masked where the target depth is known.

    ``loss = mean_b [ sum_i m_i |s_b pred_i + t_b - target_i| / (sum_i m_i * sigma_b) ]``
    with ``(s_b, t_b)`` from :func:`align_scale_shift` on the masked pixels of sample b
    (gradients flow through the fit) and ``sigma_b`` the masked standard deviation of the
    target, which makes the loss unit-free (mm or m give the same value), so one
    ``lambda_depth`` serves any depth unit.

    Parameters
    ----------
    pred : Tensor of shape (B, 1, H, W) or (B, H, W), float
        Network depth.
    target : Tensor of the same shape
        Known depth (NaN allowed where ``mask`` is 0).
    mask : Tensor of the same shape, bool or float in [0, 1]
        Where the target is known and trusted.

    Returns
    -------
    Tensor of shape ()
        Samples whose alignment is degenerate (see :class:`DepthAlignment`) are left out; 0
        (connected to the graph) if none is left.
    """
    for name, value in (("pred", pred), ("target", target), ("mask", mask)):
        if not isinstance(value, torch.Tensor):
            raise TypeError(f"{name} must be a torch.Tensor, got {type(value).__name__}")
    weight = mask.to(torch.float64)
    fit = align_scale_shift(pred, target, weight)
    batch = pred.shape[0]
    w = weight.reshape(batch, -1)
    t = torch.where(w > 0, target.reshape(batch, -1).to(torch.float64), torch.zeros_like(w))
    residual = (fit.aligned.reshape(batch, -1).to(torch.float64) - t).abs()
    sw = w.sum(dim=1).clamp_min(1e-12)
    t_mean = (w * t).sum(dim=1) / sw
    sigma = torch.sqrt((w * (t - t_mean[:, None]) ** 2).sum(dim=1) / sw).clamp_min(1e-9)
    per_sample = (w * residual).sum(dim=1) / (sw * sigma)
    keep = fit.valid
    if not torch.any(keep):
        return (pred * 0).sum()
    return per_sample[keep].mean().to(pred.dtype)


def depth_sample_weight(
    confidence: ArrayLike,
    incidence_rad: ArrayLike,
    condition_number: ArrayLike | None = None,
    *,
    max_incidence_deg: float = 80.0,
    min_confidence: float = 0.0,
) -> ArrayLike:
    """Weight of a 3-D sample from segmentation confidence, incidence and conditioning.

    ``w = c * cos(theta)^2 / kappa^2``, set to 0 where ``theta >= max_incidence_deg`` or
    ``c < min_confidence``. Each factor is proportional to an inverse variance:

    - ``c`` -- the pixel's class probability (the paper's segmentation confidence);
    - ``cos(theta)^2`` -- a pixel's footprint on the surface grows as ``1 / cos(theta)``
      with the incidence angle theta between the viewing ray and the surface normal, so the
      variance of a ray-cast or monocular point along the surface grows as ``1/cos^2``;
    - ``1 / kappa^2`` -- the condition number ``kappa >= 1`` of the sample's triangulation
      (Eq. 5) scales its error; pass None (factor 1) for samples that were not triangulated
      (ray-cast or monocular).

    Parameters
    ----------
    confidence : (n,) or any shape, float in [0, 1]
    incidence_rad : same shape, float, radians in [0, pi/2]
    condition_number : same shape, float >= 1, optional
    max_incidence_deg : float
        Grazing cut-off.
    min_confidence : float
        Samples less confident than this get weight 0.

    Returns
    -------
    Same shape, float in [0, 1], the input kind (numpy float64 for numpy input).
    """
    is_numpy = isinstance(confidence, np.ndarray)
    c = _as_tensor(confidence, "confidence").to(torch.float64)
    theta = _as_tensor(incidence_rad, "incidence_rad").to(torch.float64)
    tensors = {"confidence": c, "incidence_rad": theta}
    if condition_number is not None:
        tensors["condition_number"] = _as_tensor(condition_number, "condition_number").to(
            torch.float64
        )
    shapes = {name: tuple(t.shape) for name, t in tensors.items()}
    if len(set(shapes.values())) != 1:
        raise ValueError(f"shapes must match: {shapes}")
    if torch.any((c < 0) | (c > 1)):
        raise ValueError("confidence must lie in [0, 1]")
    if torch.any(theta < 0):
        raise ValueError("incidence_rad must be >= 0 (angle between ray and normal)")
    weight = c * torch.cos(theta) ** 2
    if condition_number is not None:
        kappa = tensors["condition_number"]
        if torch.any(~(kappa >= 1)):
            raise ValueError("condition_number must be >= 1 (and not NaN)")
        weight = weight / kappa**2
    keep = (theta < np.deg2rad(max_incidence_deg)) & (c >= min_confidence)
    weight = torch.where(keep, weight.clamp(0.0, 1.0), torch.zeros_like(weight))
    if is_numpy:
        return weight.numpy()
    return weight.to(confidence.dtype if confidence.is_floating_point() else torch.float32)
