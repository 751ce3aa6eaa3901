"""Shape and dtype checks shared by the lifting modules (one helper, one kind of message)."""

from __future__ import annotations

from typing import Any

import numpy as np


def as_points(value: Any, dim: int, name: str, *, finite: bool = True) -> np.ndarray:
    """``value`` as an ``(n, dim)`` float64 array (a single ``(dim,)`` point becomes one row).

    Raises
    ------
    ValueError
        Naming ``name``, the shape found and how to fix it; or non-finite values when
        ``finite`` is set.
    """
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim == 1 and arr.shape[0] == dim:
        arr = arr[None, :]
    if arr.size == 0:
        return np.zeros((0, dim))
    if arr.ndim != 2 or arr.shape[1] != dim:
        raise ValueError(
            f"{name} must be an array of shape (n, {dim}), got shape {arr.shape}; "
            f"stack the points as rows, e.g. np.asarray({name}).reshape(-1, {dim})"
        )
    if finite and not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} holds non-finite values (NaN or inf)")
    return arr


def as_label_mask(value: Any, name: str) -> np.ndarray:
    """A 2-D integer class mask as ``uint8`` (0 background, 1 scratch, 2 missing weld)."""
    arr = np.asarray(value)
    if arr.ndim != 2:
        raise ValueError(f"{name} must be a 2-D (H, W) class mask, got shape {arr.shape}")
    if arr.dtype == bool:
        return arr.astype(np.uint8)
    if not np.issubdtype(arr.dtype, np.integer):
        raise ValueError(f"{name} must hold integer class values, got dtype {arr.dtype}")
    if arr.size and (arr.min() < 0 or arr.max() > 255):
        raise ValueError(f"{name} holds class values outside 0..255")
    return arr.astype(np.uint8, copy=False)


def unit(v: np.ndarray) -> np.ndarray:
    """Rows of ``v`` scaled to unit length (zero rows stay zero)."""
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.divide(v, n, out=np.zeros_like(v), where=n > 0)


def arc_length(points: np.ndarray) -> np.ndarray:
    """Cumulative arc length at each vertex of a polyline ``(n, d)``: ``(n,)``, 0 first
    (empty for no points)."""
    p = np.asarray(points, dtype=np.float64)
    if len(p) == 0:
        return np.zeros(0)
    return np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))]
