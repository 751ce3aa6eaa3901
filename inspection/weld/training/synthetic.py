"""CAD-anchored synthetic weld defects, consistent between the two views by construction.

The weld paper (Sec. 3, "physically informed generative augmentation"): "defects are first
defined in 3D on the module surface. Scratches and weld anomalies are modelled as cubic
B-spline curves whose control points lie on the CAD mesh and are sampled with randomized
length, curvature and orientation ... projected into each calibrated camera ... Rasterising
these curves with a randomised width produces a binary defect mask in each view that is
geometrically consistent by construction." The appearance comes from the patch GAN (or
its procedural fallback), alpha-blended with random weights, softness and noise.

Here:

- :func:`sample_scratch` -- a cubic B-spline on the CAD surface
  (:func:`inspection.weld.surface_curves.sample_surface_curve`) starting near a weld seam,
  random length, curvature and heading (along the seam or any direction), random width;
- :func:`sample_missing_weld` -- a stretch of a CAD seam's centre line with the bead
  width (a missing weld is where the bead should be);
- :func:`defect_footprint` -- the rasterisation: a pixel is labelled when the CAD point its
  ray hits lies within half the width of the curve (widened to half a pixel footprint so
  a thin scratch stays connected). This is the projection of the 3-D band into the view,
  occlusion-aware (a hidden part of the curve is not where any ray hits), and the same
  3-D band decides in both views: the masks are consistent by construction. It mirrors
  how the simulator labels its own defects;
- :func:`paint_synthetic_defects` -- masks and appearance
  (:func:`inspection.weld.nn.appearance.synthesize_defect`) for every view.

All randomness comes from the ``numpy.random.Generator`` passed in.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from inspection.weld.lifting.raycast import CadSurface
from inspection.weld.nn.appearance import synthesize_defect
from inspection.weld.nn.gan import PatchGenerator
from inspection.weld.surface_curves import MeshSurface, resample_polyline, sample_surface_curve
from inspection.weld.training.geometry import WindowHits

__all__ = [
    "CLASS_IDS",
    "SyntheticDefect",
    "SyntheticSettings",
    "defect_direction_px",
    "defect_footprint",
    "paint_synthetic_defects",
    "sample_missing_weld",
    "sample_scratch",
    "sample_synthetic_defects",
    "seam_start_triangles",
    "window_start_triangles",
]

#: Label value of each defect class (archive-v1 masks).
CLASS_IDS = {"scratch": 1, "missing_weld": 2}


@dataclass(frozen=True)
class SyntheticSettings:
    """Distributions of the synthetic defects (lengths and widths in mm on the part).

    Attributes
    ----------
    scratch_share : float
        Probability that a synthetic defect is a scratch (else a missing weld).
    defects_per_capture : (int, int)
        Inclusive range of the number of defects injected into one capture.
    scratch_length_mm, scratch_width_mm : (float, float)
        Uniform ranges.
    curvature_sigma_per_mm : float
        Scratch curvature is normal with this sigma (1/mm).
    along_seam_share : float
        Probability that a scratch starts heading along the nearest seam (else random).
    start_near_seam_mm : float
        Scratches start on CAD triangles within this distance of a seam ...
    window_start_share : float
        ... except this share, which start anywhere on the CAD that a weld window sees
        (:func:`window_start_triangles`; used when the caller gives that pool). Scratches
        happen wherever a tool slips, not only beside beads: in the simulator's archives
        about a quarter of the labelled scratches lie wholly more than 6 mm from every
        seam (the low front face, the far top face), and a network that never saw one
        there misses them.
    window_min_cos_incidence : float
        The far start pool keeps the surface a window sees within ``arccos`` of this of
        its normal (default 0.25: 75.5 deg). The top camera sees the low front face of the
        module at 78-80 deg (cos 0.18-0.22) and the edge camera's window does not reach it,
        so that face is not in the default pool, and the network misses the labelled
        scratches there (plain dashed glints, peak probability 0.00-0.06). 0.15 (81.4 deg)
        brings it in; trained so with the default command it did not help (docs/training.md,
        "Tried and dropped": with 26 synthetic captures about one synthetic scratch lands
        there, and tuning archive 707's scratch recall fell from 0.76 to 0.67).
    missing_length_mm : (float, float)
        Uniform range of a missing stretch.
    max_missing_fraction : float
        A missing stretch is at most this share of its seam.
    alpha_range, softness_range, noise_range : (float, float)
        Blend parameters of :func:`inspection.weld.nn.appearance.synthesize_defect`
        (mixing weight, edge softness in px, sensor noise in grey levels).
    remove_bead : bool
        A synthetic missing weld takes the bead out under its mask
        (:func:`inspection.weld.nn.appearance.remove_bead`) before its appearance is
        painted, and the patch GAN of missing welds is trained and run on such bead-free
        crops. The simulator renders a missing weld by leaving the bead out, so its
        labelled pixels show the bare surface; with ``False`` (every model up to and
        including weld-net-6dc3edd12979) the white bead stayed under the label with a dark
        stripe painted on it, a cue no real missing weld shows (docs/training.md, stop 11).
    """

    scratch_share: float = 0.6
    defects_per_capture: tuple[int, int] = (1, 2)
    scratch_length_mm: tuple[float, float] = (3.0, 18.0)
    scratch_width_mm: tuple[float, float] = (0.12, 0.4)
    curvature_sigma_per_mm: float = 0.03
    along_seam_share: float = 0.5
    start_near_seam_mm: float = 6.0
    window_start_share: float = 0.3
    window_min_cos_incidence: float = 0.25
    missing_length_mm: tuple[float, float] = (2.5, 9.0)
    max_missing_fraction: float = 0.6
    alpha_range: tuple[float, float] = (0.7, 1.0)
    softness_range: tuple[float, float] = (0.5, 1.5)
    noise_range: tuple[float, float] = (0.0, 3.0)
    remove_bead: bool = True

    def __post_init__(self) -> None:
        if not 0.0 <= self.scratch_share <= 1.0:
            raise ValueError(f"scratch_share must be in [0, 1], got {self.scratch_share}")
        if not 0.0 <= self.window_start_share <= 1.0:
            raise ValueError(f"window_start_share must be in [0, 1], got {self.window_start_share}")
        if not 0.0 < self.window_min_cos_incidence <= 1.0:
            raise ValueError(
                f"window_min_cos_incidence must be in (0, 1], got {self.window_min_cos_incidence}"
            )
        lo, hi = self.defects_per_capture
        if not 1 <= lo <= hi:
            raise ValueError(f"defects_per_capture must be 1 <= lo <= hi, got {(lo, hi)}")
        for name in ("scratch_length_mm", "scratch_width_mm", "missing_length_mm"):
            a, b = getattr(self, name)
            if not 0 < a <= b:
                raise ValueError(f"{name} must be 0 < lo <= hi, got {(a, b)}")


@dataclass(frozen=True, eq=False)
class SyntheticDefect:
    """One synthetic defect on the CAD surface.

    Attributes
    ----------
    class_name : {"scratch", "missing_weld"}
    polyline_mm : ndarray of shape (k, 3), float64, module frame
        Centre line on the (nominal) CAD surface.
    width_mm : float
        Scratch width, or the bead width of a missing weld.
    seam_id : str or None
        The seam a missing weld belongs to.
    """

    class_name: str
    polyline_mm: np.ndarray
    width_mm: float
    seam_id: str | None = None


def _seam_points(surface: CadSurface, step_mm: float = 0.5) -> np.ndarray:
    pts = [resample_polyline(s.polyline_mm, step_mm) for s in surface.seams]
    if not pts:
        raise ValueError(
            f"CAD {surface.cad_id!r} has no weld_seams: synthetic defects are placed on seams"
        )
    return np.vstack(pts)


def seam_start_triangles(surface: CadSurface, near_mm: float) -> np.ndarray:
    """Triangles whose centroid lies within ``near_mm`` of a CAD weld seam.

    Returns
    -------
    ndarray of shape (j,), int64
        Triangle indices of ``surface``; start pool of :func:`sample_scratch`.
    """
    centroids = surface.triangles.mean(axis=1)
    dist, _ = cKDTree(_seam_points(surface)).query(centroids, distance_upper_bound=near_mm)
    return np.flatnonzero(np.isfinite(dist))


def window_start_triangles(
    surface: CadSurface,
    hits: Sequence[WindowHits],
    *,
    min_cos_incidence: float = 0.25,
    step_px: int = 2,
) -> np.ndarray:
    """Triangles of the CAD that some weld window sees: the start pool of scratches away
    from the seams.

    Parameters
    ----------
    surface : CadSurface
    hits : sequence of WindowHits
        CAD hits of the windows (any processing scale).
    min_cos_incidence : float
        Only hits seen within ``arccos`` of this of the normal (default 75.5 deg, as
        :attr:`SyntheticSettings.window_min_cos_incidence`): a scratch on a surface seen
        edge-on has no pixels to learn from.
    step_px : int
        Every ``step_px``-th window row and column is used (the pool is a set of
        triangles; neighbouring pixels hit the same ones).

    Returns
    -------
    ndarray of shape (j,), int64
        Sorted unique triangle indices of ``surface``; empty when no window sees the CAD.
    """
    if step_px < 1:
        raise ValueError(f"step_px must be >= 1, got {step_px}")
    pts = []
    for h in hits:
        p = h.points_mm[::step_px, ::step_px].reshape(-1, 3)
        c = h.cos_incidence[::step_px, ::step_px].reshape(-1)
        ok = np.isfinite(p).all(axis=1) & np.isfinite(c) & (c >= min_cos_incidence)
        pts.append(p[ok])
    pts = np.vstack(pts) if pts else np.zeros((0, 3))
    if len(pts) == 0:
        return np.zeros(0, dtype=np.int64)
    _, _, tri = surface.closest_index.closest(pts)
    return np.unique(np.asarray(tri, dtype=np.int64))


def _seam_tangent(surface: CadSurface, point: np.ndarray) -> np.ndarray:
    best, tangent = np.inf, np.array([1.0, 0.0, 0.0])
    for seam in surface.seams:
        p = seam.polyline_mm
        if len(p) < 2:
            continue
        d = np.linalg.norm(p - point, axis=1)
        i = int(np.argmin(d))
        if d[i] < best:
            j0, j1 = max(0, i - 1), min(len(p) - 1, i + 1)
            t = p[j1] - p[j0]
            if np.linalg.norm(t) > 0:
                best, tangent = float(d[i]), t / np.linalg.norm(t)
    return tangent


def sample_scratch(
    surface: CadSurface,
    rng: np.random.Generator,
    settings: SyntheticSettings,
    triangles: np.ndarray,
    *,
    mesh: MeshSurface | None = None,
    tries: int = 20,
) -> SyntheticDefect:
    """A random scratch: a cubic B-spline on the CAD surface near a seam.

    Parameters
    ----------
    surface : CadSurface
        Nominal CAD (its seams give the start region and the along-seam heading).
    rng : numpy.random.Generator
    settings : SyntheticSettings
    triangles : ndarray of shape (j,), int
        Start pool (:func:`seam_start_triangles`).
    mesh : MeshSurface, optional
        Closest-point index of the same mesh (default ``surface.closest_index``).
    tries : int
        Starts to draw before giving up (a start can land under a busbar).

    Returns
    -------
    SyntheticDefect
        ``class_name="scratch"``, samples at most 0.05 mm apart on the mesh.

    Raises
    ------
    ValueError
        ``triangles`` is empty, or no start in ``tries`` could be walked from.
    """
    triangles = np.asarray(triangles, dtype=np.int64)
    if len(triangles) == 0:
        raise ValueError("sample_scratch: the start pool 'triangles' is empty")
    surf = surface.closest_index if mesh is None else mesh
    area = np.asarray(surf.mesh.area_faces)[triangles]
    p = area / area.sum()
    last: Exception | None = None
    for _ in range(tries):
        tri = int(rng.choice(triangles, p=p))
        a, b = rng.random(2)
        if a + b > 1:
            a, b = 1 - a, 1 - b
        v = surf.triangles[tri]
        start = v[0] + a * (v[1] - v[0]) + b * (v[2] - v[0])
        direction = None
        if rng.random() < settings.along_seam_share:
            tangent = _seam_tangent(surface, start)
            angle = rng.normal(0.0, np.deg2rad(10.0))
            side = np.cross(surf.normals_at(start[None], [tri])[0], tangent)
            direction = (np.cos(angle) * tangent + np.sin(angle) * side) * rng.choice([-1.0, 1.0])
        length = float(rng.uniform(*settings.scratch_length_mm))
        curvature = float(rng.normal(0.0, settings.curvature_sigma_per_mm))
        width = float(rng.uniform(*settings.scratch_width_mm))
        try:
            curve = sample_surface_curve(
                surf, rng, length_mm=length, curvature=curvature, start=start, direction=direction
            )
        except ValueError as exc:  # covered start, or a walk that cannot leave the start
            last = exc
            continue
        if len(curve.points_mm) >= 2:
            return SyntheticDefect("scratch", curve.points_mm, width)
    raise ValueError(f"sample_scratch: no usable start in {tries} tries ({last})")


def sample_missing_weld(
    surface: CadSurface, rng: np.random.Generator, settings: SyntheticSettings
) -> SyntheticDefect:
    """A random missing stretch of one CAD weld seam (centre line, bead width).

    Returns
    -------
    SyntheticDefect
        ``class_name="missing_weld"``, ``seam_id`` set, samples 0.05 mm apart.
    """
    if not surface.seams:
        raise ValueError(f"CAD {surface.cad_id!r} has no weld_seams to leave a gap in")
    seam = surface.seams[int(rng.integers(len(surface.seams)))]
    pts = resample_polyline(seam.polyline_mm, 0.05)
    arc = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))]
    total = float(arc[-1])
    length = min(
        float(rng.uniform(*settings.missing_length_mm)), settings.max_missing_fraction * total
    )
    s0 = float(rng.uniform(0.0, max(total - length, 0.0)))
    keep = (arc >= s0) & (arc <= s0 + length)
    stretch = pts[keep]
    if len(stretch) < 2:
        stretch = pts[: max(2, int(np.count_nonzero(keep)))]
    return SyntheticDefect("missing_weld", stretch, float(seam.width_mm), seam.seam_id)


def sample_synthetic_defects(
    surface: CadSurface,
    rng: np.random.Generator,
    settings: SyntheticSettings,
    triangles: np.ndarray,
    window_triangles: np.ndarray | None = None,
) -> list[SyntheticDefect]:
    """The defects of one synthetic capture: ``defects_per_capture`` draws of a scratch
    (probability ``scratch_share``) or a missing weld.

    A scratch starts in ``triangles`` (near a seam, :func:`seam_start_triangles`) or, with
    probability ``settings.window_start_share`` when ``window_triangles`` is given and not
    empty, anywhere in ``window_triangles`` (:func:`window_start_triangles`)."""
    lo, hi = settings.defects_per_capture
    far = window_triangles is not None and len(window_triangles) > 0
    out = []
    for _ in range(int(rng.integers(lo, hi + 1))):
        if rng.random() < settings.scratch_share:
            pool = triangles
            if far and rng.random() < settings.window_start_share:
                pool = window_triangles
            out.append(sample_scratch(surface, rng, settings, pool))
        else:
            out.append(sample_missing_weld(surface, rng, settings))
    return out


def defect_footprint(hits: WindowHits, defect: SyntheticDefect) -> np.ndarray:
    """The pixels of a window that show the defect: the view's rasterised mask.

    A pixel is labelled when its CAD hit lies within ``max(width / 2, footprint / 2)`` of
    the defect's centre line (``footprint`` the pixel's length on the surface), or when a
    centre-line sample projects into the pixel and the pixel's hit is that sample's
    surface (within one footprint of it): so a scratch narrower than a pixel stays one
    connected line, and hidden samples (the hit is another surface) label nothing. This is
    the simulator's labelling rule. A missing weld ends flat at its stretch's ends (the
    bead resumes there); a scratch has round ends.

    Parameters
    ----------
    hits : WindowHits
        CAD hits of the window's pixel grid.
    defect : SyntheticDefect

    Returns
    -------
    ndarray of shape hits.shape, bool
    """
    line = resample_polyline(np.asarray(defect.polyline_mm, dtype=np.float64), 0.02)
    half = 0.5 * float(defect.width_mm)
    pts = hits.points_mm.reshape(-1, 3)
    foot = np.nan_to_num(hits.footprint_mm.reshape(-1), nan=0.0)
    reach = max(half, float(np.nanmax(foot, initial=0.0))) + 0.02
    lo, hi = line.min(axis=0) - reach, line.max(axis=0) + reach
    with np.errstate(invalid="ignore"):
        near = np.flatnonzero(np.all((pts >= lo) & (pts <= hi), axis=1))
    out = np.zeros(len(pts), dtype=bool)
    if len(near) == 0:
        return out.reshape(hits.shape)
    tree = cKDTree(line)
    dist, index = tree.query(pts[near], distance_upper_bound=reach)
    take = np.isfinite(dist) & (dist <= np.maximum(half, 0.5 * foot[near]))
    if defect.class_name == "missing_weld" and len(line) >= 2 and take.any():
        i = np.minimum(index, len(line) - 1)
        rel = pts[near] - line[i]
        before = (i == 0) & (rel @ (line[1] - line[0]) < 0)
        after = (i == len(line) - 1) & (rel @ (line[-1] - line[-2]) > 0)
        take &= ~(before | after)
    out[near[take]] = True
    # Centre-line samples label the pixel they project into, when it shows their surface.
    rows, cols = hits.shape
    g = np.rint(hits.grid_pixels(line))
    inside = np.isfinite(g).all(axis=1)
    inside &= (g[:, 0] >= 0) & (g[:, 0] < cols) & (g[:, 1] >= 0) & (g[:, 1] < rows)
    flat = (g[inside, 1] * cols + g[inside, 0]).astype(np.int64)
    gap = np.linalg.norm(pts[flat] - line[inside], axis=1)
    same_surface = np.nan_to_num(gap, nan=np.inf) <= np.maximum(foot[flat], 1e-6)
    out[flat[same_surface]] = True
    return out.reshape(hits.shape)


def defect_direction_px(hits: WindowHits, defect: SyntheticDefect) -> tuple[float, float] | None:
    """The defect's direction in a window's pixel grid: its centre line's projected ends.

    Parameters
    ----------
    hits : WindowHits
    defect : SyntheticDefect

    Returns
    -------
    (dx, dy) or None
        ``last - first`` of the centre line's finite projections (grid columns, rows; not
        normalised), None when fewer than two project or they coincide. For a missing weld
        this is its seam's direction, which :func:`inspection.weld.nn.appearance.remove_bead`
        walks across.
    """
    g = hits.grid_pixels(np.asarray(defect.polyline_mm, dtype=np.float64))
    g = g[np.isfinite(g).all(axis=1)]
    if len(g) < 2:
        return None
    d = g[-1] - g[0]
    if not np.hypot(d[0], d[1]) > 1e-9:
        return None
    return float(d[0]), float(d[1])


def paint_synthetic_defects(
    images: Mapping[str, np.ndarray],
    labels: Mapping[str, np.ndarray],
    hits: Mapping[str, WindowHits],
    defects: Sequence[SyntheticDefect],
    rng: np.random.Generator,
    settings: SyntheticSettings,
    *,
    generators: Mapping[str, PatchGenerator] | None = None,
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray], dict[str, Any]]:
    """Rasterise the defects into every view's window and paint their appearance.

    Missing welds are painted first, scratches over them (a scratch over a missing stretch
    is labelled scratch, as in the simulator's labels).

    Parameters
    ----------
    images : mapping of camera -> ndarray of shape (h, w, 3), uint8
        Rectified windows at full resolution (the grid of ``hits``).
    labels : mapping of camera -> ndarray of shape (h, w), uint8
        Their class masks (0, 1, 2; 255 = ignore).
    hits : mapping of camera -> WindowHits
        CAD hits of the same pixel grids.
    defects : sequence of SyntheticDefect
    rng : numpy.random.Generator
    settings : SyntheticSettings
    generators : mapping of class name -> PatchGenerator, optional
        Trained patch GAN generators (one per defect class, as appearance differs by
        class); classes without one use the procedural fallback.

    Returns
    -------
    images, labels : dict
        New arrays (the inputs are not modified).
    summary : dict
        ``{"painted": {camera: number of defects with >= 1 pixel}, "pixels": {camera: n}}``.
    """
    out_images = {k: np.asarray(v).copy() for k, v in images.items()}
    out_labels = {k: np.asarray(v).copy() for k, v in labels.items()}
    painted = dict.fromkeys(out_images, 0)
    pixels = dict.fromkeys(out_images, 0)
    order = sorted(range(len(defects)), key=lambda i: defects[i].class_name != "missing_weld")
    for i in order:
        d = defects[i]
        if d.class_name not in CLASS_IDS:
            raise ValueError(f"unknown defect class {d.class_name!r}; valid: {sorted(CLASS_IDS)}")
        for cam in out_images:
            if cam not in hits:
                raise KeyError(f"no WindowHits for camera {cam!r}")
            if hits[cam].shape != out_images[cam].shape[:2]:
                raise ValueError(
                    f"camera {cam!r}: hits grid {hits[cam].shape} differs from the image "
                    f"{out_images[cam].shape[:2]}"
                )
            mask = defect_footprint(hits[cam], d) & (out_labels[cam] != 255)
            if not mask.any():
                continue
            out_images[cam] = synthesize_defect(
                out_images[cam],
                mask,
                d.class_name,  # type: ignore[arg-type]
                rng,
                generator=(generators or {}).get(d.class_name),
                alpha_range=settings.alpha_range,
                softness_range=settings.softness_range,
                noise_range=settings.noise_range,
                remove_bead=settings.remove_bead,
                along=defect_direction_px(hits[cam], d) if settings.remove_bead else None,
            )
            out_labels[cam][mask] = CLASS_IDS[d.class_name]
            painted[cam] += 1
            pixels[cam] += int(mask.sum())
    return out_images, out_labels, {"painted": painted, "pixels": pixels}
