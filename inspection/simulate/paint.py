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

The model is split by subject, and every public name is importable from here:
:mod:`~inspection.simulate.paint_surface` (surfaces, segment grid and views),
:mod:`~inspection.simulate.paint_defects` (Table 1 defects and labels),
:mod:`~inspection.simulate.paint_optics` (station optics, paint colours, phase schedules,
reflection) and :mod:`~inspection.simulate.paint_render` (image formation). This module
draws parts, plans captures and holds the entry points.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from inspection.simulate.paint_defects import (
    DEFECT_TYPES,
    DefectKind,
    HeightBump,
    PaintDefect,
    SeenIn,
    SimulatedDefect,
    _draw_defect,
    _footprint,
    defect_heights,
    label_defects,
    make_defect,
)
from inspection.simulate.paint_optics import (
    DEFAULT_OPTICS,
    PAINT_COLOURS,
    PHASE_SCHEDULES,
    Optics,
    PaintAppearance,
    _colour,
    phase_schedule,
    phase_shifted_frame,
    reflected_screen_point,
)
from inspection.simulate.paint_render import RenderedSegment, _check_common, render_view
from inspection.simulate.paint_surface import (
    _F32,
    BumperSurface,
    OrangePeel,
    PatchSurface,
    SegmentView,
    Surface,
    _fit_tangent_plane,
    make_orange_peel,
    segment_grid,
)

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


# =========================================================================== capture plan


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


# =========================================================================== captures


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
