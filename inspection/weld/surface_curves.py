"""Curves that lie on a triangle mesh: closest points, cubic B-splines on the surface, faces crossed.

The weld paper (Sec. 3, "physically informed augmentation") models scratches and weld
anomalies as cubic B-spline curves whose control points lie on the CAD mesh, sampled with
randomised length, curvature and orientation. :func:`sample_surface_curve` does that:
it walks a heading over the surface (so the control points lie on the mesh and follow it
over edges, e.g. from a busbar top over the top-front edge onto the front face), fits the
clamped cubic B-spline to those control points, evaluates it densely and projects every
sample back onto the mesh. The same helpers place the weld seams of the CAD model and
cut the gaps of missing welds out of them.

Closest points on the mesh are computed here rather than with
``trimesh.proximity.closest_point``, which needs the optional ``rtree`` package (not a
project dependency): candidate triangles come from a scipy ``cKDTree`` over triangle
centroids with a conservative bounding-sphere test, and the exact distance from
``trimesh.triangles.closest_point``.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
import trimesh
from scipy.interpolate import BSpline
from scipy.spatial import cKDTree

__all__ = [
    "MeshSurface",
    "SurfaceCurve",
    "faces_crossed",
    "polyline_length",
    "resample_polyline",
    "sample_surface_curve",
]


def _points(value: Any, name: str) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim == 1 and arr.shape[0] == 3:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"{name} must have shape (n, 3), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} holds non-finite values")
    return arr


class SurfaceCurve(NamedTuple):
    """A curve sampled on a mesh.

    Attributes
    ----------
    points_mm : (k, 3) float64
        Samples on the mesh surface (same frame as the mesh), in order along the curve.
    triangle_ids : (k,) int64
        The mesh triangle each sample lies on.
    """

    points_mm: np.ndarray
    triangle_ids: np.ndarray


class MeshSurface:
    """Closest-point and surface-normal queries on one triangle mesh.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        Triangles in mm. Its vertex order and face order are used as given.
    vertex_normals : (n, 3) float, optional
        Smooth normals to interpolate (e.g. the analytic normals of the CAD); default the
        mesh's own area-weighted vertex normals.
    """

    def __init__(self, mesh: trimesh.Trimesh, vertex_normals: Any | None = None) -> None:
        self.mesh = mesh
        self.triangles = np.asarray(mesh.triangles, dtype=np.float64)  # (m, 3, 3)
        if len(self.triangles) == 0:
            raise ValueError("MeshSurface: the mesh has no triangles")
        self.centroids = self.triangles.mean(axis=1)
        self.radii = np.linalg.norm(self.triangles - self.centroids[:, None, :], axis=2).max(axis=1)
        self._tree = cKDTree(self.centroids)
        # Triangles grouped by size (bounding-sphere radius within a factor 2), one tree
        # each, so that a few large triangles do not widen every candidate search.
        level = np.floor(np.log2(np.maximum(self.radii, 1e-6))).astype(int)
        self._groups = []
        for lv in np.unique(level):
            idx = np.flatnonzero(level == lv)
            self._groups.append((idx, cKDTree(self.centroids[idx]), float(self.radii[idx].max())))
        if vertex_normals is None:
            vn = np.asarray(mesh.vertex_normals, dtype=np.float64)
        else:
            vn = _points(vertex_normals, "vertex_normals")
            if len(vn) != len(mesh.vertices):
                raise ValueError(
                    f"vertex_normals has {len(vn)} rows but the mesh has {len(mesh.vertices)} vertices"
                )
        self.vertex_normals = vn
        self.face_normals = np.asarray(mesh.face_normals, dtype=np.float64)
        self._ray = None

    @property
    def ray(self) -> Any:
        """A ``trimesh.ray.ray_pyembree.RayMeshIntersector`` of the mesh (built on first use)."""
        if self._ray is None:
            from trimesh.ray.ray_pyembree import RayMeshIntersector

            self._ray = RayMeshIntersector(self.mesh)
        return self._ray

    def closest(self, points_mm: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The closest surface point of each query point.

        Parameters
        ----------
        points_mm : (n, 3) float, mesh frame, mm

        Returns
        -------
        closest : (n, 3) float64
        distance : (n,) float64, mm
        triangle_ids : (n,) int64
        """
        pts = _points(points_mm, "points_mm")
        n = len(pts)
        if n == 0:
            return np.zeros((0, 3)), np.zeros(0), np.zeros(0, dtype=np.int64)
        # Upper bound from the few triangles with the nearest centroids.
        k = min(8, len(self.centroids))
        _, near = self._tree.query(pts, k=k)
        near = np.asarray(near).reshape(n, k)
        cand_p = np.repeat(np.arange(n), k)
        cand_t = near.ravel()
        best = self._pair_distance(pts, cand_p, cand_t)[1].reshape(n, k).min(axis=1)
        # Every triangle whose bounding sphere comes closer than the bound is a candidate.
        cps, cts = [], []
        for idx, tree, rmax in self._groups:
            lists = tree.query_ball_point(pts, best + rmax + 1e-9)
            counts = np.fromiter((len(c) for c in lists), dtype=np.int64, count=n)
            cps.append(np.repeat(np.arange(n), counts))
            cts.append(
                idx[
                    np.fromiter(
                        (t for c in lists for t in c), dtype=np.int64, count=int(counts.sum())
                    )
                ]
            )
        cand_p = np.concatenate(cps)
        cand_t = np.concatenate(cts)
        keep = (
            np.linalg.norm(pts[cand_p] - self.centroids[cand_t], axis=1) - self.radii[cand_t]
            <= best[cand_p] + 1e-9
        )
        cand_p, cand_t = cand_p[keep], cand_t[keep]
        foot, dist = self._pair_distance(pts, cand_p, cand_t)
        order = np.lexsort((cand_t, dist, cand_p))  # per point: smallest distance first
        first = order[np.r_[0, np.flatnonzero(np.diff(cand_p[order])) + 1]]
        return foot[first], dist[first], cand_t[first]

    def _pair_distance(
        self, pts: np.ndarray, cand_p: np.ndarray, cand_t: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        foot = trimesh.triangles.closest_point(self.triangles[cand_t], pts[cand_p])
        return foot, np.linalg.norm(foot - pts[cand_p], axis=1)

    def normals_at(self, points_mm: Any, triangle_ids: Any) -> np.ndarray:
        """Interpolated (smooth) unit normals at surface points on the given triangles.

        Parameters
        ----------
        points_mm : (n, 3) float
            Points on the triangles.
        triangle_ids : (n,) int

        Returns
        -------
        (n, 3) float64 unit normals.
        """
        pts = _points(points_mm, "points_mm")
        tri = np.asarray(triangle_ids, dtype=np.int64)
        bary = trimesh.triangles.points_to_barycentric(self.triangles[tri], pts)
        vn = self.vertex_normals[self.mesh.faces[tri]]  # (n, 3, 3)
        nrm = np.einsum("nk,nkd->nd", bary, vn)
        length = np.linalg.norm(nrm, axis=1, keepdims=True)
        bad = length[:, 0] < 1e-9
        nrm[bad] = self.face_normals[tri[bad]]
        length[bad] = 1.0
        return nrm / length

    def covered(self, points_mm: Any, normals: Any) -> np.ndarray:
        """Whether each surface point is hidden inside another body of the mesh.

        A point is covered when the first surface its outward normal ray meets is seen
        from behind (the ray leaves through a back face): e.g. the housing top under a
        busbar, or the front face under a busbar tab.

        Parameters
        ----------
        points_mm : (n, 3) float
        normals : (n, 3) float, unit outward normals at the points

        Returns
        -------
        (n,) bool
        """
        pts = _points(points_mm, "points_mm")
        nrm = _points(normals, "normals")
        if len(pts) == 0:
            return np.zeros(0, dtype=bool)
        tri = self.ray.intersects_first(pts + 1e-3 * nrm, nrm)
        hit = tri >= 0
        out = np.zeros(len(pts), dtype=bool)
        out[hit] = np.einsum("nd,nd->n", self.face_normals[tri[hit]], nrm[hit]) > 0
        return out


def polyline_length(points_mm: Any) -> float:
    """Arc length of a polyline, mm. ``points_mm``: (k, 3) float."""
    pts = _points(points_mm, "points_mm")
    return float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum())


