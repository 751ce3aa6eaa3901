"""Simulated dual-view battery-module weld station (pure: seeded generators in, arrays out).

The station follows the weld paper's Table 3: two Basler acA2500-14gc cameras
(2592 x 1944 px of 2.2 um, 16 mm lenses), about 300 mm apart with 60 degrees between their
optical axes, looking at the module's top-front edge. Both cameras aim at one point near
the middle of that edge from about 300 mm: the ``top`` camera looks down, tilted 15 degrees
towards the front (it sees the top face almost square on and the front face at grazing
incidence); the ``edge`` camera is tilted 75 degrees (it sees the front face almost square on
and the top face at grazing incidence). At 300 mm a 16 mm lens on a 5.7 x 4.3 mm sensor
sees about 107 x 80 mm, not the paper's "~250 mm" (that would need ~700 mm, inconsistent
with a 300 mm baseline at 60 degrees); the consistent geometry is used. See
``docs/simulator-weld.md`` and ``docs/cameras.md``.

:func:`make_station` draws the true cameras (mounting and lens tolerances) and the
station's *estimated* calibration (the truth perturbed within its own uncertainty block).
:func:`simulate_capture` builds the as-built module of one capture (part tolerances and a
fixture pose error), places defects on it, and renders both views with their truth masks,
depth, face ids and hit points.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import trimesh

from inspection.simulate.weld_defects import (
    SeamTrack,
    TruthDefect,
    missing_weld,
    random_scratch,
    seam_tracks,
)
from inspection.simulate.weld_render import (
    LedPanel,
    Lighting,
    Material,
    Optics,
    Overlay,
    RenderedView,
    Scene,
    SpotLight,
    default_materials,
    render_view,
    visible_points,
)
from inspection.weld.cad import AsBuiltModule, ModuleCad, as_built, make_module_cad, random_pose
from inspection.weld.camera import (
    Camera,
    look_at,
    project_points,
    rotation_from_rvec,
    rvec_from_rotation,
)

__all__ = [
    "CAPTURE_MIX",
    "DEFAULT_SIZE",
    "FULL_SIZE",
    "FOCAL_MM",
    "PIXEL_PITCH_MM",
    "SimulatedCapture",
    "StationGeometry",
    "WeldStation",
    "make_station",
    "perturb_calibration",
    "render_capture_views",
    "simulate_capture",
    "station_from_cameras",
    "station_lighting",
]

FULL_SIZE = (2592, 1944)  # Basler acA2500-14gc
PIXEL_PITCH_MM = 0.0022
FOCAL_MM = 16.0
DEFAULT_SIZE = (1296, 972)  # 2x binned: 0.08 mm per pixel at the weld, 2 views render in seconds

# capture kind -> probability (defect-free, scratches only, missing welds only, both)
CAPTURE_MIX: dict[str, float] = {"ok": 0.45, "scratch": 0.25, "missing_weld": 0.15, "both": 0.15}


@dataclass(frozen=True)
class StationGeometry:
    """Nominal camera layout (mm, degrees).

    The cameras aim at ``aim_offset_mm`` from the middle of the module's top-front edge,
    from ``distance_mm``; their optical axes lie in the module's y-z plane, tilted
    ``tilt_deg`` from vertical towards the front (so the angle between them is
    ``tilt_deg[1] - tilt_deg[0]``). Tolerances are 1-sigma mounting errors of the true
    cameras.
    """

    distance_mm: float = 300.0
    tilt_deg: tuple[float, float] = (15.0, 75.0)
    names: tuple[str, str] = ("top", "edge")
    aim_offset_mm: tuple[float, float, float] = (0.0, 10.0, 0.0)
    position_sigma_mm: float = 1.5
    aim_sigma_mm: float = 1.5
    roll_sigma_deg: float = 0.3
    focal_sigma: float = 0.003  # relative
    principal_sigma_px: float = 6.0  # full size
    k1: tuple[float, float] = (-0.09, 0.015)  # mean, sigma
    k2: tuple[float, float] = (0.12, 0.04)
    tangential_sigma: float = 1.5e-4

    @property
    def baseline_mm(self) -> float:
        """Distance between the nominal camera centres."""
        half = np.deg2rad(self.tilt_deg[1] - self.tilt_deg[0]) / 2
        return float(2 * self.distance_mm * np.sin(half))

    @property
    def axes_angle_deg(self) -> float:
        return float(self.tilt_deg[1] - self.tilt_deg[0])


@dataclass(frozen=True, eq=False)
class WeldStation:
    """A simulated dual-view weld station.

    Attributes
    ----------
    station_id, calibration_id : str
    cameras : dict of str to Camera
        The true cameras (they render the images). Kept for evaluation only.
    calibration : dict of str to Camera
        The estimated calibration the station writes (what inspection uses).
    uncertainty : dict
        archive-v1 ``uncertainty`` block of the calibration file.
    cad : ModuleCad
        Nominal CAD.
    lighting : Lighting
    aim_mm : (3,) float64
        The point both cameras aim at (module frame); the dot fixture holds the target there.
    """

    station_id: str
    calibration_id: str
    cameras: dict[str, Camera]
    calibration: dict[str, Camera]
    uncertainty: dict[str, Any]
    cad: ModuleCad
    lighting: Lighting
    aim_mm: np.ndarray = field(default_factory=lambda: np.array([100.0, 10.0, 108.0]))

    @property
    def camera_names(self) -> list[str]:
        return list(self.cameras)

    @property
    def image_size(self) -> tuple[int, int]:
        return next(iter(self.cameras.values())).image_size

    def station_dict(self, line: str = "L2") -> dict[str, Any]:
        """archive-v1 ``station.json``."""
        return {
            "station_id": self.station_id,
            "kind": "dual_view_weld",
            "line": line,
            "cameras": self.camera_names,
        }

    def calibration_dict(
        self, valid_from: str | None = None, *, truth: bool = False
    ) -> dict[str, Any]:
        """archive-v1 calibration file: the estimate (default) or the truth (``truth=True``)."""
        cams = self.cameras if truth else self.calibration
        out: dict[str, Any] = {
            "schema": "linesight.calibration/1",
            "calibration_id": self.calibration_id,
            "station_id": self.station_id,
        }
        if valid_from is not None:
            out["valid_from"] = valid_from
        out["cameras"] = {name: cam.to_calibration_dict() for name, cam in cams.items()}
        out["uncertainty"] = self.uncertainty
        if truth:
            out["truth"] = True
        return out


def _true_camera(
    rng: np.random.Generator, name: str, tilt_deg: float, aim: np.ndarray, g: StationGeometry
) -> Camera:
    tilt = np.deg2rad(tilt_deg)
    direction = np.array([0.0, -np.sin(tilt), np.cos(tilt)])
    center = aim + g.distance_mm * direction + rng.normal(0.0, g.position_sigma_mm, 3)
    target = aim + rng.normal(0.0, g.aim_sigma_mm, 3)
    R, _ = look_at(center, target, right_hint=(1.0, 0.0, 0.0))
    roll = rotation_from_rvec([0.0, 0.0, np.deg2rad(rng.normal(0.0, g.roll_sigma_deg))])
    R = roll @ R
    f = FOCAL_MM / PIXEL_PITCH_MM * (1.0 + rng.normal(0.0, g.focal_sigma))
    w, h = FULL_SIZE
    cx = (w - 1) / 2 + rng.normal(0.0, g.principal_sigma_px)
    cy = (h - 1) / 2 + rng.normal(0.0, g.principal_sigma_px)
    K = np.array([[f, 0.0, cx], [0.0, f, cy], [0.0, 0.0, 1.0]])
    dist = np.array(
        [
            rng.normal(*g.k1),
            rng.normal(*g.k2),
            rng.normal(0.0, g.tangential_sigma),
            rng.normal(0.0, g.tangential_sigma),
            0.0,
        ]
    )
    return Camera(name, K, dist, R, -R @ center, FULL_SIZE)


def perturb_calibration(
    rng: np.random.Generator, cameras: dict[str, Camera], sigma: dict[str, dict[str, float]]
) -> dict[str, Camera]:
    """An estimated calibration: each true camera perturbed by its 1-sigma uncertainty.

    ``fx``, ``fy`` get independent normal errors of sigma ``f`` (px), ``cx``, ``cy`` of sigma
    ``c`` (px), each rotation-vector component of sigma ``rvec`` (rad) and each translation
    component of sigma ``t_mm`` (mm): exactly the quantities of the archive-v1
    ``uncertainty.camera_sigma`` block, so the written uncertainty describes the actual
    error. Distortion is kept (the block has no distortion entry).

    Parameters
    ----------
    rng : numpy.random.Generator
    cameras : dict of str to Camera
    sigma : dict of camera name to {"f", "c", "rvec", "t_mm"}

    Returns
    -------
    dict of str to Camera
    """
    out = {}
    for name, cam in cameras.items():
        s = sigma[name]
        K = cam.K.copy()
        K[0, 0] += rng.normal(0.0, s["f"])
        K[1, 1] += rng.normal(0.0, s["f"])
        K[0, 2] += rng.normal(0.0, s["c"])
        K[1, 2] += rng.normal(0.0, s["c"])
        R = rotation_from_rvec(rvec_from_rotation(cam.R) + rng.normal(0.0, s["rvec"], 3))
        t = cam.t + rng.normal(0.0, s["t_mm"], 3)
        out[name] = Camera(name, K, cam.dist, R, t, cam.image_size)
    return out


def station_lighting(cad: ModuleCad, aim: np.ndarray | None = None) -> Lighting:
    """LED panel above the module and two spot lights aimed at the weld area."""
    p = cad.params
    aim = np.array([p.length_mm / 2, 10.0, p.height_mm]) if aim is None else aim
    panel = LedPanel(
        center_mm=(float(aim[0]), float(aim[1] - 60.0), float(aim[2] + 450.0)),
        half_size_mm=(260.0, 170.0),
        radiance=0.9,
    )
    spots = (
        SpotLight(
            (float(aim[0] - 230.0), float(aim[1] - 260.0), float(aim[2] + 220.0)),
            tuple(aim + [-15.0, 0.0, 0.0]),
            (1.25, 1.22, 1.18),
        ),
        SpotLight(
            (float(aim[0] + 240.0), float(aim[1] - 200.0), float(aim[2] + 300.0)),
            tuple(aim + [15.0, 5.0, 0.0]),
            (1.1, 1.1, 1.12),
        ),
    )
    return Lighting(panel=panel, spots=spots, ambient=0.05, shadows=True)


def make_station(
    rng: np.random.Generator,
    *,
    size: tuple[int, int] = DEFAULT_SIZE,
    station_id: str = "weld-01",
    calibration_id: str | None = None,
    cad: ModuleCad | None = None,
    geometry: StationGeometry | None = None,
    sigma_full: dict[str, float] | None = None,
) -> WeldStation:
    """A simulated station: true cameras, estimated calibration with its uncertainty, nominal CAD.

    Parameters
    ----------
    rng : numpy.random.Generator
    size : (width, height)
        Image size; the full sensor is 2592 x 1944, smaller sizes are the same field of view
        binned (aspect ratio kept within 1 %).
    station_id : str
    calibration_id : str, optional
        Default ``"<station_id>-cal"``.
    cad : ModuleCad, optional
        Default :func:`inspection.weld.cad.make_module_cad`.
    geometry : StationGeometry, optional
    sigma_full : dict, optional
        Calibration 1-sigma at full size: ``{"f": 3.0, "c": 1.0, "rvec": 0.0005, "t_mm": 0.2}``
        (pixel values scale with ``size``).

    Returns
    -------
    WeldStation
    """
    g = StationGeometry() if geometry is None else geometry
    cad = make_module_cad() if cad is None else cad
    p = cad.params
    aim = np.array([p.length_mm / 2, 0.0, p.height_mm]) + np.asarray(g.aim_offset_mm)
    full = {
        name: _true_camera(rng, name, tilt, aim, g)
        for name, tilt in zip(g.names, g.tilt_deg, strict=True)
    }
    true = {name: cam.resized(size) for name, cam in full.items()}
    scale = true[g.names[0]].image_size[0] / FULL_SIZE[0]
    base = (
        {"f": 3.0, "c": 1.0, "rvec": 0.0005, "t_mm": 0.2}
        if sigma_full is None
        else dict(sigma_full)
    )
    per_cam = {
        name: {
            "f": round(base["f"] * scale, 6),
            "c": round(base["c"] * scale, 6),
            "rvec": base["rvec"],
            "t_mm": base["t_mm"],
        }
        for name in true
    }
    estimate = perturb_calibration(rng, true, per_cam)
    uncertainty = {"pixel_sigma": 0.5, "camera_sigma": per_cam}
    return WeldStation(
        station_id=station_id,
        calibration_id=calibration_id or f"{station_id}-cal",
        cameras=true,
        calibration=estimate,
        uncertainty=uncertainty,
        cad=cad,
        lighting=station_lighting(cad, aim),
        aim_mm=aim,
    )


def station_from_cameras(
    station_id: str,
    calibration_id: str,
    cameras: dict[str, Camera],
    calibration: dict[str, Camera],
    uncertainty: dict[str, Any],
    *,
    cad: ModuleCad | None = None,
    geometry: StationGeometry | None = None,
) -> WeldStation:
    """A station from known true cameras and calibration (e.g. read back from an archive)."""
    g = StationGeometry() if geometry is None else geometry
    cad = make_module_cad() if cad is None else cad
    p = cad.params
    aim = np.array([p.length_mm / 2, 0.0, p.height_mm]) + np.asarray(g.aim_offset_mm)
    if set(cameras) != set(calibration):
        raise ValueError(
            f"true cameras {sorted(cameras)} and calibration {sorted(calibration)} differ"
        )
    return WeldStation(
        station_id,
        calibration_id,
        dict(cameras),
        dict(calibration),
        dict(uncertainty),
        cad,
        station_lighting(cad, aim),
        aim,
    )


# --------------------------------------------------------------------------- captures
@dataclass(frozen=True, eq=False)
class SimulatedCapture:
    """One simulated capture.

    Attributes
    ----------
    capture_id : str
    kind : str
        Which mix it was drawn as: ``ok``, ``scratch``, ``missing_weld`` or ``both``.
    views : dict of str to RenderedView
        Per camera: image, mask, depth, face ids, hit points (raw pixel coordinates).
    defects : tuple of TruthDefect
        On the as-built surface, module frame.
    visible_in : dict of str to list of str
        Per defect id, the cameras whose mask shows it.
    as_built : AsBuiltModule
    in_view_mm : dict of str to float
        Per defect id, the length of its centre line that at least one camera sees
        (:func:`in_view_length`); less than its length where it runs out of both frames
        or onto a face hidden from both (behind an edge, or turned away).
    """

    capture_id: str
    kind: str
    views: dict[str, RenderedView]
    defects: tuple[TruthDefect, ...]
    visible_in: dict[str, list[str]] = field(default_factory=dict)
    as_built: AsBuiltModule | None = None
    in_view_mm: dict[str, float] = field(default_factory=dict)

    def labels_dict(
        self,
        masks: dict[str, str],
        depths: dict[str, str] | None = None,
        *,
        calibration_id: str | None = None,
    ) -> dict[str, Any]:
        """archive-v1 ``labels.json`` content (plus the documented extra fields).

        Parameters
        ----------
        masks : dict of camera to mask file name (relative to labels.json)
        depths : dict of camera to depth file name, optional
        calibration_id : str, optional
            The calibration whose truth file holds the true cameras.
        """
        out: dict[str, Any] = {
            "schema": "linesight.labels/1",
            "capture_id": self.capture_id,
            "masks": dict(masks),
            "defects": [
                d.to_label_dict(
                    self.visible_in.get(d.defect_id, []),
                    in_view_length_mm=self.in_view_mm.get(d.defect_id),
                )
                for d in self.defects
            ],
            "capture_kind": self.kind,
        }
        if depths:
            out["depth"] = {
                "files": dict(depths),
                "unit_mm": 0.01,
                "no_hit": 0,
                "quantity": "camera-frame z of the hit, true camera",
            }
        if self.as_built is not None:
            out["as_built"] = self.as_built.to_dict()
        if calibration_id is not None:
            out["true_calibration"] = calibration_id
        return out


def _draw_kind(rng: np.random.Generator) -> str:
    kinds = list(CAPTURE_MIX)
    p = np.array([CAPTURE_MIX[k] for k in kinds])
    return str(rng.choice(kinds, p=p / p.sum()))


def _place_defects(
    placed: AsBuiltModule,
    tracks: list[SeamTrack],
    rng: np.random.Generator,
    kind: str,
    n_scratches: int | None,
    n_missing: int | None,
) -> tuple[list[TruthDefect], dict[str, list[tuple[float, float, int]]]]:
    """Defects on the placed module (before the fixture pose) and the bead gaps they cut."""
    ns = (
        n_scratches
        if n_scratches is not None
        else (int(rng.integers(1, 4)) if kind in ("scratch", "both") else 0)
    )
    nm = (
        n_missing
        if n_missing is not None
        else (int(rng.integers(1, 3)) if kind in ("missing_weld", "both") else 0)
    )
    defects: list[TruthDefect] = []
    gaps: dict[str, list[tuple[float, float, int]]] = {}
    taken: dict[str, list[tuple[float, float]]] = {}
    for _ in range(nm):
        d, (s0, s1) = missing_weld(
            placed.cad, rng, defect_id=f"d{len(defects) + 1}", tracks=tracks, taken=taken
        )
        gaps.setdefault(d.seam_id, []).append((s0, s1, len(defects)))
        defects.append(d)
    for _ in range(ns):
        defects.append(
            random_scratch(placed.cad, rng, defect_id=f"d{len(defects) + 1}", tracks=tracks)
        )
    return defects, gaps


def _face_materials(cad: ModuleCad, materials: dict[str, Material]) -> tuple[Material, ...]:
    out = []
    for name in cad.face_names:
        if name.startswith("busbar"):
            out.append(materials["busbar"])
        elif name.startswith("screw"):
            out.append(materials["screw"])
        else:
            out.append(materials["housing"])
    return tuple(out)


def render_capture_views(
    station: WeldStation,
    module: AsBuiltModule,
    defects: list[TruthDefect] | tuple[TruthDefect, ...],
    tracks: list[SeamTrack],
    gaps: dict[str, list[tuple[float, float, int]]],
    rng: np.random.Generator | None,
    *,
    texture_seed: int = 0,
    optics: Optics | None = None,
) -> dict[str, RenderedView]:
    """Render every true camera of the station on the as-built module.

    Parameters
    ----------
    station : WeldStation
    module : AsBuiltModule
        Where the module physically is (its CAD in the module frame).
    defects : sequence of TruthDefect
        In the module frame; scratches are drawn, missing welds come in through ``gaps``.
    tracks : list of SeamTrack
        Seam centre lines in the module frame (the beads).
    gaps : dict of seam id to list of (s0, s1, defect index)
    rng : numpy.random.Generator or None
        Sensor noise (None: noise-free).
    texture_seed : int
    optics : Optics, optional

    Returns
    -------
    dict of camera name to RenderedView
    """
    from trimesh.ray.ray_pyembree import RayMeshIntersector

    cad = module.cad
    beads = tuple(
        Overlay("bead", t.points_mm, t.width_mm, k, tuple(gaps.get(t.seam_id, ())))
        for k, t in enumerate(tracks)
    )
    scratches = tuple(
        Overlay("scratch", d.dense_mm, d.width_mm, k, contrast=d.contrast)
        for k, d in enumerate(defects)
        if d.defect_class == "scratch"
    )
    scene = Scene(
        face_materials=_face_materials(cad, default_materials()),
        beads=beads,
        scratches=scratches,
        screws=cad.screws,
        lighting=station.lighting,
        optics=Optics() if optics is None else optics,
        texture_seed=texture_seed,
    )
    ray = RayMeshIntersector(cad.mesh)
    views = {}
    for name, cam in station.cameras.items():
        views[name] = render_view(
            cad.mesh,
            cad.triangle_face,
            cam,
            scene,
            vertex_normals=cad.vertex_normals,
            rng=rng,
            intersector=ray,
        )
    return views


def simulate_capture(
    rng: np.random.Generator,
    station: WeldStation,
    *,
    capture_id: str,
    part_rng: np.random.Generator | None = None,
    kind: str | None = None,
    n_scratches: int | None = None,
    n_missing: int | None = None,
    noise: bool = True,
) -> SimulatedCapture:
    """Simulate one capture: as-built module, defects, both rendered views with truth.

    Part-level draws (busbar tolerances, defects, surface textures) come from ``part_rng``
    (default ``rng``), so two captures of the same part (a re-inspection) given the same
    ``part_rng`` seed show the same part; the fixture pose error and the sensor noise come
    from ``rng``.

    Parameters
    ----------
    rng : numpy.random.Generator
    station : WeldStation
    capture_id : str
    part_rng : numpy.random.Generator, optional
    kind : {"ok", "scratch", "missing_weld", "both"}, optional
        Default drawn from ``CAPTURE_MIX``.
    n_scratches, n_missing : int, optional
        Override the numbers of defects (default 1-3 scratches, 1-2 missing welds where
        the kind has them).
    noise : bool
        Sensor noise on (default) or off.

    Returns
    -------
    SimulatedCapture
        Defect polylines are where the defects physically are (as-built surface) in the
        module frame; ``visible_in`` lists the views whose mask shows each defect.
    """
    part_rng = rng if part_rng is None else part_rng
    kind = _draw_kind(part_rng) if kind is None else kind
    if kind not in CAPTURE_MIX:
        raise KeyError(f"unknown capture kind {kind!r}; kinds are {list(CAPTURE_MIX)}")
    placed = as_built(station.cad, part_rng, pose_sigma_mm=0.0, pose_sigma_deg=0.0)
    tracks = seam_tracks(placed.cad)
    defects, gaps = _place_defects(placed, tracks, part_rng, kind, n_scratches, n_missing)
    texture_seed = int(part_rng.integers(2**31))
    R, t = random_pose(rng)
    module = placed.moved(R, t)
    tracks = [
        SeamTrack(tr.seam_id, tr.points_mm @ R.T + t, tr.arc_mm, tr.triangle_ids, tr.width_mm)
        for tr in tracks
    ]
    defects = [d.transformed(R, t) for d in defects]
    views = render_capture_views(
        station, module, defects, tracks, gaps, rng if noise else None, texture_seed=texture_seed
    )
    visible: dict[str, list[str]] = {}
    for k, d in enumerate(defects):
        visible[d.defect_id] = [
            name for name, v in views.items() if v.defect_pixels(len(defects))[k] > 0
        ]
    in_view = in_view_length(module.cad.mesh, list(station.cameras.values()), defects)
    return SimulatedCapture(
        capture_id, kind, views, tuple(defects), visible, module, in_view_mm=in_view
    )


def in_view_length(
    mesh: trimesh.Trimesh, cameras: Sequence[Camera], defects: Sequence[TruthDefect]
) -> dict[str, float]:
    """Length (mm) of each defect's centre line that at least one camera sees.

    A segment of the dense centre line counts when both its ends are seen, each by some
    camera: inside that camera's frame (raw pixel coordinates, distortion included) and
    visible
    (:func:`inspection.simulate.weld_render.visible_points`: nothing in front of the
    point). Returns ``{defect_id: mm}``.
    """
    from trimesh.ray.ray_pyembree import RayMeshIntersector

    ray = RayMeshIntersector(mesh)
    out: dict[str, float] = {}
    for d in defects:
        pts = np.asarray(d.dense_mm, dtype=np.float64)
        seen = np.zeros(len(pts), dtype=bool)
        for cam in cameras:
            uv = project_points(pts, cam)
            w, h = cam.image_size
            in_frame = (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)
            seen |= in_frame & visible_points(mesh, ray, cam, pts)
        seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        out[d.defect_id] = float(seg[seen[:-1] & seen[1:]].sum())
    return out
