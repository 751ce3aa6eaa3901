"""Optics and radiometry of the simulated paint station (pure: no I/O, no randomness).

The station constants (:class:`Optics`: screen, camera, noise), the radiometry of the
paper's paint colours (:data:`PAINT_COLOURS`), the phase-shift schedules the screen can
display (:data:`PHASE_SCHEDULES`), and the two pieces of physics every rendered pixel goes
through: the law of reflection onto the screen (:func:`reflected_screen_point`) and the
phase-shifted frame ``I = A + B cos(phi + delta)`` (:func:`phase_shifted_frame`, paint paper
Eq. 2). Part of the paint simulator; :mod:`inspection.simulate.paint` re-exports every
public name.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

__all__ = [
    "DEFAULT_OPTICS",
    "Optics",
    "PAINT_COLOURS",
    "PHASE_SCHEDULES",
    "PaintAppearance",
    "phase_schedule",
    "phase_shifted_frame",
    "reflected_screen_point",
]

_F32 = np.float32


# =========================================================================== station


@dataclass(frozen=True)
class Optics:
    """Geometry and camera constants of the deflectometry station (all lengths in mm).

    Attributes
    ----------
    standoff_mm : distance camera/screen to the surface along the tangent-plane normal
        (the paper keeps 350-450 mm).
    camera_offset_mm : the camera sits beside the screen at ``(0, -offset, standoff)`` in
        the segment's tangent frame and looks at the image centre; the screen centre is at
        ``(0, +offset, standoff)`` so a flat part reflects it into the image centre.
    screen_size_mm : active area of the 40-inch pattern screen, (width, height).
    screen_period_mm : fringe period displayed on the screen.
    screen_contrast : ``m`` in ``L = 0.5 (1 + m cos(...))`` (black level of the LCD).
    screen_blur_mm : 1-sigma blur of the screen as seen in the part (the camera focuses on
        the part, so the reflected screen is out of focus); reduces fringe contrast by
        ``exp(-2 pi^2 sigma^2 / P^2)``.
    screen_edge_mm : width of the soft fall-off at the screen border.
    lens_blur_mm : 1-sigma lens blur on the part.
    full_well : electrons at full scale (shot noise).
    read_noise : read noise, fraction of full scale.
    vibration_mm : 1-sigma rigid shift of the part between frames (on the part).
    phase_jitter_rad : 1-sigma phase error per frame (screen timing, vibration along the
        surface normal).
    flicker : 1-sigma relative brightness change of the screen between frames.
    supersample : sub-samples per pixel and axis for pixel integration.
    """

    standoff_mm: float = 400.0
    camera_offset_mm: float = 60.0
    screen_size_mm: tuple[float, float] = (885.0, 498.0)
    screen_period_mm: float = 8.0
    screen_contrast: float = 0.95
    screen_blur_mm: float = 0.9
    screen_edge_mm: float = 6.0
    lens_blur_mm: float = 0.06
    full_well: float = 10000.0
    read_noise: float = 0.0015
    vibration_mm: float = 0.015
    phase_jitter_rad: float = 0.015
    flicker: float = 0.003
    supersample: int = 2

    @property
    def screen_modulation(self) -> float:
        """Fringe contrast of the reflected screen: ``m exp(-2 pi^2 sigma_s^2 / P^2)``."""
        return self.screen_contrast * math.exp(
            -2.0 * math.pi**2 * (self.screen_blur_mm / self.screen_period_mm) ** 2
        )


DEFAULT_OPTICS = Optics()


@dataclass(frozen=True)
class PaintAppearance:
    """Radiometry of one paint colour, in fractions of the camera's full scale.

    Attributes
    ----------
    specular : level of a mirror reflection of the full-white screen (clear-coat gloss
        times the station's exposure); fringes have ``A_spec = B / m = specular / 2``.
    diffuse : level of light the paint scatters diffusely from the screen's mean
        illumination; adds to the ambient ``A`` only.
    sparkle : relative fixed-pattern texture of metallic flakes (per pixel, in A and B).
    stray : amplitude of slow stray-light drift between the frames of a segment.
    hot_spot_probability : chance per segment that a direct light reflects into the image.
    """

    specular: float
    diffuse: float
    sparkle: float = 0.0
    stray: float = 0.004
    hot_spot_probability: float = 0.02


#: The paper's colours (section 5.2, Table 3). White is bright and diffuse with muted
#: fringes and more stray light; dark glossy paint has the strongest fringe contrast.
PAINT_COLOURS: dict[str, PaintAppearance] = {
    "black": PaintAppearance(specular=0.80, diffuse=0.03, stray=0.003, hot_spot_probability=0.02),
    "dark blue": PaintAppearance(specular=0.76, diffuse=0.06, sparkle=0.01, stray=0.004),
    "purple": PaintAppearance(specular=0.72, diffuse=0.09, sparkle=0.01, stray=0.004),
    "red": PaintAppearance(specular=0.66, diffuse=0.20, stray=0.006, hot_spot_probability=0.04),
    "dark silver": PaintAppearance(
        specular=0.56, diffuse=0.24, sparkle=0.06, stray=0.006, hot_spot_probability=0.04
    ),
    "white": PaintAppearance(specular=0.36, diffuse=0.86, stray=0.03, hot_spot_probability=0.25),
}

_BACKGROUND_LEVEL = 0.015  # dark carrier / booth where the part is absent


def _colour(colour: str) -> tuple[str, PaintAppearance]:
    key = " ".join(str(colour).strip().lower().replace("_", " ").replace("-", " ").split())
    if key not in PAINT_COLOURS:
        raise ValueError(f"unknown paint colour {colour!r}; valid colours: {sorted(PAINT_COLOURS)}")
    return key, PAINT_COLOURS[key]


# =========================================================================== schedules


def _uniform(n: int, step: float) -> tuple[float, ...]:
    return tuple(round(k * step, 6) for k in range(n))


#: Phase-shift schedules the simulated station can display, ``delta_n`` in rad, in order.
#: ``7x2pi/7`` is the paper's Eq. 1; ``7xpi/2`` the quarter-period shifts its 7-frame closed
#: form (Eq. 3) assumes; ``6xnonuniform`` a known irregular schedule.
PHASE_SCHEDULES: dict[str, tuple[float, ...]] = {
    "7x2pi/7": _uniform(7, 2 * math.pi / 7),
    "7xpi/2": _uniform(7, math.pi / 2),
    "4xpi/2": _uniform(4, math.pi / 2),
    "5x2pi/5": _uniform(5, 2 * math.pi / 5),
    "3x2pi/3": _uniform(3, 2 * math.pi / 3),
    "8x2pi/8": _uniform(8, 2 * math.pi / 8),
    "6xnonuniform": (0.0, 0.9, 2.05, 3.0, 4.15, 5.3),
}


def phase_schedule(name: str) -> tuple[float, ...]:
    """The phase shifts (rad) of a named schedule; ``ValueError`` listing names if unknown."""
    if name not in PHASE_SCHEDULES:
        raise ValueError(
            f"unknown phase-shift schedule {name!r}; valid: {sorted(PHASE_SCHEDULES)} or 'mixed'"
        )
    return PHASE_SCHEDULES[name]


# =========================================================================== optics


def reflected_screen_point(
    a: np.ndarray,
    b: np.ndarray,
    z: np.ndarray,
    slope_a: np.ndarray,
    slope_b: np.ndarray,
    *,
    standoff_mm: float,
    camera_offset_mm: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Where the camera ray reflected at each surface point meets the screen.

    Law of reflection ``r = d - 2 (d . n) n`` for the ray ``d`` from the camera centre
    ``(0, -offset, D)`` to the surface point ``(a, b, z)`` with normal ``n ~ (-dz/da, -dz/db,
    1)``, intersected with the screen plane ``z = D``. For a flat mirror this gives
    ``(2a, 2b)``; a surface slope ``alpha`` moves the point by about ``2 D tan(alpha)``.

    Parameters
    ----------
    a, b : ndarray, float32
        Surface point in the segment's tangent frame, mm (``a`` along image x, ``b`` along
        image y, origin at the image centre).
    z : ndarray, float32
        Height above the tangent plane, mm.
    slope_a, slope_b : ndarray, float32
        ``dz/da``, ``dz/db`` (rad, as tangents).

    Returns
    -------
    sx, sy : ndarray, float32
        Screen coordinates (mm) relative to the screen centre, along image x and y.
    valid : ndarray of bool
        False where the reflected ray points away from the screen.
    """
    d_ = standoff_mm
    dx, dy, dz = a, b + camera_offset_mm, z - d_
    nn = 1.0 + slope_a * slope_a + slope_b * slope_b
    k = 2.0 * (-slope_a * dx - slope_b * dy + dz) / nn
    rx, ry, rz = dx + k * slope_a, dy + k * slope_b, dz - k
    valid = rz > 1e-3 * d_
    t = (d_ - z) / np.where(valid, rz, 1.0)
    return a + t * rx, b + t * ry - camera_offset_mm, valid


def phase_shifted_frame(
    ambient: np.ndarray, b_cos: np.ndarray, b_sin: np.ndarray, shift_rad: float
) -> np.ndarray:
    """One phase-shifted frame ``I = A + B cos(phi + delta)`` (paint paper Eq. 2, archive-v1).

    Written as ``A + (B cos phi) cos delta - (B sin phi) sin delta`` so that pixel
    integration, which is linear, can be done once on ``B cos phi`` and ``B sin phi``
    rather than once per frame.

    Parameters
    ----------
    ambient, b_cos, b_sin : ndarray (H, W) float32
        ``A``, ``B cos(phi)``, ``B sin(phi)`` (fractions of full scale).
    shift_rad : float
        ``delta`` (rad).
    """
    return cv2.addWeighted(b_cos, math.cos(shift_rad), b_sin, -math.sin(shift_rad), 0.0) + ambient


def _box_mtf(freq: np.ndarray) -> np.ndarray:
    """Contrast left by integrating a fringe of ``freq`` cycles/sample over one sample."""
    x = np.pi * freq
    small = np.abs(x) < 1e-4
    return np.where(small, 1.0, np.sin(x) / np.where(small, 1.0, x)).astype(_F32)
