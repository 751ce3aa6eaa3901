"""Paint defects and their ground truth (pure: a generator in, dataclasses out).

The defect types of the paint paper's Table 1 (:data:`DEFECT_TYPES`) drawn as compact
height profiles (:class:`HeightBump`, :class:`PaintDefect`, :func:`make_defect`,
:func:`defect_heights`), and the labels of a capture: which segments show each defect,
where and how large (:func:`label_defects`). Part of the paint simulator;
:mod:`inspection.simulate.paint` re-exports every public name.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from inspection.simulate.paint_surface import SegmentView

__all__ = [
    "DEFECT_TYPES",
    "DefectKind",
    "HeightBump",
    "PaintDefect",
    "SeenIn",
    "SimulatedDefect",
    "defect_heights",
    "label_defects",
    "make_defect",
]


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
