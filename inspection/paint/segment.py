"""Per-segment paint inspection: N phase-shifted images in, defect list out.

:func:`inspect_segment` runs the stages of the paint paper (Fig. 1) in order:

1. fringe fit, wrapped phase, modulation (:mod:`inspection.paint.phase`; archive-v1 model,
   general least squares instead of the paper's Eq. 3),
2. phase derivative along the pattern axis (Eq. 4, from the wrapped phase),
3. fringe-region segmentation (:mod:`inspection.paint.fringe`, section 3.2),
4. defect pool: departures of the derivative from its smooth background, in noise sigmas,
   on a small pyramid (:mod:`inspection.paint.pool`, section 3.3), plus the whitened tier
   for sharp small defects on the finest level (not in the paper),
5. the three false-defect filters (:mod:`inspection.paint.filters`), and a search of the
   members too large for the size filter (the part's shape) for the compact washouts of
   the fringe modulation that sharp defects hidden in them leave (not in the paper),
6. attributes of the surviving defects (:mod:`inspection.paint.attributes`, section 3.4).

Speed: the full-resolution work is a handful of passes of OpenCV SIMD kernels over float32
maps (fringe fit in cache-sized strips, phase, modulation, derivative, one score map per
level); everything else runs on a coarse grid (fringe region, background, curvature) or on
small regions of interest around the few pool seeds.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

from inspection.paint._validate import check_axis, check_images, check_shifts
from inspection.paint.attributes import (
    Candidate,
    confidence_over_threshold,
    fused_candidates,
    weighted_centroid,
)
from inspection.paint.config import PaintConfig
from inspection.paint.filters import (
    curved_regions,
    is_edge_artefact,
    modulation_drop,
    modulation_washouts,
    passes_size_filter,
)
from inspection.paint.fringe import fringe_region, saturated_pixels
from inspection.paint.phase import (
    fit_fringe_model,
    fringe_modulation,
    phase_derivative,
    unwrap_phase,
    wrapped_phase,
)
from inspection.paint.pool import (
    bump_curvature_score,
    departure_score,
    derivative_background,
    noise_scale,
    whitened_departure_score,
)

__all__ = [
    "SegmentDefect",
    "SegmentMaps",
    "SegmentResult",
    "inspect_segment",
    "SEGMENT_STAGES",
    "SegmentWork",
    "start_segment",
    "finish_segment",
]


@dataclass(frozen=True)
class SegmentDefect:
    """One defect seen in one segment image (segment pixel frame, OpenCV convention).

    Attributes
    ----------
    centroid_px : (float, float)
        ``(x, y)``, score-weighted centroid of the defect's pixels.
    bbox_px : (int, int, int, int)
        ``[x0, y0, x1, y1]``, inclusive.
    area_px : int
        Pixels of the defect (departures above the extent threshold).
    confidence : float
        In [0, 1]; 0.5 at the threshold, rising with the strength over it
        (``1 / (1 + (threshold / score) ** 2)``).
    score : float
        Peak departure of the phase derivative from its background, in noise sigmas.
    """

    centroid_px: tuple[float, float]
    bbox_px: tuple[int, int, int, int]
    area_px: int
    confidence: float
    score: float


@dataclass
class SegmentMaps:
    """Intermediate maps of one segment, for people and for debugging (``keep_maps=True``).

    All arrays are (H, W) in the segment pixel frame.

    Attributes
    ----------
    wrapped_phase : float32, rad in [0, 2 pi)
    phase : float32, rad, unwrapped (scikit-image), NaN outside the fringe region
    modulation : float32, grey levels (``B``)
    ambient : float32, grey levels (``A``)
    derivative : float32, rad/px, paper Eq. 4 (absolute value)
    score : float32, sigmas, departure from the background (max over pyramid levels)
    fringe_mask : bool, fringe region
    pool : bool, pixels of every pool member (kept or filtered out)
    curved : bool, strongly curved region (curvature filter)
    """

    wrapped_phase: np.ndarray
    phase: np.ndarray
    modulation: np.ndarray
    ambient: np.ndarray
    derivative: np.ndarray
    score: np.ndarray
    fringe_mask: np.ndarray
    pool: np.ndarray
    curved: np.ndarray


@dataclass
class SegmentResult:
    """Result of :func:`inspect_segment`.

    Attributes
    ----------
    defects : list of SegmentDefect
        Detections that passed every filter, sorted by (y, x) of the centroid.
    fringe_fraction : float
        Share of the image that is fringe region (where defects can be seen at all).
    maps : SegmentMaps or None
        Only with ``keep_maps=True``.
    rejected : list of (SegmentDefect, str)
        Pool members removed by a filter, with the filter's name (``"size"``,
        ``"curvature"``, ``"edge"``, or ``"modulation"`` for a member of the whitened tier
        that does not wash the fringes out): candidates for review and retraining
        selection.
    """

    defects: list[SegmentDefect]
    fringe_fraction: float
    maps: SegmentMaps | None = None
    rejected: list[tuple[SegmentDefect, str]] = field(default_factory=list)


_MIN_LINE_PERIOD_PX = 6.0
# Surroundings (px around the fused region) of the modulation-drop (washout) test.
_MODULATION_RING_PX = 6


@dataclass
class _Level:
    """The departure score (sigmas, float32) of one pyramid level: 2**k x 2**k px blocks.

    ``whitened``: the score of the whitened tier on that level's grid
    (:func:`~inspection.paint.pool.whitened_departure_score`), not the plain departure.
    """

    k: int
    score: np.ndarray
    whitened: bool = False
    broad: bool = False

    @property
    def tier(self) -> bool:
        """A tier (whitened or broad) adds defects; the pyramid levels measure them."""
        return self.whitened or self.broad


@dataclass
class SegmentWork:
    """Inputs and intermediate results of one :func:`inspect_segment` run, stage by stage.

    Exposed so that a benchmark can time :data:`SEGMENT_STAGES` one by one on exactly the
    code path of :func:`inspect_segment` (the core itself reads no clock).
    """

    imgs: list[np.ndarray]
    shifts: np.ndarray
    axis: str
    cfg: PaintConfig
    keep_maps: bool
    full_scale: float
    step: int
    top: int
    aligned: tuple[int, int]
    coarse_shape: tuple[int, int]
    binning: int = 1
    original_shape: tuple[int, int] = (0, 0)
    fit: Any = None
    modulation: np.ndarray | None = None
    phase: np.ndarray | None = None
    derivative: np.ndarray | None = None
    pyramid: list[tuple[np.ndarray, np.ndarray]] = field(default_factory=list)
    mask_c: np.ndarray | None = None
    fringe_fraction: float = 0.0
    bg_c: np.ndarray | None = None
    backgrounds: dict[int, tuple[np.ndarray, int]] = field(default_factory=dict)
    curved_c: np.ndarray | None = None
    curvature: Any = None
    levels: list[_Level] = field(default_factory=list)
    seed_cells: np.ndarray | None = None
    kept: list[SegmentDefect] = field(default_factory=list)
    rejected: list[tuple[SegmentDefect, str]] = field(default_factory=list)
    pool_map: np.ndarray | None = None

    @property
    def shape(self) -> tuple[int, int]:
        """Shape of the analysed (binned) images."""
        h, w = self.original_shape
        return h // self.binning, w // self.binning


def _area_down(x: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    h, w = shape
    return cv2.resize(x, (w, h), interpolation=cv2.INTER_AREA)


def _up(x: np.ndarray, shape: tuple[int, int], interpolation: int) -> np.ndarray:
    h, w = shape
    return cv2.resize(x, (w, h), interpolation=interpolation)


def start_segment(
    images: Sequence[np.ndarray],
    phase_shifts_rad: Sequence[float],
    axis: str,
    config: PaintConfig = PaintConfig(),
    *,
    keep_maps: bool = False,
) -> SegmentWork:
    """Check the inputs of :func:`inspect_segment` and set up its work record."""
    imgs = check_images(images)
    shifts = check_shifts(phase_shifts_rad, len(imgs))
    check_axis(axis)
    if not isinstance(config, PaintConfig):
        raise ValueError(f"config: expected a PaintConfig, got {type(config).__name__}")
    b = int(config.binning)
    h, w = imgs[0].shape[0] // b, imgs[0].shape[1] // b
    # The coarse grid and the pyramid cover the largest aligned area; the last rows and
    # columns (fewer than ``align``) are image border and never searched.
    step = int(config.coarse_step_px)
    top = max(config.detection_levels)
    align = math.lcm(step, 1 << top)
    ha, wa = (h // align) * align, (w // align) * align
    if ha == 0 or wa == 0:
        raise ValueError(
            f"images: shape {(h, w)} is smaller than one coarse cell of {align} px "
            "(coarse_step_px and detection_levels); use smaller settings for tiny images"
        )
    return SegmentWork(
        imgs=imgs,
        shifts=shifts,
        axis=axis,
        cfg=config,
        keep_maps=keep_maps,
        full_scale=float(np.iinfo(imgs[0].dtype).max),
        step=step,
        top=top,
        aligned=(ha, wa),
        coarse_shape=(ha // step, wa // step),
        binning=b,
        original_shape=imgs[0].shape,
    )


def _stage_binning(wk: SegmentWork) -> None:
    """Average the images over ``binning`` x ``binning`` blocks (what a binning camera does).

    The fringe model is linear in the intensities, so this is the block average of ``C``
    and ``S``: for fringes of more than two binned pixels per period, the same departures
    at the coarser levels for a quarter (binning 2) of the work.
    """
    b = wk.binning
    if b == 1:
        return
    h, w = wk.shape
    wk.imgs = [
        cv2.resize(im[: h * b, : w * b], (w, h), interpolation=cv2.INTER_AREA) for im in wk.imgs
    ]


def _stage_phase(wk: SegmentWork) -> None:
    """Fringe fit (general least squares), modulation and wrapped phase (full resolution)."""
    wk.fit = fit_fringe_model(
        wk.imgs, wk.shifts, ambient_drift=wk.cfg.ambient_drift, with_ambient=wk.keep_maps
    )
    wk.modulation = fringe_modulation(wk.fit.c, wk.fit.s)
    wk.phase = wrapped_phase(wk.fit.c, wk.fit.s)


def _stage_derivative(wk: SegmentWork) -> None:
    """Signed phase derivative along the pattern axis (Eq. 4 without the absolute value)."""
    wk.derivative = phase_derivative(wk.phase, wk.axis, absolute=False)


def _stage_pyramid(wk: SegmentWork) -> None:
    """Derivative and modulation averaged over 2**k x 2**k blocks, k = 0 .. top level."""
    ha, wa = wk.aligned
    wk.pyramid = [(wk.derivative[:ha, :wa], wk.modulation[:ha, :wa])]
    for k in range(1, wk.top + 1):
        shape_k = (ha >> k, wa >> k)
        src = (slice(0, shape_k[0] << 1), slice(0, shape_k[1] << 1))
        der, mod = wk.pyramid[-1]
        wk.pyramid.append((_area_down(der[src], shape_k), _area_down(mod[src], shape_k)))


def _stage_fringe_region(wk: SegmentWork) -> None:
    """Fringe region on the coarse grid: modulation threshold, saturation, smooth, erode, size."""
    cfg, step = wk.cfg, wk.step
    ha, wa = wk.aligned
    h, w = wk.shape
    sat = saturated_pixels(wk.imgs, cfg.saturation_level)
    sat_c = _area_down(sat[:ha, :wa], wk.coarse_shape).astype(np.float32) / 255.0
    mod_c = _grid(wk, step, 1)
    wk.mask_c = fringe_region(
        mod_c,
        full_scale=wk.full_scale,
        saturated_fraction=sat_c,
        min_modulation=cfg.min_modulation,
        rel_modulation=cfg.rel_modulation,
        max_saturated_fraction=cfg.max_saturated_fraction,
        smooth_sigma_px=cfg.fringe_smooth_px / step,
        erode_px=cfg.fringe_erode_px / step,
        min_area_fraction=cfg.min_fringe_area_fraction,
    )
    wk.fringe_fraction = float(wk.mask_c.sum()) * step * step / float(h * w)


def _grid(wk: SegmentWork, step: int, which: int) -> np.ndarray:
    """Derivative (0) or modulation (1) averaged over ``step`` x ``step`` px (power of 2)."""
    k = step.bit_length() - 1
    if k <= wk.top:
        return wk.pyramid[k][which]
    ha, wa = wk.aligned
    return _area_down(wk.pyramid[wk.top][which], (ha // step, wa // step))


def _background_grid(wk: SegmentWork, sigma_px: float) -> int:
    """Grid step (px) for a background of ``sigma_px``: about sigma / 2, a power of two
    dividing the coarse step (so regions of interest stay aligned)."""
    step = 1
    while step * 2 <= min(wk.step, sigma_px / 2.0):
        step *= 2
    return step


def _stage_background(wk: SegmentWork) -> None:
    """Robust local-linear backgrounds of the derivative, one scale per detection level.

    The coarsest detection level uses ``background_sigma_px``; each finer level halves it
    (down to ``min_background_sigma_px``), so a small defect is judged against the
    part's shape at a scale that follows feature lines and rolled edges more closely, and
    a broad one against a background broad enough not to swallow it.
    """
    cfg = wk.cfg
    wk.backgrounds = {}
    cache: dict[tuple[int, float], np.ndarray] = {}
    for k in sorted(set(cfg.detection_levels)):
        sigma = max(cfg.min_background_sigma_px, cfg.background_sigma_px / (1 << (wk.top - k)))
        step = _background_grid(wk, sigma)
        if (step, sigma) not in cache:
            der = _grid(wk, step, 0)
            mask = wk.mask_c if step == wk.step else _smooth_mask(wk.mask_c, der.shape)
            cache[step, sigma] = derivative_background(der, mask, sigma / step)
        wk.backgrounds[k] = (cache[step, sigma], step)
    bg_top, step_top = wk.backgrounds[wk.top]
    wk.bg_c = bg_top if step_top == wk.step else _area_down(bg_top, wk.coarse_shape)
    # The background derivative is the local fringe frequency. Where the fringes are
    # denser than min_fringe_period_px the wrapped phase differences alias (a period of
    # 2 px is the sampling limit) and departures there are not measurable: not fringe
    # region for the detection.
    resolved = np.abs(wk.bg_c) < 2.0 * np.pi / cfg.min_fringe_period_px
    wk.mask_c = wk.mask_c & resolved


class _CurvatureMap:
    """The curved region (coarse grid), computed on demand around the places that need it.

    Canny + Hough on the decimated wrapped phase is the costliest part of the filters and
    is only needed where a pool member reaches the curvature test, so areas are analysed
    the first time a member in them asks (with the context the line-angle window needs),
    and never twice.
    """

    def __init__(self, wk: SegmentWork) -> None:
        cfg, step = wk.cfg, wk.step
        self._wk = wk
        self.curved = np.zeros(wk.coarse_shape, bool)
        self._done = np.zeros(wk.coarse_shape, bool)
        self._active = bool(cfg.curvature_filter and wk.mask_c.any())
        self._cs = _curvature_step(wk) if self._active else 1
        # the curved region is the window around a strong variation
        self._grow = int(round(0.5 * cfg.curvature_window_px / step))
        self._context = self._grow + int(math.ceil(0.5 * cfg.curvature_window_px / step))
        # line pixels expected per fringe pixel where the fringes are straight: one per period
        self._expected = np.abs(wk.bg_c) * (self._cs / (2.0 * np.pi))

    def ensure(self, cx0: int, cy0: int, cw: int, ch: int) -> None:
        """Make ``curved`` valid on the coarse cells ``[cy0, cy0 + ch) x [cx0, cx0 + cw)``."""
        if not self._active or self._done[cy0 : cy0 + ch, cx0 : cx0 + cw].all():
            return
        wk, cfg, step, cs = self._wk, self._wk.cfg, self._wk.step, self._cs
        hc, wc = wk.coarse_shape
        c = self._context
        ax0, ay0 = max(0, cx0 - c), max(0, cy0 - c)
        ax1, ay1 = min(wc, cx0 + cw + c), min(hc, cy0 + ch + c)
        cells = (slice(ay0, ay1), slice(ax0, ax1))
        phase_d = np.ascontiguousarray(
            wk.phase[ay0 * step : ay1 * step : cs, ax0 * step : ax1 * step : cs]
        )
        mask_d = _smooth_mask(wk.mask_c[cells], phase_d.shape)
        curved = curved_regions(
            phase_d,
            mask_d,
            hough_threshold=cfg.hough_threshold,
            min_length_px=cfg.hough_min_length_px / cs,
            max_gap_px=cfg.hough_max_gap_px / cs,
            window_px=cfg.curvature_window_px / cs,
            angle_std_rad=cfg.curvature_angle_std_rad,
            out_factor=step // cs,
            expected_support=self._expected[cells],
        ).astype(np.uint8)
        g = self._grow
        if g > 0:
            curved = cv2.dilate(
                curved, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * g + 1, 2 * g + 1))
            )
        curved = (curved > 0) & wk.mask_c[cells]
        # keep only the part whose context was complete (the requested cells), unless this
        # area reaches the segment's edge anyway
        inner = (slice(cy0 - ay0, cy0 - ay0 + ch), slice(cx0 - ax0, cx0 - ax0 + cw))
        target = (slice(cy0, cy0 + ch), slice(cx0, cx0 + cw))
        todo = ~self._done[target]
        self.curved[target][todo] = curved[inner][todo]
        self._done[target] = True


def _stage_curvature(wk: SegmentWork) -> None:
    """Curved regions from Canny + Hough fringe lines on the decimated wrapped phase.

    Computed for the whole segment only when the maps are kept; otherwise the candidates
    stage asks for the areas its pool members need (:class:`_CurvatureMap`).
    """
    wk.curvature = _CurvatureMap(wk)
    if wk.keep_maps:
        hc, wc = wk.coarse_shape
        wk.curvature.ensure(0, 0, wc, hc)
    wk.curved_c = wk.curvature.curved


def _roi_reach(wk: SegmentWork) -> int:
    """Coarse cells a region of interest reaches beyond its seeds (fusing included)."""
    return 1 + int(math.ceil(wk.cfg.fuse_px / wk.step))


def _curvature_step(wk: SegmentWork) -> int:
    """Decimation of the wrapped phase for fringe-line detection.

    Curvature is low-frequency, so the lines are found on a decimated phase, but the
    densest fringes of the segment must keep at least ``_MIN_LINE_PERIOD_PX`` samples per
    period for Canny to separate neighbouring lines. The local fringe period is
    ``2 pi / |d phi / d axis|``, read from the derivative background (its 90th percentile:
    the dense end). The step is a power of two, at most ``curvature_step_px`` and the
    coarse step.
    """
    freq = np.abs(wk.bg_c[wk.mask_c])
    if freq.size == 0:
        return int(wk.cfg.curvature_step_px)
    dense = float(np.percentile(freq, 90))
    period = 2.0 * np.pi / max(dense, 1e-6)
    limit = min(int(wk.cfg.curvature_step_px), wk.step)
    cs = 1
    while cs * 2 <= limit and cs * 2 * _MIN_LINE_PERIOD_PX <= period:
        cs *= 2
    return cs


def _stage_pool(wk: SegmentWork) -> None:
    """Departure scores per pyramid level and the coarse cells holding pool seeds.

    Seeds are looked for inside the smooth fringe mask the candidates use, away from its
    outer rim: within about half the edge margin of the boundary a member could only be an
    edge artefact (a real defect's peak lies deeper inside), and the rim is where most
    artefact seeds are.
    """
    cfg, step = wk.cfg, wk.step
    t = float(cfg.threshold_sigma)
    mask_u8 = wk.mask_c.astype(np.uint8)
    mask_f = wk.mask_c.astype(np.float32)
    # the bilinearly interpolated mask rises from 0.5 at the boundary to 1 half a cell in
    rim = min(1.0, 0.5 + 0.5 * cfg.edge_margin_px / step) if cfg.edge_filter else 0.5
    seed_cells = np.zeros(wk.coarse_shape, np.uint8)
    resolved = _resolved_cells(wk) if cfg.whitened_tier else None
    for k in sorted(set(cfg.detection_levels)):
        der_k, mod_k = wk.pyramid[k]
        bg_grid, _ = wk.backgrounds[k]
        bg_k = _up(bg_grid, der_k.shape, cv2.INTER_LINEAR)
        mask_k = _up(mask_u8, der_k.shape, cv2.INTER_NEAREST)
        noise = noise_scale(der_k, bg_k, mod_k, mask_k > 0)
        level = _Level(k, departure_score(der_k, bg_k, mod_k, noise))
        inner = cv2.compare(_up(mask_f, der_k.shape, cv2.INTER_LINEAR), rim - 1e-6, cv2.CMP_GE)
        seed_cells |= _seed_cells(wk, level, t, inner)
        wk.levels.append(level)
        if cfg.whitened_tier and k == min(cfg.detection_levels):
            f = 1 << k
            tier_mask = _up(resolved, der_k.shape, cv2.INTER_NEAREST)
            tier = whitened_departure_score(
                der_k,
                bg_k,
                mod_k,
                tier_mask > 0,
                highpass_sigma_px=cfg.whitened_highpass_px / f,
                energy_sigma_px=cfg.whitened_energy_px / f,
            )
            whitened = _Level(k, tier, whitened=True)
            seed_cells |= _seed_cells(wk, whitened, t, inner)
            wk.levels.append(whitened)
    if cfg.broad_tier:
        k = min(cfg.broad_level, wk.top)
        f = 1 << k
        der_k, mod_k = wk.pyramid[k]
        # judged against the broadest background: a 2-6 mm bump is not to be swallowed
        bg_k = _up(wk.backgrounds[wk.top][0], der_k.shape, cv2.INTER_LINEAR)
        mask_k = _up(mask_u8, der_k.shape, cv2.INTER_NEAREST)
        broad = _Level(
            k,
            bump_curvature_score(
                der_k,
                bg_k,
                mod_k,
                mask_k > 0,
                axis=wk.axis,
                sigmas_px=tuple(s / f for s in cfg.broad_sigmas_px),
            ),
            broad=True,
        )
        if cfg.broad_threshold_factor != 1.0:
            cv2.multiply(broad.score, 1.0 / cfg.broad_threshold_factor, dst=broad.score)
        # the filter's support must lie in the fringe region: near its boundary (and the
        # image border) the cut-off residual itself looks like a bump
        dist = cv2.distanceTransform(
            cv2.copyMakeBorder(mask_k, 1, 1, 1, 1, cv2.BORDER_CONSTANT, value=0),
            cv2.DIST_L2,
            3,
        )[1:-1, 1:-1]
        inner = cv2.compare(_up(mask_f, der_k.shape, cv2.INTER_LINEAR), rim - 1e-6, cv2.CMP_GE)
        cv2.bitwise_and(inner, cv2.compare(dist, cfg.broad_margin_px / f, cv2.CMP_GE), dst=inner)
        seed_cells |= _seed_cells(wk, broad, t, inner)
        wk.levels.append(broad)
    wk.seed_cells = seed_cells


def _resolved_cells(wk: SegmentWork) -> np.ndarray:
    """Coarse cells (uint8 0/1) of the fringe region where the whitened tier may search:
    the local fringe period is at least ``tier_min_period_px``.

    Two readings of the period must agree: the background derivative (the signed
    local fringe frequency) and the cell mean of ``|D|``. Near the sampling limit the
    wrapped phase differences alias to values of either sign up to pi: their mean (the
    background) can then look like a long period (0.1-0.3 rad/px on the simulator's
    feature lines) while ``|D|`` averages about pi / 2. There the whitened energy
    follows the aliasing, not defects.
    """
    freq = 2.0 * np.pi / wk.cfg.tier_min_period_px
    ha, wa = wk.aligned
    mean_abs = _area_down(np.abs(wk.derivative[:ha, :wa]), wk.coarse_shape)
    ok = wk.mask_c & (np.abs(wk.bg_c) < freq) & (mean_abs < freq)
    return ok.astype(np.uint8)


def _seed_cells(wk: SegmentWork, level: _Level, threshold: float, inner: np.ndarray) -> np.ndarray:
    """Coarse cells (uint8 0/1) holding a seed of ``level``: a score at or above
    ``threshold`` inside ``inner`` (uint8 0/255 on the level's grid, the fringe region
    away from its rim)."""
    seeds = cv2.compare(level.score, threshold, cv2.CMP_GE)
    cv2.bitwise_and(seeds, inner, dst=seeds)
    # a coarse cell holds a seed when any of its level-k pixels is one: the block mean
    # of the 0/255 map is then at least 255 / f**2 (exact in uint8 up to f = 16)
    f = wk.step >> level.k
    src = seeds if f <= 16 else seeds.astype(np.float32)
    return (_area_down(src, wk.coarse_shape) > 0).astype(np.uint8)


def _bilinear(grid: np.ndarray, x: np.ndarray, y: np.ndarray, step: int) -> np.ndarray:
    """Values of a coarse ``grid`` (cells of ``step`` px) at full-resolution points, with
    the bilinear interpolation ``cv2.resize(..., INTER_LINEAR)`` uses (edges replicated)."""
    h, w = grid.shape
    u = np.clip((x + 0.5) / step - 0.5, 0, w - 1)
    v = np.clip((y + 0.5) / step - 0.5, 0, h - 1)
    u0, v0 = (
        np.minimum(u.astype(np.int64), w - 2 if w > 1 else 0),
        np.minimum(v.astype(np.int64), h - 2 if h > 1 else 0),
    )
    u1, v1 = np.minimum(u0 + 1, w - 1), np.minimum(v0 + 1, h - 1)
    fu, fv = u - u0, v - v0
    top = grid[v0, u0] * (1 - fu) + grid[v0, u1] * fu
    bottom = grid[v1, u0] * (1 - fu) + grid[v1, u1] * fu
    return top * (1 - fv) + bottom * fv


def _smooth_mask(mask_c: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Coarse fringe mask at pixel resolution with a smooth (not staircase) boundary."""
    return _up(mask_c.astype(np.float32), shape, cv2.INTER_LINEAR) > 0.5


class _RoiGeometry:
    """Fringe mask (smooth boundary) of a region of interest at pixel resolution, and the
    boundary distance around its members.

    The crop is widened by enough coarse cells that the mask near the region's own edges
    and every distance below the edge margin are those of the whole segment.
    """

    def __init__(self, wk: SegmentWork, cx0: int, cy0: int, cw: int, ch: int) -> None:
        hc, wc = wk.coarse_shape
        pad = 1 + int(math.ceil(wk.cfg.edge_margin_px / wk.step))
        ex0, ey0 = max(0, cx0 - pad), max(0, cy0 - pad)
        ex1, ey1 = min(wc, cx0 + cw + pad), min(hc, cy0 + ch + pad)
        s = wk.step
        self._cells = wk.mask_c[ey0:ey1, ex0:ex1]
        self._wide_shape = ((ey1 - ey0) * s, (ex1 - ex0) * s)
        self._offset = ((cy0 - ey0) * s, (cx0 - ex0) * s)
        self._size = (ch * s, cw * s)
        self._wide = _smooth_mask(self._cells, self._wide_shape)
        self._inner = self._window(0)
        self.mask = self._wide[self._inner]

    def _window(self, k: int) -> tuple[slice, slice]:
        (oy, ox), (sh, sw) = self._offset, self._size
        return slice(oy >> k, (oy + sh) >> k), slice(ox >> k, (ox + sw) >> k)

    def mask_at(self, k: int) -> np.ndarray:
        """The region's fringe mask on the grid of pyramid level ``k``."""
        if k == 0:
            return self.mask
        h, w = self._wide_shape
        return _smooth_mask(self._cells, (h >> k, w >> k))[self._window(k)]

    def distance(self, window: tuple[slice, slice], margin_px: float) -> np.ndarray:
        """Boundary distance (px) on ``window`` (ROI frame), exact below ``margin_px``.

        Computed on the window widened by the margin only (members are small; the ROI
        may not be); the widened crop's own border does not count as boundary.
        """
        rows, cols = window
        m = int(math.ceil(margin_px)) + 1
        oy, ox = self._offset
        h, w = self._wide.shape
        r0, r1 = max(0, oy + rows.start - m), min(h, oy + rows.stop + m)
        c0, c1 = max(0, ox + cols.start - m), min(w, ox + cols.stop + m)
        crop = self._wide[r0:r1, c0:c1].astype(np.uint8)
        if crop.all():
            return np.full((rows.stop - rows.start, cols.stop - cols.start), np.inf, np.float32)
        dist = cv2.distanceTransform(crop, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
        top, left = oy + rows.start - r0, ox + cols.start - c0
        return dist[top : top + (rows.stop - rows.start), left : left + (cols.stop - cols.start)]


class _DenseEnergy:
    """Departure energy ``|D - background| * B`` at full resolution around a member,
    smoothed to the scale of its pyramid level (Gaussian, sigma ``2**k / 2``).

    The pyramid levels sample the departure on grids of 2**k px, which is fine for finding
    defects but moves a centroid by up to a pixel with the defect's position on the grid.
    This dense, shift-invariant map weighs the centroid instead (weights only, so its
    noise scale does not matter). It is computed on the member's window only.
    """

    def __init__(self, wk: SegmentWork, box: tuple[int, int, int, int]) -> None:
        self._wk, self._box = wk, box

    def on(self, k: int, window: tuple[slice, slice]) -> np.ndarray:
        """The energy at level ``k`` on ``window`` (ROI frame)."""
        wk = self._wk
        x0, y0, _, _ = self._box
        ha, wa = wk.aligned
        rows, cols = window
        pad = 0 if k == 0 else int(math.ceil(1.5 * (1 << k)))
        r0, r1 = max(0, y0 + rows.start - pad), min(ha, y0 + rows.stop + pad)
        c0, c1 = max(0, x0 + cols.start - pad), min(wa, x0 + cols.stop + pad)
        der0, mod0 = wk.pyramid[0]
        d = np.ascontiguousarray(der0[r0:r1, c0:c1])
        b = np.ascontiguousarray(mod0[r0:r1, c0:c1])
        grid, g = wk.backgrounds[k]
        # background on this window: bilinear samples of its grid at the pixel centres
        yy, xx = np.mgrid[r0:r1, c0:c1]
        bg = _bilinear(grid, xx.ravel().astype(np.float64), yy.ravel().astype(np.float64), g)
        e = cv2.multiply(cv2.absdiff(d, bg.reshape(d.shape).astype(np.float32)), b)
        if k > 0:
            e = cv2.GaussianBlur(e, (0, 0), 0.5 * (1 << k), borderType=cv2.BORDER_REPLICATE)
        top, left = y0 + rows.start - r0, x0 + cols.start - c0
        return e[top : top + (rows.stop - rows.start), left : left + (cols.stop - cols.start)]


@dataclass
class _Found:
    """A pool member found at one pyramid level, judged by the filters (pixel grid)."""

    level: int
    cand: Candidate
    verdict: str | None
    threshold: float
    tier: bool = False  # found by a tier (whitened or broad), not a pyramid level
    washout: bool = False
    broad: bool = False


def _one_per_defect(found: list[_Found]) -> list[_Found]:
    """Pool members found at several levels are one defect: keep the strongest of each
    group of overlapping fused regions. Members of the tiers come after those of the
    pyramid levels (the whitened tier's footprint of a larger defect may be only the sharp
    part, the broad tier's is widened by its filter, and their scores are in other
    sigmas): they add defects, they do not re-measure them."""
    out: list[_Found] = []
    for f in sorted(found, key=lambda f: (f.tier, -f.cand.peak)):
        if not any(f.cand.overlaps(o.cand) for o in out):
            out.append(f)
    return out


def _boxes_overlap(a: tuple[int, int, int, int], b: tuple[int, int, int, int]) -> bool:
    return a[0] <= b[2] and b[0] <= a[2] and a[1] <= b[3] and b[1] <= a[3]


def _one_per_artefact(found: list[tuple[SegmentDefect, str]]) -> list[tuple[SegmentDefect, str]]:
    """Filtered pool members seen at several levels are reported once (the strongest of
    each group of overlapping boxes; boxes, because a large member's masks are never built
    at pixel resolution)."""
    out: list[tuple[SegmentDefect, str]] = []
    for d, why in sorted(found, key=lambda dw: -dw[0].score):
        if not any(_boxes_overlap(d.bbox_px, o.bbox_px) for o, _ in out):
            out.append((d, why))
    return out


def _stage_candidates(wk: SegmentWork) -> None:
    """Pool members around the seeds, per pyramid level; the three filters; attributes.

    Members are found on each level's own grid (the coarse levels' regions of interest
    are 4**k times smaller there) and brought to the pixel grid only when they pass the
    size filter, so that the part's large shape residuals cost little.
    """
    cfg, step = wk.cfg, wk.step
    t = float(cfg.threshold_sigma)
    reach = _roi_reach(wk)
    grown = cv2.dilate(wk.seed_cells, np.ones((2 * reach + 1, 2 * reach + 1), np.uint8))
    n_roi, roi_labels, roi_stats, _ = cv2.connectedComponentsWithStats(grown, connectivity=8)
    if wk.keep_maps:
        wk.pool_map = np.zeros(wk.shape, bool)
    for r in range(1, n_roi):
        cx0, cy0, cw, ch = (int(v) for v in roi_stats[r, :4])
        x0, y0, x1, y1 = cx0 * step, cy0 * step, (cx0 + cw) * step, (cy0 + ch) * step
        geometry = _RoiGeometry(wk, cx0, cy0, cw, ch)
        energy = _DenseEnergy(wk, (x0, y0, x1, y1))
        found: list[_Found] = []
        too_large: list[tuple[SegmentDefect, str]] = []
        # members too large, on their level grid, with that level's score (ROI frame)
        shapes: list[tuple[Candidate, int, np.ndarray]] = []
        for lv in wk.levels:
            k, f = lv.k, 1 << lv.k
            score_k = lv.score[y0 >> k : y1 >> k, x0 >> k : x1 >> k]
            mask_k = geometry.mask_at(k)
            for coarse in fused_candidates(
                score_k,
                mask_k,
                threshold=t,
                extent_ratio=cfg.hysteresis_ratio,
                fuse_px=max(1, int(round(cfg.fuse_px / f))) if cfg.fuse_px > 0 else 0,
                footprint_fraction=cfg.footprint_fraction,
            ):
                py, px = coarse.peak_yx
                if roi_labels[(y0 + py * f + f // 2) // step, (x0 + px * f + f // 2) // step] != r:
                    continue  # belongs to the region of interest of another seed group
                if not _passes_size(coarse, f, cfg):
                    too_large.append((_level_defect(coarse, f, x0, y0, t), "size"))
                    # the part's shape (not noise); the broad tier's members are widened by
                    # its filter and scored in other sigmas: no evidence of shape for the veto
                    if _too_large(coarse, f, cfg) and not lv.broad:
                        shapes.append((coarse, f, score_k))
                    continue
                if lv.whitened and coarse.area_px * f * f > cfg.tier_max_area_px:
                    # the tier looks for sharp small defects; larger ones are the
                    # pyramid levels' to find (and measure)
                    too_large.append((_level_defect(coarse, f, x0, y0, t), "size"))
                    continue
                cand = coarse.upscaled(f)
                if lv.broad:  # the pyramid levels come first (wk.levels)
                    over = [o for o in found if not o.tier and o.cand.overlaps(cand)]
                    if any(o.verdict is None for o in over):
                        continue  # the pyramid's member reports it (as _one_per_defect would)
                    if any(o.verdict == "edge" for o in over):
                        # the tier's footprint is widened by its filter, so its own edge
                        # test is weaker: where a pyramid level found an edge artefact,
                        # the tier has found it too
                        found.append(_Found(k, cand, "edge", t, tier=True, broad=True))
                        continue
                win = cand.window
                verdict, t_loc = _judge(
                    cand,
                    lambda c=cand, box=(cx0, cy0, cw, ch), o=(x0, y0): _curved_share(wk, c, box, o),
                    lambda w=win, g=geometry: g.distance(w, cfg.edge_margin_px),
                    cfg,
                    lambda c=cand, g=geometry, o=(x0, y0): _modulation_drop(wk, g, c, o),
                    needs_washout=lv.whitened,
                )
                if verdict is None:  # the dense centroid, for the defects reported
                    # the whitened tier's own score is dense on the pixel grid, and its
                    # members are those the plain energy (texture included) cannot place;
                    # the broad tier's matched filter peaks at the bump's centre, the plain
                    # energy on its flanks
                    if lv.whitened and k == 0:
                        e = score_k[win]
                    elif lv.broad:
                        e = _up(
                            score_k, (score_k.shape[0] * f, score_k.shape[1] * f), cv2.INTER_LINEAR
                        )[win]
                    else:
                        e = energy.on(k, win)
                    inside = cand.region & geometry.mask[win]
                    floor = cfg.footprint_fraction * float(e[inside].max())
                    cx, cy = weighted_centroid(inside, np.maximum(e - floor, 0.0))
                    ox, oy = cand.origin
                    cand = dataclasses.replace(cand, centroid_px=(cx + ox, cy + oy))
                found.append(_Found(k, cand, verdict, t_loc, tier=lv.tier, broad=lv.broad))
        if cfg.residual_washout and shapes:
            # a residual washout was found by its drop of B: the washout test against its
            # surroundings asks for the same drop (washout_ratio is for members found by
            # their score alone)
            cfg_w = dataclasses.replace(cfg, washout_ratio=cfg.residual_washout_ratio)
            for cand in _residual_washouts(wk, geometry, shapes, (x0, y0, x1, y1)):
                verdict, t_loc = _judge(
                    cand,
                    lambda c=cand, box=(cx0, cy0, cw, ch), o=(x0, y0): _curved_share(wk, c, box, o),
                    lambda w=cand.window, g=geometry: g.distance(w, cfg.edge_margin_px),
                    cfg_w,
                    lambda c=cand, g=geometry, o=(x0, y0): _modulation_drop(wk, g, c, o),
                    needs_washout=True,
                )
                found.append(_Found(0, cand, verdict, t_loc, washout=True))
        kept = _one_per_defect([f for f in found if f.verdict is None and not f.washout])
        if cfg.shape_veto and shapes:
            for f in kept:
                if _inside_shape_residual(f.cand, shapes, cfg.shape_veto_share):
                    f.verdict = "size"  # reported with the filtered members below
            kept = [f for f in kept if f.verdict is None]
        # washouts inside the shape residuals are defects the residual hid; they are not
        # its core (no veto), and add to the members kept, never replace one
        for f in sorted(
            (f for f in found if f.verdict is None and f.washout), key=lambda f: -f.cand.peak
        ):
            if any(f.cand.overlaps(o.cand) for o in kept):
                f.verdict = "size"  # one defect: the member kept already reports it
            else:
                kept.append(f)
        for f in kept:
            if wk.pool_map is not None:
                rows, cols = f.cand.window
                wk.pool_map[y0 + rows.start : y0 + rows.stop, x0 + cols.start : x0 + cols.stop] |= (
                    f.cand.pixels
                )
            wk.kept.append(_to_defect(f.cand, x0, y0, f.threshold))
        rejected = [
            (_to_defect(f.cand, x0, y0, f.threshold), f.verdict)
            for f in found
            if f.verdict is not None
        ]
        wk.rejected.extend(_one_per_artefact(rejected + too_large))


def _residual_washouts(
    wk: SegmentWork,
    geometry: _RoiGeometry,
    shapes: list[tuple[Candidate, int, np.ndarray]],
    box: tuple[int, int, int, int],
) -> list[Candidate]:
    """Washouts of the fringe modulation inside the members too large for the size filter.

    The too-large members (the part's shape: a dense feature-line band, a boss) are
    searched, at pixel resolution, on their fused regions inside the fringe region,
    eroded by ``residual_washout_erode_px``, for compact drops of ``B`` below its local
    background (:func:`~inspection.paint.filters.modulation_washouts`). Each washout
    becomes a candidate on the pixel grid (ROI frame): its footprint the washout's extent
    pixels, its fused region their dilation by ``fuse_px``, its centroid weighted by the
    depth ``1 - B / background``, its peak the largest departure score of any pyramid
    level over the fused region.

    Parameters
    ----------
    wk : SegmentWork
        The segment (modulation and level scores are read from it).
    geometry : _RoiGeometry
        The region of interest's fringe mask.
    shapes : list of (Candidate, int, ndarray)
        The too-large members, each on its level grid (ROI frame) with its block size.
    box : (int, int, int, int)
        ``(x0, y0, x1, y1)`` of the region of interest (px, analysed images).

    Returns
    -------
    list of Candidate
        On the pixel grid of the analysed images, ROI frame (``window``, ``bbox_px``,
        ``centroid_px`` and ``peak_yx`` relative to ``box``'s corner); ``peak`` in the
        sigmas of the pyramid levels.
    """
    cfg = wk.cfg
    x0, y0, _, _ = box
    roi = geometry.mask
    union = np.zeros(roi.shape, np.uint8)
    for big, f, _ in shapes:
        rows, cols = big.window
        region = big.region.repeat(f, 0).repeat(f, 1)
        r0, c0 = rows.start * f, cols.start * f
        r1, c1 = min(roi.shape[0], r0 + region.shape[0]), min(roi.shape[1], c0 + region.shape[1])
        union[r0:r1, c0:c1] |= region[: r1 - r0, : c1 - c0].astype(np.uint8)
    union &= roi.astype(np.uint8)
    e = int(round(cfg.residual_washout_erode_px))
    if e > 0:
        union = cv2.erode(
            union,
            cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * e + 1, 2 * e + 1)),
            borderType=cv2.BORDER_CONSTANT,
            borderValue=0,
        )
    pts = cv2.findNonZero(union)
    if pts is None:
        return []
    bx, by, bw, bh = cv2.boundingRect(pts)
    win = (slice(by, by + bh), slice(bx, bx + bw))
    b = wk.modulation[y0 + by : y0 + by + bh, x0 + bx : x0 + bx + bw]
    labels, relative = modulation_washouts(
        b,
        union[win] > 0,
        sigma_px=cfg.residual_washout_sigma_px,
        max_ratio=cfg.residual_washout_ratio,
        extent_ratio=cfg.residual_washout_extent_ratio,
        min_area_px=cfg.min_area_px,
        max_area_px=min(cfg.max_area_px, cfg.residual_washout_max_area_px),
        max_extent_px=cfg.max_extent_px,
        fuse_px=int(cfg.fuse_px),
    )
    n = int(labels.max())
    if n == 0:
        return []
    r = int(cfg.fuse_px)
    disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
    levels = [lv for lv in wk.levels if not lv.tier]
    out: list[Candidate] = []
    h, w = roi.shape
    for i in range(1, n + 1):
        ys, xs = np.nonzero(labels == i)
        ys, xs = ys + by, xs + bx  # ROI frame
        wr0, wr1 = max(0, int(ys.min()) - r), min(h, int(ys.max()) + r + 1)
        wc0, wc1 = max(0, int(xs.min()) - r), min(w, int(xs.max()) + r + 1)
        pixels = np.zeros((wr1 - wr0, wc1 - wc0), np.uint8)
        pixels[ys - wr0, xs - wc0] = 1
        region = (cv2.dilate(pixels, disc) > 0) & roi[wr0:wr1, wc0:wc1]
        ry, rx = np.nonzero(region)
        gy, gx = ry + wr0 + y0, rx + wc0 + x0  # analysed-image frame
        peak_map = np.zeros(ry.size, np.float32)
        for lv in levels:
            np.maximum(peak_map, lv.score[gy >> lv.k, gx >> lv.k], out=peak_map)
        j = int(np.argmax(peak_map))
        depth = np.maximum(1.0 - relative[ys - by, xs - bx].astype(np.float64), 0.0)
        total = float(depth.sum())
        cx = float(np.dot(depth, xs) / total) if total > 0 else float(xs.mean())
        cy = float(np.dot(depth, ys) / total) if total > 0 else float(ys.mean())
        out.append(
            Candidate(
                window=(slice(wr0, wr1), slice(wc0, wc1)),
                pixels=pixels > 0,
                region=region,
                area_px=int(ys.size),
                bbox_px=(int(xs.min()), int(ys.min()), int(xs.max()), int(ys.max())),
                centroid_px=(cx, cy),
                peak=float(peak_map[j]),
                peak_yx=(int(ry[j]) + wr0, int(rx[j]) + wc0),
            )
        )
    return out


def _inside_shape_residual(
    cand: Candidate, shapes: list[tuple[Candidate, int, np.ndarray]], share: float
) -> bool:
    """Is a member only a piece of a pool member that the size filter removed?

    The backgrounds of the finer levels are narrower, so a stretch of the part's shape
    (a feature line, a rolled edge) the coarse background cannot follow may leave a
    compact member at a fine level inside a large one at a coarser level. When the
    member's centroid lies in the fused region of such a too-large member, that member's
    own score there is at least the member's peak, and the member spans at least
    ``share`` (``shape_veto_share``) of its extent (bounding-box diagonals), the member is
    the core of that residual seen through a narrower background, not a defect. A defect
    that stands out of a residual (its peak above the residual's score at its place)
    survives, and so does a tiny one on a long feature-line band (on the tuning parts of
    seeds 100-311 the residual cores spanned 30-37 % of the too-large member's extent, on
    the feature bosses and lips of the tuning archives 601-603 5-20 %; docs/paint.md).

    Parameters
    ----------
    cand : Candidate
        The member, on the pixel grid (ROI frame).
    shapes : list of (Candidate, int, ndarray)
        Members removed by the size filter, each on its own level grid (ROI frame), with
        the block size ``f`` of that grid (px) and the level's score map (sigmas, float32,
        ROI frame of that grid).
    share : float
        ``shape_veto_share``: the least share of the too-large member's extent.
    """
    cx, cy = cand.centroid_px
    for big, f, score in shapes:
        gy, gx = int(cy + 0.5) // f, int(cx + 0.5) // f
        rows, cols = big.window
        if not (rows.start <= gy < rows.stop and cols.start <= gx < cols.stop):
            continue
        if (
            big.region[gy - rows.start, gx - cols.start]
            and score[gy, gx] >= cand.peak
            and _extent_px(cand.bbox_px, 1) >= share * _extent_px(big.bbox_px, f)
        ):
            return True
    return False


def _extent_px(bbox: tuple[int, int, int, int], factor: int) -> float:
    """Diagonal (px) of an inclusive bounding box on a grid of ``factor`` px blocks."""
    x0, y0, x1, y1 = bbox
    return math.hypot((x1 - x0 + 1) * factor, (y1 - y0 + 1) * factor)


def _level_defect(
    cand: Candidate, factor: int, x0: int, y0: int, threshold: float
) -> SegmentDefect:
    """The record of a member of a level grid, on the pixel grid, without its masks."""
    f = factor
    bx0, by0, bx1, by1 = cand.bbox_px
    cx, cy = cand.centroid_px
    return SegmentDefect(
        centroid_px=((cx + 0.5) * f - 0.5 + x0, (cy + 0.5) * f - 0.5 + y0),
        bbox_px=(bx0 * f + x0, by0 * f + y0, bx1 * f + f - 1 + x0, by1 * f + f - 1 + y0),
        area_px=cand.area_px * f * f,
        confidence=confidence_over_threshold(cand.peak, threshold),
        score=cand.peak,
    )


def _too_large(cand: Candidate, factor: int, cfg: PaintConfig) -> bool:
    """Does a member of a level grid fail the size filter for being too large or too long
    (the part's shape), rather than too small (noise)?"""
    return cand.area_px * factor * factor > cfg.max_area_px or (
        _extent_px(cand.bbox_px, factor) > cfg.max_extent_px
    )


def _passes_size(cand: Candidate, factor: int, cfg: PaintConfig) -> bool:
    """Size filter on a member of a level grid (blocks of ``factor`` px), in pixels."""
    return passes_size_filter(
        cand.area_px * factor * factor,
        cfg.min_area_px,
        cfg.max_area_px,
        extent_px=_extent_px(cand.bbox_px, factor),
        max_extent_px=cfg.max_extent_px,
    )


SEGMENT_STAGES: tuple[tuple[str, Callable[[SegmentWork], None]], ...] = (
    ("binning", _stage_binning),
    ("fringe fit + phase", _stage_phase),
    ("derivative", _stage_derivative),
    ("pyramid", _stage_pyramid),
    ("fringe region", _stage_fringe_region),
    ("background", _stage_background),
    ("pool", _stage_pool),
    ("curvature", _stage_curvature),
    ("candidates + filters", _stage_candidates),
)
"""The stages of :func:`inspect_segment`, in order: ``(name, function(work))``."""


def _unbinned(d: SegmentDefect, b: int) -> SegmentDefect:
    """A detection on the binned grid in the pixels of the original images."""
    if b == 1:
        return d
    x0, y0, x1, y1 = d.bbox_px
    cx, cy = d.centroid_px
    return dataclasses.replace(
        d,
        centroid_px=((cx + 0.5) * b - 0.5, (cy + 0.5) * b - 0.5),
        bbox_px=(x0 * b, y0 * b, x1 * b + b - 1, y1 * b + b - 1),
        area_px=d.area_px * b * b,
    )


def finish_segment(wk: SegmentWork) -> SegmentResult:
    """Sort the detections and assemble the :class:`SegmentResult` (maps on request)."""
    b = wk.binning
    kept = sorted(
        (_unbinned(d, b) for d in wk.kept), key=lambda d: (d.centroid_px[1], d.centroid_px[0])
    )
    rejected = sorted(
        ((_unbinned(d, b), why) for d, why in wk.rejected),
        key=lambda dr: (dr[0].centroid_px[1], dr[0].centroid_px[0]),
    )
    maps = _segment_maps(wk) if wk.keep_maps else None
    return SegmentResult(
        defects=kept, fringe_fraction=wk.fringe_fraction, maps=maps, rejected=rejected
    )


def inspect_segment(
    images: Sequence[np.ndarray],
    phase_shifts_rad: Sequence[float],
    axis: str,
    config: PaintConfig = PaintConfig(),
    *,
    keep_maps: bool = False,
) -> SegmentResult:
    """Detect paint defects in one deflectometry segment.

    Parameters
    ----------
    images : sequence of N ndarrays of shape (H, W), uint8 or uint16
        The segment's phase-shifted images, ``I_n = A + B cos(phi + delta_n)`` (archive-v1),
        in the order of ``phase_shifts_rad``; all of one shape and dtype.
    phase_shifts_rad : sequence of N floats
        The displayed shifts ``delta_n`` (rad); any N >= 3 known, non-degenerate shifts.
    axis : {"x", "y"}
        Image axis along which the fringes vary.
    config : PaintConfig
        Thresholds; apply per-segment / per-colour overrides before calling
        (``config.for_colour(colour).for_segment(n)``).
    keep_maps : bool
        Also return the intermediate maps (costs time and memory; for overlays, debugging).

    Returns
    -------
    SegmentResult

    Raises
    ------
    ValueError
        Fewer than 3 images or shifts, a count mismatch, a degenerate shift schedule,
        images of different shapes or dtypes, images that are not 2-D uint8/uint16, or
        images smaller than one coarse cell.
    """
    wk = start_segment(images, phase_shifts_rad, axis, config, keep_maps=keep_maps)
    for _, stage in SEGMENT_STAGES:
        stage(wk)
    return finish_segment(wk)


def _curved_share(
    wk: SegmentWork, cand: Candidate, roi_cells: tuple[int, int, int, int], origin: tuple[int, int]
) -> float:
    """Share of a member's footprint in the curved region (analysed on first need)."""
    wk.curvature.ensure(*roi_cells)
    ys, xs = np.nonzero(cand.pixels)
    rows, cols = cand.window
    x0, y0 = origin
    cy = (y0 + rows.start + ys) // wk.step
    cx = (x0 + cols.start + xs) // wk.step
    return float(np.mean(wk.curvature.curved[cy, cx]))


def _modulation_drop(
    wk: SegmentWork, geometry: _RoiGeometry, cand: Candidate, origin: tuple[int, int]
) -> float:
    """:func:`~inspection.paint.filters.modulation_drop` of a member (pixel grid, ROI
    frame) over its fused region, its surroundings taken within the region of interest.

    The fused region, not the footprint: the score is weighted by the modulation, so the
    pixels where a dirt washes the fringes out score low and lie beside the footprint
    (on the tuning parts: lowest modulation 0.5-0.6 of the surroundings in the footprint
    of such dirt, 0.02-0.11 in its fused region).
    """
    ring = _MODULATION_RING_PX
    rows, cols = cand.window
    h, w = geometry.mask.shape
    r0, r1 = max(0, rows.start - ring), min(h, rows.stop + ring)
    c0, c1 = max(0, cols.start - ring), min(w, cols.stop + ring)
    footprint = np.zeros((r1 - r0, c1 - c0), bool)
    footprint[rows.start - r0 : rows.stop - r0, cols.start - c0 : cols.stop - c0] = cand.region
    region = geometry.mask[r0:r1, c0:c1]
    x0, y0 = origin
    b = wk.modulation[y0 + r0 : y0 + r1, x0 + c0 : x0 + c1]
    return modulation_drop(footprint & region, b, region, ring_px=ring)


def _judge(
    cand: Candidate,
    curved_share: Callable[[], float],
    distance: Callable[[], np.ndarray],
    cfg: PaintConfig,
    drop: Callable[[], float] = lambda: 1.0,
    *,
    needs_washout: bool = False,
) -> tuple[str | None, float]:
    """Apply the edge and curvature filters (the size filter came first, on the member's
    own level grid); return (rejecting filter or None, the threshold that applies).

    ``curved_share()`` is the share of the footprint in the curved region,
    ``distance()`` the boundary distance on the member's window and ``drop()`` the
    member's modulation relative to its surroundings; each is computed only when its
    filter is reached (the edge filter goes first: it is the cheaper one, and most
    members near region edges end there). A member with ``needs_washout`` (of the
    whitened tier) must also wash the fringes out (``drop() <= washout_ratio``), else
    it is rejected as ``"modulation"``.
    """
    t = float(cfg.threshold_sigma)
    if cfg.edge_filter and is_edge_artefact(
        cand.pixels,
        distance(),
        margin_px=cfg.edge_margin_px,
        max_fraction=cfg.edge_max_fraction,
    ):
        return "edge", t
    if cfg.curvature_filter and curved_share() >= 0.5:
        t_curved = t * cfg.curved_threshold_factor
        if cand.peak < t_curved:
            return "curvature", t_curved
        # small members need the curved minimum area, unless they are strong enough that
        # neither noise nor a distorted fringe explains them, or they wash the fringes
        # out as sharp dirt does (2-4 px) and a distorted fringe does not
        if not (
            passes_size_filter(cand.area_px, cfg.curved_min_area_px)
            or cand.peak >= t * cfg.curved_small_threshold_factor
            or drop() <= cfg.washout_ratio
        ):
            return "curvature", t_curved
        verdict, t_loc = None, t_curved
    else:
        verdict, t_loc = None, t
    if needs_washout and drop() > cfg.washout_ratio:
        return "modulation", t_loc
    return verdict, t_loc


def _to_defect(cand: Candidate, x0: int, y0: int, threshold: float) -> SegmentDefect:
    bx0, by0, bx1, by1 = cand.bbox_px
    return SegmentDefect(
        centroid_px=(cand.centroid_px[0] + x0, cand.centroid_px[1] + y0),
        bbox_px=(bx0 + x0, by0 + y0, bx1 + x0, by1 + y0),
        area_px=cand.area_px,
        confidence=confidence_over_threshold(cand.peak, threshold),
        score=cand.peak,
    )


def _segment_maps(wk: SegmentWork) -> SegmentMaps:
    h, w = wk.shape
    ha, wa = wk.aligned

    def full(x: np.ndarray, interpolation: int) -> np.ndarray:
        up = _up(x, (ha, wa), interpolation)
        return cv2.copyMakeBorder(up, 0, h - ha, 0, w - wa, cv2.BORDER_CONSTANT, value=0)

    fringe_mask = full(_smooth_mask(wk.mask_c, (ha, wa)).astype(np.uint8), cv2.INTER_NEAREST) > 0
    score = np.zeros((h, w), np.float32)
    for lv in wk.levels:
        s = full(lv.score, cv2.INTER_LINEAR)
        np.maximum(score, s, out=score)
    maps = {
        "wrapped_phase": wk.phase,
        "phase": unwrap_phase(wk.phase, fringe_mask),
        "modulation": wk.modulation,
        "ambient": wk.fit.ambient,
        "derivative": np.abs(wk.derivative),
        "score": score,
        "fringe_mask": fringe_mask,
        "pool": wk.pool_map,
        "curved": full(wk.curved_c.astype(np.uint8), cv2.INTER_NEAREST) > 0,
    }
    if wk.binning > 1:  # back to the pixels of the original images
        oh, ow = wk.original_shape
        for name, m in maps.items():
            if m.dtype == bool:
                up = (
                    _up(m.astype(np.uint8), (h * wk.binning, w * wk.binning), cv2.INTER_NEAREST) > 0
                )
            else:
                up = _up(m, (h * wk.binning, w * wk.binning), cv2.INTER_NEAREST)
            pad = cv2.copyMakeBorder(
                up.astype(np.uint8) if up.dtype == bool else up,
                0,
                oh - up.shape[0],
                0,
                ow - up.shape[1],
                cv2.BORDER_CONSTANT,
                value=0,
            )
            maps[name] = pad.astype(bool) if m.dtype == bool else pad
    return SegmentMaps(**maps)
