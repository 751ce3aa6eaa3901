"""Rays against the CAD mesh: first hits with their CAD face, visibility between views.

The weld paper (Sec. 3) lifts every skeleton pixel by intersecting its back-projected
ray, Eq. (2) (:func:`inspection.weld.camera.pixel_rays`), with the module's CAD mesh.
Embree (through ``trimesh.ray.ray_pyembree.RayMeshIntersector``) finds the first
triangle each ray meets; Embree works in float32, so the hit point is then recomputed
exactly in float64 on that triangle (Moller-Trumbore), which makes projecting a hit back
into the camera reproduce its pixel to ~1e-9 px.

:class:`CadSurface` holds one CAD mesh with its named faces and builds the Embree scene
and the closest-point index once, on first use. It is pure (no file I/O); callers that
inspect many captures keep one per CAD id (``linesight.weld_inspector`` caches them per
process).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from inspection.weld.camera import Camera
from inspection.weld.lifting._arrays import as_points, unit
from inspection.weld.surface_curves import MeshSurface, faces_crossed

__all__ = ["CadSeam", "CadSurface", "RayHits", "cast_rays"]

_PARALLEL_EPS = 1e-12


@dataclass(frozen=True)
class RayHits:
    """First intersections of rays with the CAD mesh.

    Attributes
    ----------
    points_mm : (n, 3) float64, module frame
        Hit points; NaN where the ray missed the mesh.
    triangle_ids : (n,) int64
        Mesh triangle hit; -1 where the ray missed.
    distance_mm : (n,) float64
        Distance from the ray origin to the hit along the (unit) direction; NaN on a miss.
    normals : (n, 3) float64
        Unit outward normal of the hit triangle; NaN on a miss.
    cos_incidence : (n,) float64
        ``|d . n|``: 1 looking straight at the surface, 0 at grazing incidence; NaN on a miss.
    """

    points_mm: np.ndarray
    triangle_ids: np.ndarray
    distance_mm: np.ndarray
    normals: np.ndarray
    cos_incidence: np.ndarray

    @property
    def hit(self) -> np.ndarray:
        """(n,) bool: the ray met the mesh."""
        return self.triangle_ids >= 0

    def __len__(self) -> int:
        return len(self.triangle_ids)


@dataclass(frozen=True, eq=False)
class CadSeam:
    """A weld seam of the CAD: id, centre line ``polyline_mm`` (k, 3) float64 (module frame)
    and bead ``width_mm``."""

    seam_id: str
    polyline_mm: np.ndarray
    width_mm: float


class CadSurface:
    """A CAD mesh (module frame, mm) with named faces, ready for ray and closest-point queries.

    Parameters
    ----------
    vertices : (n, 3) float
        Mesh vertices, mm, module frame.
    faces : (m, 3) int
        Vertex indices of each triangle (counter-clockwise seen from outside).
    triangle_face : (m,) int
        Index into ``face_names`` of each triangle (archive-v1 ``triangle_face``).
    face_names : sequence of str
    cad_id : str
        For messages.
    seams : sequence of CadSeam, optional
        The weld seams (archive-v1 ``weld_seams``).

    Raises
    ------
    ValueError
        Wrong shapes, an empty mesh, vertex indices out of range, or ``triangle_face``
        of the wrong length or with indices outside ``face_names``.
    """

    def __init__(
        self,
        vertices: Any,
        faces: Any,
        triangle_face: Any,
        face_names: Any,
        *,
        cad_id: str = "cad",
        seams: Any = (),
    ) -> None:
        self.cad_id = str(cad_id)
        v = as_points(vertices, 3, f"{self.cad_id}: vertices")
        f = np.asarray(faces, dtype=np.int64)
        if f.ndim != 2 or f.shape[1] != 3 or len(f) == 0:
            raise ValueError(
                f"{self.cad_id}: faces must have shape (m, 3) with m > 0, got {f.shape}"
            )
        if f.min() < 0 or f.max() >= len(v):
            raise ValueError(
                f"{self.cad_id}: faces index vertices outside 0..{len(v) - 1} "
                f"(found {f.min()}..{f.max()})"
            )
        tf = np.asarray(triangle_face, dtype=np.int64)
        names = tuple(str(n) for n in face_names)
        if tf.shape != (len(f),):
            raise ValueError(
                f"{self.cad_id}: triangle_face has {tf.size} entries for {len(f)} triangles"
            )
        if tf.min() < 0 or tf.max() >= len(names):
            raise ValueError(
                f"{self.cad_id}: triangle_face indices must lie in 0..{len(names) - 1}"
            )
        for arr in (v, f, tf):
            arr.setflags(write=False)
        self._memo: dict[Any, Any] = {}
        self.vertices = v
        self.faces = f
        self.triangle_face = tf
        self.face_names = names
        self.seams = tuple(
            CadSeam(
                str(sm.seam_id),
                as_points(sm.polyline_mm, 3, f"{self.cad_id}: seam {sm.seam_id}"),
                float(sm.width_mm),
            )
            for sm in seams
        )

    @classmethod
    def from_cad_model(cls, cad: Any) -> CadSurface:
        """From an archive :class:`inspection.io.archive.CadModel` (``vertices``, ``faces``,
        ``triangle_face``, ``face_names``, ``cad_id`` and the seams of ``info.weld_seams``)."""
        seams = [
            CadSeam(s.seam_id, np.asarray(s.polyline_mm, dtype=np.float64), float(s.width_mm))
            for s in getattr(getattr(cad, "info", None), "weld_seams", [])
        ]
        return cls(
            cad.vertices,
            cad.faces,
            cad.triangle_face,
            cad.face_names,
            cad_id=cad.cad_id,
            seams=seams,
        )

    def __repr__(self) -> str:
        return f"CadSurface({self.cad_id!r}, {len(self.faces)} triangles, {len(self.face_names)} faces)"

    # ------------------------------------------------------------------ cached
    @cached_property
    def mesh(self) -> trimesh.Trimesh:
        """The triangles as a ``trimesh.Trimesh`` (``process=False``: order kept)."""
        return trimesh.Trimesh(
            vertices=self.vertices, faces=self.faces, process=False, validate=False
        )

    @cached_property
    def triangles(self) -> np.ndarray:
        """(m, 3, 3) float64 corner coordinates of every triangle."""
        return self.vertices[self.faces]

    @cached_property
    def face_normals(self) -> np.ndarray:
        """(m, 3) float64 unit normals from the winding (counter-clockwise = outward)."""
        t = self.triangles
        return unit(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]))

    @cached_property
    def intersector(self) -> Any:
        """The Embree scene (``RayMeshIntersector``), built on first use."""
        from trimesh.ray.ray_pyembree import RayMeshIntersector

        return RayMeshIntersector(self.mesh)

    @cached_property
    def triangle_body(self) -> np.ndarray:
        """(m,) int64: the rigid part each triangle belongs to, numbered from 0.

        Parts are the mesh's connected pieces, joined where two pieces share an edge's
        worth of coincident vertices (at least 3 within 1 um: a busbar's end caps are
        meshed apart from its top but are the same part; a part merely resting on another,
        a busbar on the housing, shares at most a stray vertex). Parts move rigidly in the
        fixture, each with its own placement tolerance, and their outlines are the
        contrast edges of the image (:mod:`.edges`).
        """
        comp = np.asarray(
            trimesh.graph.connected_component_labels(
                self.mesh.face_adjacency, node_count=len(self.faces)
            ),
            dtype=np.int64,
        )
        vert = np.full(len(self.vertices), -1, dtype=np.int64)
        vert[self.faces.ravel()] = np.repeat(comp, 3)
        pairs = cKDTree(self.vertices).query_pairs(1e-3, output_type="ndarray")
        if len(pairs):
            a, b = vert[pairs[:, 0]], vert[pairs[:, 1]]
            keep = (a != b) & (a >= 0) & (b >= 0)
            if keep.any():
                lo, hi = np.minimum(a[keep], b[keep]), np.maximum(a[keep], b[keep])
                edges, counts = np.unique(np.column_stack([lo, hi]), axis=0, return_counts=True)
                parent = np.arange(comp.max() + 1)

                def find(i: int) -> int:
                    while parent[i] != i:
                        parent[i] = parent[parent[i]]
                        i = parent[i]
                    return i

                for (i, j), c in zip(edges, counts, strict=True):
                    if c >= 3:
                        ri, rj = find(int(i)), find(int(j))
                        parent[max(ri, rj)] = min(ri, rj)
                comp = np.array([find(int(c)) for c in comp], dtype=np.int64)
        _, first = np.unique(comp, return_index=True)
        order = np.argsort(first)
        relabel = np.empty(comp.max() + 1, dtype=np.int64)
        relabel[np.unique(comp)[order]] = np.arange(len(order))
        out = relabel[comp]
        out.setflags(write=False)
        return out

    @cached_property
    def closest_index(self) -> MeshSurface:
        """Closest-point queries (:class:`inspection.weld.surface_curves.MeshSurface`)."""
        return MeshSurface(self.mesh)

    def memo(self, key: Any, compute: Any) -> Any:
        """``compute()`` once per ``key`` for this CAD (results that depend only on the CAD
        and a camera, e.g. the seams' projections); a small bounded cache."""
        if key not in self._memo:
            if len(self._memo) >= 64:
                self._memo.pop(next(iter(self._memo)))
            self._memo[key] = compute()
        return self._memo[key]

    # ------------------------------------------------------------------ queries
    def cast(self, origins: Any, directions: Any) -> RayHits:
        """First hit of each ray on the mesh (see :func:`cast_rays`)."""
        return cast_rays(self, origins, directions)

    def cast_from_camera(self, pixels: Any, camera: Camera) -> RayHits:
        """First hits of the rays through raw pixels of ``camera`` (weld paper Eq. 2).

        Parameters
        ----------
        pixels : (n, 2) float
            Raw (distorted) pixel coordinates ``[x, y]``.
        camera : Camera
        """
        from inspection.weld.camera import pixel_rays

        origins, directions = pixel_rays(pixels, camera)
        return cast_rays(self, origins, directions)

    def visible_from(
        self, points_mm: Any, center_mm: Any, *, tolerance_mm: float = 0.05
    ) -> np.ndarray:
        """Whether each surface point is seen, unoccluded, from a camera centre.

        A point is visible when the ray from ``center_mm`` towards it first meets the mesh
        within ``tolerance_mm`` of the point (so the point itself is the first thing the
        camera sees along that line of sight) and on a triangle facing the camera.

        Parameters
        ----------
        points_mm : (n, 3) float
            Points on the mesh surface, module frame.
        center_mm : (3,) float
            Camera centre, module frame.
        tolerance_mm : float

        Returns
        -------
        (n,) bool
        """
        pts = as_points(points_mm, 3, "points_mm")
        c = as_points(center_mm, 3, "center_mm")[0]
        if len(pts) == 0:
            return np.zeros(0, dtype=bool)
        d = pts - c
        dist = np.linalg.norm(d, axis=1)
        hits = self.cast(np.broadcast_to(c, pts.shape), d / np.maximum(dist, 1e-12)[:, None])
        ok = hits.hit & (np.abs(hits.distance_mm - dist) <= tolerance_mm)
        return ok

    def nearest(self, points_mm: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Closest mesh point, distance (mm) and triangle id of each query point."""
        return self.closest_index.closest(as_points(points_mm, 3, "points_mm"))

    def faces_along(
        self, points_mm: Any, triangle_ids: Any | None = None, *, min_run_mm: float = 0.5
    ) -> list[str]:
        """CAD faces a curve crosses, in order (short grazing runs dropped).

        Parameters
        ----------
        points_mm : (k, 3) float
            Curve samples in order.
        triangle_ids : (k,) int, optional
            Triangle of each sample; default the nearest triangle.
        min_run_mm : float
            Runs over a face shorter than this arc length are not listed.
        """
        pts = as_points(points_mm, 3, "points_mm")
        if len(pts) == 0:
            return []
        tri = self.nearest(pts)[2] if triangle_ids is None else np.asarray(triangle_ids)
        return faces_crossed(pts, tri, self.triangle_face, self.face_names, min_run_mm=min_run_mm)


def cast_rays(surface: CadSurface, origins: Any, directions: Any) -> RayHits:
    """First intersection of each ray with the CAD mesh, exact in float64.

    Embree finds the first triangle (float32); the hit is then recomputed on that triangle
    in float64 (Moller-Trumbore), so it lies on the triangle's plane to ~1e-12 mm.

    Parameters
    ----------
    surface : CadSurface
    origins : (n, 3) float, module frame, mm
    directions : (n, 3) float, module frame
        Need not be unit length; they are normalised.

    Returns
    -------
    RayHits
    """
    o = as_points(origins, 3, "origins")
    d = unit(as_points(directions, 3, "directions"))
    if len(o) != len(d):
        raise ValueError(f"origins ({len(o)}) and directions ({len(d)}) must have the same length")
    n = len(o)
    pts = np.full((n, 3), np.nan)
    dist = np.full(n, np.nan)
    nrm = np.full((n, 3), np.nan)
    cos = np.full(n, np.nan)
    if n == 0:
        return RayHits(pts, np.zeros(0, dtype=np.int64), dist, nrm, cos)
    tri = np.asarray(surface.intersector.intersects_first(o, d), dtype=np.int64)
    hit = np.flatnonzero(tri >= 0)
    if len(hit):
        t = surface.triangles[tri[hit]]
        lam = _moller_trumbore(o[hit], d[hit], t)
        ok = np.isfinite(lam)
        tri[hit[~ok]] = -1
        hit, lam = hit[ok], lam[ok]
        pts[hit] = o[hit] + lam[:, None] * d[hit]
        dist[hit] = lam
        nrm[hit] = surface.face_normals[tri[hit]]
        cos[hit] = np.abs(np.einsum("ij,ij->i", d[hit], nrm[hit]))
    return RayHits(pts, tri, dist, nrm, cos)


def _moller_trumbore(o: np.ndarray, d: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """Distance along each ray to the plane of its triangle (float64); NaN when parallel.

    The barycentric test is not applied: Embree already chose the triangle, and a hit
    on its edge may fall a hair outside in float64.
    """
    e1 = tri[:, 1] - tri[:, 0]
    e2 = tri[:, 2] - tri[:, 0]
    p = np.cross(d, e2)
    det = np.einsum("ij,ij->i", e1, p)
    tvec = o - tri[:, 0]
    q = np.cross(tvec, e1)
    with np.errstate(divide="ignore", invalid="ignore"):
        lam = np.einsum("ij,ij->i", e2, q) / det
    lam[np.abs(det) < _PARALLEL_EPS] = np.nan
    return lam
