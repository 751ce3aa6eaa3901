"""Physically plausible ray-cast rendering of one camera view of a battery module.

For every raw (distorted) pixel the ray through its centre (:func:`~inspection.weld.camera.pixel_rays`)
is cast against the mesh with Embree (``trimesh.ray.ray_pyembree.RayMeshIntersector``); the
hit is then recomputed exactly in float64 on the triangle Embree found (Moller-Trumbore),
which gives the hit point, the barycentric coordinates (smooth normals from the CAD's
exact vertex normals) and the depth.

Shading, in linear radiance, per hit:

* materials per CAD face: dark housing (diffuse, weak broad gloss, low-frequency mottling),
  brushed-metal busbars (streaks along the busbar), polished domed screws with a dark hex
  socket and turned rings (weld-like heads), and weld beads drawn over the seams:
  near-saturated metal with a crowned cross-section and chevron ripples that tilt the
  normal, heat tint at the bead edges;
* lights: a large LED panel above (diffuse irradiance and its blurred mirror reflection on
  glossy metal) and directional spot lights aimed at the weld area (diffuse plus
  Blinn-Phong highlights: the glare on beads and screws), with shadow rays;
* defects: scratches change the local normal (groove walls) and the reflectance (fresh
  metal scatters diffusely: dark on bright beads, bright on the dark housing), with
  sub-pixel coverage; missing welds remove the bead over a stretch of seam and show the
  bare busbar with its unwelded joint line.

The camera then applies exposure, vignetting (cos^4 of the field angle plus lens
fall-off), glare (a wide bloom of over-exposed light), lens blur, shot and read noise,
a display gamma and 8-bit quantisation.

The truth mask is made from the same hits: a pixel is labelled when its hit point lies
within the defect's 3-D footprint (distance to the scratch centre line, or the missing
stretch of a seam), so masks are occlusion-aware and consistent between views by
construction. Footprints narrower than a pixel are widened to half the pixel's footprint
on the surface so that thin scratches stay visible in binned images.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any

import cv2
import numpy as np
import trimesh
from scipy.spatial import cKDTree

from inspection.weld.camera import Camera, pixel_rays, project_points

__all__ = [
    "LedPanel",
    "Lighting",
    "Material",
    "Optics",
    "Overlay",
    "RenderedView",
    "Scene",
    "SpotLight",
    "SCRATCH",
    "MISSING_WELD",
    "camera_rays",
    "camera_response",
    "default_materials",
    "render_view",
    "visible_points",
]

BACKGROUND, SCRATCH, MISSING_WELD = 0, 1, 2


# --------------------------------------------------------------------------- scene
@dataclass(frozen=True)
class Material:
    """Reflectance of a CAD face (linear RGB, dimensionless).

    Parameters
    ----------
    name : str
    albedo : (3,) float
        Diffuse reflectance.
    specular : (3,) float
        Strength and colour of the spot-light highlights (metals: tinted).
    shininess : float
        Blinn-Phong exponent of those highlights.
    panel : float
        Strength of the LED panel's mirror-like reflection.
    panel_blur : float
        Softness of that reflection (tangent of the blur half-angle).
    texture : str
        ``housing``, ``brushed``, ``screw`` or ``none``.
    """

    name: str
    albedo: tuple[float, float, float]
    specular: tuple[float, float, float]
    shininess: float
    panel: float
    panel_blur: float
    texture: str = "none"


def default_materials() -> dict[str, Material]:
    """The station's materials: housing, busbar, screw, bead."""
    return {
        "housing": Material(
            "housing", (0.03, 0.034, 0.042), (0.05, 0.05, 0.05), 12.0, 0.03, 0.35, "housing"
        ),
        "busbar": Material(
            "busbar", (0.34, 0.32, 0.30), (0.55, 0.53, 0.50), 60.0, 0.45, 0.12, "brushed"
        ),
        "screw": Material(
            "screw", (0.25, 0.25, 0.26), (0.95, 0.95, 0.95), 90.0, 0.85, 0.04, "screw"
        ),
        "bead": Material("bead", (0.62, 0.62, 0.64), (2.2, 2.15, 2.1), 25.0, 1.1, 0.18, "none"),
    }


@dataclass(frozen=True)
class SpotLight:
    """A directional spot light aimed at the weld area (module frame, mm)."""

    position_mm: tuple[float, float, float]
    target_mm: tuple[float, float, float]
    intensity: tuple[float, float, float] = (1.0, 1.0, 1.0)
    cone_deg: float = 18.0
    softness_deg: float = 8.0
    reference_mm: float = 400.0  # distance at which the irradiance equals ``intensity``


@dataclass(frozen=True)
class LedPanel:
    """A rectangular LED panel facing down (module frame, mm)."""

    center_mm: tuple[float, float, float]
    half_size_mm: tuple[float, float] = (250.0, 200.0)  # along module x, y
    radiance: float = 1.0


@dataclass(frozen=True)
class Lighting:
    panel: LedPanel
    spots: tuple[SpotLight, ...]
    ambient: float = 0.04
    shadows: bool = True


@dataclass(frozen=True)
class Optics:
    """Camera effects. Pixel quantities are for the full 2592 x 1944 sensor and scale with size.

    Parameters
    ----------
    exposure : float
        Linear gain from radiance to sensor level (1 = saturation).
    gamma : float
        Display gamma of the 8-bit output (DN = 255 * level ** (1 / gamma)).
    blur_sigma_px : float
        Lens blur (Gaussian sigma) at full size.
    vignetting : float
        Extra radial fall-off at the image corner beyond cos^4.
    full_well_e : float
        Electrons at saturation (shot noise).
    read_noise_e : float
        Read noise, electrons.
    glare : float
        Fraction of over-exposed light spread as bloom.
    glare_sigma_px : float
        Width of the bloom at full size.
    """

    exposure: float = 1.0
    gamma: float = 2.2
    blur_sigma_px: float = 0.9
    vignetting: float = 0.15
    full_well_e: float = 9000.0
    read_noise_e: float = 12.0
    glare: float = 0.08
    glare_sigma_px: float = 24.0