def _arc(pts: np.ndarray) -> np.ndarray:
    return np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))]


def resample_polyline(points_mm: Any, step_mm: float) -> np.ndarray:
    """Resample a polyline at (nearly) equal arc-length steps, endpoints kept.

    Parameters
    ----------
    points_mm : (k, 3) float
    step_mm : float
        Largest step; the steps are equal and at most this.

    Returns
    -------
    (j, 3) float64, j >= 2 (for a polyline of non-zero length).
    """
    pts = _points(points_mm, "points_mm")
    if step_mm <= 0:
        raise ValueError(f"step_mm must be > 0, got {step_mm}")
    s = _arc(pts)
    if len(pts) < 2 or s[-1] == 0:
        return pts.copy()
    n = max(1, int(np.ceil(s[-1] / step_mm - 1e-9)))
    si = np.linspace(0.0, s[-1], n + 1)
    return np.column_stack([np.interp(si, s, pts[:, d]) for d in range(3)])


def faces_crossed(
    points_mm: Any,
    triangle_ids: Any,
    triangle_face: Any,
    face_names: Any,
    *,
    min_run_mm: float = 0.2,
) -> list[str]:
    """The CAD faces a curve crosses, in order, without repeats of consecutive faces.

    Runs shorter than ``min_run_mm`` of arc length (a curve grazing a face boundary)
    are dropped, unless the curve has no longer run.

    Parameters
    ----------
    points_mm : (k, 3) float
        Curve samples in order.
    triangle_ids : (k,) int
        Triangle of each sample.
    triangle_face : (m,) int
        CAD face index of each mesh triangle.
    face_names : sequence of str
    min_run_mm : float

    Returns
    -------
    list of str
    """
    pts = _points(points_mm, "points_mm")
    tri = np.asarray(triangle_ids, dtype=np.int64)
    if len(tri) != len(pts):
        raise ValueError(f"triangle_ids has {len(tri)} entries for {len(pts)} points")
    if len(pts) == 0:
        return []
    face = np.asarray(triangle_face)[tri]
    seg = np.r_[np.linalg.norm(np.diff(pts, axis=0), axis=1), 0.0]
    starts = np.r_[0, np.flatnonzero(np.diff(face)) + 1]
    ends = np.r_[starts[1:], len(face)]
    runs = [(int(face[a]), float(seg[a:b].sum())) for a, b in zip(starts, ends, strict=True)]
    longest = max(length for _, length in runs)
    kept = [f for f, length in runs if length >= min(min_run_mm, longest)]
    out: list[int] = []
    for f in kept:
        if not out or out[-1] != f:
            out.append(f)
    names = list(face_names)
    return [names[f] for f in out]


