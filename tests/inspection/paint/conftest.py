"""Small synthetic deflectometry segments for the paint-core tests.

Independent of the project's simulator on purpose: the core must work on any archive-v1
capture, so its tests build their own images from the archive-v1 model
``I_n = A + B cos(phi + delta_n)`` with a phase field ``phi`` made of a fringe carrier, an
optional strong curvature, and defects that perturb the phase like a surface bump does in
deflectometry (the reflected screen coordinate moves with the local slope, so a bump adds a
term proportional to its slope along the pattern axis).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pytest

SEVEN_2PI_7 = tuple(2 * np.pi * n / 7 for n in range(7))


def fringe_phase(
    shape: tuple[int, int],
    *,
    axis: str = "x",
    period_px: float = 16.0,
    defects: Sequence[tuple[float, float, float, float]] = (),
    curvature: float = 0.0,
) -> np.ndarray:
    """Phase field (H, W) float64: carrier + curvature + defects.

    ``defects``: ``(x_px, y_px, sigma_px, amplitude_rad)``; each adds
    ``amplitude * sigma * d/d(axis) exp(-r^2 / 2 sigma^2)`` (a Gaussian bump's slope along
    the pattern axis; peak phase change ``0.61 * amplitude``).
    ``curvature``: strength of a strong saddle-like curvature that bends the fringes.
    """
    h, w = shape
    y, x = np.mgrid[0:h, 0:w].astype(np.float64)
    u = x if axis == "x" else y
    v = y if axis == "x" else x
    phi = 2 * np.pi * u / period_px
    if curvature:
        cu, cv = u - u.mean(), v - v.mean()
        phi += curvature * (cu * cv / 40.0 + (cv**2) / 60.0) * 2 * np.pi / period_px
    for dx, dy, s, amp in defects:
        du, dv = (x - dx, y - dy) if axis == "x" else (y - dy, x - dx)
        g = np.exp(-(du**2 + dv**2) / (2 * s * s))
        phi += amp * s * (-du / (s * s)) * g
    return phi


def render(
    shape: tuple[int, int] = (192, 256),
    *,
    shifts: Sequence[float] = SEVEN_2PI_7,
    axis: str = "x",
    period_px: float = 16.0,
    defects: Sequence[tuple[float, float, float, float]] = (),
    curvature: float = 0.0,
    ambient: float = 90.0,
    modulation: float = 70.0,
    noise: float = 1.5,
    region: np.ndarray | None = None,
    seed: int = 0,
    dtype=np.uint8,
) -> list[np.ndarray]:
    """Render N phase-shifted images (uint8 or uint16) of a synthetic segment."""
    rng = np.random.default_rng(seed)
    phi = fringe_phase(shape, axis=axis, period_px=period_px, defects=defects, curvature=curvature)
    b = np.full(shape, float(modulation))
    a = np.full(shape, float(ambient))
    if region is not None:
        b = np.where(region, b, 0.0)
        a = np.where(region, a, 12.0)
    full = np.iinfo(dtype).max
    gain = full / 255.0
    out = []
    for d in shifts:
        i = (a + b * np.cos(phi + d)) * gain + rng.normal(0.0, noise * gain, shape)
        out.append(np.clip(np.round(i), 0, full).astype(dtype))
    return out


@pytest.fixture
def render_segment():
    return render


@pytest.fixture
def phase_field():
    return fringe_phase