@dataclass(frozen=True, eq=False)
class Overlay:
    """Something drawn over the surface along a polyline.

    Attributes
    ----------
    kind : {"bead", "scratch"}
    points_mm : (k, 3) float64
        Dense centre line on the surface (<= 0.1 mm spacing), module frame.
    width_mm : float
    index : int
        Seam index (beads) or defect index (scratches) in the scene.
    gaps : tuple of (float, float, int)
        Beads only: arc-length intervals (mm from the first point) where the bead is
        missing, with the defect index of that missing weld.
    contrast : float
        Scratches: diffuse reflectance factor of the groove (about 0.2-0.45). On bright
        metal the groove reflects 0.3 times this (a dark line), on the dark housing 2.5
        times this (a bright line).
    """

    kind: str
    points_mm: np.ndarray
    width_mm: float
    index: int
    gaps: tuple[tuple[float, float, int], ...] = ()
    contrast: float = 0.3

    @property
    def arc_mm(self) -> np.ndarray:
        return np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(self.points_mm, axis=0), axis=1))]


@dataclass(frozen=True, eq=False)
class Scene:
    """Everything the renderer needs besides the mesh and the camera.

    Attributes
    ----------
    face_materials : tuple of Material
        One per CAD face index.
    beads : tuple of Overlay
        Weld beads (kind ``bead``), with their missing stretches.
    scratches : tuple of Overlay
    screws : tuple of inspection.weld.cad.Screw
    lighting : Lighting
    optics : Optics
    bead_material : Material
    texture_seed : int
        Seeds the brushing, mottling and ripple phases (per part).
    """

    face_materials: tuple[Material, ...]
    beads: tuple[Overlay, ...]
    scratches: tuple[Overlay, ...]
    screws: tuple[Any, ...]
    lighting: Lighting
    optics: Optics = field(default_factory=Optics)
    bead_material: Material = field(default_factory=lambda: default_materials()["bead"])
    texture_seed: int = 0


@dataclass(frozen=True, eq=False)
class RenderedView:
    """One rendered camera view, all arrays in raw (distorted) pixel coordinates.

    Attributes
    ----------
    camera : str
    image : (H, W, 3) uint8, RGB
    mask : (H, W) uint8
        0 background, 1 scratch, 2 missing weld.
    depth_mm : (H, W) float32
        Depth of the hit along the optical axis (camera-frame z), mm; NaN where no hit.
    face_id : (H, W) int32
        CAD face index of the hit; -1 where no hit.
    hit_mm : (H, W, 3) float32
        Hit point in the module frame, mm; NaN where no hit.
    instance : (H, W) int16
        1 + index of the defect labelled at the pixel; 0 where none.
    """

    camera: str
    image: np.ndarray
    mask: np.ndarray
    depth_mm: np.ndarray
    face_id: np.ndarray
    hit_mm: np.ndarray
    instance: np.ndarray

    def defect_pixels(self, n_defects: int) -> np.ndarray:
        """(n_defects,) int: mask pixels of each defect in this view."""
        counts = np.bincount(self.instance.ravel(), minlength=n_defects + 1)
        return counts[1 : n_defects + 1]


# --------------------------------------------------------------------------- rays
_RAY_CACHE: OrderedDict[bytes, tuple[np.ndarray, np.ndarray]] = OrderedDict()
_RAY_CACHE_SIZE = 4


def _camera_key(camera: Camera) -> bytes:
    parts = (
        camera.K,
        camera.dist,
        camera.R,
        camera.t,
        np.asarray(camera.image_size, dtype=np.int64),
    )
    return b"".join(np.ascontiguousarray(a).tobytes() for a in parts)


def camera_rays(camera: Camera) -> tuple[np.ndarray, np.ndarray]:
    """The camera centre and the unit ray of every raw pixel, row-major.

    Parameters
    ----------
    camera : Camera

    Returns
    -------
    center : (3,) float64, module frame
    directions : (H * W, 3) float64, module frame, read-only
        Ray of pixel ``(x, y)`` at row ``y * W + x``. The last few cameras are cached
        (computing the rays of a full-size frame takes about two seconds).
    """
    key = _camera_key(camera)
    hit = _RAY_CACHE.get(key)
    if hit is None:
        w, h = camera.image_size
        xs, ys = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
        _, d = pixel_rays(np.column_stack([xs.ravel(), ys.ravel()]), camera)
        d.setflags(write=False)
        hit = (camera.center, d)
        _RAY_CACHE[key] = hit
        while len(_RAY_CACHE) > _RAY_CACHE_SIZE:
            _RAY_CACHE.popitem(last=False)
    else:
        _RAY_CACHE.move_to_end(key)
    return hit


