"""Configuration of the paint inspection core: every threshold, with documented defaults.

Pixel-valued settings are in pixels of the analysed images (the segment images as stored,
or binned by ``binning``); the defaults are tuned for the station's usual 1024x768 images
(about 0.22 mm per pixel, the paper's 2048x1536 camera binned 2x). For full-resolution
2048x1536 images set ``binning=2`` (the same physical scales for a quarter of the work) or
use :meth:`PaintConfig.scaled` with ``2.0`` (the same scales on the full grid).

Per-segment tuning (the paper's hard segments 8-10) and optional per-colour tuning are
mappings of field overrides, applied by :meth:`PaintConfig.for_segment` and
:meth:`PaintConfig.for_colour`. The configuration is plain data: :meth:`to_dict` gives a
JSON/TOML-able dict and :meth:`from_dict` reads one back, rejecting unknown keys.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from typing import Any

__all__ = ["PaintConfig"]

_OVERRIDE_FIELDS = ("segment_overrides", "colour_overrides")
# Fields measured in pixels: what ``PaintConfig.scaled`` multiplies.
_PIXEL_LENGTH_FIELDS = (
    "fringe_smooth_px",
    "min_background_sigma_px",
    "fringe_erode_px",
    "background_sigma_px",
    "fuse_px",
    "hough_min_length_px",
    "hough_max_gap_px",
    "curvature_window_px",
    "edge_margin_px",
    "max_extent_px",
    "whitened_highpass_px",
    "whitened_energy_px",
    "residual_washout_sigma_px",
    "residual_washout_erode_px",
    "broad_margin_px",
)
_PIXEL_AREA_FIELDS = (
    "min_area_px",
    "max_area_px",
    "curved_min_area_px",
    "tier_max_area_px",
    "residual_washout_max_area_px",
)
_PIXEL_STEP_FIELDS = ("coarse_step_px", "curvature_step_px")
# Fields holding lists (plain data: lists; here: tuples).
_TUPLE_FIELDS = ("detection_levels", "broad_sigmas_px")


@dataclass(frozen=True)
class PaintConfig:
    """Every setting of the paint core. Units are given per field.

    Phase measurement

    binning : int, default 1
        Average the images over ``binning`` x ``binning`` blocks first, as a binning camera
        does; every pixel setting then refers to the binned images (results are always in
        the pixels of the original images). ``binning=2`` runs the 1024x768 defaults on
        2048x1536 images at the same physical scales, for a quarter of the work.
    auto_binning : bool, default True
        Let :meth:`for_pixel_size` choose ``binning`` from a segment's pixel size (from its
        ``pixel_to_part_mm``), so the pixel settings keep their physical meaning whatever
        the camera resolution. Ignored when ``binning`` is set above 1.
    reference_mm_per_px : float, default 0.22
        The pixel size (mm on the part) the pixel settings are tuned for.
    ambient_drift : bool, default False
        Fit a linear drift of the ambient light over the capture sequence in the
        least-squares fringe fit (needs 4 or more shifts), so slow stray-light change
        between frames does not leak into the phase.

    Coarse maps

    coarse_step_px : int, default 8
        Grid step (px, a power of two) of the coarse maps: fringe region, curvature,
        regions of interest.

    Fringe-region segmentation (paper section 3.2)

    min_modulation : float, default 0.02
        Absolute modulation floor, as a fraction of the images' full scale (255 or 65535).
    rel_modulation : float, default 0.05
        Relative modulation floor, as a fraction of the segment's 95th-percentile modulation.
    saturation_level : float, default 0.995
        A pixel is saturated where any frame reaches this fraction of full scale.
    max_saturated_fraction : float, default 0.02
        Coarse cells with a larger share of saturated pixels are not fringe region.
    fringe_smooth_px : float, default 6.0
        Gaussian sigma (px) smoothing the thresholded modulation mask.
    fringe_erode_px : float, default 6.0
        Erosion radius (px) removing the uneven rim of the fringe region.
    min_fringe_area_fraction : float, default 0.01
        Fringe-region blobs smaller than this fraction of the image are dropped.
    min_fringe_period_px : float, default 4.0
        Where the local fringe period (from the smooth phase derivative) is shorter, the
        fringes are too dense to measure (2 px is the sampling limit) and the area is not
        searched. A limit of the pixel grid, so :meth:`scaled` leaves it alone. Below 4 px
        the phase noise of bright or low-contrast paint flips single wrapped differences
        by 2 pi (one step is within ``pi - 2 pi / P`` of the wrap), which scores as
        point-like departures of 10-60 sigmas: on three tuning archives (seeds 601-603)
        4 px (was 3) removed 7 of 18 false defects and lost 3 of 234 true ones
        (docs/paint.md, fifth round).

    Defect pool (paper section 3.3)

    background_sigma_px : float, default 32.0
        Gaussian sigma (px) of the smooth background removed from the phase derivative at
        the coarsest detection level (a robust, mask-normalised local linear fit); it must
        be well above the largest defect radius. Each finer level halves it.
    min_background_sigma_px : float, default 8.0
        The smallest background sigma (px) of the finest levels.
    detection_levels : tuple of int, default (0, 1, 2)
        Pyramid levels searched for departures from the background; level k averages
        2**k x 2**k pixels (finest level 0 finds sharp small defects, coarser levels faint
        broad ones).
    threshold_sigma : float, default 7.0
        A pool member needs a departure of at least this many noise sigmas at one level.
        Noise is estimated per segment and level, and scales as 1 / modulation per pixel.
    hysteresis_ratio : float, default 0.5
        A pool member extends over connected pixels above ``hysteresis_ratio`` times its
        threshold.
    whitened_tier : bool, default False
        Also search the finest detection level for departures from the high-frequency
        noise alone: the residual prewhitened by a Gaussian high-pass, its local energy
        in sigmas of the whitened noise (the same ``threshold_sigma``). The texture's
        curvature dominates the plain residual's noise; sharp small defects (dirt,
        spits) stand out of the whitened one. Where its members overlap those of the
        pyramid levels, the pyramid's are kept. Off by default for speed: on five tuning
        sets it added 0.00-0.01 per-segment F (white F -0.16 to +0.10) for 25-65 % more
        time per segment (docs/paint.md).
    whitened_highpass_px : float, default 1.5
        Gaussian sigma (px) of the low-pass removed by the prewhitening.
    whitened_energy_px : float, default 1.0
        Gaussian sigma (px) of the window of the whitened tier's local energy.
    tier_max_area_px : int, default 40
        Members of the whitened tier are sharp small defects: dirt and spits of at most
        1.5 mm, 7 px across, about 40 px; they must also wash the fringes out (see
        ``washout_ratio``). Larger tier members are removed
        (``"size"``; larger defects are the pyramid levels' to find; on the tuning parts
        the large ones were the part's feature lines and rolled edges).
    tier_min_period_px : float, default 6.0
        The whitened tier searches only where the local fringe period is at least this
        long, by the background derivative and by the mean ``|D|`` of the coarse cell:
        denser fringes alias into high-frequency energy of their own (on the tuning parts, strong false members on feature lines at
        periods of 2-5.6 px; the flat paint has 13-17 px). A limit of the pixel grid, so
        :meth:`scaled` leaves it alone.
    broad_tier : bool, default False
        Also search for broad shallow bumps and dents (cold slugs, over-sanded marks) with
        a matched filter of their curvature along the pattern axis
        (:func:`~inspection.paint.pool.bump_curvature_score`) on level ``broad_level``,
        against the coarsest level's background. Its members go through the same filters;
        where they overlap a pyramid member, the pyramid's is kept; where a pyramid member
        there was an edge artefact, so is the tier's; its too-large members are not
        shape residuals for the shape veto. Seventh round (docs/paint.md): on four tuning
        archives 8 more cold slugs found and no false defect added, for 5-15 % more time
        on real segments (within the 0.05 s budget) and up to 50 % on the speed
        benchmark's defect-rich one; off by default for speed, like the whitened tier.
    broad_level : int, default 1
        Pyramid level of the broad tier; above the largest detection level, that level is
        used (the pyramid goes no further).
    broad_sigmas_px : tuple of float, default (2.0, 3.5, 5.0)
        Sigmas (px of the segment images) of the Gaussian bumps whose curvature is matched:
        about a quarter of the diameter of a 2-6 mm defect at 0.22 mm/px. The score is the
        largest over them, each in its own robust sigmas.
    broad_threshold_factor : float, default 0.85
        The broad tier's seeds need ``broad_threshold_factor * threshold_sigma`` of its
        sigmas (the tier's score is divided by it, so the hysteresis and the curved-region
        factor apply to it as to the others).
    broad_margin_px : float, default 16.0
        The broad tier's seeds lie at least this far (px) inside the fringe region and the
        image: near the boundary the cut-off residual itself matches a bump.

    Size / noise filter

    min_area_px : int, default 2
        Pool members with fewer pixels are noise.
    max_extent_px : float, default 60.0
        Pool members whose footprint's bounding-box diagonal is longer are the part's shape
        (a stretch of feature line or rolled edge), not defects: defects are at most
        about 6 mm (27 px) across.
    max_area_px : int, default 400
        Pool members with more pixels are the part's shape (feature lines, rolled edges
        the background cannot follow), not defects: the largest defects (about 6 mm, 27 px
        across at 0.22 mm/px) have footprints of a few hundred pixels.

    shape_veto : bool, default True
        A member whose centroid lies inside a member that the size filter removed as too
        large (at another pyramid level), whose score there is at least the member's peak,
        and which spans at least ``shape_veto_share`` of that member's extent, is the core
        of that shape residual seen through a narrower background, and is removed too
        (reported as ``"size"``).
    shape_veto_share : float, default 0.05
        The least share of the too-large member's extent (bounding-box diagonals) that a
        member must span to be vetoed as its core. Was 0.2 (the residual cores of the
        tuning parts of seeds 100-311 spanned 30-37 %); the cores left on the feature
        bosses and lips of segments 17, 18 and 24 of the tuning archives (seeds 601-603)
        span 5-20 %, and no true defect of those archives lies in such a core (0.05
        removed 4 of their 18 false defects and no true one; docs/paint.md, fifth round).
    residual_washout : bool, default True
        Search the members that the size filter removed as too large (the part's shape:
        a dense feature-line band, a boss) for defects inside them: compact places where
        the fringes wash out, the modulation ``B`` falling to at most
        ``residual_washout_ratio`` of its local background fitted inside the member
        (:func:`~inspection.paint.filters.modulation_washouts`). A local defect scatters
        the light and ``B`` drops sharply on every side; the band changes the phase
        derivative smoothly and, where its fringes alias, ``B`` falls along the band, not
        at a compact place. Each washout is a candidate (its score: the peak departure of
        its fused region), judged by the edge and curvature filters and, like a member of
        the whitened tier, by the washout test against its surroundings
        (:func:`~inspection.paint.filters.modulation_drop`, here at
        ``residual_washout_ratio``), and not vetoed as the residual's core. On three
        tuning archives (seeds 601-603) it found 8 of the 62 missed defects (dirt, spits,
        fish eyes, water spots on the feature-line band of segments 1, 8-10 and 18) and
        added no false defect (docs/paint.md, sixth round).
    residual_washout_ratio : float, default 0.5
        Seed of a residual washout: ``B`` at most this fraction of its local background;
        also the largest ``modulation_drop`` (lowest ``B`` of the fused region over the
        median ``B`` around it) a residual washout may have (``washout_ratio`` is for
        members that stand out of the score on their own).
    residual_washout_extent_ratio : float, default 0.7
        Extent of a residual washout (hysteresis): ``B`` at most this fraction of its
        background; the extent must pass the size filter (``min_area_px``,
        ``max_area_px``, ``max_extent_px``), so drops along a band, which join into long
        groups, are not washouts.
    residual_washout_max_area_px : int, default 40
        Larger residual washouts are not candidates: the defects hidden in a shape
        residual that wash the fringes out are sharp and small (dirt, spits, fish eyes,
        water spots of up to about 2 mm, 9 px across: 7-31 px of washout on the tuning
        archives), while the part's own compact drops of ``B`` on bosses and lips
        (segments 18, 23, 24) were 26-400 px, 95 % of them above 54 px; a washout that
        reaches the rim of the searched region (the tip of a cut-out) is not one either
        (docs/paint.md, sixth round).
    residual_washout_sigma_px : float, default 6.0
        Gaussian sigma (px) of the local background of ``B`` inside the member.
    residual_washout_erode_px : float, default 2.0
        The member's region (at pixel resolution, inside the fringe region) is eroded by
        this radius (px) before the search: its own boundary is where ``B`` and the score
        change with the band.

    Surface-curvature filter (Canny + Hough on the fringe lines)

    curvature_filter : bool, default True
    curvature_step_px : int, default 4
        Largest decimation (px) of the wrapped phase on which fringe lines are detected
        (smaller where the segment's densest fringes need it: at least 6 samples per
        fringe period are kept).
    hough_threshold : int, default 10
        Votes a Hough line needs (``cv2.HoughLinesP`` accumulator threshold).
    hough_min_length_px : float, default 12.0
        Shortest fringe-line segment (px).
    hough_max_gap_px : float, default 4.0
        Largest gap (px) bridged inside one line segment.
    curvature_window_px : float, default 48.0
        Window (px) over which the angle spread of the fringe lines is measured.
    curvature_angle_std_rad : float, default 0.15
        Angular standard deviation (rad) of the fringe lines above which a region is curved.
    curved_threshold_factor : float, default 1.6
        In curved regions the pool threshold is multiplied by this factor (``inf`` removes
        every pool member there, as the paper does).
    curved_min_area_px : int, default 6
        In curved regions pool members need at least this many pixels...
    curved_small_threshold_factor : float, default inf
        ...unless their peak reaches this factor times ``threshold_sigma`` (``inf``: never).
        Sharp small dirt (0.5-1 mm, 2-4 px) in a curved region scores tens of sigmas.
    washout_ratio : float, default 0.3
        ...or unless the fringes wash out at them: the lowest modulation of the member's
        fused region is at most this fraction of the surrounding modulation (0: never).
        Steep dirt spreads the rays one pixel collects over many screen points and the
        fringes vanish there (0.02-0.11 at the dirt of the tuning parts), while a fringe
        distorted by the surface's curvature or an aliasing point keeps them (0.7-0.95).
        Members of the whitened tier must wash out too.
    edge_filter : bool, default True
    edge_margin_px : float, default 6.0
        Band (px) along the fringe-region boundary and the image border.
    edge_max_fraction : float, default 0.5
        A pool member whose Canny edge pixels lie more than this fraction inside the band
        hugs the boundary: an edge artefact.

    Attributes

    fuse_px : int, default 4
        Radius (px) of the dilation that fuses close-by detections into one defect.
    footprint_fraction : float, default 0.25
        Area, bounding box and centroid are measured on the pixels whose departure is at
        least this fraction of the defect's peak (so size does not grow with contrast).

    Merging segments on the part

    merge_radius_mm : float, default 2.0
        Detections of different segments closer than this (mm, plus half the smaller
        detection's extent) on the part are one defect.

    Overrides

    segment_overrides : mapping of int to mapping of str to value
        Field overrides for single segments, e.g. ``{9: {"threshold_sigma": 6.5}}``. Default
        ``{11: {"threshold_sigma": 9.0}, 23: {"threshold_sigma": 9.0}}``: the two segments of
        the simulated bumper whose false defects sit on part features at region edges
        (segment 11's left image border, segment 23's lip and feature line). On the 88
        pooled tuning parts (seeds 100-123, 200-215, 300-311, 400-423, 500-511) 9 sigmas
        removed 2 of 2 false defects on segment 11 and 3 of 5 on segment 23 and lost no
        true defect (docs/paint.md). A segment's ``threshold_sigma`` also replaces the
        white colour override there (the segment override is applied last). Giving
        ``segment_overrides`` replaces the whole table (pass ``{}`` for none).
    colour_overrides : mapping of str to mapping of str to value
        Field overrides for a part colour (archive-v1 ``part.colour``, free text, matched
        case-insensitively). Default ``{"white": {"threshold_sigma": 8.0}}``: on white
        paint the high ambient light leaves a noisier derivative, and a higher threshold
        removed white false positives on tuning seeds 300-311 (white F 0.60 -> 0.75)
        without changing seeds 100-123 or 200-215. Giving ``colour_overrides`` replaces
        the whole table.
    """

    binning: int = 1
    auto_binning: bool = True
    reference_mm_per_px: float = 0.22
    ambient_drift: bool = False
    coarse_step_px: int = 8
    min_modulation: float = 0.02
    rel_modulation: float = 0.05
    saturation_level: float = 0.995
    max_saturated_fraction: float = 0.02
    fringe_smooth_px: float = 6.0
    fringe_erode_px: float = 6.0
    min_fringe_area_fraction: float = 0.01
    min_fringe_period_px: float = 4.0
    background_sigma_px: float = 32.0
    min_background_sigma_px: float = 8.0
    detection_levels: tuple[int, ...] = (0, 1, 2)
    threshold_sigma: float = 7.0
    hysteresis_ratio: float = 0.5
    whitened_tier: bool = False
    whitened_highpass_px: float = 1.5
    whitened_energy_px: float = 1.0
    tier_min_period_px: float = 6.0
    tier_max_area_px: int = 40
    broad_tier: bool = False
    broad_level: int = 1
    broad_sigmas_px: tuple[float, ...] = (2.0, 3.5, 5.0)
    broad_threshold_factor: float = 0.85
    broad_margin_px: float = 16.0
    min_area_px: int = 2
    max_area_px: int = 400
    max_extent_px: float = 60.0
    shape_veto: bool = True
    shape_veto_share: float = 0.05
    residual_washout: bool = True
    residual_washout_ratio: float = 0.5
    residual_washout_extent_ratio: float = 0.7
    residual_washout_sigma_px: float = 6.0
    residual_washout_erode_px: float = 2.0
    residual_washout_max_area_px: int = 40
    curvature_filter: bool = True
    curvature_step_px: int = 4
    hough_threshold: int = 10
    hough_min_length_px: float = 12.0
    hough_max_gap_px: float = 4.0
    curvature_window_px: float = 48.0
    curvature_angle_std_rad: float = 0.15
    curved_threshold_factor: float = 1.6
    curved_min_area_px: int = 6
    curved_small_threshold_factor: float = math.inf
    washout_ratio: float = 0.3
    edge_filter: bool = True
    edge_margin_px: float = 6.0
    edge_max_fraction: float = 0.5
    fuse_px: int = 4
    footprint_fraction: float = 0.25
    merge_radius_mm: float = 2.0
    segment_overrides: Mapping[int, Mapping[str, Any]] = field(
        default_factory=lambda: {11: {"threshold_sigma": 9.0}, 23: {"threshold_sigma": 9.0}}
    )
    colour_overrides: Mapping[str, Mapping[str, Any]] = field(
        default_factory=lambda: {"white": {"threshold_sigma": 8.0}}
    )

    def __post_init__(self) -> None:
        object.__setattr__(self, "detection_levels", tuple(int(v) for v in self.detection_levels))
        object.__setattr__(self, "broad_sigmas_px", tuple(float(v) for v in self.broad_sigmas_px))
        seg: dict[int, dict[str, Any]] = {}
        for key, over in dict(self.segment_overrides).items():
            try:
                number = int(key)
            except (TypeError, ValueError):
                raise ValueError(
                    f"segment_overrides: key {key!r} is not a segment number"
                ) from None
            seg[number] = _checked_overrides(over, f"segment_overrides[{number}]")
        col = {
            str(k).strip().lower(): _checked_overrides(v, f"colour_overrides[{k!r}]")
            for k, v in dict(self.colour_overrides).items()
        }
        object.__setattr__(self, "segment_overrides", seg)
        object.__setattr__(self, "colour_overrides", col)
        self._check_values()

    def _check_values(self) -> None:
        def need(ok: bool, name: str, what: str) -> None:
            if not ok:
                raise ValueError(f"{name}: {what}, got {getattr(self, name)!r}")

        for name in ("binning", "coarse_step_px", "curvature_step_px"):
            need(int(getattr(self, name)) >= 1, name, "must be an integer >= 1")
        step = int(self.coarse_step_px)
        need(step & (step - 1) == 0, "coarse_step_px", "must be a power of two")
        for name in (
            "min_modulation",
            "rel_modulation",
            "saturation_level",
            "max_saturated_fraction",
            "min_fringe_area_fraction",
            "edge_max_fraction",
            "footprint_fraction",
            "washout_ratio",
            "shape_veto_share",
            "residual_washout_ratio",
            "residual_washout_extent_ratio",
        ):
            need(0.0 <= getattr(self, name) <= 1.0, name, "must lie in [0, 1]")
        for name in (
            "fringe_smooth_px",
            "fringe_erode_px",
            "edge_margin_px",
            "hough_max_gap_px",
            "fuse_px",
            "min_area_px",
            "max_area_px",
            "max_extent_px",
            "curved_min_area_px",
            "tier_max_area_px",
            "merge_radius_mm",
            "residual_washout_erode_px",
            "residual_washout_max_area_px",
            "broad_margin_px",
        ):
            need(getattr(self, name) >= 0, name, "must be >= 0")
        for name in (
            "background_sigma_px",
            "min_background_sigma_px",
            "threshold_sigma",
            "curvature_window_px",
            "curvature_angle_std_rad",
            "reference_mm_per_px",
            "hough_min_length_px",
            "hough_threshold",
            "whitened_highpass_px",
            "whitened_energy_px",
            "tier_min_period_px",
            "residual_washout_sigma_px",
        ):
            need(getattr(self, name) > 0, name, "must be > 0")
        need(
            self.residual_washout_ratio <= self.residual_washout_extent_ratio,
            "residual_washout_ratio",
            "must be at most residual_washout_extent_ratio",
        )
        need(0.0 < self.hysteresis_ratio <= 1.0, "hysteresis_ratio", "must lie in (0, 1]")
        for name in ("curved_threshold_factor", "curved_small_threshold_factor"):
            need(getattr(self, name) >= 1.0, name, "must be >= 1 (or inf)")
        need(
            len(self.detection_levels) > 0 and all(0 <= v <= 6 for v in self.detection_levels),
            "detection_levels",
            "must be a non-empty list of pyramid levels between 0 and 6",
        )
        need(
            len(self.broad_sigmas_px) > 0 and all(v > 0 for v in self.broad_sigmas_px),
            "broad_sigmas_px",
            "must be a non-empty list of sigmas > 0",
        )
        need(0 <= self.broad_level <= 6, "broad_level", "must be a pyramid level between 0 and 6")
        need(self.broad_threshold_factor > 0, "broad_threshold_factor", "must be > 0")

    # -- overrides ----------------------------------------------------------------------

    def for_segment(self, segment: int) -> PaintConfig:
        """The configuration for one segment: this one with that segment's overrides applied.

        The result carries no segment overrides any more (they have been applied); colour
        overrides are kept, so ``cfg.for_colour(c).for_segment(s)`` and
        ``cfg.for_segment(s).for_colour(c)`` both work (the later call wins on conflicts).
        """
        over = self.segment_overrides.get(int(segment), {})
        return dataclasses.replace(self, **over, segment_overrides={})

    def for_colour(self, colour: str) -> PaintConfig:
        """The configuration for a part colour (case-insensitive); see :meth:`for_segment`."""
        over = self.colour_overrides.get(str(colour).strip().lower(), {})
        return dataclasses.replace(self, **over, colour_overrides={})

    def for_pixel_size(
        self, mm_per_px: float, image_size: tuple[int, int] | None = None
    ) -> PaintConfig:
        """The configuration for images of ``mm_per_px`` (mm of part surface per pixel).

        With ``auto_binning`` (and ``binning`` left at 1), images finer than the reference
        pixel size by a factor of 1.5 or more are binned by that factor, rounded (2048x1536
        images of the paper's camera: 0.11 mm/px -> ``binning=2``), as long as the binned
        image keeps at least 128 px on its short side (``image_size`` = (width, height),
        when known). Coarser images are analysed as they are.
        """
        if not (mm_per_px > 0 and math.isfinite(mm_per_px)):
            raise ValueError(f"mm_per_px: must be a positive number, got {mm_per_px!r}")
        ratio = self.reference_mm_per_px / float(mm_per_px)
        if not self.auto_binning or self.binning != 1 or ratio < 1.5:
            return self
        binning = int(round(ratio))
        if image_size is not None:
            binning = min(binning, max(1, min(int(v) for v in image_size) // 128))
        return self if binning == 1 else dataclasses.replace(self, binning=binning)

    def scaled(self, factor: float) -> PaintConfig:
        """The same detector for images ``factor`` times larger (e.g. 2.0 for 2048x1536).

        Multiplies every pixel length by ``factor``, every pixel area by ``factor ** 2``,
        grid steps by ``factor`` (rounded, at least 1) and shifts the detection levels by
        ``log2(factor)`` levels when that is a whole number, so the physical scales searched
        stay the same. Overrides are scaled too.
        """
        if not (factor > 0 and math.isfinite(factor)):
            raise ValueError(f"factor: must be a positive number, got {factor!r}")
        return PaintConfig.from_dict(_scaled_dict(self.to_dict(), factor))

    # -- plain data ---------------------------------------------------------------------

    def to_dict(self) -> dict[str, Any]:
        """All fields as JSON/TOML-able plain data (segment keys become strings)."""
        out: dict[str, Any] = {}
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name == "segment_overrides":
                v = {str(k): _plain(dict(o)) for k, o in sorted(v.items())}
            elif f.name == "colour_overrides":
                v = {k: _plain(dict(o)) for k, o in sorted(v.items())}
            else:
                v = _plain(v)
            out[f.name] = v
        return out

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> PaintConfig:
        """Build a configuration from plain data; missing keys take their defaults.

        Raises
        ------
        ValueError
            An unknown key (the message lists the valid keys) or an invalid value.
        """
        if not isinstance(d, Mapping):
            raise ValueError(
                f"paint config: expected a mapping of settings, got {type(d).__name__}"
            )
        valid = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - valid)
        if unknown:
            raise ValueError(
                f"paint config: unknown key(s) {unknown}; valid keys are: {', '.join(sorted(valid))}"
            )
        return cls(**{k: (tuple(v) if k in _TUPLE_FIELDS else v) for k, v in d.items()})


def _plain(v: Any) -> Any:
    if isinstance(v, tuple):
        return [_plain(x) for x in v]
    if isinstance(v, dict):
        return {k: _plain(x) for k, x in v.items()}
    if isinstance(v, float) and math.isinf(v):
        return v  # JSON writers spell it Infinity; TOML as inf
    return v


def _checked_overrides(over: Any, where: str) -> dict[str, Any]:
    if not isinstance(over, Mapping):
        raise ValueError(
            f"{where}: expected a mapping of field overrides, got {type(over).__name__}"
        )
    valid = {f.name for f in fields(PaintConfig)} - set(_OVERRIDE_FIELDS)
    unknown = sorted(set(over) - valid)
    if unknown:
        raise ValueError(
            f"{where}: unknown key(s) {unknown}; valid keys are: {', '.join(sorted(valid))}"
        )
    out = dict(over)
    for k in _TUPLE_FIELDS:
        if k in out:
            out[k] = tuple(out[k])
    return out


def _scaled_fields(d: dict[str, Any], factor: float) -> dict[str, Any]:
    out = dict(d)
    for k in _PIXEL_LENGTH_FIELDS:
        if k in out:
            out[k] = type(out[k])(out[k] * factor) if isinstance(out[k], int) else out[k] * factor
    for k in _PIXEL_AREA_FIELDS:
        if k in out:
            out[k] = max(1, round(out[k] * factor * factor))
    for k in _PIXEL_STEP_FIELDS:
        if k in out:
            out[k] = max(1, round(out[k] * factor))
    if "broad_sigmas_px" in out:
        out["broad_sigmas_px"] = [v * factor for v in out["broad_sigmas_px"]]
    shift = math.log2(factor)
    if "detection_levels" in out and abs(shift - round(shift)) < 1e-9:
        out["detection_levels"] = sorted(
            {max(0, v + round(shift)) for v in out["detection_levels"]}
        )
    if "broad_level" in out and abs(shift - round(shift)) < 1e-9:
        out["broad_level"] = max(0, out["broad_level"] + round(shift))
    return out


def _scaled_dict(d: dict[str, Any], factor: float) -> dict[str, Any]:
    out = _scaled_fields(d, factor)
    out["segment_overrides"] = {
        k: _scaled_fields(v, factor) for k, v in d["segment_overrides"].items()
    }
    out["colour_overrides"] = {
        k: _scaled_fields(v, factor) for k, v in d["colour_overrides"].items()
    }
    return out