def _rotate_about(v: np.ndarray, axis: np.ndarray, angle: float) -> np.ndarray:
    """Rodrigues rotation of vector ``v`` about unit ``axis``."""
    c, s = np.cos(angle), np.sin(angle)
    return v * c + np.cross(axis, v) * s + axis * (axis @ v) * (1 - c)


def _tangent(normal: np.ndarray, heading: np.ndarray) -> np.ndarray | None:
    t = heading - (heading @ normal) * normal
    length = np.linalg.norm(t)
    return None if length < 1e-9 else t / length


def _clamped_bspline(control: np.ndarray, degree: int = 3) -> BSpline:
    """Clamped uniform cubic B-spline with the given control (de Boor) points."""
    n = len(control)
    k = min(degree, n - 1)
    inner = np.linspace(0.0, 1.0, n - k + 1)
    knots = np.r_[np.zeros(k), inner, np.ones(k)]
    return BSpline(knots, control, k)


def sample_surface_curve(
    mesh: trimesh.Trimesh | MeshSurface,
    rng: np.random.Generator,
    *,
    length_mm: float,
    curvature: float,
    start: Any | None = None,
    direction: Any | None = None,
    triangles: Any | None = None,
    n_control: int | None = None,
    step_mm: float = 0.05,
    walk_step_mm: float = 0.25,
) -> SurfaceCurve:
    """A cubic B-spline curve on the mesh surface (the weld paper's synthetic defects, Sec. 3).

    A heading is walked over the surface in small steps (each step projected back onto
    the mesh and the heading carried into the new tangent plane, so the walk follows the
    surface over edges and fillets) while turning at ``curvature``. Control points are
    taken at equal arc length along the walk, a clamped cubic B-spline is fitted to them,
    evaluated every ``step_mm`` and projected onto the mesh. The walk stops early where
    it would run under another body (a busbar, a tab) or off an open mesh boundary, so
    the curve can be shorter than ``length_mm``; it is never longer.

    Parameters
    ----------
    mesh : trimesh.Trimesh or MeshSurface
        Surface in mm (a :class:`MeshSurface` reuses its search structures).
    rng : numpy.random.Generator
        Draws the start and direction when they are not given.
    length_mm : float
        Requested arc length, mm (> 0).
    curvature : float
        Signed turning rate of the heading in the tangent plane, 1/mm (positive turns
        counter-clockwise seen from outside the surface). 0 gives a straight (geodesic-like)
        curve.
    start : (3,) float, optional
        Start point (projected onto the mesh). Default: a random point, area-weighted,
        on ``triangles`` (or the whole mesh).
    direction : (3,) float, optional
        Initial heading (projected into the tangent plane). Default: random.
    triangles : (j,) int, optional
        Triangles to draw a random start from.
    n_control : int, optional
        Number of control points; default about one per 2 mm, at least 4.
    step_mm : float
        Spacing of the returned samples, mm.
    walk_step_mm : float
        Step of the surface walk, mm; smaller follows tight fillets more closely.

    Returns
    -------
    SurfaceCurve
        ``points_mm`` (k, 3) on the surface and ``triangle_ids`` (k,).

    Raises
    ------
    ValueError
        Non-positive length or steps, a direction normal to the surface at the start.
    """
    if not length_mm > 0:
        raise ValueError(f"length_mm must be > 0, got {length_mm}")
    if not (step_mm > 0 and walk_step_mm > 0):
        raise ValueError("step_mm and walk_step_mm must be > 0")
    surf = mesh if isinstance(mesh, MeshSurface) else MeshSurface(mesh)

    if start is None:
        pool = np.arange(len(surf.triangles)) if triangles is None else np.asarray(triangles)
        if len(pool) == 0:
            raise ValueError("sample_surface_curve: 'triangles' is empty; nothing to start on")
        area = np.asarray(surf.mesh.area_faces)[pool]
        for _ in range(100):  # draw until the start is on an exposed surface
            tri0 = int(rng.choice(pool, p=area / area.sum()))
            a, b = rng.random(2)
            if a + b > 1:
                a, b = 1 - a, 1 - b
            v = surf.triangles[tri0]
            p0 = v[0] + a * (v[1] - v[0]) + b * (v[2] - v[0])
            normal = surf.normals_at(p0[None], [tri0])[0]
            if not surf.covered(p0[None], normal[None])[0]:
                break
        else:
            raise ValueError("sample_surface_curve: every start drawn on 'triangles' is covered")
        p = p0
    else:
        p0 = _points(start, "start")[0]
        p, _, tri = surf.closest(p0)
        p, tri0 = p[0], int(tri[0])
        normal = surf.normals_at(p[None], [tri0])[0]
        if surf.covered(p[None], normal[None])[0]:
            raise ValueError(
                f"sample_surface_curve: start {np.round(p0, 3).tolist()} is on a covered surface "
                "(e.g. under a busbar)"
            )
    if direction is None:
        heading = _tangent(normal, rng.normal(size=3))
        while heading is None:  # pragma: no cover - measure-zero event
            heading = _tangent(normal, rng.normal(size=3))
    else:
        heading = _tangent(normal, _points(direction, "direction")[0])
        if heading is None:
            raise ValueError(
                "sample_surface_curve: direction is normal to the surface at the start"
            )

    # Walk the surface.
    target = 1.05 * length_mm  # the B-spline cuts corners: walk a little further, trim later
    walk = [p]
    walked = 0.0
    while walked < target:
        h = min(walk_step_mm, target - walked)
        q, _, qt = surf.closest(p + h * heading)
        q, qt = q[0], int(qt[0])
        moved = np.linalg.norm(q - p)
        if moved < 0.2 * h:  # stuck (open boundary or a concave corner)
            break
        qn = surf.normals_at(q[None], [qt])[0]
        if surf.covered(q[None], qn[None])[0]:
            break
        new_heading = _tangent(qn, q - p)
        if new_heading is None:
            break
        heading = _rotate_about(new_heading, qn, curvature * moved)
        walked += moved
        p = q
        walk.append(p)
    walk_pts = np.asarray(walk)
    if len(walk_pts) < 2:
        raise ValueError(
            "sample_surface_curve: could not walk away from the start point "
            f"{np.round(p0, 3).tolist()} (a boundary or a covered surface)"
        )

    # Control points at equal arc length along the walk; clamped cubic B-spline.
    s = _arc(walk_pts)
    if n_control is None:
        n_control = max(4, int(np.ceil(s[-1] / 2.0)) + 1)
    n_control = max(2, min(int(n_control), len(walk_pts)))
    sc = np.linspace(0.0, s[-1], n_control)
    control = np.column_stack([np.interp(sc, s, walk_pts[:, d]) for d in range(3)])
    control, _, _ = surf.closest(control)
    spline = _clamped_bspline(control)
    u = np.linspace(0.0, 1.0, max(8, int(np.ceil(4 * s[-1] / step_mm)) + 1))
    dense = spline(u)
    dense = resample_polyline(dense, step_mm)
    pts, _, tri = surf.closest(dense)

    # Trim to the requested length.
    arc = _arc(pts)
    if arc[-1] > length_mm:
        last = int(np.searchsorted(arc, length_mm, side="right"))
        frac = (length_mm - arc[last - 1]) / max(arc[last] - arc[last - 1], 1e-12)
        end = pts[last - 1] + frac * (pts[last] - pts[last - 1])
        end_p, _, end_t = surf.closest(end)
        pts = np.vstack([pts[:last], end_p])
        tri = np.r_[tri[:last], end_t]
    return SurfaceCurve(pts, tri.astype(np.int64))