def _exact_hits(
    mesh: trimesh.Trimesh, tri: np.ndarray, origin: np.ndarray, d: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Float64 ray-triangle intersection on the triangles Embree found.

    Embree works in float32; redoing the one intersection per ray in float64 (ray against
    the triangle's plane, then barycentric coordinates from a per-triangle dual basis)
    puts the hit on the triangle to ~1e-12 mm. Returns the distance along the ray and the
    barycentric weights (u, v) of the triangle's vertices 1 and 2.
    """
    v = np.asarray(mesh.vertices, dtype=np.float64)[np.asarray(mesh.faces)]  # (m, 3, 3)
    e1 = v[:, 1] - v[:, 0]
    e2 = v[:, 2] - v[:, 0]
    nf = np.cross(e1, e2)
    nf /= np.maximum(np.linalg.norm(nf, axis=1, keepdims=True), 1e-300)
    off = np.einsum("md,md->m", nf, v[:, 0])
    # dual basis: (u, v) = [b1; b2] @ (p - v0) for p in the triangle's plane
    g11, g12, g22 = (np.einsum("md,md->m", x, y) for x, y in ((e1, e1), (e1, e2), (e2, e2)))
    det = np.where(np.abs(g11 * g22 - g12 * g12) < 1e-300, 1e-300, g11 * g22 - g12 * g12)
    b1 = (g22[:, None] * e1 - g12[:, None] * e2) / det[:, None]
    b2 = (g11[:, None] * e2 - g12[:, None] * e1) / det[:, None]
    n = nf[tri]
    denom = _dot(n, d)
    denom = np.where(np.abs(denom) < 1e-15, 1e-15, denom)
    dist = (off[tri] - n @ origin) / denom
    r = origin + dist[:, None] * d - v[tri, 0]
    return dist, _dot(b1[tri], r), _dot(b2[tri], r)


# --------------------------------------------------------------------------- helpers
def _smoothstep(e0: float | np.ndarray, e1: float | np.ndarray, x: np.ndarray) -> np.ndarray:
    t = np.clip((x - e0) / (np.asarray(e1) - e0), 0.0, 1.0).astype(np.float32, copy=False)
    return t * t * (3 - 2 * t)


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.einsum("nd,nd->n", a, b)


def _normalize(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.sqrt(_dot(v, v)), 1e-12)[:, None]


@lru_cache(maxsize=8)
def _noise_texture(seed: int, size: int = 512) -> np.ndarray:
    """A tileable (size, size) float32 noise texture of unit variance: blurred octaves."""
    rng = np.random.default_rng([seed, 7])
    fy = np.fft.fftfreq(size)[:, None]
    fx = np.fft.rfftfreq(size)[None, :]
    f2 = fx * fx + fy * fy
    tex = np.zeros((size, size))
    for sigma, weight in ((24.0, 1.0), (6.0, 0.6), (1.5, 0.3)):  # periodic Gaussian blurs
        spectrum = np.fft.rfft2(rng.standard_normal((size, size))) * np.exp(
            -2 * (np.pi * sigma) ** 2 * f2
        )
        layer = np.fft.irfft2(spectrum, s=(size, size))
        tex += weight * layer / max(float(layer.std()), 1e-12)
    tex = (tex / max(float(tex.std()), 1e-12)).astype(np.float32)
    tex.setflags(write=False)
    return tex


def _surface_noise(points: np.ndarray, seed: int, cell_mm: float = 0.5) -> np.ndarray:
    """Smooth mottling noise (about unit variance) on the housing, (c,) float32.

    A tiled 2-D noise texture is sampled at ``(x + 0.3 (y + z), y - z)``: a
    parametrisation without seams over the top-front edge whose two coordinates vary
    independently on every housing face (much cheaper than 3-D noise).
    """
    tex = _noise_texture(seed)
    size = tex.shape[0]
    x, y, z = points[:, 0], points[:, 1], points[:, 2]
    u = ((x + 0.3 * (y + z)) / cell_mm).astype(np.float32)
    w = ((y - z) / cell_mm).astype(np.float32)
    n = len(u)
    cols = 4096
    rows = -(-n // cols)
    mu = np.zeros(rows * cols, np.float32)
    mv = np.zeros(rows * cols, np.float32)
    mu[:n] = np.mod(u, size)
    mv[:n] = np.mod(w, size)
    out = cv2.remap(
        tex,
        mu.reshape(rows, cols),
        mv.reshape(rows, cols),
        cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_WRAP,
    )
    return out.ravel()[:n]


def _line_noise(coord: np.ndarray, rng: np.random.Generator, cell_mm: float) -> np.ndarray:
    """1-D smooth value noise along ``coord`` (mm), unit-ish variance: brushing streaks."""
    lo, hi = float(coord.min()) - 1.0, float(coord.max()) + 1.0
    n = int(np.ceil((hi - lo) / cell_mm)) + 2
    table = np.convolve(rng.normal(size=n), [0.25, 0.5, 0.25], mode="same") / 0.61
    return np.interp(coord, lo + cell_mm * np.arange(n), table).astype(np.float32)


@dataclass
class _Near:
    """Hits near an overlay's centre line, with their coordinates along it."""

    hits: np.ndarray  # indices into the compact hit arrays
    dist: np.ndarray  # 3-D distance to the centre line, mm
    s: np.ndarray  # arc length of the foot point, mm
    u: np.ndarray  # signed distance across the line, mm
    tangent: np.ndarray  # (c, 3) unit tangent at the foot point
    across: np.ndarray  # (c, 3) unit direction across the line, in the surface
    foot: np.ndarray  # pixel footprint on the surface across the line, mm
    line: np.ndarray  # bool: the projected line passes within half a pixel, same surface


def _candidate_pixels(
    overlay: Overlay, reach_mm: float, camera: Camera
) -> tuple[np.ndarray, np.ndarray]:
    """Flat indices of the pixels within ``reach_mm`` (in 3-D) of the overlay, or more.

    The projected centre line is rasterised with a thickness that covers the image of
    a ``reach_mm`` tube around it, so only those pixels need the exact 3-D test. Also
    returns the projected centre line (k, 2) raw pixels, NaN behind the camera.
    """
    w, h = camera.image_size
    pts = overlay.points_mm
    px = project_points(pts, camera)
    ok = np.all(np.isfinite(px), axis=1)
    if ok.sum() == 0:
        return np.zeros(0, dtype=np.int64), px
    depth = (pts[ok] - camera.center) @ camera.R[2]
    reach_px = reach_mm * camera.K[0, 0] / max(float(depth.min()), 1.0) + 2.0
    half_t = int(np.ceil(reach_px)) + 2
    lim = 4.0 * max(w, h)
    q = np.clip(px, -lim, lim)
    # rasterise into the bounding box of the line only (cheap for short overlays)
    x0 = int(max(0, np.floor(np.nanmin(q[ok, 0])) - half_t))
    y0 = int(max(0, np.floor(np.nanmin(q[ok, 1])) - half_t))
    x1 = int(min(w, np.ceil(np.nanmax(q[ok, 0])) + half_t + 1))
    y1 = int(min(h, np.ceil(np.nanmax(q[ok, 1])) + half_t + 1))
    if x1 <= x0 or y1 <= y0:
        return np.zeros(0, dtype=np.int64), px
    canvas = np.zeros((y1 - y0, x1 - x0), np.uint8)
    shift = 4
    qi = np.round((np.where(ok[:, None], q, 0.0) - [x0, y0]) * (1 << shift)).astype(np.int32)
    thickness = int(min(2 * half_t - 1, 2 * max(w, h)))
    for run in np.split(np.arange(len(pts)), np.flatnonzero(~ok)):
        run = run[ok[run]]
        if len(run) >= 2:
            cv2.polylines(
                canvas, [qi[run].reshape(-1, 1, 2)], False, 1, thickness, cv2.LINE_8, shift
            )
        elif len(run) == 1:
            cv2.circle(
                canvas,
                tuple(int(v) for v in qi[run[0]]),
                (thickness // 2) << shift,
                1,
                -1,
                cv2.LINE_8,
                shift,
            )
    ys, xs = np.nonzero(canvas)
    return (ys + y0).astype(np.int64) * w + (xs + x0), px


def _segment_distance(
    X: np.ndarray, pts: np.ndarray, nearest: np.ndarray
) -> tuple[np.ndarray, ...]:
    """Distance from each X to the polyline segments either side of its nearest vertex.

    Returns distance, index of the segment start, fraction along it, and the foot point.
    """
    best_d = np.full(len(X), np.inf)
    best_a = np.zeros(len(X), dtype=np.int64)
    best_tau = np.zeros(len(X))
    best_f = np.zeros_like(X, dtype=np.float64)
    for off in (-1, 0):  # the segments before and after the nearest vertex
        a = np.clip(nearest + off, 0, len(pts) - 2)
        A, B = pts[a], pts[a + 1]
        AB = B - A
        L2 = np.maximum(_dot(AB, AB), 1e-18)
        tau = np.clip(_dot(X - A, AB) / L2, 0.0, 1.0)
        F = A + tau[:, None] * AB
        d = np.sqrt(_dot(X - F, X - F))
        better = d < best_d
        best_d[better] = d[better]
        best_a[better] = a[better]
        best_tau[better] = tau[better]
        best_f[better] = F[better]
    return best_d, best_a, best_tau, best_f


#: How far (mm) in front of a centre-line point the first hit of its camera ray may lie
#: for the point to count as visible (hits are exact to ~1e-12 mm; the centre lines lie on
#: the flat triangles, so this only absorbs their sampling).
VISIBLE_TOLERANCE_MM = 0.05


def visible_points(
    mesh: trimesh.Trimesh, intersector: Any, camera: Camera, points_mm: Any
) -> np.ndarray:
    """Whether each surface point is seen by the camera: nothing lies in front of it.

    Parameters
    ----------
    mesh : trimesh.Trimesh
    intersector : trimesh.ray.ray_pyembree.RayMeshIntersector
        An Embree scene of ``mesh``.
    camera : Camera
    points_mm : (k, 3) float
        Points on the surface of ``mesh``, module frame.

    Returns
    -------
    (k,) bool
        True where the first hit of the ray from the camera centre towards the point lies
        no more than ``VISIBLE_TOLERANCE_MM`` before it (a point on a face turned away
        from the camera, or behind an edge, is not visible).
    """
    pts = np.asarray(points_mm, dtype=np.float64).reshape(-1, 3)
    if len(pts) == 0:
        return np.zeros(0, dtype=bool)
    c = np.asarray(camera.center, dtype=np.float64)
    d = pts - c
    dist = np.linalg.norm(d, axis=1)
    d = d / np.maximum(dist, 1e-12)[:, None]
    tri = intersector.intersects_first(np.broadcast_to(c, d.shape), d)
    out = np.zeros(len(pts), dtype=bool)
    hit = tri >= 0
    if hit.any():
        t = _exact_hits(mesh, tri[hit], c, d[hit])[0]
        out[hit] = t >= dist[hit] - VISIBLE_TOLERANCE_MM
    return out


def _near_overlay(
    overlay: Overlay,
    radius_mm: float,
    camera: Camera,
    pixel_of_hit: np.ndarray,
    pos: np.ndarray,
    nrm: np.ndarray,
    view: np.ndarray,
    rho: np.ndarray,
    visible: np.ndarray | None = None,
) -> _Near | None:
    """The hits within ``radius_mm`` (or half a pixel footprint) of an overlay's centre line.

    ``rho`` is the pixel footprint (mm) on a fronto-parallel surface at each hit; across
    the line it is stretched by the obliquity of the view, so that a line seen at grazing
    incidence still covers the pixels it crosses. ``visible`` (k,) bool, which centre-line
    points the camera sees (:func:`visible_points`), keeps that grazing rule to the parts
    of the line in view: where the line runs on a face hidden behind an edge, the pixels
    next to the edge see the surface there, not the line.
    """
    pix, px = _candidate_pixels(overlay, radius_mm + 3.0 * float(rho.max()), camera)
    cand = pixel_of_hit[pix]
    keep = cand >= 0
    cand, pix = cand[keep], pix[keep]
    if len(cand) == 0:
        return None
    pts = overlay.points_mm
    X = pos[cand].astype(np.float64)
    dnear, inear = cKDTree(pts).query(
        X, k=1, distance_upper_bound=radius_mm + 4.0 * float(rho[cand].max()) + 1.0
    )
    keep = np.isfinite(dnear)
    if not keep.any():
        return None
    cand, pix, X, inear = cand[keep], pix[keep], X[keep], inear[keep]
    dist, seg, tau, F = _segment_distance(X, pts, inear)
    arc = overlay.arc_mm
    seg_len = np.diff(arc)
    s = arc[seg] + tau * seg_len[seg]
    tangent = (pts[seg + 1] - pts[seg]) / np.maximum(seg_len[seg], 1e-12)[:, None]
    n = nrm[cand].astype(np.float64)
    across = _normalize(np.cross(n, tangent))
    # pixel footprint across the line: the footprint ellipse's extent along `across`
    v = view[cand].astype(np.float64)
    cos_t = np.clip(_dot(n, v), 0.15, 1.0)
    vt = v - cos_t[:, None] * n
    along = _dot(across, _normalize(vt)) ** 2
    foot = rho[cand] * np.sqrt(1.0 - along + along / cos_t**2)
    # On curved surfaces seen at grazing incidence the tangent-plane footprint is too
    # small; there the projected line itself decides: it passes within half a pixel of
    # the pixel centre, and the pixel sees the same surface (no occluder in between).
    ok = np.all(np.isfinite(px), axis=1)
    line = np.zeros(len(cand), dtype=bool)
    if ok.sum() >= 2:
        lp = px[ok]
        w = camera.image_size[0]
        P = np.column_stack([pix % w, pix // w]).astype(np.float64)
        _, i2 = cKDTree(lp).query(P, k=1)
        d2 = _segment_distance(P, lp, i2)[0]
        line = (d2 <= 0.5) & (dist <= radius_mm + np.maximum(3.0 * foot, 1.0))
        if visible is not None:
            # the nearest centre-line point (either end of its segment) must be in view
            line &= visible[seg] | visible[seg + 1]
    within = (dist <= radius_mm + 0.5 * foot) | line
    if not within.any():
        return None
    u = _dot(X[within] - F[within], across[within])
    return _Near(
        cand[within],
        dist[within],
        s[within],
        u,
        tangent[within],
        across[within],
        foot[within],
        line[within],
    )


# --------------------------------------------------------------------------- render
def render_view(
    mesh: trimesh.Trimesh,
    triangle_face: Any,
    camera: Camera,
    scene: Scene,
    *,
    vertex_normals: Any | None = None,
    rng: np.random.Generator | None = None,
    intersector: Any | None = None,
) -> RenderedView:
    """Render one raw camera frame of the module, with its truth mask, depth and hits.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        The as-built module, module frame, mm.
    triangle_face : (m,) int
        CAD face index of each triangle (selects ``scene.face_materials``).
    camera : Camera
        The *true* camera (the one that took the picture).
    scene : Scene
    vertex_normals : (n, 3) float, optional
        Smooth shading normals; default the mesh's vertex normals.
    rng : numpy.random.Generator, optional
        Sensor noise; ``None`` renders without noise.
    intersector : trimesh.ray.ray_pyembree.RayMeshIntersector, optional
        An Embree scene of ``mesh`` to reuse (e.g. for the second view).

    Returns
    -------
    RenderedView

    Raises
    ------
    ValueError
        ``triangle_face`` of the wrong length or with indices without a material.
    """
    from trimesh.ray.ray_pyembree import RayMeshIntersector

    tface = np.asarray(triangle_face, dtype=np.int64)
    if tface.shape != (len(mesh.faces),):
        raise ValueError(
            f"triangle_face has shape {tface.shape} but the mesh has {len(mesh.faces)} triangles"
        )
    if len(tface) and (tface.min() < 0 or tface.max() >= len(scene.face_materials)):
        raise ValueError(
            f"triangle_face indices must lie in 0..{len(scene.face_materials) - 1} "
            f"(one material per face), got {tface.min()}..{tface.max()}"
        )
    vn_all = np.asarray(
        mesh.vertex_normals if vertex_normals is None else vertex_normals, dtype=np.float64
    )
    if vn_all.shape != (len(mesh.vertices), 3):
        raise ValueError(
            f"vertex_normals must have shape ({len(mesh.vertices)}, 3), got {vn_all.shape}"
        )
    w, h = camera.image_size
    scale = w / 2592.0
    center, dirs = camera_rays(camera)
    ray = intersector if intersector is not None else RayMeshIntersector(mesh)

    # ---- visibility: Embree finds the triangle, float64 recomputes the hit
    tri_all = ray.intersects_first(np.broadcast_to(center, dirs.shape), dirs)
    hit_pix = np.flatnonzero(tri_all >= 0)
    tri = tri_all[hit_pix]
    d = dirs[hit_pix]
    dist, bu, bv = _exact_hits(mesh, tri, center, d)
    depth = dist * (d @ camera.R[2])  # float64: camera-frame z
    # from here on float32 (positions to ~1e-5 mm): half the memory traffic
    pos = (center + dist[:, None] * d).astype(np.float32)
    view = -d.astype(np.float32)
    del d
    fv = np.asarray(mesh.faces)[tri]
    vn32 = vn_all.astype(np.float32)
    b1, b2 = bu.astype(np.float32), bv.astype(np.float32)
    nrm = (1 - b1 - b2)[:, None] * vn32[fv[:, 0]]
    nrm += b1[:, None] * vn32[fv[:, 1]]
    nrm += b2[:, None] * vn32[fv[:, 2]]
    nrm = _normalize(nrm)
    del fv, b1, b2, bu, bv
    face = tface[tri]
    pixel_of_hit = np.full(w * h, -1, dtype=np.int64)
    pixel_of_hit[hit_pix] = np.arange(len(hit_pix))
    rho = (depth / camera.K[0, 0]).astype(np.float32)  # pixel footprint, fronto-parallel, mm

    # ---- materials and textures
    mats = scene.face_materials
    kind = np.array([_MATERIAL_KIND[m.texture] for m in mats], dtype=np.int8)[face]
    albedo = np.array([m.albedo for m in mats], dtype=np.float32)[face]
    spec = np.array([m.specular for m in mats], dtype=np.float32)[face]
    shin = np.array([m.shininess for m in mats], dtype=np.float32)[face]
    panel_k = np.array([m.panel for m in mats], dtype=np.float32)[face]
    panel_blur = np.array([m.panel_blur for m in mats], dtype=np.float32)[face]
    gloss = np.ones(len(hit_pix), dtype=np.float32)
    trng = np.random.default_rng(scene.texture_seed)
    _apply_textures(scene, trng, pos, kind, albedo, gloss)
    surf = _Surface(nrm, albedo, spec, gloss, shin, panel_k, panel_blur)

    # ---- beads and missing welds, scratches; truth mask from the same 3-D footprints
    mask = np.zeros(len(hit_pix), np.uint8)
    instance = np.zeros(len(hit_pix), np.int16)
    for ov in scene.beads:
        seen = visible_points(mesh, ray, camera, ov.points_mm)
        near = _near_overlay(ov, 0.8 * ov.width_mm, camera, pixel_of_hit, pos, nrm, view, rho, seen)
        if near is not None:
            _draw_bead(
                ov,
                near,
                np.random.default_rng([scene.texture_seed, ov.index]),
                scene.bead_material,
                surf,
                mask,
                instance,
            )
    groove_alpha = np.zeros(len(hit_pix), np.float32)
    groove_tilt = np.zeros((len(hit_pix), 3), np.float32)
    groove_albedo = np.zeros(len(hit_pix), np.float32)
    for ov in scene.scratches:
        seen = visible_points(mesh, ray, camera, ov.points_mm)
        near = _near_overlay(ov, 0.5 * ov.width_mm, camera, pixel_of_hit, pos, nrm, view, rho, seen)
        if near is None:
            continue
        i = near.hits
        half = 0.5 * ov.width_mm
        thin = np.minimum(1.0, ov.width_mm / near.foot)
        cover = np.clip((half + 0.5 * near.foot - near.dist) / near.foot, 0.0, 1.0) * thin
        cover = np.maximum(cover, np.where(near.line, thin, 0.0))
        first = cover > groove_alpha[i]
        j = i[first]
        wall = np.clip(near.u[first] / max(half, 1e-6), -1.0, 1.0)[:, None] * near.across[first]
        groove_tilt[j] = 0.8 * wall
        groove_alpha[j] = cover[first]
        groove_albedo[j] = ov.contrast
        lab = (near.dist <= np.maximum(half, 0.5 * near.foot)) | near.line
        mask[i[lab]] = SCRATCH
        instance[i[lab]] = ov.index + 1

    # ---- shading, in chunks that stay in the CPU cache
    blocked = (
        _spot_shadows(ray, scene.lighting, pos, nrm, hit_pix, pixel_of_hit, w)
        if scene.lighting.shadows
        else [None] * len(scene.lighting.spots)
    )
    rad = np.empty((len(hit_pix), 3), np.float32)
    for a in range(0, len(hit_pix), _CHUNK):
        sl = slice(a, a + _CHUNK)
        rad[sl] = _shade(
            scene.lighting,
            pos[sl],
            view[sl],
            surf.chunk(sl),
            [None if b is None else b[sl] for b in blocked],
        )
    sc = np.flatnonzero(groove_alpha > 0)
    if len(sc):
        # Fresh metal in the groove scatters diffusely: darker than bright metal around it,
        # brighter than the dark housing around it.
        n_s = _normalize(nrm[sc] + groove_tilt[sc])
        around = rad[sc].mean(axis=1)
        k = np.where(around > 0.3, 0.3, 2.5) * groove_albedo[sc]
        local = [_spot_irradiance(spot, pos[sc]) for spot in scene.lighting.spots]
        groove = k[:, None] * _diffuse_irradiance(scene.lighting, pos[sc], n_s, local)
        a = groove_alpha[sc, None]
        rad[sc] = (1 - a) * rad[sc] + a * groove

    # ---- camera
    img = np.full((h * w, 3), 0.012, np.float32)  # dark cell beyond the module
    img[hit_pix] = rad
    image = _camera_response(img.reshape(h, w, 3), camera, scene.optics, scale, rng)

    def full(values: np.ndarray, fill: Any, dtype: Any, tail: tuple[int, ...] = ()) -> np.ndarray:
        out = np.full((w * h, *tail), fill, dtype)
        out[hit_pix] = values
        return out.reshape(h, w, *tail)

    return RenderedView(
        camera=camera.name,
        image=image,
        mask=full(mask, 0, np.uint8),
        depth_mm=full(depth, np.nan, np.float32),
        face_id=full(face, -1, np.int32),
        hit_mm=full(pos, np.nan, np.float32, (3,)),
        instance=full(instance, 0, np.int16),
    )


_MATERIAL_KIND = {"none": 0, "housing": 1, "brushed": 2, "screw": 3}


_CHUNK = 1 << 17  # hits shaded at a time: keeps the temporaries in the CPU cache


@dataclass
class _Surface:
    """Per-hit shading inputs (float32), edited in place by textures and overlays."""

    nrm: np.ndarray  # (c, 3)
    albedo: np.ndarray  # (c, 3)
    spec: np.ndarray  # (c, 3)
    gloss: np.ndarray  # (c,)
    shin: np.ndarray  # (c,)
    panel_k: np.ndarray  # (c,)
    panel_blur: np.ndarray  # (c,)

    def chunk(self, sl: slice) -> _Surface:
        """A view of the rows ``sl`` (no copies)."""
        return _Surface(*(getattr(self, f)[sl] for f in self.__dataclass_fields__))


def _apply_textures(
    scene: Scene,
    rng: np.random.Generator,
    pos: np.ndarray,
    kind: np.ndarray,
    albedo: np.ndarray,
    gloss: np.ndarray,
) -> None:
    """Per-part surface texture, in place: housing mottling, brushing, screw sockets."""
    housing = np.flatnonzero(kind == 1)
    if len(housing):
        m = _surface_noise(pos[housing], scene.texture_seed)
        albedo[housing] *= (1.0 + 0.07 * m)[:, None]
    brushed = np.flatnonzero(kind == 2)
    if len(brushed):
        x = pos[brushed, 0].astype(np.float64)
        streak = _line_noise(x, rng, 0.03)
        coarse = _line_noise(x, rng, 0.6)
        albedo[brushed] *= (1.0 + 0.10 * streak + 0.06 * coarse)[:, None]
        gloss[brushed] *= 1.0 + 0.3 * streak
    screws = np.flatnonzero(kind == 3)
    if len(screws) and scene.screws:
        centres = np.array([s.center_mm for s in scene.screws])
        owner = cKDTree(centres).query(pos[screws])[1]
        for k, sc in enumerate(scene.screws):
            sel = screws[owner == k]
            if not len(sel):
                continue
            rel = pos[sel].astype(np.float64) - sc.center_mm
            e1 = np.cross(sc.axis, [1.0, 0.0, 0.0] if abs(sc.axis[0]) < 0.9 else [0.0, 1.0, 0.0])
            e1 /= np.linalg.norm(e1)
            e2 = np.cross(sc.axis, e1)
            a, b = rel @ e1, rel @ e2
            ang = np.arctan2(b, a)
            r = np.hypot(a, b)
            hex_r = 0.42 * sc.head_radius_mm
            # distance to the socket's hexagon: r * cos(angle to the nearest flat's normal)
            hexd = r * np.cos(((ang + np.pi / 6) % (np.pi / 3)) - np.pi / 6)
            socket = _smoothstep(hex_r + 0.05, hex_r - 0.05, hexd)
            rings = 1.0 + 0.25 * np.sin(2 * np.pi * r / 0.35) * _smoothstep(hex_r, hex_r + 0.5, r)
            albedo[sel] *= ((1 - 0.9 * socket) * rings)[:, None].astype(np.float32)
            gloss[sel] *= ((1 - 0.97 * socket) * rings).astype(np.float32)


def _draw_bead(
    ov: Overlay,
    near: _Near,
    rng: np.random.Generator,
    bead: Material,
    surf: _Surface,
    mask: np.ndarray,
    instance: np.ndarray,
) -> None:
    """Weld bead appearance over a seam (in place), and the missing-weld mask in its gaps."""
    half = 0.5 * ov.width_mm
    i = near.hits
    q = near.u / half  # -1..1 across the bead
    in_gap = np.zeros(len(i), dtype=bool)
    gap_defect = np.full(len(i), -1)
    for s0, s1, k in ov.gaps:
        g = (near.s >= s0) & (near.s <= s1)
        in_gap |= g
        gap_defect[g] = k
    # heat tint: straw to blue over a band around the bead's edge
    aq = np.abs(q).astype(np.float32)
    haz = _smoothstep(1.6, 1.0, aq) * _smoothstep(0.7, 1.0, aq)
    f = np.clip(aq / 1.6, 0.0, 1.0)[:, None]
    tint = (1 - f) * np.array([0.95, 0.78, 0.45], np.float32) + f * np.array(
        [0.45, 0.55, 0.95], np.float32
    )
    mix = (0.5 * haz)[:, None]
    surf.albedo[i] *= 1 - mix + mix * tint
    surf.spec[i] *= 1 - mix + mix * tint

    on = np.flatnonzero((near.dist <= half) & ~in_gap)  # rounded bead ends
    if len(on):
        j = i[on]
        qq, s = q[on], near.s[on]
        lam = 0.55 + 0.1 * rng.random()
        chevron = 0.45 * half * qq * qq
        ripple = np.sin(2 * np.pi * (s - chevron) / lam + rng.uniform(0, 2 * np.pi))
        tilt = (-1.6 * qq)[:, None] * near.across[on] + (0.35 * ripple)[:, None] * near.tangent[on]
        surf.nrm[j] = _normalize(surf.nrm[j] + tilt).astype(np.float32)
        edge = _smoothstep(1.0, 0.8, np.abs(qq))
        e3 = edge[:, None]
        rough = (1.0 + 0.12 * ripple).astype(np.float32)
        surf.albedo[j] = (1 - e3) * surf.albedo[j] + e3 * np.asarray(
            bead.albedo, np.float32
        ) * rough[:, None]
        surf.spec[j] = (1 - e3) * surf.spec[j] + e3 * np.asarray(bead.specular, np.float32)
        surf.gloss[j] = (1 - edge) * surf.gloss[j] + edge * rough
        surf.shin[j] = bead.shininess
        surf.panel_k[j] = bead.panel
        surf.panel_blur[j] = bead.panel_blur

    gap = np.flatnonzero(
        in_gap & ((np.abs(near.u) <= np.maximum(half, 0.5 * near.foot)) | near.line)
    )
    if len(gap):
        j = i[gap]
        line = _smoothstep(0.25, 0.08, np.abs(near.u[gap]))  # the unwelded joint along the centre
        surf.albedo[j] *= (1 - 0.85 * line)[:, None]
        surf.gloss[j] *= 1 - 0.9 * line
        mask[j] = MISSING_WELD
        instance[j] = gap_defect[gap] + 1


def _spot_irradiance(spot: SpotLight, pos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Irradiance at normal incidence (c,) float32 and unit directions to the light (c, 3) float32."""
    P = np.asarray(spot.position_mm, dtype=np.float32)
    axis = np.asarray(spot.target_mm, dtype=np.float64) - np.asarray(
        spot.position_mm, dtype=np.float64
    )
    axis = (axis / np.linalg.norm(axis)).astype(np.float32)
    to_light = P - pos
    d2 = _dot(to_light, to_light)
    inv = 1.0 / np.sqrt(d2)
    L = to_light * inv[:, None]
    cos_off = -(L @ axis)
    inner = np.cos(np.deg2rad(spot.cone_deg))
    outer = np.cos(np.deg2rad(spot.cone_deg + spot.softness_deg))
    cone = _smoothstep(outer, inner, cos_off)
    return cone * np.float32(spot.reference_mm**2) * (inv * inv), L


def _diffuse_irradiance(
    light: Lighting, pos: np.ndarray, n: np.ndarray, spots: list[tuple[np.ndarray, np.ndarray]]
) -> np.ndarray:
    """(c, 3) float32 irradiance from the panel and the spots (no shadows): scratch grooves.

    ``spots`` holds each spot's (irradiance, direction) at these points.
    """
    to_panel = _normalize(np.asarray(light.panel.center_mm, np.float32) - pos)
    e = light.ambient + light.panel.radiance * 0.6 * np.clip(_dot(n, to_panel), 0.0, None)
    out = np.repeat(e[:, None], 3, axis=1).astype(np.float32)
    for spot, (irr, L) in zip(light.spots, spots, strict=True):
        out += (irr * np.clip(_dot(n, L), 0.0, None))[:, None] * np.asarray(
            spot.intensity, np.float32
        )
    return out


def _spot_shadows(
    ray: Any,
    light: Lighting,
    pos: np.ndarray,
    nrm: np.ndarray,
    hit_pix: np.ndarray,
    pixel_of_hit: np.ndarray,
    w: int,
) -> list[np.ndarray]:
    """Per spot light, (c,) bool: the hit is in that light's shadow.

    Spot shadows are soft (the spots are not points) and the lens blurs them further, so
    the shadow ray of a block's top-left pixel stands for the block (2 x 2 pixels at the
    default 1296 px width, 4 x 4 at the full 2592: about 0.16 mm at the weld); pixels whose
    block corner missed the module trace their own.
    """
    b = max(1, int(round(2 * w / 1296)))
    y, x = np.divmod(hit_pix, w)
    rep = pixel_of_hit[(y - y % b) * w + (x - x % b)]
    src = np.where(rep >= 0, rep, np.arange(len(hit_pix)))
    traced = np.flatnonzero(src == np.arange(len(hit_pix)))
    slot = np.full(len(hit_pix), -1, dtype=np.int64)
    slot[traced] = np.arange(len(traced))
    where = slot[src]
    origin = pos[traced] + np.float32(0.01) * nrm[traced]
    out = []
    for spot in light.spots:
        L = _normalize(np.asarray(spot.position_mm, np.float32) - origin)
        out.append(ray.intersects_any(origin, L)[where])
    return out


def _shade(
    light: Lighting,
    pos: np.ndarray,
    view: np.ndarray,
    surf: _Surface,
    blocked: list[np.ndarray | None],
) -> np.ndarray:
    """Linear RGB radiance (c, 3) float32 of hits (``pos`` float32, module frame).

    ``blocked`` holds, per spot light, whether each hit is in its shadow (or None).
    """
    n = surf.nrm
    ndv = np.clip(_dot(n, view), 0.0, 1.0)
    # LED panel: diffuse irradiance from its centre direction, and its blurred mirror image.
    pc = np.asarray(light.panel.center_mm, dtype=np.float32)
    to_panel = _normalize(pc - pos)
    diffuse = np.float32(light.ambient) + np.float32(light.panel.radiance * 0.6) * np.clip(
        _dot(n, to_panel), 0.0, None
    )
    rad = surf.albedo * diffuse[:, None]
    refl = 2 * ndv[:, None] * n - view
    up = refl[:, 2]
    t = (pc[2] - pos[:, 2]) / np.maximum(up, np.float32(1e-4))
    qx = np.abs(pos[:, 0] - pc[0] + t * refl[:, 0])
    qy = np.abs(pos[:, 1] - pc[1] + t * refl[:, 1])
    ax, ay = light.panel.half_size_mm
    soft = np.float32(1e-3) + surf.panel_blur * t  # blur radius on the panel plane, mm
    inside = _smoothstep(ax + soft, ax - soft, qx) * _smoothstep(ay + soft, ay - soft, qy)
    inside[up <= 1e-4] = 0.0
    fresnel = 1.0 + 0.6 * (1 - ndv) ** 5
    tint = surf.spec / np.maximum(surf.spec.max(axis=1, keepdims=True), np.float32(1e-6))
    rad += (
        tint
        * (surf.gloss * surf.panel_k * np.float32(light.panel.radiance) * inside * fresnel)[:, None]
    )
    spec = surf.spec * surf.gloss[:, None]
    norm = (surf.shin + 8) / np.float32(8 * np.pi) * np.float32(0.35)
    # Spot lights: diffuse + Blinn-Phong highlight, shadowed.
    for spot, shadow in zip(light.spots, blocked, strict=True):
        irr, L = _spot_irradiance(spot, pos)
        e = irr * np.clip(_dot(n, L), 0.0, None)
        if shadow is not None:
            e[shadow] = 0.0
        H = _normalize(L + view)
        ndh = np.clip(_dot(n, H), np.float32(1e-6), 1.0)
        hl = np.exp(surf.shin * np.log(ndh)) * norm
        rad += (e[:, None] * np.asarray(spot.intensity, np.float32)) * (
            surf.albedo + spec * hl[:, None]
        )
    return rad


_VIGNETTE_CACHE: OrderedDict[bytes, np.ndarray] = OrderedDict()


def _vignette(camera: Camera, strength: float) -> np.ndarray:
    """(H, W) float32: cos^4 of the field angle times a radial lens fall-off."""
    key = _camera_key(camera) + np.float64(strength).tobytes()
    vig = _VIGNETTE_CACHE.get(key)
    if vig is None:
        w, h = camera.image_size
        K = camera.K
        xn = ((np.arange(w, dtype=np.float32) - K[0, 2]) / K[0, 0])[None, :]
        yn = ((np.arange(h, dtype=np.float32) - K[1, 2]) / K[1, 1])[:, None]
        r2 = xn * xn + yn * yn
        corner = ((w / 2) / K[0, 0]) ** 2 + ((h / 2) / K[1, 1]) ** 2
        vig = ((1.0 / (1.0 + r2)) ** 2 * (1.0 - strength * r2 / corner)).astype(np.float32)
        _VIGNETTE_CACHE[key] = vig
        while len(_VIGNETTE_CACHE) > _RAY_CACHE_SIZE:
            _VIGNETTE_CACHE.popitem(last=False)
    return vig


def camera_response(
    radiance: np.ndarray, camera: Camera, optics: Optics, rng: np.random.Generator | None
) -> np.ndarray:
    """Sensor image of a linear radiance image: exposure, vignetting, glare, blur, noise, gamma.

    Parameters
    ----------
    radiance : (H, W, 3) float32, linear (1 = saturation at ``exposure`` 1)
    camera : Camera
        Its size sets the pixel scale of the blur and glare (given for the full sensor).
    optics : Optics
    rng : numpy.random.Generator or None
        Shot and read noise; None: noise-free.

    Returns
    -------
    (H, W, 3) uint8
    """
    return _camera_response(radiance, camera, optics, camera.image_size[0] / 2592.0, rng)


def _camera_response(
    img: np.ndarray, camera: Camera, optics: Optics, scale: float, rng: np.random.Generator | None
) -> np.ndarray:
    level = img * (np.float32(optics.exposure) * _vignette(camera, optics.vignetting))[..., None]
    if optics.glare > 0:
        over = np.clip(level - 1.0, 0.0, 8.0)
        if over.any():
            h, w = over.shape[:2]
            f = 4 if min(h, w) >= 64 else 1
            small = cv2.resize(over, (max(1, w // f), max(1, h // f)), interpolation=cv2.INTER_AREA)
            small = cv2.GaussianBlur(small, (0, 0), max(optics.glare_sigma_px * scale / f, 0.5))
            level += np.float32(optics.glare) * cv2.resize(
                small, (w, h), interpolation=cv2.INTER_LINEAR
            )
    level = cv2.GaussianBlur(level, (0, 0), max(optics.blur_sigma_px * scale, 0.5))
    np.clip(level, 0.0, 1.0, out=level)
    if rng is not None:  # shot + read noise, in units of the full well
        fw = np.float32(optics.full_well_e)
        sigma = level * (1 / fw) + np.float32((optics.read_noise_e / optics.full_well_e) ** 2)
        np.sqrt(sigma, out=sigma)
        noise = rng.standard_normal(level.shape, dtype=np.float32)
        noise *= sigma
        level += noise
        np.clip(level, 0.0, 1.0, out=level)
    lut = np.round(255.0 * np.linspace(0.0, 1.0, 4096) ** (1.0 / optics.gamma)).astype(np.uint8)
    return lut[(level * np.float32(4095) + np.float32(0.5)).astype(np.uint16)]
