"""Part-frame geometry of the paint simulator (pure: arrays in, arrays out).

Defect-free surfaces with their heights, exact slopes and signed edge distances: the
unrolled half bumper (:class:`BumperSurface`), the small test patch (:class:`PatchSurface`)
and the clear coat's orange peel (:func:`make_orange_peel`); and how segments cover a part:
the segment grid (:func:`segment_grid`), the camera view of one segment
(:class:`SegmentView`) and the tangent plane the robot holds the screen parallel to. Part of
the paint simulator; :mod:`inspection.simulate.paint` re-exports every public name.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple, Protocol

import cv2
import numpy as np
import scipy.fft

__all__ = [
    "BumperSurface",
    "OrangePeel",
    "PatchSurface",
    "SegmentView",
    "Surface",
    "make_orange_peel",
    "segment_grid",
]

_F32 = np.float32
_SDF_REACH_MM = 20.0  # edges are modelled exactly within this distance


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


# =========================================================================== segments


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
