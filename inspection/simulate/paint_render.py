"""Image formation of one simulated paint segment (pure: a generator in, arrays out).

:func:`render_view` turns a surface, its defects and a camera view into the phase-shifted
images of one segment: reflection of every sub-sample onto the screen, pixel integration,
the paint's radiometry, and the camera's per-frame nuisances and noise. Part of the paint
simulator; :mod:`inspection.simulate.paint` re-exports every public name.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from inspection.simulate.paint_defects import HeightBump
from inspection.simulate.paint_optics import (
    _BACKGROUND_LEVEL,
    DEFAULT_OPTICS,
    Optics,
    PaintAppearance,
    _box_mtf,
    phase_shifted_frame,
    reflected_screen_point,
)
from inspection.simulate.paint_surface import _F32, SegmentView, Surface, _smoothstep

__all__ = ["RenderedSegment", "render_view"]


# =========================================================================== rendering


def _check_common(axis: str | None, bit_depth: int) -> None:
    if axis is not None and axis not in ("x", "y"):
        raise ValueError(f"axis must be 'x' or 'y' (or None to draw one), got {axis!r}")
    if bit_depth not in (8, 16):
        raise ValueError(f"bit_depth must be 8 or 16, got {bit_depth!r}")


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
