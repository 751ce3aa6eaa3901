"""Input checks shared by the charts: one conversion on entry, one clear message on failure."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike


def as_series(values: ArrayLike, chart: str, what: str) -> np.ndarray:
    """``values`` as a finite ``(n,)`` float64 array, or ``ValueError`` naming the first bad point (1-based)."""
    try:
        a = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{chart} chart: {what} must be numbers") from None
    if a.ndim != 1:
        raise ValueError(f"{chart} chart: {what} must be a 1-D sequence, got shape {a.shape}")
    if a.size == 0:
        raise ValueError(f"{chart} chart: {what} is empty")
    bad = np.flatnonzero(~np.isfinite(a))
    if bad.size:
        raise ValueError(f"{chart} chart: {what} must be finite; point {bad[0] + 1} is {a[bad[0]]}")
    return a


def check_counts(counts: np.ndarray, chart: str, what: str = "counts") -> None:
    """Counts must be whole numbers >= 0."""
    bad = np.flatnonzero((counts < 0) | (counts != np.round(counts)))
    if bad.size:
        raise ValueError(
            f"{chart} chart: {what} must be whole numbers >= 0; point {bad[0] + 1} is {counts[bad[0]]:g}"
        )


def check_same_length(a: np.ndarray, b: np.ndarray, chart: str, names: str) -> None:
    if a.shape != b.shape:
        raise ValueError(f"{chart} chart: {names} differ in length ({a.size} and {b.size})")


def check_positive(x: float, chart: str, name: str) -> float:
    """A finite number > 0."""
    if isinstance(x, bool) or not isinstance(x, (int, float, np.floating, np.integer)):
        raise TypeError(f"{chart} chart: {name} must be a number, got {x!r}")
    x = float(x)
    if not math.isfinite(x) or x <= 0:
        raise ValueError(f"{chart} chart: {name} must be a finite number > 0, got {x}")
    return x


def check_finite(x: float, chart: str, name: str) -> float:
    if isinstance(x, bool) or not isinstance(x, (int, float, np.floating, np.integer)):
        raise TypeError(f"{chart} chart: {name} must be a number, got {x!r}")
    x = float(x)
    if not math.isfinite(x):
        raise ValueError(f"{chart} chart: {name} must be finite, got {x}")
    return x
