"""Simulated paint deflectometry captures of bumpers (pure: arrays out, a generator in).

The simulator is the project's source of test data for the paint inspection, so it models
the physics the detector has to cope with rather than drawing fringes with bumps on them:

* **Part.** The unrolled surface of one half of an SUV front bumper, ``u`` (mm, from the
  symmetry line to the wheel arch) by ``v`` (mm, from the top edge down), about 840 x 460 mm:
  a gently convex crown, a corner wrap, a rolled top edge and lower lip, a character line
  with a tight radius and a bulge crossing row 2 (the paper's hard segments 8-10), a grille
  opening, a fog-lamp pocket and two parking-sensor holes (part edges and cut-outs), and a
  per-part orange-peel texture. Defects of the paper's Table 1 are compact height profiles
  (micrometres high or deep, 0.25-6 mm across).
* **Station.** A camera beside an LCD screen, both about 400 mm from the surface; the robot
  holds the screen parallel to the segment's tangent plane. Each camera ray is reflected at
  the surface (law of reflection, exact for the relative surface) onto the screen, which
  shows ``L = 0.5 (1 + m cos(2 pi s / P + delta_n))``; where the ray misses the screen or
  the part is absent there are no fringes.
* **Camera.** Pixel integration (2 x 2 supersampling, each sub-sample integrated
  analytically over its area), lens blur, per-frame vibration (sub-pixel rigid shifts and
  phase jitter), screen flicker, slow stray-light drift, shot and read noise, saturation,
  8- or 16-bit quantisation. Paint colour sets the specular / diffuse balance: dark glossy
  paint gives high fringe contrast, white a bright diffuse ambient with muted fringes and
  more stray light (the paper's hard case).

Every image obeys archive-v1's ``I_n = A + B cos(phi + delta_n)`` up to the nuisances a real
station has. Ground truth (``labels.json``) is one entry per physical defect; a segment is
listed in ``seen_in`` when the defect centre maps inside its image and the defect footprint
lies inside that segment's fringe region (see :func:`label_defects`).

The public entry points are :func:`simulate_part` (one capture of a random part, in
memory), :func:`render_test_segment` (one small synthetic segment with given defects, for
unit tests of the inspection) and the lower-level :func:`draw_part`, :func:`plan_capture`,
:func:`render_segment`, :func:`label_defects` used by the archive writer. The imaging
model and its parameters are documented in ``docs/simulator-paint.md``.

Nothing here reads files, the clock or the environment; all randomness comes from the
``numpy.random.Generator`` passed in, so a seed reproduces the arrays bit for bit.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import NamedTuple, Protocol

import cv2
import numpy as np
import scipy.fft

__all__ = [
    "DEFECT_TYPES",
    "DefectKind",
    "HeightBump",
    "Optics",
    "OrangePeel",
    "PAINT_COLOURS",
    "PHASE_SCHEDULES",
    "PaintAppearance",
    "PaintDefect",
    "PaintPart",
    "BumperSurface",
    "PatchSurface",
    "CapturePlan",
    "RenderedSegment",
    "SeenIn",
    "SegmentView",
    "SimulatedDefect",
    "SimulatedPart",
    "SimulatedSegment",
    "Surface",
    "DEFAULT_OPTICS",
    "FIELD_OF_VIEW_MM",
    "PART_EXTENT_MM",
    "defect_heights",
    "draw_part",
    "label_defects",
    "make_defect",
    "make_orange_peel",
    "phase_schedule",
    "phase_shifted_frame",
    "plan_capture",
    "reflected_screen_point",
    "render_capture",
    "render_segment",
    "render_test_segment",
    "render_view",
    "rework_part",
    "segment_grid",
    "simulate_part",
]

#: Width of one segment image on the part, mm (the paper's 2048 px camera at 0.11 mm/px).
FIELD_OF_VIEW_MM = 2048 * 0.11
#: Unrolled extent of the inspected bumper half, (u, v) mm.
PART_EXTENT_MM = (840.0, 460.0)
#: Region of the part the segment grid covers, (u0, v0, u1, v1) mm; it overhangs the part a
#: little so the part's edges appear in the outer segments.
_GRID_SPAN_MM = (-15.0, -25.0, 855.0, 485.0)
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
_SDF_REACH_MM = 20.0  # edges are modelled exactly within this distance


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


# =========================================================================== defects


def _poly(rho: np.ndarray, p: float, scale: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """``(1 - (rho/scale)^2)^p`` for ``rho < scale`` (0 outside) and its derivative in rho."""
    t = rho / scale
    q = np.clip(1.0 - t * t, 0.0, None)
    return q**p, -2.0 * p * t * q ** (p - 1.0) / scale


def _ring(rho: np.ndarray, centre: float, width: float) -> tuple[np.ndarray, np.ndarray]:
    """A smooth raised ring ``(1 - ((rho - c)/w)^2)^3`` and its derivative."""
    t = (rho - centre) / width
    q = np.clip(1.0 - t * t, 0.0, None)
    return q**3, -6.0 * t * q * q / width


def _wendland(rho: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Wendland C2 bump ``(1 - rho)^4 (1 + 4 rho)``: peaked like a particle under paint."""
    t = np.clip(1.0 - rho, 0.0, None)
    return t**4 * (1.0 + 4.0 * rho), -20.0 * rho * t**3


