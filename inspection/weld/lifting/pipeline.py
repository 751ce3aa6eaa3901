"""The lifting stage: per-view defect masks in, one 3-D curve per physical defect out.

:func:`lift_defects` runs the method chosen in :class:`LiftingSettings`:

``"hybrid"`` (the weld paper's method, Sec. 3)
    masks -> centreline chains (:mod:`.skeleton`) -> rays onto the CAD (Eq. 2,
    :mod:`.raycast`) -> cross-view partners through the CAD (:mod:`.correspondence`) ->
    triangulation (Eq. 5, :mod:`.triangulation`) where both views see the point and the
    geometry is well conditioned, a single-view point elsewhere (ray cast onto the CAD,
    re-anchored to the defect's triangulated points, :mod:`.anchoring`; a monocular depth
    estimator can take this role, see :class:`SingleViewLifter`) -> first-order
    uncertainty (Eq. 6, :mod:`.uncertainty`) -> fusion across views and CAD faces with
    covariance weighting (:mod:`.fusion`);
``"baseline"``
    the paper's per-view baseline (:mod:`.baseline`).

When the views carry their images (``ViewInput.image``), the hybrid first registers the
CAD to each view (:func:`aligned_views`, :mod:`.alignment`: the paper's "align the camera
frames with the CAD model", per capture): single-view points are then ray cast onto the
CAD as that view sees it, and two aligned views' common points are fused from their two
ray casts rather than triangulated (``LiftingSettings.triangulate_aligned``). A view whose
image gives too little evidence keeps the nominal CAD and the rules below.

Conditioning rules for triangulating a point (all must hold):

* the angle between the two rays at the point is at least
  ``min_triangulation_angle_deg`` (COLMAP's rule; 1.5 degrees there);
* neither view sees the surface at more than ``max_incidence_deg`` from its normal
  (grazing views localise a curve poorly along the surface);
* the partner chain in the second view crosses the epipolar line at least
  ``min_epipolar_angle_deg``: a curve running along the epipolar line fixes no depth;
* the partner is the chain's crossing with the epipolar line, and the triangulated point
  lies within ``max_triangulation_offset_mm`` of the nominal CAD hit (a gross mismatch
  otherwise).

The free ends of two linked chains are also triangulated, as point features (both views
see where a defect ends, even when it runs along the epipolar lines): they fix the curve's
extent and anchor the single-view points of the defect.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, fields, replace
from typing import Any, Protocol

import numpy as np
from scipy.spatial import cKDTree

from inspection.weld.camera import Camera, undistort_pixels
from inspection.weld.lifting._arrays import arc_length, as_label_mask, unit
from inspection.weld.lifting.alignment import (
    AlignmentSettings,
    CadPose,
    ViewAlignment,
    align_views,
    aligned_ray_cast_covariance,
    posed_hits,
)
from inspection.weld.lifting.anchoring import (
    SurfaceShift,
    estimate_surface_shift,
    shift_ray_cast_points,
)
from inspection.weld.lifting.correspondence import match_through_cad
from inspection.weld.lifting.edges import cad_edges, gray_image
from inspection.weld.lifting.fusion import (
    FusedCurve,
    PointSet,
    cluster_point_sets,
    curve_bound,
    fuse_curve,
)
from inspection.weld.lifting.guided import seam_guides
from inspection.weld.lifting.hidden import hidden_end_bridges
from inspection.weld.lifting.projection import epipolar_fundamental
from inspection.weld.lifting.raycast import CadSurface, RayHits
from inspection.weld.lifting.rims import snap_to_rims
from inspection.weld.lifting.skeleton import PixelChain, SkeletonSettings, mask_chains
from inspection.weld.lifting.triangulation import triangulate_points, triangulation_angle
from inspection.weld.lifting.uncertainty import (
    CalibrationSigma,
    CameraSigma,
    ray_cast_covariance,
    ray_cast_jacobian,
    triangulated_covariance,
)

__all__ = [
    "LIFTING_METHODS",
    "LiftedDefect",
    "LiftingSettings",
    "RayCastLifter",
    "SingleViewLifter",
    "ViewChains",
    "ViewInput",
    "extract_chains",
    "foreshortening",
    "lift_defects",
]

LIFTING_METHODS = ("hybrid", "baseline")
#: Image width the pixel-valued skeleton settings refer to (the full 2592 x 1944 sensor).
REFERENCE_WIDTH_PX = 2592


# --------------------------------------------------------------------------- inputs
@dataclass(frozen=True, eq=False)
class ViewInput:
    """One view of a capture for lifting.

    Attributes
    ----------
    camera : Camera
        The calibrated camera (its ``image_size`` is the mask's size).
    mask : (H, W) uint8
        Predicted class mask in raw pixels: 0 background, 1 scratch, 2 missing weld.
    probability : (H, W) float or None
        The segmenter's probability of each pixel's class (confidence); None for oracle masks.
    image : (H, W, 3) uint8 or None
        The view's raw image (RGB, as :func:`inspection.io.images.read_png` returns; grey
        (H, W) and uint16 are accepted). When given, :func:`lift_defects` registers the CAD
        to it (:mod:`.alignment`, ``LiftingSettings.align_cad``) before ray casting.
    cad_pose : CadPose or None
        Where this view sees the module relative to the nominal CAD (:mod:`.alignment`),
        when already known; None: the nominal CAD, or the alignment's result when
        ``image`` is given.
    """

    camera: Camera
    mask: np.ndarray
    probability: np.ndarray | None = None
    cad_pose: CadPose | None = None
    image: np.ndarray | None = None

    def __post_init__(self) -> None:
        m = as_label_mask(self.mask, f"mask of view {self.camera.name!r}")
        w, h = self.camera.image_size
        if m.shape != (h, w):
            raise ValueError(
                f"mask of view {self.camera.name!r} is {m.shape[1]}x{m.shape[0]}, but the camera's "
                f"image_size is {w}x{h}; masks are in raw pixels at the calibrated size"
            )
        object.__setattr__(self, "mask", m)
        if self.image is not None:
            img = np.asarray(self.image)
            if img.shape[:2] != (h, w) or img.ndim not in (2, 3):
                raise ValueError(
                    f"image of view {self.camera.name!r} has shape {img.shape}, but the camera's "
                    f"image_size is {w}x{h}; pass the raw (H, W, 3) RGB image at the "
                    "calibrated size"
                )
            object.__setattr__(self, "image", img)


@dataclass(frozen=True)
class LiftingSettings:
    """Parameters of the lifting stage (``[weld]`` settings: ``lifting`` and ``lifting_params``).

    Attributes
    ----------
    method : {"hybrid", "baseline"}
    skeleton : SkeletonSettings
        At the full 2592-pixel width; scaled with the image width.
    search_radius_mm : float
        How far a partner chain may pass from the CAD prediction.
    visibility_tolerance_mm : float
    min_triangulation_angle_deg, max_incidence_deg, min_epipolar_angle_deg : float
        Conditioning rules (module docstring).
    max_triangulation_offset_mm : float
        Largest distance of a triangulated point from its ray's nominal CAD hit.
    max_surface_offset_mm : float
        Largest distance of a triangulated point from the nominal surface, along the
        normal (4 sigma of the as-built deviation): farther is a mismatch.
    min_link_points : int
        Cross-view partners needed to treat two chains as one defect.
    join_gap_mm : float
        Free ends of same-class curves this close are joined (cross-face continuity).
    missing_weld_join_gap_mm : float or None
        The same for missing welds (None: ``join_gap_mm``). A missing weld's mask is as
        wide as the bead and breaks where bead is left, so two of its pieces a millimetre
        apart on one seam are two gaps in the bead, not one defect broken by the mask.
    step_mm : float
        Vertex spacing of the records' polylines (metrics-v1 samples at 0.5 mm).
    smoothing_bins : float
        Light smoothing along the fused curve (Gaussian sigma in vertices).
    max_edge_mm, fill_gap_mm : float
        Largest gap bridged inside one curve (larger gaps split it).
    bridge_max_mm : float
        Largest stretch of a chain that gave no 3-D point (its pixels' rays meet the
        surface at grazing incidence or not at all: a face seen edge-on) that is bridged on
        the chord when it is longer than ``fill_gap_mm``: the chain is continuous in the
        image, so the defect is (0: split there as any other gap).
    bridge_sigma_fraction : float
        1-sigma added (isotropic) to the vertices of such a bridge, as a fraction of its
        length: how far the unseen curve may run from the chord.
    max_chain_overlap_mm : float
        Two chains of one view that run side by side along one fused curve for longer than
        this are two defects that touch (:func:`.fusion.fuse_curve`): the one farther from
        the curve becomes its own record (0: off).
    stub_max_mm : float
        A later piece of a fused cluster shorter than this, made only of points of chains
        that gave most of theirs to an earlier curve, is dropped (:func:`.fusion.fuse_curve`):
        a chain's points off its own curve are grazing rays, not a second defect (0: off).
    model_sigma_mm : float
        Isotropic 1-sigma for centreline localisation not in Eq. (6).
    anchor_residual_sigma_mm : float
        Variation of the as-built surface offset within one defect.
    capture_anchor_sigma_mm : float
        Extra 1-sigma when a defect without triangulated points borrows the shift of the
        capture's other defects.
    capture_anchor_radius_mm : float
        How close those other defects' triangulated points must be (0: never borrow).
    surface_sigma_mm : float or None
        As-built deviation from the nominal CAD; None: the documented default.
    min_length_mm : float
        Shorter curves are not reported.
    bound_level : float
        Coverage of ``bound95_mm`` (0.95).
    bound_scale : float
        Factor on the first-order sigmas in ``sigma_mm`` and ``bound95_mm``: the model's
        calibration against simulated ground truth (docs/lifting.md).
    aligned_bound_scale : float
        The same for curves lifted only from aligned views (ray casts onto the CAD as each
        view sees it, nothing triangulated): fitted on the tuning archives' re-drawn
        calibrations like ``bound_scale`` (docs/lifting.md).
    baseline_gap_mm : float
        Baseline: a gap between consecutive triangulated points longer than this splits
        the curve.
    tangent_reach_px : float
        Half-length of the chord that gives a chain's direction for the epipolar crossing
        angle (full-size pixels).
    max_ray_cast_incidence_deg : float
        Single-view rays more grazing than this give no point (:class:`RayCastLifter`).
    anchor_max_shift_mm : float
        Re-anchoring moves a ray-cast point at most this far along its ray.
    end_epipolar_px : float
        Two chains' free ends are paired for triangulation when one lies within this
        distance of the other's epipolar line (full-size pixels).
    end_sigma_px : float
        1-sigma of a chain end's position along the chain (full-size pixels).
    end_match_mm : float
        Largest distance between two paired ends' CAD hits (a grazing view's hit can be a
        few mm off along its ray).
    seam_guided : tuple of str
        Classes whose centrelines are sought along the CAD seams first (missing welds:
        :mod:`.guided`).
    foreshortened_caps : bool
        Place the round-capped ends of scratch chains with the image scale along and
        across the chain at the end (from the CAD), not the mask's width alone
        (:func:`foreshortening`): on an obliquely seen surface the cap's length in the
        image differs from its width.
    align_cad : bool
        Hybrid: register the CAD to each view's image (``ViewInput.image``) when the views
        carry images and a mask has defect pixels; single-view points are then ray cast
        onto the CAD as that view sees it instead of re-anchored (:mod:`.alignment`).
    triangulate_aligned : bool
        Hybrid, where both views of a pair are aligned: also triangulate their common points
        (and chain ends). Off by default: each aligned view's ray cast then carries only its
        own camera's calibration error, moved rigidly, while a triangulated point carries
        both cameras' errors amplified by the 60 degree baseline (tuning archives 303 and
        505: 0.55 and 0.27 mm mean error triangulating, 0.38 and 0.22 mm fusing the two
        aligned ray casts; docs/lifting.md). The two views' points are still linked
        through the CAD (clustering) and fused by their covariances.
    alignment : AlignmentSettings
        At the full 2592-pixel width; scaled with the image width.
    aligned_residual_sigma_mm : float
        Deviation of the real surface from the aligned CAD that the pose model leaves out
        (part shape, edge localisation bias), 1-sigma along the normal.
    station_check_captures : int
        Hybrid with ``align_cad``: the station-level extrinsics check
        (:mod:`.station`) takes each camera's mean aligned pose over the first this many
        complete captures of the same station, calibration and CAD (by capture time) and
        corrects the calibration with it; with fewer such captures in the archive, or 0,
        the file's calibration is used as it is. Done by the caller that reads the
        archive (``linesight.weld_inspector.station_offsets``).
    hidden_bridge_max_mm : float
        Hybrid: two pieces of one defect whose free ends face each other at most this far
        apart across a stretch of the CAD that no camera sees (a busbar side turned away
        from both) are joined, as a bridge (:mod:`.hidden`; 0: off).
    hidden_max_seen_share : float
        The most of such a stretch (sampled on the CAD) that a camera may see: a gap the
        cameras see and show no defect in separates two defects.
    bridge_on_surface : bool
        Hybrid: a bridge (an unseen stretch of a chain, a hidden gap) runs over the
        nominal CAD's surface (each vertex at its closest CAD point), not on the chord
        through the part where the defect turns over an edge.
    spur_max_mm : float
        Hybrid: a piece of a fused cluster shorter than this, made of chains that start
        at a skeleton junction on a longer curve, is a branch of the skeleton, not a
        second defect (:func:`.fusion.fuse_curve`; 0: off).
    rim_reach_mm, rim_jump_mm : float
        Chain pixels whose rays pass within ``rim_reach_mm`` (at the hit's distance) of
        the rim of another part that lies ``rim_jump_mm`` or more nearer to the camera
        (a step along the ray between neighbouring rays) are seen on that rim, where the
        chain goes on on that part (:mod:`.rims`); ``rim_reach_mm = 0`` casts each ray
        alone.
    """

    method: str = "hybrid"
    skeleton: SkeletonSettings = field(default_factory=SkeletonSettings)
    search_radius_mm: float = 2.0
    visibility_tolerance_mm: float = 0.1
    min_triangulation_angle_deg: float = 3.0
    max_incidence_deg: float = 80.0
    min_epipolar_angle_deg: float = 20.0
    max_triangulation_offset_mm: float = 2.5
    max_surface_offset_mm: float = 2.0
    min_link_points: int = 3
    join_gap_mm: float = 1.5
    missing_weld_join_gap_mm: float | None = 0.5
    step_mm: float = 0.5
    smoothing_bins: float = 1.0
    max_edge_mm: float = 3.0
    fill_gap_mm: float = 3.0
    bridge_max_mm: float = 8.0
    bridge_sigma_fraction: float = 0.1
    max_chain_overlap_mm: float = 1.5
    stub_max_mm: float = 4.0
    spur_max_mm: float = 3.0
    hidden_bridge_max_mm: float = 6.0
    bridge_on_surface: bool = True
    hidden_max_seen_share: float = 0.25
    model_sigma_mm: float = 0.03
    anchor_residual_sigma_mm: float = 0.08
    capture_anchor_sigma_mm: float = 0.2
    capture_anchor_radius_mm: float = 20.0
    surface_sigma_mm: float | None = None
    min_length_mm: float = 0.3
    bound_level: float = 0.95
    bound_scale: float = 1.25
    aligned_bound_scale: float = 0.9
    baseline_gap_mm: float = 1.0
    seam_guided: tuple[str, ...] = ("missing_weld",)
    max_ray_cast_incidence_deg: float = 85.0
    anchor_max_shift_mm: float = 6.0
    end_epipolar_px: float = 8.0
    end_sigma_px: float = 1.5
    end_match_mm: float = 6.0
    tangent_reach_px: float = 8.0
    foreshortened_caps: bool = True
    align_cad: bool = True
    triangulate_aligned: bool = False
    alignment: AlignmentSettings = field(default_factory=AlignmentSettings)
    station_check_captures: int = 30
    aligned_residual_sigma_mm: float = 0.1
    rim_reach_mm: float = 0.3
    rim_jump_mm: float = 0.5

    def __post_init__(self) -> None:
        if self.method not in LIFTING_METHODS:
            raise ValueError(
                f"unknown lifting method {self.method!r}; valid: {list(LIFTING_METHODS)}"
            )
        if not self.rim_reach_mm >= 0:
            raise ValueError(f"rim_reach_mm must be >= 0 (0 = off), got {self.rim_reach_mm!r}")
        if not self.rim_jump_mm > 0:
            raise ValueError(f"rim_jump_mm must be > 0, got {self.rim_jump_mm!r}")
        for name in ("hidden_bridge_max_mm", "spur_max_mm"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name} must be >= 0 (0 = off), got {getattr(self, name)!r}")
        if not 0 <= self.hidden_max_seen_share <= 1:
            raise ValueError(
                f"hidden_max_seen_share must lie in [0, 1], got {self.hidden_max_seen_share!r}"
            )

    @classmethod
    def from_weld_settings(cls, weld: Mapping[str, Any]) -> LiftingSettings:
        """From the ``[weld]`` settings table: ``lifting = "hybrid" | "baseline"`` and an
        optional ``[weld.lifting_params]`` table of the fields above (``skeleton`` a table
        of :class:`SkeletonSettings` fields). Other ``[weld]`` keys belong to other stages.

        Raises
        ------
        ValueError
            An unknown method or parameter, listing the valid ones.
        """
        method = str(weld.get("lifting", "hybrid"))
        params = dict(weld.get("lifting_params", {}) or {})
        valid = {f.name for f in fields(cls)} - {"method", "skeleton", "alignment"}
        sk = params.pop("skeleton", {}) or {}
        al = params.pop("alignment", {}) or {}
        unknown = sorted(set(params) - valid)
        if unknown:
            raise ValueError(
                f"unknown weld.lifting_params {unknown}; "
                f"valid: {sorted(valid | {'skeleton', 'alignment'})}"
            )
        for name, table, kind in (
            ("skeleton", sk, SkeletonSettings),
            ("alignment", al, AlignmentSettings),
        ):
            kind_valid = {f.name for f in fields(kind)}
            bad = sorted(set(table) - kind_valid)
            if bad:
                raise ValueError(
                    f"unknown weld.lifting_params.{name} {bad}; valid: {sorted(kind_valid)}"
                )
        if "windows_px" in al:
            al["windows_px"] = tuple(float(w) for w in al["windows_px"])
        return cls(
            method=method,
            skeleton=SkeletonSettings(**sk),
            alignment=AlignmentSettings(**al),
            **params,
        )


@dataclass(frozen=True, eq=False)
class LiftedDefect:
    """One reconstructed 3-D defect curve (the geometry of a records-v1 weld record).

    Attributes
    ----------
    class_name : str
        ``scratch`` or ``missing_weld``.
    polyline_mm : (k, 3) float64, module frame, vertices ``step_mm`` apart
    length_mm : float
    cad_faces : tuple of str
        CAD faces crossed, in order along the curve.
    sigma_mm : (k,) float64
        Per vertex: 1-sigma of its distance from the true curve, per axis across the curve.
    bound95_mm : float
        Radius that holds the true curve with 95 % confidence.
    point_source : tuple of str
        Per vertex: ``triangulated``, ``ray_cast`` or ``monocular``.
    views : tuple of str
        Cameras that contributed.
    confidence : float
        Mean segmenter probability over the defect's mask pixels; 1.0 without one (oracle).
    """

    class_name: str
    polyline_mm: np.ndarray
    length_mm: float
    cad_faces: tuple[str, ...]
    sigma_mm: np.ndarray
    bound95_mm: float
    point_source: tuple[str, ...]
    views: tuple[str, ...]
    confidence: float = 1.0


# --------------------------------------------------------------------------- single view
class SingleViewLifter(Protocol):
    """Lifts chain points seen (or trusted) in one view only.

    The default is :class:`RayCastLifter`. A monocular depth estimator (weld paper, Sec. 3:
    "a single-image depth estimator ... pre-calibrated to the module geometry") implements
    the same method with ``source = "monocular"``.
    """

    source: str

    def lift(
        self, view: str, camera: Camera, pixels: np.ndarray, hits: RayHits, sigma: CalibrationSigma
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Points (n, 3), covariances (n, 3, 3) and validity (n,) bool for raw ``pixels``."""
        ...


class RayCastLifter:
    """Single-view points from the CAD hit of each pixel's ray (``point_source: ray_cast``).

    Parameters
    ----------
    max_incidence_deg : float
        Rays that meet the surface more obliquely than this give no point: near grazing
        the intersection slides along the ray by ``1 / cos(incidence)`` per mm of CAD
        error and carries no information.
    """

    source = "ray_cast"

    def __init__(self, max_incidence_deg: float = 85.0) -> None:
        self.max_incidence_deg = float(max_incidence_deg)

    def lift(
        self, view: str, camera: Camera, pixels: np.ndarray, hits: RayHits, sigma: CalibrationSigma
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        ok = hits.hit & (
            np.nan_to_num(hits.cos_incidence) >= np.cos(np.deg2rad(self.max_incidence_deg))
        )
        X = hits.points_mm.copy()
        C = np.full((len(X), 3, 3), np.nan)
        if ok.any():
            C[ok] = ray_cast_covariance(X[ok], hits.normals[ok], camera, sigma)
        return X, C, ok


# --------------------------------------------------------------------------- chains
@dataclass(frozen=True, eq=False)
class ViewChains:
    """The centreline chains of one view and their rays' CAD hits.

    Attributes
    ----------
    name : str
    camera : Camera
    chains : list of PixelChain
    hits : list of RayHits
        One per chain, one entry per chain point: on the nominal CAD (correspondence,
        visibility and the conditioning rules work in the CAD's frame).
    surface_hits : list of RayHits
        The same rays on the CAD as this view sees it (``cad_pose``); the nominal hits
        when the view is not aligned. Single-view points come from these.
    cad_pose : CadPose or None
    """

    name: str
    camera: Camera
    chains: list[PixelChain]
    hits: list[RayHits]
    surface_hits: list[RayHits]
    cad_pose: CadPose | None = None


def extract_chains(
    views: Mapping[str, ViewInput], surface: CadSurface, settings: LiftingSettings
) -> list[ViewChains]:
    """Clean-up, skeleton, chains and CAD ray hits of every view, in camera-name order."""
    out = []
    for name in sorted(views):
        v = views[name]
        scale = v.camera.image_size[0] / REFERENCE_WIDTH_PX
        guides = None
        if settings.seam_guided and surface.seams and np.any(v.mask == 2):
            guides = {name: seam_guides(v.camera, surface) for name in settings.seam_guided}
        sk = settings.skeleton.scaled(scale)
        chains = mask_chains(
            v.mask,
            settings=sk,
            probability=v.probability,
            guides=guides,
            guide_search_mm=settings.search_radius_mm,
            cap_scale=foreshortening(v.camera, surface) if settings.foreshortened_caps else None,
        )
        pose = v.cad_pose

        def nominal(px: np.ndarray, cam: Camera = v.camera) -> RayHits:
            return surface.cast_from_camera(px, cam)

        def aligned(px: np.ndarray, cam: Camera = v.camera, pose: Any = pose) -> RayHits:
            return posed_hits(surface, px, cam, pose)

        body = surface.triangle_body
        hits = [_rim_hits(nominal, c.pixels, v.camera, body, settings) for c in chains]
        posed = (
            hits
            if pose is None
            else [_rim_hits(aligned, c.pixels, v.camera, body, settings) for c in chains]
        )
        out.append(ViewChains(name, v.camera, chains, hits, posed, pose))
    return out


def _rim_hits(
    cast: Any, pixels: np.ndarray, camera: Camera, body: np.ndarray, settings: LiftingSettings
) -> RayHits:
    """``cast(pixels)``, rays just beyond an occluding edge moved onto its rim
    (:func:`~inspection.weld.lifting.rims.snap_to_rims`)."""
    hits = cast(pixels)
    if settings.rim_reach_mm <= 0:
        return hits
    return snap_to_rims(
        cast,
        pixels,
        hits,
        camera,
        body,
        reach_mm=settings.rim_reach_mm,
        jump_mm=settings.rim_jump_mm,
        ordered=True,
    )[0]


def foreshortening(
    camera: Camera, surface: CadSurface
) -> Callable[[np.ndarray, np.ndarray, float], float]:
    """The image's anisotropy at a chain end, from the CAD: for ``mask_chains(cap_scale=)``.

    A scratch's mask ends in a round cap of the scratch's half-width *on the part*; on a
    surface seen obliquely the image scale along the chain and across it differ
    (foreshortening by ``cos(incidence)`` in the direction of the tilt), so the cap is
    ``half_px * r`` pixels long along the chain, where ``half_px`` is the mask's half-width
    across it and ``r = (mm per px across) / (mm per px along)``. ``r`` comes from the CAD
    hits of pixels two half-widths (at least 2 px) along and across the chain at the end;
    it is 1 (isotropic) where they do not all hit one face (an edge, a silhouette).

    Returns
    -------
    callable ``(pixel (2,), direction (2,), half_px) -> r``
        ``pixel`` raw, ``direction`` the chain's unit direction out of the end.
    """

    def ratio(pixel: np.ndarray, direction: np.ndarray, half_px: float) -> float:
        t = np.asarray(direction, dtype=np.float64)
        t = t / max(float(np.linalg.norm(t)), 1e-12)
        n = np.array([-t[1], t[0]])
        a = max(2.0, 2.0 * float(half_px))
        probe = np.asarray(pixel, dtype=np.float64) + np.array(
            [[0.0, 0.0], [-a, 0.0], [0.0, a], [0.0, -a]]
        ) @ np.vstack([t, n])
        hits = surface.cast_from_camera(probe, camera)
        if not hits.hit.all():
            return 1.0
        faces = surface.triangle_face[hits.triangle_ids]
        if np.any(faces != faces[0]):
            return 1.0
        X = hits.points_mm
        along = float(np.linalg.norm(X[1] - X[0])) / a
        across = float(np.linalg.norm(X[2] - X[3])) / (2.0 * a)
        return across / along if along > 0 else 1.0

    return ratio


# --------------------------------------------------------------------------- hybrid
@dataclass
class _Lifted:
    """Per chain: points and what re-anchoring needs (internal)."""

    view: str
    chain: PixelChain
    camera: Camera
    X: np.ndarray
    C: np.ndarray
    source: np.ndarray  # object array of str, "" where not lifted
    nominal: np.ndarray  # (n, 3) nominal CAD hits
    normals: np.ndarray
    along_ray: np.ndarray  # dX / d delta of ray-cast points
    base_cov: np.ndarray  # ray-cast covariance without the CAD term
    offsets: np.ndarray  # delta of triangulated points (NaN elsewhere)
    offset_var: np.ndarray  # its pixel-noise variance
    cal_cov: np.ndarray  # calibration part of the triangulated covariance
    aligned: bool = False  # ray-cast on the view's aligned CAD (not re-anchored)


def _single_view_points(
    single_view: SingleViewLifter,
    view: ViewChains,
    pixels: np.ndarray,
    hits: RayHits,
    sigma: CalibrationSigma,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Single-view points (n, 3), covariances (n, 3, 3) and per-point sources (n,) object
    (``""`` where the lifter gives no point) of one chain.

    A lifter with ``lift_with_sources`` (:class:`inspection.weld.monocular.MonocularLifter`)
    names the source of each point: pixels its depth cannot serve come back as
    ``"ray_cast"`` points and are treated as such (re-anchoring, the aligned CAD's
    covariance) instead of being dropped. Otherwise every valid point has the lifter's
    ``source``.
    """
    n = len(pixels)
    with_sources = getattr(single_view, "lift_with_sources", None)
    if with_sources is not None:
        X, C, ok, sources = with_sources(view.name, view.camera, pixels, hits, sigma)
        sources = np.asarray(sources, dtype=object).reshape(-1)
        if sources.shape != (n,):
            raise ValueError(
                f"{type(single_view).__name__}.lift_with_sources returned {sources.shape[0]} "
                f"sources for {n} pixels of view {view.name!r}"
            )
    else:
        X, C, ok = single_view.lift(view.name, view.camera, pixels, hits, sigma)
        sources = np.full(n, single_view.source, dtype=object)
    X = np.array(X, dtype=np.float64).reshape(n, 3)
    C = np.array(C, dtype=np.float64).reshape(n, 3, 3)
    ok = np.asarray(ok, dtype=bool).reshape(n) & (sources != "")
    ok &= np.all(np.isfinite(X), axis=1) & np.all(np.isfinite(C), axis=(1, 2))
    src = np.where(ok, sources, "").astype(object)
    return X, C, src


def _ray_cast_terms(
    view: ViewChains,
    hits: RayHits,
    src: np.ndarray,
    C: np.ndarray,
    surface: CadSurface,
    sigma: CalibrationSigma,
    settings: LiftingSettings,
) -> tuple[np.ndarray, np.ndarray]:
    """``dX / d delta`` and the covariance without the surface term of each ray-cast point.

    On an aligned view the ray-cast points' covariances ``C`` are replaced (in place) by
    :func:`~inspection.weld.lifting.alignment.aligned_ray_cast_covariance` with the
    alignment's sigma along the normal.
    """
    n = len(hits)
    along = np.full((n, 3), np.nan)
    base = np.full((n, 3, 3), np.nan)
    hit = hits.hit
    if not hit.any():
        return along, base
    P, N = hits.points_mm[hit], hits.normals[hit]
    along[hit] = ray_cast_jacobian(P, N, view.camera)[:, :, -1]
    if view.cad_pose is None:
        base[hit] = ray_cast_covariance(P, N, view.camera, replace(sigma, surface_sigma_mm=0.0))
        return along, base
    base[hit] = aligned_ray_cast_covariance(P, N, view.camera, sigma, 0.0)
    rc = hit & (src == "ray_cast")
    if rc.any():
        body = surface.triangle_body[hits.triangle_ids[rc]]
        s_pose = np.hypot(
            view.cad_pose.normal_sigma(hits.points_mm[rc], hits.normals[rc], body),
            settings.aligned_residual_sigma_mm,
        )
        C[rc] = aligned_ray_cast_covariance(
            hits.points_mm[rc], hits.normals[rc], view.camera, sigma, s_pose
        )
    return along, base


def _both_aligned(va: ViewChains, vb: ViewChains, settings: LiftingSettings) -> bool:
    """Hybrid: both views are registered to the CAD and aligned points are not triangulated
    (``settings.triangulate_aligned`` off)."""
    return not settings.triangulate_aligned and va.cad_pose is not None and vb.cad_pose is not None


def _triangulate_pair(
    va: ViewChains,
    ci: int,
    vb: ViewChains,
    surface: CadSurface,
    sigma: CalibrationSigma,
    settings: LiftingSettings,
    *,
    weighted: bool,
) -> tuple[np.ndarray, dict[int, int], np.ndarray, np.ndarray]:
    """Triangulate the well-conditioned points of chain ``ci`` of view A with view B.

    Returns the accepted point indices, partner-chain votes (B chain index -> count),
    the points (m, 3), their covariances (m, 3, 3) and the pixel-noise part of those.
    """
    chain = va.chains[ci]
    hits = va.hits[ci]
    same = [k for k, c in enumerate(vb.chains) if c.class_name == chain.class_name]
    votes: dict[int, int] = {}
    empty = (
        np.zeros(0, dtype=np.int64),
        votes,
        np.zeros((0, 3)),
        np.zeros((0, 3, 3)),
        np.zeros((0, 3, 3)),
    )
    if not same:
        return empty
    m = match_through_cad(
        chain.pixels,
        hits,
        va.camera,
        vb.camera,
        [vb.chains[k] for k in same],
        surface,
        search_radius_mm=settings.search_radius_mm,
        visibility_tolerance_mm=settings.visibility_tolerance_mm,
        tangent_reach_px=settings.tangent_reach_px * va.camera.image_size[0] / REFERENCE_WIDTH_PX,
    )
    for k in m.target_chain[m.matched]:
        votes[same[int(k)]] = votes.get(same[int(k)], 0) + 1
    if weighted and _both_aligned(va, vb, settings):
        return empty  # the partners still link the chains (votes); nothing triangulated
    cand = (
        m.on_epipolar
        & m.visible
        & (m.epipolar_sin >= np.sin(np.deg2rad(settings.min_epipolar_angle_deg)))
    )
    cos_max = np.cos(np.deg2rad(settings.max_incidence_deg))
    cand &= hits.hit & (np.nan_to_num(hits.cos_incidence) >= cos_max)
    if cand.any():
        idx = np.flatnonzero(cand)
        d_b = unit(hits.points_mm[idx] - vb.camera.center)
        cos_b = np.abs(np.einsum("ij,ij->i", d_b, hits.normals[idx]))
        cand[idx[cos_b < cos_max]] = False
    idx = np.flatnonzero(cand)
    if len(idx) == 0:
        return empty
    a_px = chain.pixels[idx]
    b_px = m.target_pixels[idx]
    if weighted:
        s2 = max(sigma.pixel_sigma, 1e-6) ** 2
        n_b = m.target_normals[idx]
        W = [
            np.broadcast_to(np.eye(2) / s2, (len(idx), 2, 2)),
            n_b[:, :, None] * n_b[:, None, :] / s2,
        ]
    else:
        W = [np.broadcast_to(np.eye(2), (len(idx), 2, 2))] * 2
    tri = triangulate_points([a_px, b_px], [va.camera, vb.camera], W)
    X = tri.points_mm
    ok = np.all(np.isfinite(X), axis=1)
    ok &= np.linalg.norm(X - hits.points_mm[idx], axis=1) <= settings.max_triangulation_offset_mm
    off_n = np.abs(np.einsum("ij,ij->i", X - hits.points_mm[idx], hits.normals[idx]))
    ok &= off_n <= settings.max_surface_offset_mm
    ang = triangulation_angle(X, [va.camera.center, vb.camera.center])
    ok &= ang >= np.deg2rad(settings.min_triangulation_angle_deg)
    ok &= (X - va.camera.center) @ va.camera.optical_axis > 0
    ok &= (X - vb.camera.center) @ vb.camera.optical_axis > 0
    if not ok.any():
        return empty
    idx, X = idx[ok], X[ok]
    Wk = [w[ok] for w in W]
    if not weighted:
        # The baseline weights nothing, but its points still get Eq. (6) covariances with
        # the pixel noise of both (point) observations.
        s2 = max(sigma.pixel_sigma, 1e-6) ** 2
        Wk = [np.broadcast_to(np.eye(2) / s2, (len(idx), 2, 2))] * 2
    C = triangulated_covariance(X, [va.camera, vb.camera], Wk, sigma)
    pixel_only = replace(
        sigma, cameras={c.name: CameraSigma(0.0, 0.0, 0.0, 0.0) for c in (va.camera, vb.camera)}
    )
    C_pix = triangulated_covariance(X, [va.camera, vb.camera], Wk, pixel_only)
    return idx, votes, X, C, C_pix


def _lift_view_chains(
    views: list[ViewChains],
    surface: CadSurface,
    sigma: CalibrationSigma,
    settings: LiftingSettings,
    single_view: SingleViewLifter,
) -> tuple[list[_Lifted], list[tuple[tuple[int, int], tuple[int, int], int]]]:
    """Hybrid lifting of every chain: triangulated where conditioned, single-view elsewhere."""
    lifted: list[_Lifted] = []
    votes_all: list[tuple[tuple[int, int], tuple[int, int], int]] = []
    for a, va in enumerate(views):
        for ci, chain in enumerate(va.chains):
            hits = va.surface_hits[ci]  # where this view sees the surface
            cad = va.hits[ci]  # the nominal CAD (re-anchoring offsets, visibility)
            n = len(chain)
            X, C, src = _single_view_points(single_view, va, chain.pixels, hits, sigma)
            along, base = _ray_cast_terms(va, hits, src, C, surface, sigma, settings)
            offsets = np.full(n, np.nan)
            offset_var = np.full(n, np.nan)
            cal_cov = np.full((n, 3, 3), np.nan)
            for b, vb in enumerate(views):
                if b == a:
                    continue
                idx, votes, Xt, Ct, Cp = _triangulate_pair(
                    va, ci, vb, surface, sigma, settings, weighted=True
                )
                for bj, count in votes.items():
                    votes_all.append(((a, ci), (b, bj), count))
                if len(idx) == 0:
                    continue
                X[idx] = Xt
                C[idx] = Ct
                src[idx] = "triangulated"
                nn = cad.normals[idx]
                offsets[idx] = np.einsum("ij,ij->i", nn, Xt - cad.points_mm[idx])
                offset_var[idx] = np.einsum("ni,nij,nj->n", nn, Cp, nn)
                cal_cov[idx] = Ct - Cp
            lifted.append(
                _Lifted(
                    va.name,
                    chain,
                    va.camera,
                    X,
                    C,
                    src,
                    cad.points_mm,
                    cad.normals,
                    along,
                    base,
                    offsets,
                    offset_var,
                    cal_cov,
                    va.cad_pose is not None,
                )
            )
    _triangulate_ends(views, lifted, votes_all, surface, sigma, settings)
    return lifted, votes_all


def _triangulate_ends(
    views: list[ViewChains],
    lifted: list[_Lifted],
    votes: list[tuple[tuple[int, int], tuple[int, int], int]],
    surface: CadSurface,
    sigma: CalibrationSigma,
    settings: LiftingSettings,
) -> None:
    """Triangulate the free ends of linked chains as point features (in place).

    A defect's end is a point both views see: the two chains' free ends correspond even
    where the chains run along the epipolar lines and no other point can be triangulated.
    Two ends are paired when each view sees the other's CAD hit, the second end lies within
    ``end_epipolar_px`` of the first's epipolar line and their CAD hits within
    ``end_match_mm`` (nearest first); they are triangulated as points (sigma along the chain
    ``end_sigma_px``, across it the pixel sigma) and then replace both chains' end points.
    """
    offset = {}
    k = 0
    for a, v in enumerate(views):
        for ci in range(len(v.chains)):
            offset[(a, ci)] = k
            k += 1
    done: set[tuple[int, int, int, int]] = set()
    for (a, ci), (b, cj), count in votes:
        if count < settings.min_link_points or a == b:
            continue
        key = (a, ci, b, cj) if a < b else (b, cj, a, ci)
        if key in done:
            continue
        done.add(key)
        a, ci, b, cj = key
        va, vb = views[a], views[b]
        A, B = lifted[offset[(a, ci)]], lifted[offset[(b, cj)]]
        if A.chain.class_name != B.chain.class_name:
            continue
        pairs = _end_pairs(va, A, vb, B, surface, settings)
        for ea, eb in pairs:
            _set_triangulated_end(va, A, ea, vb, B, eb, sigma, settings)


def _free_end_indices(L: _Lifted) -> list[int]:
    n = len(L.chain)
    return [e for e, free in zip((0, n - 1), L.chain.free_ends, strict=True) if free and n >= 2]


def _end_pairs(
    va: ViewChains,
    A: _Lifted,
    vb: ViewChains,
    B: _Lifted,
    surface: CadSurface,
    settings: LiftingSettings,
) -> list[tuple[int, int]]:
    scale = va.camera.image_size[0] / REFERENCE_WIDTH_PX
    F = epipolar_fundamental(va.camera, vb.camera)
    cand = []
    for ea in _free_end_indices(A):
        if not np.all(np.isfinite(A.nominal[ea])) or not _inside(
            A.chain.pixels[ea], va.camera, 3.0 * scale + 1
        ):
            continue
        ia = undistort_pixels(A.chain.pixels[ea : ea + 1], va.camera)[0]
        line = F @ np.r_[ia, 1.0]
        line /= max(np.hypot(line[0], line[1]), 1e-300)
        for eb in _free_end_indices(B):
            if not np.all(np.isfinite(B.nominal[eb])) or not _inside(
                B.chain.pixels[eb], vb.camera, 3.0 * scale + 1
            ):
                continue
            d_cad = float(np.linalg.norm(A.nominal[ea] - B.nominal[eb]))
            if d_cad > settings.end_match_mm:
                continue
            ib = undistort_pixels(B.chain.pixels[eb : eb + 1], vb.camera)[0]
            d_epi = abs(line @ np.r_[ib, 1.0])
            if d_epi > settings.end_epipolar_px * scale:
                continue
            # The ends of a chain along the epipolar lines are both near one epipolar line:
            # their CAD hits tell them apart.
            cand.append((d_cad, ea, eb))
    out, used_a, used_b = [], set(), set()
    for _, ea, eb in sorted(cand):
        if ea in used_a or eb in used_b:
            continue
        vis = surface.visible_from(
            np.vstack([A.nominal[ea], B.nominal[eb]]),
            vb.camera.center,
            tolerance_mm=settings.visibility_tolerance_mm,
        )[0]
        vis &= surface.visible_from(
            B.nominal[eb : eb + 1], va.camera.center, tolerance_mm=settings.visibility_tolerance_mm
        )[0]
        if not vis:
            continue
        used_a.add(ea)
        used_b.add(eb)
        out.append((ea, eb))
    return out


def _inside(px: np.ndarray, camera: Camera, margin: float) -> bool:
    w, h = camera.image_size
    return bool(margin <= px[0] <= w - 1 - margin and margin <= px[1] <= h - 1 - margin)


def _end_information(L: _Lifted, e: int, sigma_px: float, along_px: float) -> np.ndarray:
    p = L.chain.pixels
    inner = min(len(p) - 1, 3)
    t = p[e] - (p[inner] if e == 0 else p[-1 - inner])
    t = t / max(np.linalg.norm(t), 1e-12)
    n = np.array([-t[1], t[0]])
    return np.outer(n, n) / sigma_px**2 + np.outer(t, t) / along_px**2


def _set_triangulated_end(
    va: ViewChains,
    A: _Lifted,
    ea: int,
    vb: ViewChains,
    B: _Lifted,
    eb: int,
    sigma: CalibrationSigma,
    settings: LiftingSettings,
) -> None:
    if _both_aligned(va, vb, settings):
        return
    scale = va.camera.image_size[0] / REFERENCE_WIDTH_PX
    s_px = max(sigma.pixel_sigma, 1e-6)
    along = max(settings.end_sigma_px * scale, s_px)
    W = [_end_information(A, ea, s_px, along)[None], _end_information(B, eb, s_px, along)[None]]
    cams = [va.camera, vb.camera]
    tri = triangulate_points([A.chain.pixels[ea : ea + 1], B.chain.pixels[eb : eb + 1]], cams, W)
    X = tri.points_mm
    if not np.all(np.isfinite(X)):
        return
    if triangulation_angle(X, [c.center for c in cams])[0] < np.deg2rad(
        settings.min_triangulation_angle_deg
    ):
        return
    for L, e in ((A, ea), (B, eb)):
        if np.linalg.norm(X[0] - L.nominal[e]) > settings.max_triangulation_offset_mm:
            return
        if abs(float(L.normals[e] @ (X[0] - L.nominal[e]))) > settings.max_surface_offset_mm:
            return
    C = triangulated_covariance(X, cams, W, sigma)
    pixel_only = replace(sigma, cameras={c.name: CameraSigma(0.0, 0.0, 0.0, 0.0) for c in cams})
    Cp = triangulated_covariance(X, cams, W, pixel_only)
    for L, e in ((A, ea), (B, eb)):
        L.X[e] = X[0]
        L.C[e] = C[0]
        L.source[e] = "triangulated"
        nn = L.normals[e]
        L.offsets[e] = float(nn @ (X[0] - L.nominal[e]))
        L.offset_var[e] = float(nn @ Cp[0] @ nn)
        L.cal_cov[e] = C[0] - Cp[0]


def _reanchor(
    lifted: list[_Lifted],
    groups: list[list[int]],
    sigma: CalibrationSigma,
    settings: LiftingSettings,
) -> None:
    """Move each group's ray-cast points onto the surface its triangulated points measure."""
    prior = sigma.surface_sigma_mm

    def shift_of(members: list[int], near: Any | None = None) -> SurfaceShift:
        nn, dd, vv, cc = [], [], [], []
        for i in members:
            L = lifted[i]
            t = np.isfinite(L.offsets)
            if near is not None:
                t &= near(L.nominal)
            nn.append(L.normals[t])
            dd.append(L.offsets[t])
            vv.append(L.offset_var[t])
            cc.append(L.cal_cov[t])
        n = np.vstack(nn) if nn else np.zeros((0, 3))
        cal = np.concatenate(cc) if cc else np.zeros((0, 3, 3))
        if len(cal) == 0:
            return estimate_surface_shift(n, np.zeros(0), np.zeros(0), prior_sigma_mm=prior)
        # The calibration error common to all anchors is at most that of the best
        # conditioned one; what the others have beyond it is treated as their own.
        best = int(np.argmin(np.trace(cal, axis1=1, axis2=2)))
        common = cal[best]
        own = np.concatenate(vv) + np.maximum(
            np.einsum("ni,nij,nj->n", n, cal, n) - np.einsum("ni,ij,nj->n", n, common, n), 0.0
        )
        return estimate_surface_shift(
            n, np.concatenate(dd), own, prior_sigma_mm=prior, common_covariance=common
        )

    for g in groups:
        sh = shift_of(g)
        residual = settings.anchor_residual_sigma_mm
        if sh.n_points == 0 and settings.capture_anchor_radius_mm > 0:
            # No anchor of its own: borrow those of other defects close by (the rigid pose
            # error changes little over a few centimetres; farther it does, and grazing
            # views amplify it).
            pts = np.vstack(
                [lifted[i].nominal[np.all(np.isfinite(lifted[i].nominal), axis=1)] for i in g]
            )
            if len(pts):
                tree = cKDTree(pts)
                radius = settings.capture_anchor_radius_mm

                def near(P: np.ndarray, tree=tree, radius=radius) -> np.ndarray:
                    ok = np.all(np.isfinite(P), axis=1)
                    out = np.zeros(len(P), dtype=bool)
                    if ok.any():
                        out[ok] = tree.query(P[ok], k=1)[0] <= radius
                    return out

                others = [i for i in range(len(lifted)) if i not in set(g)]
                sh = shift_of(others, near)
                residual = float(np.hypot(residual, settings.capture_anchor_sigma_mm))
        for i in g:
            L = lifted[i]
            rc = L.source == "ray_cast"
            if not rc.any() or L.aligned:
                continue  # an aligned view's points are where its own image puts them
            if sh.n_points == 0:
                continue  # nominal CAD with its own sigma: already in the covariance
            X, s_surf = shift_ray_cast_points(
                L.nominal[rc],
                L.normals[rc],
                L.along_ray[rc],
                sh,
                residual_sigma_mm=residual,
                max_shift_mm=settings.anchor_max_shift_mm,
            )
            L.X[rc] = X
            g_vec = L.along_ray[rc]
            L.C[rc] = (
                L.base_cov[rc] + (s_surf**2)[:, None, None] * g_vec[:, :, None] * g_vec[:, None, :]
            )


def _point_sets(lifted: list[_Lifted]) -> tuple[list[PointSet], list[int]]:
    """PointSets of the lifted points (chains with no lifted point are left out).

    Where a chain runs on through pixels that gave no point (grazing incidence, a face
    seen edge-on), the point before them is marked ``unseen_after``: the fusion bridges
    the stretch instead of splitting the defect there.
    """
    sets, owner = [], []
    for i, L in enumerate(lifted):
        ok = L.source != ""
        if not ok.any():
            continue
        kept = np.flatnonzero(ok)
        sets.append(
            PointSet(
                L.view,
                L.chain.class_name,
                L.X[ok],
                L.C[ok],
                tuple(str(s) for s in L.source[ok]),
                _free_ends_kept(L.chain.free_ends, ok),
                L.chain.probability,
                key=i,
                unseen_after=np.r_[np.diff(kept) > 1, False],
            )
        )
        owner.append(i)
    return sets, owner


def _free_ends_kept(free: tuple[bool, bool], ok: np.ndarray) -> tuple[bool, bool]:
    return (bool(free[0] and ok[0]), bool(free[1] and ok[-1]))


def crossing_chains(
    chains: Sequence[PixelChain], views: Sequence[str], *, end_px: float = 4.0
) -> list[tuple[int, int]]:
    """Pairs of chains of one view that cross each other: two defects.

    One defect's centreline does not cross itself, so two chains of one view, class and
    mask component that come within a pixel plus their half-widths of each other away
    from their ends (more than ``end_px`` plus the half-width of arc length from either
    end; a chain that ends on another, a T or a fan, is not a crossing) show two defects
    that cross (:func:`.skeleton.skeleton_chains` pairs a crossing's arms). The views'
    links can still join their points across the crossing, where the two defects run
    close; :func:`.fusion.cluster_point_sets` keeps such pairs apart.

    Parameters
    ----------
    chains : sequence of PixelChain
    views : sequence of str
        The view of each chain.
    end_px : float

    Returns
    -------
    list of (int, int)
        Index pairs ``i < j``.
    """
    out = []
    inner = []
    for c in chains:
        p = np.asarray(c.pixels, dtype=np.float64)
        if len(p) < 2:
            inner.append(None)
            continue
        s = arc_length(p)
        margin = end_px + float(np.median(c.half_width_px))
        keep = (s > margin) & (s < s[-1] - margin)
        inner.append((p[keep], np.asarray(c.half_width_px)[keep]) if keep.any() else None)
    for i in range(len(chains)):
        for j in range(i + 1, len(chains)):
            a, b = chains[i], chains[j]
            if views[i] != views[j] or a.class_name != b.class_name:
                continue
            if a.component != b.component or inner[i] is None or inner[j] is None:
                continue
            (pa, ha), (pb, hb) = inner[i], inner[j]
            d = np.linalg.norm(pa[:, None, :] - pb[None, :, :], axis=2)
            if np.any(d <= 1.0 + 0.5 * (ha[:, None] + hb[None, :])):
                out.append((i, j))
    return out


def separate_point_sets(
    sets: Sequence[PointSet],
    *,
    near_mm: float = 3.0,
    end_mm: float = 1.5,
    min_spread: float = 0.6,
) -> list[tuple[int, int]]:
    """Pairs of point sets of one view that show two defects, judged in 3-D.

    Two chains of one view and class that come within ``near_mm`` of each other (the
    fusion's longest spanning-tree edge, where their points would join into one curve)
    are the same defect only when they are pieces one after the other: their closest
    points are an end of each (within ``end_mm`` of arc length), and the pieces go on
    away from each other, the distance between their far ends at least ``min_spread``
    times the sum of their chords (1 for a straight continuation, about 0.7 for a defect
    folding over a right-angled CAD edge). Two chains that meet at their ends and turn
    back together (a V or a U: two defects touching at an end, 0.2-0.5) or that run
    beside or across each other away from their ends are two defects. A chain that ends
    on another's side (a T) is left to the fusion, which orders branches separately.

    Returns
    -------
    list of (int, int)
        Index pairs ``i < j`` into ``sets``.
    """
    out = []
    info = []
    for st in sets:
        p = st.points_mm
        s = arc_length(p)
        info.append((cKDTree(p) if len(p) else None, s))
    for i in range(len(sets)):
        for j in range(i + 1, len(sets)):
            a, b = sets[i], sets[j]
            if a.view != b.view or a.class_name != b.class_name:
                continue
            (ta, sa), (tb, sb) = info[i], info[j]
            if ta is None or tb is None or len(a) < 2 or len(b) < 2:
                continue
            d, jb = tb.query(a.points_mm, k=1)
            ia = int(np.argmin(d))
            if d[ia] > near_mm:
                continue
            jb = int(jb[ia])
            end_a = sa[ia] <= end_mm or sa[ia] >= sa[-1] - end_mm
            end_b = sb[jb] <= end_mm or sb[jb] >= sb[-1] - end_mm
            if end_a != end_b:
                continue  # a T: one ends on the other's side
            if not end_a:
                out.append((i, j))  # beside or across each other
                continue
            near_a, far_a = (0, -1) if sa[ia] <= sa[-1] / 2 else (-1, 0)
            near_b, far_b = (0, -1) if sb[jb] <= sb[-1] / 2 else (-1, 0)
            pa, pb = a.points_mm, b.points_mm
            chords = np.linalg.norm(pa[far_a] - pa[near_a]) + np.linalg.norm(pb[far_b] - pb[near_b])
            if np.linalg.norm(pa[far_a] - pb[far_b]) < min_spread * chords:
                out.append((i, j))
    return out


def _lift_hybrid(
    views: list[ViewChains],
    surface: CadSurface,
    sigma: CalibrationSigma,
    settings: LiftingSettings,
    single_view: SingleViewLifter,
) -> list[FusedCurve]:
    lifted, votes = _lift_view_chains(views, surface, sigma, settings, single_view)
    index = {}
    k = 0
    for a, v in enumerate(views):
        for ci in range(len(v.chains)):
            index[(a, ci)] = k
            k += 1
    sets, owner = _point_sets(lifted)
    where = {o: j for j, o in enumerate(owner)}
    links = []
    for pa, pb, count in sorted(votes, key=lambda v: -v[2]):  # strongest first
        ia, ib = index[pa], index[pb]
        if ia not in where or ib not in where:
            continue
        small = min(len(lifted[ia].chain), len(lifted[ib].chain))
        if count >= min(settings.min_link_points, max(1, small // 2)):
            links.append((where[ia], where[ib]))
    apart = {
        (where[i], where[j])
        for i, j in crossing_chains([L.chain for L in lifted], [L.view for L in lifted])
        if i in where and j in where
    }
    apart |= set(separate_point_sets(sets, near_mm=settings.max_edge_mm))
    groups = cluster_point_sets(
        sets,
        links,
        join_gap_mm=settings.join_gap_mm,
        cannot_link=sorted(apart),
        join_gap_by_class=(
            {"missing_weld": settings.missing_weld_join_gap_mm}
            if settings.missing_weld_join_gap_mm is not None
            else None
        ),
    )
    _reanchor(lifted, [[owner[j] for j in g] for g in groups], sigma, settings)
    sets, owner = _point_sets(lifted)  # re-read the moved points
    bridges: list[tuple[PointSet, int, PointSet, int]] = []
    if settings.hidden_bridge_max_mm > 0 and len(sets) > 1:
        joins = hidden_end_bridges(
            sets,
            surface,
            [v.camera for v in views],
            max_gap_mm=settings.hidden_bridge_max_mm,
            max_seen_share=settings.hidden_max_seen_share,
            cannot_link=sorted(apart),
            max_incidence_deg=settings.max_ray_cast_incidence_deg,
        )
        groups = _merge_groups(groups, [(i, j) for i, _, j, _ in joins], apart)
        bridges = [(sets[i], ei, sets[j], ej) for i, ei, j, ej in joins]
    on_surface = (lambda X: surface.nearest(X)[0]) if settings.bridge_on_surface else None
    curves = []
    for g in groups:
        curves += fuse_curve(
            [sets[j] for j in g],
            weighted=True,
            step_mm=settings.step_mm,
            max_edge_mm=settings.max_edge_mm,
            smoothing_bins=settings.smoothing_bins,
            fill_gap_mm=settings.fill_gap_mm,
            bridge_max_mm=settings.bridge_max_mm,
            bridge_sigma_fraction=settings.bridge_sigma_fraction,
            max_chain_overlap_mm=settings.max_chain_overlap_mm,
            stub_max_mm=settings.stub_max_mm,
            spur_max_mm=settings.spur_max_mm,
            end_bridges=bridges,
            bridge_path=on_surface,
        )
    return curves


def _merge_groups(
    groups: list[list[int]], pairs: Sequence[tuple[int, int]], apart: set[tuple[int, int]]
) -> list[list[int]]:
    """``groups`` with the groups of each pair merged, unless that would put two sets of
    ``apart`` into one group; sorted as :func:`.fusion.cluster_point_sets` sorts them."""
    out = [set(g) for g in groups]
    for i, j in pairs:
        gi = next(k for k, g in enumerate(out) if i in g)
        gj = next(k for k, g in enumerate(out) if j in g)
        if gi == gj:
            continue
        if any(
            (x in out[gi] and y in out[gj]) or (y in out[gi] and x in out[gj]) for x, y in apart
        ):
            continue
        out[gi] |= out[gj]
        del out[gj]
    return sorted((sorted(g) for g in out), key=lambda g: g[0])


# --------------------------------------------------------------------------- entry point
def lift_defects(
    views: Mapping[str, ViewInput],
    surface: CadSurface,
    sigma: CalibrationSigma | None = None,
    settings: LiftingSettings | None = None,
    *,
    single_view: SingleViewLifter | None = None,
) -> list[LiftedDefect]:
    """Lift the defects of one capture's views into 3-D curves on the module.

    Parameters
    ----------
    views : mapping of camera name to ViewInput
        Masks in raw pixels at each camera's calibrated size. One view is enough for the
        hybrid method (single-view points only); the baseline needs two.
    surface : CadSurface
        The nominal CAD of the capture's part.
    sigma : CalibrationSigma, optional
        Uncertainty inputs of Eq. (6); default the documented defaults.
    settings : LiftingSettings, optional
    single_view : SingleViewLifter, optional
        Lifts the points that are not triangulated (hybrid); default :class:`RayCastLifter`.

    Notes
    -----
    Views that carry their ``image`` are registered to the CAD first (hybrid,
    ``settings.align_cad``; :func:`aligned_views`); without images, or where the image
    evidence is too weak, the nominal CAD is used as before.

    Returns
    -------
    list of LiftedDefect
        Ordered by class, then by the position of the curve's first vertex (x, y, z),
        so that the same input always gives the same list.
    """
    s = LiftingSettings() if settings is None else settings
    sig = CalibrationSigma() if sigma is None else sigma
    if s.surface_sigma_mm is not None:
        sig = replace(sig, surface_sigma_mm=float(s.surface_sigma_mm))
    if s.method == "hybrid" and s.align_cad:
        views = aligned_views(views, surface, sig, s)[0]
    chains = extract_chains(views, surface, s)
    if s.method == "baseline":
        from inspection.weld.lifting.baseline import lift_baseline

        curves = lift_baseline(chains, surface, sig, s)
    else:
        lifter = single_view or RayCastLifter(s.max_ray_cast_incidence_deg)
        curves = _lift_hybrid(chains, surface, sig, s, lifter)
    aligned = {n for n, v in views.items() if v.cad_pose is not None}
    defects = [_to_defect(c, surface, s, aligned) for c in curves]
    defects = [d for d in defects if d is not None]
    defects.sort(
        key=lambda d: (
            d.class_name,
            *np.round(d.polyline_mm[0], 3),
            *np.round(d.polyline_mm[-1], 3),
        )
    )
    return defects


def aligned_views(
    views: Mapping[str, ViewInput],
    surface: CadSurface,
    sigma: CalibrationSigma,
    settings: LiftingSettings,
) -> tuple[dict[str, ViewInput], dict[str, ViewAlignment]]:
    """The views with ``cad_pose`` set from their images (:func:`.alignment.align_views`).

    Only views that carry an ``image`` and no ``cad_pose`` yet are aligned, and only when
    some view's mask has defect pixels (a clean module needs no geometry). A view whose
    alignment fails keeps the nominal CAD; the reason is in the second return value.

    Returns
    -------
    views : dict of camera name to ViewInput
    alignments : dict of camera name to ViewAlignment
        One per view that was tried.
    """
    out = dict(views)
    todo = [n for n, v in views.items() if v.image is not None and v.cad_pose is None]
    if not todo or not any(bool(v.mask.any()) for v in views.values()):
        return out, {}
    cameras = {n: v.camera for n, v in views.items()}
    result = align_images(
        {n: views[n].image for n in todo}, cameras, surface, sigma, settings.alignment
    )
    for n, r in result.items():
        if r.pose is not None:
            out[n] = replace(views[n], cad_pose=r.pose)
    return out, result


def align_images(
    images: Mapping[str, Any],
    cameras: Mapping[str, Camera],
    surface: CadSurface,
    sigma: CalibrationSigma,
    settings: AlignmentSettings | None = None,
) -> dict[str, ViewAlignment]:
    """Register the CAD to each view's raw frame (:func:`.alignment.align_views`).

    Parameters
    ----------
    images : mapping of camera name to (H, W) or (H, W, 3) array
        Raw frames of the views to align, at their cameras' calibrated size.
    cameras : mapping of camera name to Camera
        Every view of the capture (views without an image take part through the prior).
    surface : CadSurface
    sigma : CalibrationSigma
    settings : AlignmentSettings, optional
        At the full 2592-pixel width; scaled here to the images' width.

    Returns
    -------
    dict of camera name to ViewAlignment
        One per view in ``images``.
    """
    st = AlignmentSettings() if settings is None else settings
    if not images:
        return {}
    grays = {n: gray_image(im) for n, im in images.items()}
    edges = {n: cad_edges(surface, cameras[n], spacing_px=st.spacing_px) for n in images}
    scale = cameras[next(iter(images))].image_size[0] / REFERENCE_WIDTH_PX
    return align_views(grays, cameras, edges, surface, sigma, st.scaled(scale))


def _to_defect(
    curve: FusedCurve,
    surface: CadSurface,
    settings: LiftingSettings,
    aligned: set[str] | frozenset[str] = frozenset(),
) -> LiftedDefect | None:
    if curve.length_mm < settings.min_length_mm or len(curve.polyline_mm) < 2:
        return None
    on_aligned = (
        settings.method == "hybrid"
        and not settings.triangulate_aligned
        and bool(curve.views)
        and set(curve.views) <= set(aligned)
    )
    sigma_mm, bound = curve_bound(
        curve.polyline_mm,
        curve.covariances,
        level=settings.bound_level,
        model_sigma_mm=settings.model_sigma_mm,
        scale=settings.aligned_bound_scale if on_aligned else settings.bound_scale,
    )
    faces = (
        curve.cad_faces
        if curve.cad_faces is not None
        else tuple(surface.faces_along(curve.polyline_mm))
    )
    conf = 1.0 if curve.probability is None else float(curve.probability)
    return LiftedDefect(
        curve.class_name,
        curve.polyline_mm,
        curve.length_mm,
        faces,
        sigma_mm,
        bound,
        curve.sources,
        curve.views,
        conf,
    )