def _plateau(rho: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Flat-topped bump ``(1 - rho^4)^3``."""
    q = np.clip(1.0 - rho**4, 0.0, None)
    return q**3, -12.0 * rho**3 * q * q


def _combine(*terms: tuple[float, tuple[np.ndarray, np.ndarray]]) -> tuple[np.ndarray, np.ndarray]:
    f = sum(w * t[0] for w, t in terms)
    d = sum(w * t[1] for w, t in terms)
    return f, d


# Unit height profiles f(rho), rho = r / R (R = footprint semi-axis), zero for rho >= 1.
# Positive = raised, negative = depressed. They are design choices (the paper gives no
# profiles): compact support makes the footprint, and with it the label bbox, exact.
_PROFILES: dict[str, Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]] = {
    "sharp_bump": _wendland,
    "low_dome": lambda r: _poly(r, 2.0),
    "bump": lambda r: _poly(r, 3.0),
    "dome": lambda r: _poly(r, 1.5),
    "plateau": _plateau,
    "dent": lambda r: _combine((-1.0, _poly(r, 2.5))),
    "shallow_dent": lambda r: _combine((-1.0, _poly(r, 2.0))),
    "crater": lambda r: _combine((-1.0, _poly(r, 3.0))),
    "crater_rim": lambda r: _combine((-1.0, _poly(r, 3.0, 0.65)), (0.35, _ring(r, 0.8, 0.2))),
    "dimpled_bump": lambda r: _combine((1.0, _poly(r, 3.0)), (-0.7, _poly(r, 3.0, 0.4))),
    "burn": lambda r: _combine((-1.0, _poly(r, 2.0)), (0.25, _ring(r, 0.85, 0.15))),
    "ring": lambda r: _ring(r, 0.72, 0.28),
}


@dataclass(frozen=True)
class DefectKind:
    """A defect type of the paint paper's Table 1 and how the simulator draws it.

    Attributes
    ----------
    name : type name written to ``labels.json``.
    profile : key of the unit height profile (see ``_PROFILES``).
    size_mm : (min, max) footprint major diameter, mm (uniform).
    height_um : (min, max) peak amplitude of the profile, micrometres (log-uniform).
    aspect : (min, max) minor/major axis ratio of the footprint.
    weight : relative frequency in the plant mix.
    cluster : (min, max) number of tiny craters for clustered defects (popping); 0 = single.
    """

    name: str
    profile: str
    size_mm: tuple[float, float]
    height_um: tuple[float, float]
    aspect: tuple[float, float] = (0.8, 1.0)
    weight: float = 0.05
    cluster: tuple[int, int] = (0, 0)


#: Table 1 of the paint paper with plausible sizes and heights (the paper gives none).
DEFECT_TYPES: dict[str, DefectKind] = {
    k.name: k
    for k in (
        DefectKind("dirt", "sharp_bump", (0.5, 1.5), (4.0, 30.0), (0.85, 1.0), 0.24),
        DefectKind("cold slug", "low_dome", (2.0, 6.0), (0.35, 3.0), (0.7, 1.0), 0.07),
        DefectKind("spits", "bump", (0.5, 1.2), (2.0, 10.0), (0.85, 1.0), 0.08),
        DefectKind("fish eye", "crater_rim", (1.0, 4.0), (1.5, 8.0), (0.85, 1.0), 0.08),
        DefectKind("flash", "bump", (1.5, 6.0), (2.0, 10.0), (0.15, 0.35), 0.03),
        DefectKind("blister", "dome", (1.0, 4.0), (2.0, 12.0), (0.8, 1.0), 0.05),
        DefectKind("TPO protrusion", "plateau", (1.0, 3.0), (3.0, 15.0), (0.7, 1.0), 0.04),
        DefectKind("over sanded", "shallow_dent", (2.0, 6.0), (0.3, 2.0), (0.25, 0.5), 0.06),
        DefectKind("hot pre-paint", "dimpled_bump", (1.5, 5.0), (0.6, 4.0), (0.8, 1.0), 0.03),
        DefectKind("overflame torch", "burn", (2.0, 6.0), (0.5, 3.0), (0.6, 1.0), 0.03),
        DefectKind("water spots", "ring", (1.5, 5.0), (0.15, 1.2), (0.8, 1.0), 0.05),
        DefectKind("TPO residue", "low_dome", (1.0, 3.0), (0.8, 5.0), (0.5, 0.9), 0.04),
        DefectKind("popping", "crater", (1.5, 5.0), (0.6, 3.0), (1.0, 1.0), 0.05, (5, 15)),
        DefectKind("HD post paint", "dent", (1.5, 5.0), (1.5, 8.0), (0.8, 1.0), 0.05),
    )
}
_TYPE_ALIASES = {
    "fisheye": "fish eye",
    "cold sludge": "cold slug",
    "tpo protusion": "TPO protrusion",
}


def _defect_kind(name: str) -> DefectKind:
    key = " ".join(str(name).strip().replace("_", " ").split())
    key = _TYPE_ALIASES.get(key.lower(), key)
    for kind in DEFECT_TYPES.values():
        if kind.name.lower() == key.lower():
            return kind
    raise ValueError(f"unknown defect type {name!r}; valid types: {list(DEFECT_TYPES)}")


@dataclass(frozen=True)
class HeightBump:
    """One compact height feature ``z = amplitude * f(rho)`` on the part.

    ``rho`` is the elliptical radius ``sqrt((x'/a)^2 + (y'/b)^2)`` in the bump's axes, which
    are rotated by ``angle_rad`` from the part's (u, v) axes; ``f`` is zero for ``rho >= 1``.
    """

    centre_mm: tuple[float, float]
    semi_axes_mm: tuple[float, float]
    angle_rad: float
    amplitude_mm: float
    profile: str

    def extent_mm(self) -> tuple[float, float]:
        """Half widths of the bump's axis-aligned bounding box in (u, v), mm."""
        a, b = self.semi_axes_mm
        c, s = math.cos(self.angle_rad), math.sin(self.angle_rad)
        return math.hypot(a * c, b * s), math.hypot(a * s, b * c)

    def slopes(self, du: np.ndarray, dv: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Height (mm) and slopes dz/du, dz/dv at offsets ``(du, dv)`` mm from the centre."""
        a, b = self.semi_axes_mm
        c, s = math.cos(self.angle_rad), math.sin(self.angle_rad)
        x = c * du + s * dv
        y = -s * du + c * dv
        rho = np.sqrt((x / a) ** 2 + (y / b) ** 2)
        f, df = _PROFILES[self.profile](rho)
        g = self.amplitude_mm * df / np.maximum(rho, 1e-6)
        gx, gy = g * x / (a * a), g * y / (b * b)
        return self.amplitude_mm * f, c * gx - s * gy, s * gx + c * gy


@dataclass(frozen=True)
class PaintDefect:
    """One physical defect on a part (the unit of ground truth).

    Attributes
    ----------
    defect_id : id unique within the part (``d1``, ``d2``, ...).
    type : type name (``DEFECT_TYPES``).
    part_uv_mm : centre, part frame (u, v) mm.
    size_mm : footprint major diameter, mm.
    height_um : peak amplitude of the profile, micrometres (> 0; whether the defect is a
        bump or a crater is the type's profile).
    semi_axes_mm, angle_rad : footprint ellipse (major, minor semi-axis) and orientation
        from the u axis; the defect changes the surface only inside it.
    bumps : the height features that make up the defect (several for popping).
    """

    defect_id: str
    type: str
    part_uv_mm: tuple[float, float]
    size_mm: float
    height_um: float
    semi_axes_mm: tuple[float, float]
    angle_rad: float
    bumps: tuple[HeightBump, ...]


def make_defect(
    rng: np.random.Generator,
    type: str,
    centre_mm: tuple[float, float],
    *,
    size_mm: float,
    height_um: float,
    defect_id: str = "d1",
    angle_rad: float | None = None,
) -> PaintDefect:
    """Build a defect of a given type, size and height at ``centre_mm`` (part frame).

    ``rng`` draws what the arguments leave open: the footprint's aspect ratio and
    orientation and, for popping, the layout of the tiny craters inside the footprint.
    """
    kind = _defect_kind(type)
    if not (math.isfinite(size_mm) and size_mm > 0):
        raise ValueError(f"defect size_mm must be a positive number, got {size_mm!r}")
    if not (math.isfinite(height_um) and height_um > 0):
        raise ValueError(f"defect height_um must be a positive number, got {height_um!r}")
    u, v = float(centre_mm[0]), float(centre_mm[1])
    aspect = float(rng.uniform(*kind.aspect))
    angle = float(rng.uniform(0.0, math.pi)) if angle_rad is None else float(angle_rad)
    a = size_mm / 2.0
    if kind.cluster[1] > 0:  # popping: many tiny craters inside one circular footprint
        b, aspect = a, 1.0
        n = int(rng.integers(kind.cluster[0], kind.cluster[1] + 1))
        bumps: list[HeightBump] = []
        for _ in range(20 * n):  # distinct pits: rejection-sample non-overlapping craters
            if len(bumps) == n:
                break
            r_crater = min(float(rng.uniform(0.125, 0.25)), a)
            reach = a - r_crater
            rad = reach * math.sqrt(float(rng.uniform()))
            th = float(rng.uniform(0.0, 2 * math.pi))
            cu, cv = u + rad * math.cos(th), v + rad * math.sin(th)
            if any(
                math.hypot(cu - o.centre_mm[0], cv - o.centre_mm[1]) < r_crater + o.semi_axes_mm[0]
                for o in bumps
            ):
                continue
            depth = height_um * float(rng.uniform(0.5, 1.0)) * 1e-3
            bumps.append(HeightBump((cu, cv), (r_crater, r_crater), 0.0, depth, kind.profile))
        bumps_t = tuple(bumps)
    else:
        b = a * aspect
        bumps_t = (HeightBump((u, v), (a, b), angle, height_um * 1e-3, kind.profile),)
    return PaintDefect(
        defect_id=defect_id,
        type=kind.name,
        part_uv_mm=(u, v),
        size_mm=float(size_mm),
        height_um=float(height_um),
        semi_axes_mm=(a, b),
        angle_rad=angle if kind.cluster[1] == 0 else 0.0,
        bumps=bumps_t,
    )


def _draw_defect(
    rng: np.random.Generator, kind: DefectKind, centre: tuple[float, float], defect_id: str
) -> PaintDefect:
    size = float(rng.uniform(*kind.size_mm))
    lo, hi = kind.height_um
    height = float(math.exp(rng.uniform(math.log(lo), math.log(hi))))
    return make_defect(rng, kind.name, centre, size_mm=size, height_um=height, defect_id=defect_id)


def defect_heights(
    defects: Sequence[PaintDefect] | Sequence[HeightBump], u: np.ndarray, v: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Height (mm) and slopes (dz/du, dz/dv) of defects at part points.

    Parameters
    ----------
    defects : PaintDefect or HeightBump sequence
    u, v : ndarray, same shape, part frame mm

    Returns
    -------
    z, dz_du, dz_dv : ndarray of the shape of ``u``, float64
    """
    u = np.asarray(u, dtype=np.float64)
    v = np.asarray(v, dtype=np.float64)
    z, zu, zv = np.zeros_like(u), np.zeros_like(u), np.zeros_like(u)
    bumps = [b for d in defects for b in (d.bumps if isinstance(d, PaintDefect) else (d,))]
    for bump in bumps:
        h, hu, hv = bump.slopes(u - bump.centre_mm[0], v - bump.centre_mm[1])
        z += h
        zu += hu
        zv += hv
    return z, zu, zv


# =========================================================================== surfaces


class Surface(Protocol):
    """A defect-free part surface: ``evaluate(u, v) -> (z, dz/du, dz/dv, sdf)``.

    All arrays float32 of the shape of ``u``; ``z`` in mm along the normal of the unrolled
    reference, ``sdf`` the signed distance (mm) to the nearest part edge, positive on the
    part.
    """

    def evaluate(self, u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, ...]: ...


@dataclass(frozen=True, eq=False)
class OrangePeel:
    """A band-limited random height texture of the clear coat, sampled on a grid.

    Attributes
    ----------
    origin_mm : (u, v) of grid element [0, 0], mm.
    pitch_mm : grid spacing, mm.
    height_mm, slope_u, slope_v : (rows, cols) float32 height and its exact (spectral)
        derivatives along u and v; rows run along v.
    periodic : if True the grid is one period of a periodic texture and tiles the plane
        (sampling wraps); otherwise samples outside it are mirrored.
    """

    origin_mm: tuple[float, float]
    pitch_mm: float
    height_mm: np.ndarray
    slope_u: np.ndarray
    slope_v: np.ndarray
    periodic: bool = False

    def sample(self, u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Bilinear samples (OpenCV ``remap``) of height and slopes at part points ``(u, v)``."""
        mx = ((u - self.origin_mm[0]) / self.pitch_mm).astype(_F32, copy=False)
        my = ((v - self.origin_mm[1]) / self.pitch_mm).astype(_F32, copy=False)
        if self.periodic:  # BORDER_WRAP tiles; a whole-period shift keeps indices small
            rows, cols = self.height_mm.shape
            mx = mx - _F32(cols * math.floor(float(mx.min()) / cols))
            my = my - _F32(rows * math.floor(float(my.min()) / rows))
            border = cv2.BORDER_WRAP
        else:
            border = cv2.BORDER_REFLECT_101
        out = []
        for grid in (self.height_mm, self.slope_u, self.slope_v):
            out.append(cv2.remap(grid, mx, my, cv2.INTER_LINEAR, borderMode=border))
        return out[0], out[1], out[2]


def make_orange_peel(
    rng: np.random.Generator,
    extent_mm: tuple[float, float, float, float],
    *,
    slope_rms: float = 1.4e-4,
    wavelength_mm: tuple[float, float] = (2.5, 15.0),
    pitch_mm: float = 0.5,
    periodic: bool = False,
) -> OrangePeel:
    """Random orange-peel texture over ``extent_mm = (u0, v0, u1, v1)``.

    White noise filtered in the Fourier domain to the band ``wavelength_mm`` with a
    ``k^-1.5`` amplitude spectrum (long waves dominate, as in wave-scan measurements of
    clear coats), scaled to the RMS slope ``slope_rms`` (rad). Slopes are the exact spectral
    derivatives, so the reflection model sees a consistent surface. The FFT makes the
    field periodic over the extent; with ``periodic`` it is used as a tile that repeats
    (cheap for a whole bumper: a tile larger than one field of view never repeats within
    an image).
    """
    u0, v0, u1, v1 = extent_mm
    extra = 0 if periodic else 1
    nu = int(math.ceil((u1 - u0) / pitch_mm - 1e-9)) + extra
    nv = int(math.ceil((v1 - v0) / pitch_mm - 1e-9)) + extra
    noise = rng.standard_normal((nv, nu), dtype=np.float32)
    spec = scipy.fft.rfft2(noise)
    ku = scipy.fft.rfftfreq(nu, d=pitch_mm).astype(_F32)[None, :]
    kv = scipy.fft.fftfreq(nv, d=pitch_mm).astype(_F32)[:, None]
    k = np.sqrt(ku * ku + kv * kv)
    k_lo, k_hi = 1.0 / wavelength_mm[1], 1.0 / wavelength_mm[0]
    # raised-cosine band edges over a factor 1.5 in k, k^-1.5 amplitude inside
    lk = np.log(np.maximum(k, 1e-9))
    edge = math.log(1.5)
    w_lo = np.clip((lk - math.log(k_lo)) / edge + 0.5, 0.0, 1.0)
    w_hi = np.clip((math.log(k_hi) - lk) / edge + 0.5, 0.0, 1.0)
    band = (0.5 - 0.5 * np.cos(np.pi * w_lo)) * (0.5 - 0.5 * np.cos(np.pi * w_hi))
    spec = spec * (band * np.maximum(k, k_lo) ** -1.5)
    height = scipy.fft.irfft2(spec, s=(nv, nu)).astype(_F32)
    su = scipy.fft.irfft2(spec * (2j * np.pi * ku), s=(nv, nu)).astype(_F32)
    sv = scipy.fft.irfft2(spec * (2j * np.pi * kv), s=(nv, nu)).astype(_F32)
    rms = float(np.sqrt(np.mean(su * su + sv * sv)))
    scale = slope_rms / rms if rms > 0 else 0.0
    return OrangePeel((u0, v0), pitch_mm, height * scale, su * scale, sv * scale, periodic)


def _smoothstep(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``3t^2 - 2t^3`` on [0, 1] (clamped) and its derivative."""
    t = np.clip(t, 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t), 6.0 * t * (1.0 - t)


def _edge_rolloff(sdf: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """Quarter-round edge of ``radius`` mm: height drop and its derivative along the sdf."""
    d = np.clip(sdf, 0.0, radius)
    q = radius - d
    root = np.sqrt(np.maximum(radius * radius - q * q, 1e-12))
    drop = radius - root
    slope = np.minimum(q / root, 8.0)  # the last ~0.1 mm is near-vertical: clip
    return -drop, slope


class _Sdf(NamedTuple):
    d: np.ndarray
    du: np.ndarray
    dv: np.ndarray


def _sdf_min(a: _Sdf | None, b: _Sdf) -> _Sdf:
    if a is None:
        return b
    m = b.d < a.d
    return _Sdf(np.where(m, b.d, a.d), np.where(m, b.du, a.du), np.where(m, b.dv, a.dv))


def _sdf_circle(u, v, cu, cv, r) -> _Sdf:
    du, dv = u - cu, v - cv
    n = np.maximum(np.sqrt(du * du + dv * dv), 1e-6)
    return _Sdf(n - r, du / n, dv / n)


def _sdf_ellipse(u, v, cu, cv, a, b, angle) -> _Sdf:
    """First-order distance outside an ellipse hole: ``(q - 1) / |grad q|``."""
    c, s = math.cos(angle), math.sin(angle)
    x = c * (u - cu) + s * (v - cv)
    y = -s * (u - cu) + c * (v - cv)
    q = np.sqrt((x / a) ** 2 + (y / b) ** 2)
    gx, gy = x / (a * a * np.maximum(q, 1e-6)), y / (b * b * np.maximum(q, 1e-6))
    gn = np.maximum(np.sqrt(gx * gx + gy * gy), 1e-9)
    nx, ny = gx / gn, gy / gn
    return _Sdf((q - 1.0) / gn, c * nx - s * ny, s * nx + c * ny)


def _sdf_round_rect(u, v, cu, cv, hu, hv, r) -> _Sdf:
    """Exact distance outside a rounded-rectangle hole (half sizes hu, hv, corner radius r)."""
    pu, pv = u - cu, v - cv
    qu, qv = np.abs(pu) - (hu - r), np.abs(pv) - (hv - r)
    ou, ov = np.maximum(qu, 0.0), np.maximum(qv, 0.0)
    outer = np.sqrt(ou * ou + ov * ov)
    d = outer + np.minimum(np.maximum(qu, qv), 0.0) - r
    corner = outer > 0
    on = np.maximum(outer, 1e-9)
    gu = np.where(corner, ou / on, (qu >= qv).astype(u.dtype)) * np.sign(pu)
    gv = np.where(corner, ov / on, (qv > qu).astype(u.dtype)) * np.sign(pv)
    return _Sdf(d, gu, gv)


def _fog_lamp(u: np.ndarray, v: np.ndarray) -> _Sdf:
    return _sdf_ellipse(u, v, 700.0, 338.0, 60.0, 30.0, -0.15)


@dataclass(frozen=True, eq=False)
class BumperSurface:
    """The unrolled half front bumper (model ``SUV-front``) with its orange peel.

    Frame: ``u`` mm from the bumper's symmetry line towards the wheel arch, ``v`` mm from
    the top edge down; ``z`` mm towards the camera. The features and where they fall in
    the default 6 x 4 segment grid (segments numbered row by row from the top left):

    ========================  ===========================================  ===============
    feature                   shape                                        segments
    ========================  ===========================================  ===============
    crown                     convex, R 2600 mm along u, 1100 mm along v   all
    corner wrap               curvature rising to 1/600 mm at u = 840      6, 12, 18, 24
    top edge roll, lower lip  R 80 mm over the top 25 mm, R 150 mm below   1-6, 19-24
    character line            1.2 mm rounded rib (R ~ 10 mm) at v ~ 178    8, 9, 10
    bulge                     1 mm Gaussian (30 x 7 mm) at (440, 178) mm   9, 10
    grille opening            rounded slot on the symmetry line            13, 14, 19, 20
    parking sensors           two 19 mm holes                              16, 17, 20-23
    fog-lamp pocket           ellipse hole in a 5 mm recess                17, 18, 23, 24
    ========================  ===========================================  ===============

    Every part edge ends in a 3 mm quarter-round roll-off.
    """

    orange_peel: OrangePeel | None = None
    edge_radius_mm: float = 3.0

    # ---- outline: signed distance to the nearest edge (positive on the part)
    def sdf(self, u: np.ndarray, v: np.ndarray, *, fog: _Sdf | None = None) -> _Sdf:
        """Signed distance (mm) to the nearest part edge and its gradient.

        Exact within ``_SDF_REACH_MM`` of an edge; farther away it is only a lower bound
        (edges whose bounding box is farther than that from all points are skipped).
        ``fog`` is the fog-lamp opening's distance if the caller has it already.
        """
        reach = _SDF_REACH_MM
        umin, umax = float(u.min()), float(u.max())
        vmin, vmax = float(v.min()), float(v.max())

        def near(u0: float, u1: float, v0: float, v1: float) -> bool:
            return (
                umax > u0 - reach and umin < u1 + reach and vmax > v0 - reach and vmin < v1 + reach
            )

        out: _Sdf | None = None
        s = 1.0 / 840.0**2
        if vmin < 12.0 + reach:
            v_top, dv_top = 4.0 + 8.0 * u * u * s, 16.0 * u * s
            n = np.sqrt(1.0 + dv_top * dv_top)
            out = _sdf_min(out, _Sdf((v - v_top) / n, -dv_top / n, 1.0 / n))
        if vmax > 452.0 - reach:
            v_bot, dv_bot = 458.0 - 6.0 * u * u * s, -12.0 * u * s
            n = np.sqrt(1.0 + dv_bot * dv_bot)
            out = _sdf_min(out, _Sdf((v_bot - v) / n, dv_bot / n, -1.0 / n))
        if umax > 880.0 - reach:
            out = _sdf_min(out, _Sdf(880.0 - u, np.full_like(u, -1.0), np.zeros_like(u)))
        if near(-40, 150, 268, 322):
            out = _sdf_min(out, _sdf_round_rect(u, v, 55.0, 295.0, 95.0, 27.0, 14.0))
        if near(640, 760, 308, 368):
            out = _sdf_min(out, fog if fog is not None else _fog_lamp(u, v))
        for cu, cv in ((250.0, 388.0), (520.0, 376.0)):
            if near(cu - 10, cu + 10, cv - 10, cv + 10):
                out = _sdf_min(out, _sdf_circle(u, v, cu, cv, 9.5))
        if out is None:
            zero = np.zeros_like(u)
            out = _Sdf(np.full_like(u, 2.0 * reach), zero, zero)
        return out

    def evaluate(self, u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, ...]:
        """Height, slopes and signed edge distance at part points (float32, mm)."""
        u = np.asarray(u, dtype=_F32)
        v = np.asarray(v, dtype=_F32)
        umin, umax = float(u.min()), float(u.max())
        vmin, vmax = float(v.min()), float(v.max())
        # crown
        dv = v - 220.0
        z = u * u * (-1.0 / 5200.0) - dv * dv * (1.0 / 2200.0)
        zu = u * (-1.0 / 2600.0)
        zv = dv * (-1.0 / 1100.0)
        # corner wrap: curvature grows linearly from u = 600 to 1/600 mm at u = 840
        if umax > 600.0:
            c = 1.0 / (1200.0 * 240.0)
            t = np.maximum(u - 600.0, 0.0)
            z -= (c / 3.0) * t * t * t
            zu -= c * t * t
        # rolled top edge and lower lip
        if vmin < 25.0:
            t = np.maximum(25.0 - v, 0.0)
            z -= t * t * (1.0 / 160.0)
            zv += t * (1.0 / 80.0)
        if vmax > 420.0:
            t = np.maximum(v - 420.0, 0.0)
            z -= t * t * (1.0 / 300.0)
            zv -= t * (1.0 / 150.0)
        # character line: a raised rounded rib along v_f(u), steep above, flatter below,
        # tapered in and out along u (local: it leaves the rest of the part alone)
        if umax > 210.0 and umin < 510.0 and vmax > 150.0 and vmin < 205.0:
            ramp_in, d_in = _smoothstep((u - 210.0) / 70.0)
            ramp_out, d_out = _smoothstep((510.0 - u) / 70.0)
            taper = ramp_in * ramp_out
            dtaper = (d_in * ramp_out - ramp_in * d_out) / 70.0
            phase = (u - 210.0) * (2.0 * math.pi / 300.0)
            v_f = 178.0 + 4.0 * np.sin(phase)
            dv_f = np.cos(phase) * (4.0 * 2.0 * math.pi / 300.0)
            t = v - v_f
            inv_w2 = np.where(t < 0.0, _F32(1.0 / 3.5**2), _F32(1.0 / 4.5**2))
            rib = 1.2 * np.exp(-0.5 * t * t * inv_w2)
            drib = -rib * t * inv_w2
            z += taper * rib
            zv += taper * drib
            zu += dtaper * rib - taper * drib * dv_f
            # bulge on the line
            gu, gv = (u - 440.0) * (1.0 / 30.0), (v - 178.0) * (1.0 / 7.0)
            g = np.exp(-0.5 * (gu * gu + gv * gv))
            z += g
            zu -= g * gu * (1.0 / 30.0)
            zv -= g * gv * (1.0 / 7.0)
        # fog-lamp recess around its opening
        fog = None
        if umax > 580.0 and vmax > 250.0:
            fog = _fog_lamp(u, v)
            dd = np.maximum(fog.d, 0.0)
            rec = -5.0 * np.exp(-((dd / 18.0) ** 2))
            dr = rec * (-2.0 * dd / 18.0**2)
            z += rec
            zu += dr * fog.du
            zv += dr * fog.dv
        sdf = self.sdf(u, v, fog=fog)
        if float(sdf.d.min()) < self.edge_radius_mm:
            drop, slope = _edge_rolloff(sdf.d, self.edge_radius_mm)
            z += drop
            zu += slope * sdf.du
            zv += slope * sdf.dv
        if self.orange_peel is not None:
            h, hu, hv = self.orange_peel.sample(u, v)
            z += h
            zu += hu
            zv += hv
        return z, zu, zv, sdf.d.astype(_F32, copy=False)


@dataclass(frozen=True, eq=False)
class PatchSurface:
    """A small flat test patch, optionally with a rounded feature line and a part edge.

    Frame: the patch's part coordinates equal pixel coordinates times ``mm_per_px``.

    Attributes
    ----------
    crease_curvature : peak curvature (1/mm) of a rounded convex feature line through
        ``crease_point_mm`` whose normal is at ``crease_normal_rad`` from the u axis; the
        surface turns by ``2 * crease_width_mm * crease_curvature`` rad across it. The patch
        also bends gently (spherical curvature ``crease_curvature / 10``). 0 = flat.
    edge_u_mm : the part ends at ``u = edge_u_mm`` (nothing beyond), or None.
    """

    orange_peel: OrangePeel | None
    crease_curvature: float = 0.0
    crease_point_mm: tuple[float, float] = (0.0, 0.0)
    crease_normal_rad: float = -math.pi / 6
    crease_width_mm: float = 6.0
    edge_u_mm: float | None = None
    edge_radius_mm: float = 3.0

    def evaluate(self, u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, ...]:
        u = np.asarray(u, dtype=_F32)
        v = np.asarray(v, dtype=_F32)
        z = np.zeros_like(u)
        zu = np.zeros_like(u)
        zv = np.zeros_like(u)
        k = float(self.crease_curvature)
        if k != 0.0:
            cu, cv = self.crease_point_mm
            nx, ny = math.cos(self.crease_normal_rad), math.sin(self.crease_normal_rad)
            w = self.crease_width_mm
            t = ((u - cu) * nx + (v - cv) * ny) / w
            logcosh = np.logaddexp(t, -t) - math.log(2.0)
            z = z - k * w * w * logcosh
            s = -k * w * np.tanh(t)
            zu, zv = zu + s * nx, zv + s * ny
            kg = k / 10.0
            z = z - 0.5 * kg * ((u - cu) ** 2 + (v - cv) ** 2)
            zu, zv = zu - kg * (u - cu), zv - kg * (v - cv)
        if self.edge_u_mm is not None:
            d = self.edge_u_mm - u
            drop, slope = _edge_rolloff(d, self.edge_radius_mm)
            z, zu = z + drop, zu - slope
        else:
            d = np.full_like(u, 1e4)
        if self.orange_peel is not None:
            h, hu, hv = self.orange_peel.sample(u, v)
            z, zu, zv = z + h, zu + hu, zv + hv
        return z.astype(_F32), zu.astype(_F32), zv.astype(_F32), d.astype(_F32)


# =========================================================================== parts


@dataclass(frozen=True, eq=False)
class PaintPart:
    """One physical bumper: its surface (shared by all its captures) and its defects."""

    part_id: str
    colour: str
    surface: BumperSurface
    defects: tuple[PaintDefect, ...]
    family: str = "bumper"
    model: str = "SUV-front"


def _place_defect(
    rng: np.random.Generator, surface: BumperSurface, radius: float
) -> tuple[float, float]:
    """A defect centre on the part: anywhere (80 %), on the character line (12 %) or near an edge (8 %)."""
    mode = rng.choice(3, p=[0.80, 0.12, 0.08])
    for _ in range(400):
        if mode == 1:
            u = float(rng.uniform(230.0, 490.0))
            v = (
                178.0
                + 4.0 * math.sin(2 * math.pi * (u - 210.0) / 300.0)
                + float(rng.normal(0, 8.0))
            )
        else:
            u = float(rng.uniform(0.0, PART_EXTENT_MM[0]))
            v = float(rng.uniform(0.0, PART_EXTENT_MM[1]))
        d = float(surface.sdf(np.array([u], _F32), np.array([v], _F32)).d[0])
        if d < radius + 0.5:
            continue
        if mode == 2 and d > 20.0:
            continue
        return u, v
    return 420.0, 230.0 + float(rng.uniform(-20, 20))


def draw_part(
    rng: np.random.Generator,
    *,
    part_id: str,
    colour: str,
    defect_free_probability: float = 0.2,
    mean_defects: float = 2.8,
) -> PaintPart:
    """A random bumper of ``colour``: orange peel and defects from the plant's mix.

    A part is defect-free with ``defect_free_probability``; otherwise it has
    ``1 + Poisson(mean_defects - 1)`` defects, types drawn by ``DefectKind.weight``, sizes
    uniform and heights log-uniform in each type's range, placed anywhere on the part
    (including near edges and on the character line).
    """
    colour_key, _ = _colour(colour)
    slope_rms = float(rng.uniform(0.8e-4, 2.0e-4))
    peel = make_orange_peel(rng, (0.0, 0.0, 320.0, 320.0), slope_rms=slope_rms, periodic=True)
    surface = BumperSurface(orange_peel=peel)
    n = 0 if rng.uniform() < defect_free_probability else 1 + int(rng.poisson(mean_defects - 1.0))
    kinds = list(DEFECT_TYPES.values())
    p = np.array([k.weight for k in kinds])
    defects = []
    for i in range(n):
        kind = kinds[int(rng.choice(len(kinds), p=p / p.sum()))]
        centre = _place_defect(rng, surface, kind.size_mm[1] / 2.0)
        defects.append(_draw_defect(rng, kind, centre, f"d{i + 1}"))
    return PaintPart(part_id=part_id, colour=colour_key, surface=surface, defects=tuple(defects))


def rework_part(
    rng: np.random.Generator, part: PaintPart, *, repair_probability: float = 0.7
) -> PaintPart:
    """The same part after rework: each defect repaired with ``repair_probability``.

    A repaired spot is sanded and polished; a quarter of them leave an ``over sanded`` mark
    (a new defect with a new id). The surface texture is unchanged.
    """
    kept: list[PaintDefect] = []
    next_id = 1 + max(
        (int(d.defect_id[1:]) for d in part.defects if d.defect_id[1:].isdigit()), default=0
    )
    for d in part.defects:
        if rng.uniform() >= repair_probability:
            kept.append(d)
        elif rng.uniform() < 0.25:
            kind = DEFECT_TYPES["over sanded"]
            kept.append(_draw_defect(rng, kind, d.part_uv_mm, f"d{next_id}"))
            next_id += 1
    return PaintPart(part.part_id, part.colour, part.surface, tuple(kept), part.family, part.model)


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


# =========================================================================== capture plan


def segment_grid(n_segments: int) -> tuple[int, int]:
    """(columns, rows) of the segment grid: ``cols * rows == n_segments``, aspect near 1.5.

    24 segments give the paper's 6 x 4 grid (Figure 11).
    """
    if not isinstance(n_segments, int | np.integer) or n_segments < 1:
        raise ValueError(f"n_segments must be a positive integer, got {n_segments!r}")
    best = None
    for rows in range(1, int(math.isqrt(n_segments)) + 1):
        if n_segments % rows == 0:
            cols = n_segments // rows
            score = abs(math.log(cols / rows / 1.5))
            if best is None or score < best[0]:
                best = (score, cols, rows)
    assert best is not None
    return best[1], best[2]


@dataclass(frozen=True, eq=False)
class SegmentView:
    """Where the camera looks for one segment of one capture.

    Attributes
    ----------
    segment : segment number (1-based, row by row from the top left of the grid).
    pixel_to_part_mm : (2, 3) float64, pixel ``[x, y, 1]`` -> part ``[u, v]`` mm (archive-v1).
    size : (width, height) px.
    tangent_plane : (u0, v0, z0, dz/du, dz/dv): the plane the robot holds the screen
        parallel to, ``z = z0 + p_u (u - u0) + p_v (v - v0)`` in the part frame.
    standoff_mm : camera/screen distance to the tangent plane.
    phase_offset_rad : phase of the screen pattern at screen coordinate 0.
    """

    segment: int
    pixel_to_part_mm: np.ndarray
    size: tuple[int, int]
    tangent_plane: tuple[float, float, float, float, float]
    standoff_mm: float
    phase_offset_rad: float

    @property
    def mm_per_px(self) -> float:
        return float(math.sqrt(abs(np.linalg.det(self.pixel_to_part_mm[:, :2]))))

    def part_to_pixel(self, uv: np.ndarray) -> np.ndarray:
        """Inverse of ``pixel_to_part_mm``: (n, 2) part mm -> (n, 2) pixel ``[x, y]``."""
        m = self.pixel_to_part_mm
        lin_inv = np.linalg.inv(m[:, :2])
        return (np.atleast_2d(np.asarray(uv, dtype=np.float64)) - m[:, 2]) @ lin_inv.T


@dataclass(frozen=True, eq=False)
class CapturePlan:
    """Everything a capture's images depend on except the per-segment noise."""

    part: PaintPart
    schedule: str
    shifts_rad: tuple[float, ...]
    axis: str
    bit_depth: int
    size: tuple[int, int]
    views: tuple[SegmentView, ...]
    exposure_gain: float
    optics: Optics = DEFAULT_OPTICS


def _check_size(size: Sequence[int]) -> tuple[int, int]:
    try:
        w, h = (int(size[0]), int(size[1]))
    except (TypeError, ValueError, IndexError):
        raise ValueError(f"size must be (width, height) in pixels, got {size!r}") from None
    if len(size) != 2 or w < 8 or h < 8 or w != size[0] or h != size[1]:
        raise ValueError(f"size must be two integers >= 8 (width, height), got {size!r}")
    return w, h


def _check_common(axis: str | None, bit_depth: int) -> None:
    if axis is not None and axis not in ("x", "y"):
        raise ValueError(f"axis must be 'x' or 'y' (or None to draw one), got {axis!r}")
    if bit_depth not in (8, 16):
        raise ValueError(f"bit_depth must be 8 or 16, got {bit_depth!r}")


def _fit_tangent_plane(
    surface: Surface, affine: np.ndarray, size: tuple[int, int]
) -> tuple[float, ...]:
    """Least-squares plane through the part surface seen by a segment (robot path planning)."""
    w, h = size
    xs, ys = np.meshgrid(np.linspace(0, w - 1, 15), np.linspace(0, h - 1, 11))
    u = affine[0, 0] * xs + affine[0, 1] * ys + affine[0, 2]
    v = affine[1, 0] * xs + affine[1, 1] * ys + affine[1, 2]
    z, _, _, sdf = surface.evaluate(u.astype(_F32), v.astype(_F32))
    u0, v0 = float(u.mean()), float(v.mean())
    ok = sdf > 3.0
    if ok.sum() < 10:
        return (u0, v0, 0.0, 0.0, 0.0)
    m = np.column_stack([np.ones(ok.sum()), u[ok] - u0, v[ok] - v0])
    coef, *_ = np.linalg.lstsq(m, z[ok].astype(np.float64), rcond=None)
    return (u0, v0, float(coef[0]), float(coef[1]), float(coef[2]))


def _rigid(theta: float, tu: float, tv: float, about: tuple[float, float]) -> np.ndarray:
    """3x3 homogeneous rotation by theta about ``about`` followed by a shift."""
    c, s = math.cos(theta), math.sin(theta)
    r = np.array([[c, -s], [s, c]])
    p = np.asarray(about, dtype=np.float64)
    out = np.eye(3)
    out[:2, :2] = r
    out[:2, 2] = p - r @ p + np.array([tu, tv])
    return out


def plan_capture(
    rng: np.random.Generator,
    part: PaintPart,
    *,
    size: tuple[int, int] = (1024, 768),
    n_segments: int = 24,
    schedule: str = "mixed",
    axis: str | None = None,
    bit_depth: int = 8,
    optics: Optics = DEFAULT_OPTICS,
) -> CapturePlan:
    """Draw a capture of ``part``: schedule, fringe axis, part placement and robot poses.

    The segment grid (:func:`segment_grid`) covers the part with overlapping fields of view
    of ``FIELD_OF_VIEW_MM`` width; the mm-per-pixel scale is ``FIELD_OF_VIEW_MM / width`` so
    the physical field of view does not depend on ``size``. The part is placed with a
    random rigid error (about 1.5 mm, 0.2 degrees) and each robot pose repeats to about
    0.3 mm; ``pixel_to_part_mm`` includes both (the station measures placement).
    """
    w, h = _check_size(size)
    _check_common(axis, bit_depth)
    if schedule == "mixed":
        names = list(PHASE_SCHEDULES)
        schedule = names[int(rng.integers(len(names)))]
    shifts = phase_schedule(schedule)
    if axis is None:
        axis = "x" if rng.uniform() < 0.5 else "y"
    cols, rows = segment_grid(n_segments)
    mm_px = FIELD_OF_VIEW_MM / w
    fov_u, fov_v = mm_px * w, mm_px * h
    u0, v0, u1, v1 = _GRID_SPAN_MM
    centre = (PART_EXTENT_MM[0] / 2, PART_EXTENT_MM[1] / 2)
    placement = _rigid(
        float(rng.normal(0, 0.0035)), float(rng.normal(0, 1.5)), float(rng.normal(0, 1.5)), centre
    )
    gain = float(np.clip(rng.normal(1.0, 0.04), 0.9, 1.1))
    views = []
    for k in range(cols * rows):
        r, c = divmod(k, cols)
        uc = (u0 + u1) / 2 if cols == 1 else u0 + fov_u / 2 + c * (u1 - u0 - fov_u) / (cols - 1)
        vc = (v0 + v1) / 2 if rows == 1 else v0 + fov_v / 2 + r * (v1 - v0 - fov_v) / (rows - 1)
        nominal = np.array(
            [
                [mm_px, 0.0, uc - mm_px * (w - 1) / 2],
                [0.0, mm_px, vc - mm_px * (h - 1) / 2],
                [0, 0, 1],
            ]
        )
        plane = _fit_tangent_plane(part.surface, nominal[:2], (w, h))
        robot = _rigid(
            float(rng.normal(0, 0.0008)),
            float(rng.normal(0, 0.3)),
            float(rng.normal(0, 0.3)),
            (uc, vc),
        )
        affine = (placement @ robot @ nominal)[:2]
        tilt_u, tilt_v = rng.normal(0, 0.0015, size=2)
        standoff = float(np.clip(rng.normal(optics.standoff_mm, 6.0), 350.0, 450.0))
        views.append(
            SegmentView(
                segment=k + 1,
                pixel_to_part_mm=affine,
                size=(w, h),
                tangent_plane=(
                    plane[0],
                    plane[1],
                    plane[2],
                    plane[3] + float(tilt_u),
                    plane[4] + float(tilt_v),
                ),
                standoff_mm=standoff,
                phase_offset_rad=float(rng.uniform(0, 2 * math.pi)),
            )
        )
    return CapturePlan(part, schedule, shifts, axis, bit_depth, (w, h), tuple(views), gain, optics)


# =========================================================================== rendering


@dataclass(frozen=True, eq=False)
class RenderedSegment:
    """Images of one segment and the noise-free truth maps behind them.

    Attributes
    ----------
    images : list of (H, W) uint8 or uint16, one per phase shift, in order.
    fringe_region : (H, W) bool
        Pixels that show fringes on the defect-free surface: the reflected ray lands on the
        screen (soft-edge weight >= 0.5), the pixel is entirely on the part, pixel
        integration leaves >= 30 % of the fringe contrast, and the pixel is not blinded
        (mean level < full scale).
    phase_rad, ambient, modulation : (H, W) float32 or None
        Only with ``keep_maps``: the wrapped phase ``phi`` (rad), ``A`` and ``B`` (fractions of
        full scale) of the noise-free, unshifted pixel signal ``A + B cos(phi + delta)``.
    """

    images: list[np.ndarray]
    fringe_region: np.ndarray
    phase_rad: np.ndarray | None = None
    ambient: np.ndarray | None = None
    modulation: np.ndarray | None = None


def _bump_windows(
    bumps: Sequence[HeightBump], view: SegmentView, ss: int
) -> list[tuple[HeightBump, int, int, int, int]]:
    """Sub-sample index boxes (i0, i1, j0, j1; exclusive ends) of the bumps inside the view."""
    w, h = view.size
    out = []
    for bump in bumps:
        eu, ev = bump.extent_mm()
        cu, cv = bump.centre_mm
        corners = np.array(
            [[cu - eu, cv - ev], [cu + eu, cv - ev], [cu - eu, cv + ev], [cu + eu, cv + ev]]
        )
        px = view.part_to_pixel(corners)
        x0, y0 = px.min(axis=0)
        x1, y1 = px.max(axis=0)
        if x1 < -1 or y1 < -1 or x0 > w or y0 > h:
            continue
        i0 = max(int(math.floor((x0 + 0.5) * ss - 0.5)) - 2, 0)
        i1 = min(int(math.ceil((x1 + 0.5) * ss - 0.5)) + 3, w * ss)
        j0 = max(int(math.floor((y0 + 0.5) * ss - 0.5)) - 2, 0)
        j1 = min(int(math.ceil((y1 + 0.5) * ss - 0.5)) + 3, h * ss)
        if i1 > i0 and j1 > j0:
            out.append((bump, i0, i1, j0, j1))
    return out


def _relative_slopes(view: SegmentView, u, v, z, zu, zv):
    """Height and slopes relative to the tangent plane, rotated into the camera frame."""
    u0, v0, z0, pu, pv = view.tangent_plane
    zr = z - (z0 + pu * (u - u0) + pv * (v - v0))
    gu, gv = zu - pu, zv - pv
    lin = (view.pixel_to_part_mm[:, :2] / view.mm_per_px).tolist()  # rotation camera -> part
    ga = lin[0][0] * gu + lin[1][0] * gv
    gb = lin[0][1] * gu + lin[1][1] * gv
    return zr, ga, gb


def _screen_phase(view: SegmentView, optics: Optics, axis: str, a, b, zr, ga, gb):
    """Phase of the reflected screen pattern and the on-screen weight at each sub-sample."""
    sx, sy, valid = reflected_screen_point(
        a, b, zr, ga, gb, standoff_mm=view.standoff_mm, camera_offset_mm=optics.camera_offset_mm
    )
    half_w, half_h = optics.screen_size_mm[0] / 2, optics.screen_size_mm[1] / 2
    e = optics.screen_edge_mm
    wx, _ = _smoothstep((half_w - np.abs(sx)) / e)
    wy, _ = _smoothstep((half_h - np.abs(sy)) / e)
    weight = np.where(valid, wx * wy, 0.0).astype(_F32)
    s = sx if axis == "x" else sy
    phi = (2.0 * math.pi / optics.screen_period_mm) * s + view.phase_offset_rad
    return phi.astype(_F32), weight


def _integration_contrast(phi: np.ndarray) -> np.ndarray:
    """Fringe contrast left after integrating each sub-sample over its area (box MTF)."""
    fy, fx = np.gradient(phi)
    return _box_mtf(fx / (2 * math.pi)) * _box_mtf(fy / (2 * math.pi))


def _downsample(img: np.ndarray, w: int, h: int) -> np.ndarray:
    return cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA)


def render_view(
    rng: np.random.Generator,
    surface: Surface,
    bumps: Sequence[HeightBump],
    view: SegmentView,
    *,
    appearance: PaintAppearance,
    shifts_rad: Sequence[float],
    axis: str,
    bit_depth: int = 8,
    optics: Optics = DEFAULT_OPTICS,
    exposure_gain: float = 1.0,
    keep_maps: bool = False,
) -> RenderedSegment:
    """Render the phase-shifted images of one segment.

    Per sub-sample (``optics.supersample`` per pixel and axis): the surface and defect
    slopes relative to the tangent plane, the reflected screen point
    (:func:`reflected_screen_point`), the pattern phase ``2 pi s / P + offset``, the on-screen
    weight and the contrast left by integrating the sub-sample's area. Radiometry:
    ``A = spec/2 * w * cov + diffuse/2 * illum * cov + background * (1 - cov)`` and
    ``B = spec/2 * m * w * cov * contrast`` (``cov`` = part coverage), averaged to pixels.
    Then per frame: :func:`phase_shifted_frame` with the frame's phase jitter, screen
    flicker, stray-light drift, a sub-pixel vibration shift, lens blur, shot and read
    noise, clipping at full scale and quantisation.

    Parameters
    ----------
    rng : numpy.random.Generator
        Draws the per-frame nuisances and the noise.
    surface : Surface
        Defect-free surface (:class:`BumperSurface` or :class:`PatchSurface`).
    bumps : sequence of HeightBump
        Defect height features (part frame); only those inside the view cost time.
    view : SegmentView
    appearance : PaintAppearance
    shifts_rad : sequence of float, length >= 3
    axis : {"x", "y"}
        Image axis along which the displayed fringes vary.
    bit_depth : {8, 16}
    keep_maps : bool
        Also return the noise-free phase, ambient and modulation maps.

    Returns
    -------
    RenderedSegment
    """
    _check_common(axis, bit_depth)
    shifts = [float(s) for s in shifts_rad]
    if len(shifts) < 3 or not all(math.isfinite(s) for s in shifts):
        raise ValueError(f"shifts_rad must hold at least 3 finite phase shifts, got {shifts_rad!r}")
    w, h = view.size
    ss = int(optics.supersample)
    mm_px = view.mm_per_px
    m = view.pixel_to_part_mm.astype(np.float64)
    windows = _bump_windows(bumps, view, ss)
    pitch = mm_px / ss
    half_spec = 0.5 * appearance.specular
    modulation = half_spec * optics.screen_modulation

    amb = np.empty((h, w), _F32)
    bcos = np.empty((h, w), _F32)
    bsin = np.empty((h, w), _F32)
    on_screen = np.empty((h, w), _F32)
    cover = np.empty((h, w), _F32)
    contrast = np.empty((h, w), _F32)
    xs = ((np.arange(w * ss, dtype=np.float64) + 0.5) / ss - 0.5)[None, :]
    rows_per_strip = max(4, (1 << 19) // (w * ss * ss))
    for y0 in range(0, h, rows_per_strip):
        y1 = min(h, y0 + rows_per_strip)
        j0, j1 = y0 * ss - 1, y1 * ss + 1  # one halo row each side for the gradients
        ys = ((np.arange(j0, j1, dtype=np.float64) + 0.5) / ss - 0.5)[:, None]
        u = (m[0, 0] * xs + m[0, 1] * ys + m[0, 2]).astype(_F32)
        v = (m[1, 0] * xs + m[1, 1] * ys + m[1, 2]).astype(_F32)
        a = np.broadcast_to(((xs - (w - 1) / 2) * mm_px).astype(_F32), u.shape)
        b = np.broadcast_to(((ys - (h - 1) / 2) * mm_px).astype(_F32), u.shape)
        z, zu, zv, sdf = surface.evaluate(u, v)
        zr, ga, gb = _relative_slopes(view, u, v, z, zu, zv)
        phi_base, w_base = _screen_phase(view, optics, axis, a, b, zr, ga, gb)
        mod_base = _integration_contrast(phi_base)
        here = [
            (bp, i0, i1, jj0 - j0, jj1 - j0)
            for bp, i0, i1, jj0, jj1 in windows
            if jj1 > j0 and jj0 < j1
        ]
        if here:
            zu_d, zv_d = zu.copy(), zv.copy()
            for bump, i0, i1, r0, r1 in here:
                r0, r1 = max(r0, 0), min(r1, j1 - j0)
                du = u[r0:r1, i0:i1] - _F32(bump.centre_mm[0])
                dv = v[r0:r1, i0:i1] - _F32(bump.centre_mm[1])
                _, hu, hv = bump.slopes(du, dv)
                zu_d[r0:r1, i0:i1] += hu
                zv_d[r0:r1, i0:i1] += hv
            _, ga, gb = _relative_slopes(view, u, v, z, zu_d, zv_d)
            phi, weight = _screen_phase(view, optics, axis, a, b, zr, ga, gb)
            mod = _integration_contrast(phi)
        else:
            phi, weight, mod = phi_base, w_base, mod_base
        cov = np.clip(sdf / pitch + 0.5, 0.0, 1.0).astype(_F32)
        sl = slice(1, -1)
        phi, weight, mod, cov = phi[sl], weight[sl], mod[sl], cov[sl]
        spec = half_spec * weight * cov
        ambient = spec + (0.5 * appearance.diffuse) * cov + _BACKGROUND_LEVEL * (1.0 - cov)
        bamp = (modulation / half_spec) * spec * mod if half_spec > 0 else np.zeros_like(spec)
        n_rows = y1 - y0
        cos_phi, sin_phi = np.cos(phi), np.sin(phi)
        amb[y0:y1] = _downsample(ambient, w, n_rows)
        bcos[y0:y1] = _downsample(bamp * cos_phi, w, n_rows)
        bsin[y0:y1] = _downsample(bamp * sin_phi, w, n_rows)
        on_screen[y0:y1] = _downsample(w_base[sl], w, n_rows)
        cover[y0:y1] = _downsample(cov, w, n_rows)
        if here:  # the fringe region is defined on the defect-free surface
            mod_base = mod_base[sl]
            cos_phi, sin_phi = np.cos(phi_base[sl]), np.sin(phi_base[sl])
        else:
            mod_base = mod
        contrast[y0:y1] = np.hypot(
            _downsample(mod_base * cos_phi, w, n_rows), _downsample(mod_base * sin_phi, w, n_rows)
        )

    # ---- slowly varying radiometry at pixel level: diffuse illumination, vignetting
    yy, xx = np.mgrid[0:h, 0:w].astype(_F32)
    r2 = ((xx - (w - 1) / 2) ** 2 + (yy - (h - 1) / 2) ** 2) / (
        ((w - 1) / 2) ** 2 + ((h - 1) / 2) ** 2
    )
    vignette = (1.0 - 0.10 * r2) * exposure_gain
    illum_loss = (0.5 * appearance.diffuse) * 0.25 * r2 * cover  # the screen lights the centre best
    amb = (amb - illum_loss) * vignette
    bcos *= vignette
    bsin *= vignette
    if appearance.sparkle > 0:
        tex = 1.0 + appearance.sparkle * rng.standard_normal((h, w), dtype=_F32)
        tex = cv2.GaussianBlur(tex, (0, 0), 0.6)
        amb *= tex
        bcos *= tex
        bsin *= tex
    if rng.uniform() < appearance.hot_spot_probability:  # a direct light reflected into the lens
        cx, cy = rng.uniform(0, w), rng.uniform(0, h)
        sig = rng.uniform(0.03, 0.10) * w
        amp = rng.uniform(0.15, 0.45)
        amb += (amp * np.exp(-((xx - cx) ** 2 + (yy - cy) ** 2) / (2 * sig * sig)) * cover).astype(
            _F32
        )

    fringe_region = (on_screen >= 0.5) & (cover >= 0.999) & (contrast >= 0.3) & (amb < 1.0)

    # ---- per-frame nuisances
    n = len(shifts)
    jitter = rng.normal(0.0, optics.phase_jitter_rad, n)
    flicker = 1.0 + rng.normal(0.0, optics.flicker, n)
    shift_px = rng.normal(0.0, optics.vibration_mm / mm_px, (n, 2))
    drift = np.cumsum(rng.normal(0.0, 1.0, n))
    drift = (drift - drift.mean()) / max(float(np.abs(drift - drift.mean()).max()), 1e-9)
    gx0, gy0 = rng.uniform(-0.5, 1.5, 2)
    stray = np.exp(-((xx / w - gx0) ** 2 + (yy / h - gy0) ** 2) / 0.5).astype(_F32) * cover
    blur_px = optics.lens_blur_mm / mm_px
    max_val = 255.0 if bit_depth == 8 else 65535.0
    dtype = np.uint8 if bit_depth == 8 else np.uint16
    images = []
    for k, delta in enumerate(shifts):
        frame = phase_shifted_frame(amb, bcos, bsin, delta + float(jitter[k])) * float(flicker[k])
        frame += float(appearance.stray * drift[k]) * stray
        shift = np.float32([[1, 0, shift_px[k, 0]], [0, 1, shift_px[k, 1]]])
        frame = cv2.warpAffine(
            frame, shift, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT_101
        )
        if blur_px >= 0.2:
            frame = cv2.GaussianBlur(frame, (0, 0), blur_px)
        sigma = np.sqrt(np.maximum(frame, 0.0) / optics.full_well + optics.read_noise**2)
        frame += sigma * rng.standard_normal((h, w), dtype=_F32)
        images.append(np.rint(np.clip(frame, 0.0, 1.0) * max_val).astype(dtype))

    if not keep_maps:
        return RenderedSegment(images, fringe_region)
    return RenderedSegment(
        images,
        fringe_region,
        phase_rad=np.arctan2(bsin, bcos).astype(_F32),
        ambient=amb.astype(_F32),
        modulation=np.hypot(bcos, bsin).astype(_F32),
    )


# =========================================================================== labels


class SeenIn(NamedTuple):
    """One segment that shows a defect: its number, centroid ``(x, y)`` and inclusive bbox."""

    segment: int
    centroid_px: tuple[float, float]
    bbox_px: tuple[int, int, int, int]


@dataclass(frozen=True)
class SimulatedDefect:
    """Ground truth of one physical defect (one ``labels.json`` entry)."""

    defect_id: str
    type: str
    part_uv_mm: tuple[float, float]
    size_mm: float
    height_um: float
    seen_in: list[SeenIn] = field(default_factory=list)


@dataclass(frozen=True, eq=False)
class SimulatedSegment:
    """One segment of a capture.

    Attributes
    ----------
    number : segment number.
    images : list of (H, W) uint8/uint16 arrays, one per phase shift.
    pixel_to_part_mm : (2, 3) float64 (archive-v1).
    fringe_region : (H, W) bool, the truth fringe region (see :class:`RenderedSegment`).
    """

    number: int
    images: list[np.ndarray]
    pixel_to_part_mm: np.ndarray
    fringe_region: np.ndarray


@dataclass(frozen=True, eq=False)
class SimulatedPart:
    """One simulated capture of a part: images of every segment and the ground truth."""

    part_id: str
    colour: str
    schedule: str
    shifts_rad: tuple[float, ...]
    axis: str
    segments: list[SimulatedSegment]
    defects: list[SimulatedDefect]
    family: str = "bumper"
    model: str = "SUV-front"


def _footprint(
    defect: PaintDefect, view: SegmentView
) -> tuple[tuple[float, float], tuple[int, int, int, int], np.ndarray, np.ndarray]:
    """Centroid (px), inclusive bbox (px) and the pixels of a defect footprint in a view.

    The footprint is the defect's ellipse mapped through the inverse of
    ``pixel_to_part_mm``; its pixels are those whose centres lie inside it, plus the pixel
    holding the centre (so sub-pixel defects have one).
    """
    cx, cy = view.part_to_pixel(np.asarray(defect.part_uv_mm))[0]
    a, b = defect.semi_axes_mm
    c, s = math.cos(defect.angle_rad), math.sin(defect.angle_rad)
    lin_inv = np.linalg.inv(view.pixel_to_part_mm[:, :2])
    ell = lin_inv @ np.array([[a * c, -b * s], [a * s, b * c]])  # unit circle -> pixel ellipse
    ex, ey = float(np.hypot(*ell[0])), float(np.hypot(*ell[1]))
    bbox = (
        int(math.floor(cx - ex + 0.5)),
        int(math.floor(cy - ey + 0.5)),
        int(math.floor(cx + ex + 0.5)),
        int(math.floor(cy + ey + 0.5)),
    )
    ys, xs = np.mgrid[bbox[1] : bbox[3] + 1, bbox[0] : bbox[2] + 1]
    q = np.linalg.solve(ell, np.stack([xs.ravel() - cx, ys.ravel() - cy]))
    inside = (q * q).sum(axis=0) <= 1.0
    px, py = xs.ravel()[inside], ys.ravel()[inside]
    px = np.append(px, int(math.floor(cx + 0.5)))
    py = np.append(py, int(math.floor(cy + 0.5)))
    return (float(cx), float(cy)), bbox, px, py


def label_defects(
    defects: Sequence[PaintDefect],
    views: Sequence[SegmentView],
    fringe_regions: Mapping[int, np.ndarray],
) -> list[SimulatedDefect]:
    """Ground truth of a capture: for each defect, every segment whose image shows it.

    A segment shows a defect when the defect centre maps inside its image and every pixel of
    the defect footprint lies inside the segment's fringe region. ``centroid_px`` is the
    centre mapped through the inverse of ``pixel_to_part_mm``; ``bbox_px`` the inclusive
    box ``[x0, y0, x1, y1]`` of the footprint ellipse (pixels whose area it reaches). A
    defect that no segment shows keeps an empty ``seen_in``.
    """
    out = []
    for d in defects:
        seen = []
        for view in views:
            w, h = view.size
            region = fringe_regions[view.segment]
            (cx, cy), bbox, px, py = _footprint(d, view)
            if not (-0.5 <= cx < w - 0.5 and -0.5 <= cy < h - 0.5):
                continue
            if px.min() < 0 or py.min() < 0 or px.max() >= w or py.max() >= h:
                continue
            if not bool(region[py, px].all()):
                continue
            seen.append(SeenIn(view.segment, (cx, cy), bbox))
        out.append(SimulatedDefect(d.defect_id, d.type, d.part_uv_mm, d.size_mm, d.height_um, seen))
    return out


# =========================================================================== entry points


def render_segment(
    rng: np.random.Generator, plan: CapturePlan, view: SegmentView
) -> SimulatedSegment:
    """Render one segment of a planned capture (``rng`` draws that segment's noise)."""
    _, appearance = _colour(plan.part.colour)
    bumps = [b for d in plan.part.defects for b in d.bumps]
    r = render_view(
        rng,
        plan.part.surface,
        bumps,
        view,
        appearance=appearance,
        shifts_rad=plan.shifts_rad,
        axis=plan.axis,
        bit_depth=plan.bit_depth,
        optics=plan.optics,
        exposure_gain=plan.exposure_gain,
    )
    return SimulatedSegment(view.segment, r.images, view.pixel_to_part_mm.copy(), r.fringe_region)


def render_capture(
    rng: np.random.Generator,
    part: PaintPart,
    *,
    size: tuple[int, int] = (1024, 768),
    n_segments: int = 24,
    schedule: str = "mixed",
    axis: str | None = None,
    bit_depth: int = 8,
) -> SimulatedPart:
    """One capture of an existing part (e.g. a re-inspection), all segments in memory."""
    plan = plan_capture(
        rng,
        part,
        size=size,
        n_segments=n_segments,
        schedule=schedule,
        axis=axis,
        bit_depth=bit_depth,
    )
    seeds = rng.integers(0, 2**63, size=len(plan.views))
    segments = [
        render_segment(np.random.default_rng(int(s)), plan, v)
        for s, v in zip(seeds, plan.views, strict=True)
    ]
    truth = label_defects(part.defects, plan.views, {s.number: s.fringe_region for s in segments})
    return SimulatedPart(
        part.part_id,
        part.colour,
        plan.schedule,
        plan.shifts_rad,
        plan.axis,
        segments,
        truth,
        part.family,
        part.model,
    )


def simulate_part(
    rng: np.random.Generator,
    *,
    part_id: str,
    colour: str,
    size: tuple[int, int] = (1024, 768),
    n_segments: int = 24,
    schedule: str = "mixed",
    axis: str | None = None,
    bit_depth: int = 8,
) -> SimulatedPart:
    """Simulate one capture of a random bumper: images of every segment plus ground truth.

    Parameters
    ----------
    rng : numpy.random.Generator
        The only source of randomness: the same seed gives the same arrays.
    part_id : str
    colour : str
        One of ``PAINT_COLOURS`` (black, dark blue, dark silver, purple, white, red).
    size : (width, height), default (1024, 768)
        Image size in pixels. The field of view is fixed (``FIELD_OF_VIEW_MM`` wide), so
        ``pixel_to_part_mm`` scales with the width: 0.22 mm/px at 1024, 0.11 at 2048.
    n_segments : int, default 24
        Segments on a grid from :func:`segment_grid` (24 = the paper's 6 x 4).
    schedule : str, default "mixed"
        A key of ``PHASE_SCHEDULES``, or "mixed" to draw one.
    axis : {"x", "y"} or None
        Fringe axis; None draws one.
    bit_depth : {8, 16}

    Returns
    -------
    SimulatedPart
        ``segments[k].images``: (H, W) uint8/uint16 arrays; ``defects``: truth with
        ``seen_in`` per segment (see :func:`label_defects`).
    """
    part = draw_part(rng, part_id=part_id, colour=colour)
    return render_capture(
        rng,
        part,
        size=size,
        n_segments=n_segments,
        schedule=schedule,
        axis=axis,
        bit_depth=bit_depth,
    )


def render_test_segment(
    rng: np.random.Generator,
    *,
    size: tuple[int, int] = (320, 240),
    defects: Sequence[Mapping[str, object]] = (),
    colour: str = "black",
    shifts_rad: Sequence[float] | None = None,
    axis: str = "x",
    curvature: float = 0.0,
    edge: bool = False,
    mm_per_px: float = 0.22,
    bit_depth: int = 8,
) -> tuple[list[np.ndarray], list[dict[str, object]]]:
    """A single synthetic segment for unit tests of the inspection.

    The same physics as :func:`simulate_part` (reflection, pixel integration, noise,
    vibration, orange peel) on a small patch whose part coordinates are pixel coordinates
    times ``mm_per_px`` and whose camera looks straight at it.

    Parameters
    ----------
    rng : numpy.random.Generator
        Three child seeds are drawn first: surface texture, defect details (orientation,
        popping layout) and imaging noise; so two calls from equal seeds that differ only
        in ``defects`` share texture and noise exactly.
    size : (width, height) px
    defects : sequence of dict
        Each ``{"x_px", "y_px", "diameter_mm", "height_um", "type"}``: centre in pixels,
        footprint major diameter (mm), peak height or depth (um, > 0), a type of
        ``DEFECT_TYPES`` (default "dirt").
    colour : str
        A key of ``PAINT_COLOURS``.
    shifts_rad : sequence of float or None
        Phase shifts (rad); None = the paper's ``7x2pi/7``.
    axis : {"x", "y"}
    curvature : float, 1/mm
        Peak curvature of a rounded convex feature line through the patch centre
        (at 60 degrees to the x axis; the surface turns by ``12 mm * curvature`` rad across
        it) plus a gentle overall bend; 0 = flat. ``0.02`` is a tight (50 mm) radius.
    edge : bool
        The part ends with a rounded edge at ``x = 0.75 * width`` (nothing beyond).
    mm_per_px : float
    bit_depth : {8, 16}

    Returns
    -------
    images : list of (H, W) uint8/uint16, one per shift
    truth : list of dict, one per defect, in order
        ``{"type", "centroid_px": (x, y), "bbox_px": (x0, y0, x1, y1) inclusive,
        "diameter_mm", "height_um", "in_fringe_region": bool}``.
    """
    w, h = _check_size(size)
    _check_common(axis, bit_depth)
    _, appearance = _colour(colour)
    if not (math.isfinite(mm_per_px) and mm_per_px > 0):
        raise ValueError(f"mm_per_px must be a positive number, got {mm_per_px!r}")
    if not math.isfinite(curvature) or curvature < 0:
        raise ValueError(f"curvature must be >= 0 (1/mm), got {curvature!r}")
    shifts = (
        PHASE_SCHEDULES["7x2pi/7"] if shifts_rad is None else tuple(float(s) for s in shifts_rad)
    )
    surf_seed, defect_seed, image_seed = (int(s) for s in rng.integers(0, 2**63, size=3))
    extent = (-10.0, -10.0, w * mm_per_px + 10.0, h * mm_per_px + 10.0)
    srng = np.random.default_rng(surf_seed)
    peel = make_orange_peel(srng, extent, slope_rms=1.4e-4)
    phase_offset = float(srng.uniform(0.0, 2 * math.pi))
    centre = ((w - 1) / 2 * mm_per_px, (h - 1) / 2 * mm_per_px)
    surface = PatchSurface(
        orange_peel=peel,
        crease_curvature=float(curvature),
        crease_point_mm=centre,
        edge_u_mm=(0.75 * w) * mm_per_px if edge else None,
    )
    affine = np.array([[mm_per_px, 0.0, 0.0], [0.0, mm_per_px, 0.0]])
    plane = _fit_tangent_plane(surface, affine, (w, h))
    view = SegmentView(1, affine, (w, h), plane, DEFAULT_OPTICS.standoff_mm, phase_offset)
    drng = np.random.default_rng(defect_seed)
    placed = []
    for i, spec in enumerate(defects):
        missing = {"x_px", "y_px", "diameter_mm", "height_um"} - set(spec)
        if missing:
            raise ValueError(
                f"defects[{i}] lacks {sorted(missing)}; each needs x_px, y_px, diameter_mm, height_um"
            )
        uv = (float(spec["x_px"]) * mm_per_px, float(spec["y_px"]) * mm_per_px)
        placed.append(
            make_defect(
                drng,
                str(spec.get("type", "dirt")),
                uv,
                size_mm=float(spec["diameter_mm"]),
                height_um=float(spec["height_um"]),
                defect_id=f"d{i + 1}",
            )
        )
    rendered = render_view(
        np.random.default_rng(image_seed),
        surface,
        [b for d in placed for b in d.bumps],
        view,
        appearance=appearance,
        shifts_rad=shifts,
        axis=axis,
        bit_depth=bit_depth,
    )
    truth = []
    labelled = label_defects(placed, [view], {1: rendered.fringe_region})
    for d, lab in zip(placed, labelled, strict=True):
        (cx, cy), bbox, _, _ = _footprint(d, view)
        truth.append(
            {
                "type": d.type,
                "centroid_px": (cx, cy),
                "bbox_px": bbox,
                "diameter_mm": d.size_mm,
                "height_um": d.height_um,
                "in_fringe_region": bool(lab.seen_in),
            }
        )
    return rendered.images, truth
