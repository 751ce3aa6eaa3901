"""A parametric battery-module CAD: housing, busbars, screws and weld seams, as one mesh.

Module frame (mm): ``x`` along the module length (left face ``x = 0``, right face
``x = length``), ``y`` from the front face (``y = 0``) to the back face (``y = depth``),
``z`` up from the bottom (``z = 0``) to the top face (``z = height``). The dual-view station
looks at the top-front edge (``y = 0, z = height``).

The model, every part built from analytic surfaces so that the normals are exact:

* **housing**: a box with rounded edges and corners (radius ``edge_radius_mm``). Each
  fillet is split along its bisector between the two faces it joins, so the faces are
  ``top``, ``front``, ``back``, ``left``, ``right``, ``bottom`` and the surface is
  continuous (tangent-continuous) over every edge.
* **busbars** on the top face, running along ``y``: flat ones that end on the top face,
  and terminal busbars that wrap over the top-front edge (bend radius = the housing's
  fillet radius) and run down the front face as a tab. Each busbar ``busbar_k`` has the
  faces ``busbar_k`` (its top surface, on the top of the module), ``busbar_k_front`` (the
  outer surface of its tab, wrapping busbars only) and ``busbar_k_side`` (its side walls,
  edge fillets and end faces). The contact face under a busbar is never visible and is not
  modelled.
* **screws**: domed heads (a spherical cap) on the top and front faces, ``screw_k``: bright
  round metal heads that look like weld spots, a classic false-positive source.
* **weld seams**: laser seams on the busbars. Terminal seams (across a flat busbar) and lap
  seams (along it) stay on one face; the twin seams of a wrapping busbar run over the
  bend from ``busbar_k`` onto ``busbar_k_front``. Seams are polylines on the mesh surface
  (mid-line of the bead) with a bead width.

:func:`as_built` turns the nominal model into the physical module of one capture: a rigid
fixture pose error and per-busbar placement tolerances.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import cached_property
from typing import Any

import numpy as np
import trimesh

from inspection.weld.surface_curves import MeshSurface, faces_crossed, resample_polyline

__all__ = [
    "AsBuiltModule",
    "BusbarSpec",
    "ModuleCad",
    "ModuleParams",
    "ScrewSpec",
    "SeamSpec",
    "Screw",
    "WeldSeam",
    "as_built",
    "default_module_params",
    "make_module_cad",
    "random_pose",
]

HOUSING = "housing"


# --------------------------------------------------------------------------- parameters
@dataclass(frozen=True)
class BusbarSpec:
    """One busbar on the top face, running along ``y`` (mm, module frame).

    Parameters
    ----------
    name : str
        Also the name of its top face (``busbar_1``).
    x_center_mm, width_mm : float
        Position and width across the module (along ``x``).
    y_back_mm : float
        Where the busbar ends towards the back.
    y_front_mm : float or None
        Where a flat busbar ends towards the front; ``None`` for a terminal busbar that wraps
        over the top-front edge.
    tab_drop_mm : float
        How far a wrapping busbar's tab runs down the front face, from the top face.
    thickness_mm : float
    edge_radius_mm : float
        Fillet radius of its long top edges.
    """

    name: str
    x_center_mm: float
    width_mm: float
    y_back_mm: float
    y_front_mm: float | None = None
    tab_drop_mm: float = 30.0
    thickness_mm: float = 2.0
    edge_radius_mm: float = 0.4

    @property
    def wraps(self) -> bool:
        return self.y_front_mm is None


@dataclass(frozen=True)
class ScrewSpec:
    """A domed screw head. ``position_mm`` is the centre of its base on the housing surface."""

    name: str
    position_mm: tuple[float, float, float]
    axis: tuple[float, float, float] = (0.0, 0.0, 1.0)
    head_radius_mm: float = 3.2
    head_height_mm: float = 1.6


@dataclass(frozen=True)
class SeamSpec:
    """A weld seam drawn on a busbar's outer surface.

    ``path_uv_mm`` are points ``(u, p)`` in the busbar's surface coordinates: ``u`` across
    the busbar from its centre line (mm, along ``x``), ``p`` arc length along the busbar's
    contact path from its back end (mm). The seam is the straight ``(u, p)`` interpolation,
    mapped onto the outer surface.
    """

    seam_id: str
    busbar: str
    path_uv_mm: tuple[tuple[float, float], ...]
    width_mm: float
    kind: str = "lap"


@dataclass(frozen=True)
class ModuleParams:
    """Parameters of the parametric module (mm)."""

    cad_id: str = "module-m12-v1"
    model: str = "M12"
    length_mm: float = 200.0
    depth_mm: float = 130.0
    height_mm: float = 108.0
    edge_radius_mm: float = 2.0
    busbars: tuple[BusbarSpec, ...] = ()
    screws: tuple[ScrewSpec, ...] = ()
    seams: tuple[SeamSpec, ...] = ()
    coarse_mm: float = 10.0
    fillet_steps: int = 8
    bend_steps: int = 24


def default_module_params() -> ModuleParams:
    """The "M12" module of the simulated station: four busbars, five screws, eight seams.

    Busbars 1 and 4 are flat interconnect busbars with a terminal seam across and a lap
    seam along each; busbars 2 and 3 are terminal busbars wrapping over the top-front
    edge, each with twin seams that run from the top over the bend down the tab.
    """
    H = 108.0
    w = 14.0
    busbars = (
        BusbarSpec("busbar_1", 62.0, w, y_back_mm=60.0, y_front_mm=6.0),
        BusbarSpec("busbar_2", 86.0, w, y_back_mm=54.0, tab_drop_mm=30.0),
        BusbarSpec("busbar_3", 114.0, w, y_back_mm=54.0, tab_drop_mm=30.0),
        BusbarSpec("busbar_4", 138.0, w, y_back_mm=60.0, y_front_mm=6.0),
    )
    r, t = 2.0, 2.0
    # Arc length along a wrapping busbar's path: top run (54 - r), bend (pi r / 2), tab.
    top_run = 54.0 - r
    bend = np.pi * r / 2
    p_edge = top_run + bend / 2  # the top-front edge (fillet bisector)

    def wrap_seam(sid: str, bus: str, u: float) -> SeamSpec:
        return SeamSpec(sid, bus, ((u, p_edge - 24.0), (u, p_edge + 20.0)), 2.5, "lap")

    seams = (
        SeamSpec("S1", "busbar_1", ((-4.5, 42.0), (4.5, 42.0)), 2.5, "terminal"),
        SeamSpec("S2", "busbar_1", ((0.0, 8.0), (0.0, 34.0)), 2.5, "lap"),
        wrap_seam("S3", "busbar_2", -3.2),
        wrap_seam("S4", "busbar_2", 3.2),
        wrap_seam("S5", "busbar_3", -3.2),
        wrap_seam("S6", "busbar_3", 3.2),
        SeamSpec("S7", "busbar_4", ((-4.5, 42.0), (4.5, 42.0)), 2.5, "terminal"),
        SeamSpec("S8", "busbar_4", ((0.0, 8.0), (0.0, 34.0)), 2.5, "lap"),
    )
    screws = (
        ScrewSpec("screw_1", (74.0, 24.0, H)),
        ScrewSpec("screw_2", (100.0, 30.0, H)),
        ScrewSpec("screw_3", (126.0, 24.0, H)),
        ScrewSpec("screw_4", (100.0, 0.0, H - 18.0), axis=(0.0, -1.0, 0.0)),
        ScrewSpec("screw_5", (62.0, 0.0, H - 24.0), axis=(0.0, -1.0, 0.0)),
    )
    return ModuleParams(
        height_mm=H,
        edge_radius_mm=r,
        busbars=tuple(replace(b, thickness_mm=t) for b in busbars),
        screws=screws,
        seams=seams,
    )


# --------------------------------------------------------------------------- results
@dataclass(frozen=True, eq=False)
class WeldSeam:
    """A weld seam of the CAD.

    Attributes
    ----------
    seam_id : str
    polyline_mm : (k, 3) float64
        Mid-line of the bead on the mesh surface, module frame, mm.
    width_mm : float
        Bead width.
    cad_faces : tuple of str
        Faces the seam crosses, in order.
    body : str
        The body (busbar) it is welded on; it moves with it in :func:`as_built`.
    kind : str
        ``terminal`` or ``lap``.
    """

    seam_id: str
    polyline_mm: np.ndarray
    width_mm: float
    cad_faces: tuple[str, ...]
    body: str
    kind: str = "lap"

    def to_dict(self, decimals: int = 4) -> dict[str, Any]:
        """archive-v1 ``weld_seams`` entry (plus the extra ``cad_faces`` and ``kind``)."""
        return {
            "seam_id": self.seam_id,
            "polyline_mm": np.round(self.polyline_mm, decimals).tolist(),
            "width_mm": float(self.width_mm),
            "cad_faces": list(self.cad_faces),
            "kind": self.kind,
        }


@dataclass(frozen=True, eq=False)
class Screw:
    """A screw head: base centre and outward axis (module frame), head radius and height (mm)."""

    name: str
    center_mm: np.ndarray
    axis: np.ndarray
    head_radius_mm: float
    head_height_mm: float


@dataclass(frozen=True, eq=False)
class ModuleCad:
    """A battery-module CAD as one triangle mesh with named faces and weld seams.

    Attributes
    ----------
    cad_id : str
    vertices : (n, 3) float64, module frame, mm
    faces : (m, 3) int64
        Vertex indices; counter-clockwise seen from outside.
    vertex_normals : (n, 3) float64
        Exact unit normals of the analytic surfaces (smooth over fillets, split at creases).
    triangle_face : (m,) int32
        Index into ``face_names`` of each triangle (archive-v1 ``triangle_face``).
    face_names : tuple of str
    vertex_body : (n,) int32
        Index into ``body_names`` of each vertex (bodies share no vertices).
    body_names : tuple of str
        ``housing``, the busbars, the screws.
    seams : tuple of WeldSeam
    screws : tuple of Screw
    params : ModuleParams
    """

    cad_id: str
    vertices: np.ndarray
    faces: np.ndarray
    vertex_normals: np.ndarray
    triangle_face: np.ndarray
    face_names: tuple[str, ...]
    vertex_body: np.ndarray
    body_names: tuple[str, ...]
    seams: tuple[WeldSeam, ...]
    screws: tuple[Screw, ...]
    params: ModuleParams = field(default_factory=ModuleParams)

    @cached_property
    def mesh(self) -> trimesh.Trimesh:
        """The triangles as a ``trimesh.Trimesh`` (``process=False``: order kept)."""
        return trimesh.Trimesh(
            vertices=self.vertices,
            faces=self.faces,
            vertex_normals=self.vertex_normals,
            process=False,
        )

    @cached_property
    def surface(self) -> MeshSurface:
        """Closest-point / normal queries on the mesh with the exact vertex normals."""
        return MeshSurface(self.mesh, self.vertex_normals)

    def face_index(self, name: str) -> int:
        """Index of a face name; ``KeyError`` lists the valid names."""
        try:
            return self.face_names.index(name)
        except ValueError:
            raise KeyError(f"no CAD face {name!r}; faces are {list(self.face_names)}") from None

    def triangles_of(self, *names: str) -> np.ndarray:
        """Indices of the triangles of the given faces, (j,) int64."""
        idx = [self.face_index(n) for n in names]
        return np.flatnonzero(np.isin(self.triangle_face, idx))

    def seam(self, seam_id: str) -> WeldSeam:
        for s in self.seams:
            if s.seam_id == seam_id:
                return s
        raise KeyError(f"no seam {seam_id!r}; seams are {[s.seam_id for s in self.seams]}")

    def to_cad_dict(self) -> dict[str, Any]:
        """The archive-v1 ``cad/<cad_id>.json`` content."""
        return {
            "schema": "linesight.cad/1",
            "cad_id": self.cad_id,
            "face_names": list(self.face_names),
            "triangle_face": self.triangle_face.astype(int).tolist(),
            "weld_seams": [s.to_dict() for s in self.seams],
        }

    def to_ply(self) -> bytes:
        """The mesh as binary PLY bytes (vertices, normals, faces, in order)."""
        return trimesh.exchange.ply.export_ply(self.mesh, encoding="binary", vertex_normal=True)

    def transformed_bodies(self, transforms: dict[str, tuple[np.ndarray, np.ndarray]]) -> ModuleCad:
        """A copy with rigid transforms ``X' = R @ X + t`` applied per body name.

        Bodies missing from ``transforms`` stay put. Seams move with their body, screws
        with theirs; the topology, faces and ids are unchanged.
        """
        v = self.vertices.copy()
        vn = self.vertex_normals.copy()
        for name, (R, t) in transforms.items():
            sel = self.vertex_body == self.body_names.index(name)
            v[sel] = v[sel] @ R.T + t
            vn[sel] = vn[sel] @ R.T
        seams = []
        for s in self.seams:
            if s.body in transforms:
                R, t = transforms[s.body]
                s = replace(s, polyline_mm=s.polyline_mm @ R.T + t)
            seams.append(s)
        screws = []
        for sc in self.screws:
            if sc.name in transforms:
                R, t = transforms[sc.name]
                sc = replace(sc, center_mm=R @ sc.center_mm + t, axis=R @ sc.axis)
            screws.append(sc)
        return replace(
            self, vertices=v, vertex_normals=vn, seams=tuple(seams), screws=tuple(screws)
        )


# --------------------------------------------------------------------------- builders
class _MeshBuilder:
    """Collects parts (vertices, normals, triangles, face names, body)."""

    def __init__(self) -> None:
        self.v: list[np.ndarray] = []
        self.n: list[np.ndarray] = []
        self.f: list[np.ndarray] = []
        self.face: list[np.ndarray] = []
        self.body: list[np.ndarray] = []
        self.face_names: list[str] = []
        self.body_names: list[str] = []
        self._nv = 0

    def face_id(self, name: str) -> int:
        name = str(name)
        if name not in self.face_names:
            self.face_names.append(name)
        return self.face_names.index(name)

    def add(
        self, body: str, v: np.ndarray, n: np.ndarray, tri: np.ndarray, names: list[str]
    ) -> None:
        if body not in self.body_names:
            self.body_names.append(body)
        ids = np.array([self.face_id(str(name)) for name in names], dtype=np.int32)
        tri = _orient(v, n, tri)
        self.v.append(v)
        self.n.append(n / np.linalg.norm(n, axis=1, keepdims=True))
        self.f.append(tri + self._nv)
        self.face.append(ids)
        self.body.append(np.full(len(v), self.body_names.index(body), dtype=np.int32))
        self._nv += len(v)


def _orient(v: np.ndarray, n: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """Flip triangles whose winding disagrees with the outward vertex normals."""
    a, b, c = v[tri[:, 0]], v[tri[:, 1]], v[tri[:, 2]]
    geo = np.cross(b - a, c - a)
    want = n[tri].sum(axis=1)
    flip = np.einsum("nd,nd->n", geo, want) < 0
    tri = tri.copy()
    tri[flip] = tri[flip][:, [0, 2, 1]]
    return tri


def _grid_triangles(rows: int, cols: int) -> np.ndarray:
    """Two triangles per cell of a (rows, cols) vertex grid in row-major order."""
    i, j = np.meshgrid(np.arange(rows - 1), np.arange(cols - 1), indexing="ij")
    a = (i * cols + j).ravel()
    b, c, d = a + 1, a + cols, a + cols + 1
    return np.concatenate([np.column_stack([a, b, d]), np.column_stack([a, d, c])])


def _fillet_axis(a0: float, a1: float, r: float, coarse: float, steps: int) -> np.ndarray:
    """1-D cube-face coordinates: uniform fillet angles near both ends, coarse in between.

    On the rounded box, cube coordinate ``a1 - r + r tan(phi)`` maps to fillet angle
    ``phi`` in [0, 45 deg] (the other half of the fillet belongs to the adjacent face).
    """
    phi = np.linspace(0.0, np.pi / 4, steps + 1)
    near1 = a1 - r + r * np.tan(phi)
    near0 = a0 + r - r * np.tan(phi)
    inner_n = max(1, int(np.ceil((a1 - a0 - 2 * r) / coarse)))
    inner = np.linspace(a0 + r, a1 - r, inner_n + 1)
    return np.unique(np.round(np.r_[near0, inner, near1], 12))


def _rounded_box(
    b: _MeshBuilder, lo: np.ndarray, hi: np.ndarray, r: float, coarse: float, steps: int
) -> None:
    """Housing: a box with rounded edges (radius r), by mapping a cube grid onto it."""
    axes = [_fillet_axis(lo[d], hi[d], r, coarse, steps) for d in range(3)]
    names = {
        (0, 0): "left",
        (0, 1): "right",
        (1, 0): "front",
        (1, 1): "back",
        (2, 0): "bottom",
        (2, 1): "top",
    }
    verts, norms, tris, labels = [], [], [], []
    offset = 0
    for d in range(3):
        d1, d2 = [k for k in range(3) if k != d]
        g1, g2 = np.meshgrid(axes[d1], axes[d2], indexing="ij")
        for side in (0, 1):
            p = np.zeros((g1.size, 3))
            p[:, d] = hi[d] if side else lo[d]
            p[:, d1] = g1.ravel()
            p[:, d2] = g2.ravel()
            inner = np.clip(p, lo + r, hi - r)
            n = p - inner
            n /= np.linalg.norm(n, axis=1, keepdims=True)
            verts.append(inner + r * n)
            norms.append(n)
            t = _grid_triangles(*g1.shape) + offset
            tris.append(t)
            labels += [names[(d, side)]] * len(t)
            offset += len(p)
    v = np.concatenate(verts)
    n = np.concatenate(norms)
    f = np.concatenate(tris)
    # Merge the coincident vertices along the cube edges: a closed, crack-free surface.
    key = np.round(v, 9)
    _, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
    b.add(HOUSING, v[first], n[first], inverse.ravel()[f], labels)


class _BusbarPath:
    """The contact path of a busbar in the (y, z) plane, parametrised by arc length p."""

    def __init__(self, spec: BusbarSpec, height: float, r: float) -> None:
        self.spec, self.H, self.r = spec, height, r
        if spec.wraps:
            self.a = spec.y_back_mm - r  # top run
            self.bend = np.pi * r / 2
            self.c = spec.tab_drop_mm - r  # tab run below the fillet
            self.total = self.a + self.bend + self.c
        else:
            self.a = spec.y_back_mm - spec.y_front_mm
            self.bend = 0.0
            self.c = 0.0
            self.total = self.a

    @property
    def p_edge(self) -> float:
        """Path position of the fillet bisector (where the top face ends), wrapping only."""
        return self.a + self.bend / 2

    def at(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(y, z) points and unit outward normals (ny, nz) at path positions p."""
        p = np.asarray(p, dtype=np.float64)
        yz = np.zeros(p.shape + (2,))
        nn = np.zeros(p.shape + (2,))
        y0, H, r = self.spec.y_back_mm, self.H, self.r
        top = p <= self.a
        yz[top] = np.column_stack([y0 - p[top], np.full(top.sum(), H)])
        nn[top] = (0.0, 1.0)
        if self.spec.wraps:
            arc = (p > self.a) & (p < self.a + self.bend)
            th = (p[arc] - self.a) / r
            yz[arc] = np.column_stack([r - r * np.sin(th), H - r + r * np.cos(th)])
            nn[arc] = np.column_stack([-np.sin(th), np.cos(th)])
            tab = p >= self.a + self.bend
            yz[tab] = np.column_stack([np.zeros(tab.sum()), H - r - (p[tab] - self.a - self.bend)])
            nn[tab] = (-1.0, 0.0)
        return yz, nn

    def samples(self, coarse: float, bend_steps: int) -> np.ndarray:
        top = np.linspace(0.0, self.a, max(2, int(np.ceil(self.a / coarse)) + 1))
        if not self.spec.wraps:
            return top
        bend = self.a + np.linspace(0.0, self.bend, bend_steps + 1)
        tab = (
            self.a + self.bend + np.linspace(0.0, self.c, max(2, int(np.ceil(self.c / coarse)) + 1))
        )
        return np.unique(np.round(np.r_[top, bend, tab], 12))


def _busbar_profile(
    w: float, t: float, re: float, steps: int = 4
) -> tuple[np.ndarray, np.ndarray, list[bool]]:
    """Open cross-section (u, s) from the bottom-left up, over the top, down to bottom-right.

    Returns points (q, 2), unit normals (q, 2) and, per profile segment, whether it belongs
    to the top surface (True) or the side (False); the edge fillets split at their bisector.
    """
    pts = [(-w / 2, 0.0), (-w / 2, t - re)]
    nrm = [(-1.0, 0.0), (-1.0, 0.0)]
    for th in np.linspace(np.pi, np.pi / 2, steps + 1)[1:]:
        pts.append((-w / 2 + re + re * np.cos(th), t - re + re * np.sin(th)))
        nrm.append((np.cos(th), np.sin(th)))
    for th in np.linspace(np.pi / 2, 0.0, steps + 1):
        pts.append((w / 2 - re + re * np.cos(th), t - re + re * np.sin(th)))
        nrm.append((np.cos(th), np.sin(th)))
    pts.append((w / 2, 0.0))
    nrm.append((1.0, 0.0))
    pts_a, nrm_a = np.array(pts), np.array(nrm)
    # A segment is "top" when its mid-normal points more up than sideways.
    mid = nrm_a[:-1] + nrm_a[1:]
    is_top = list(np.abs(mid[:, 1]) > np.abs(mid[:, 0]))
    return pts_a, nrm_a, is_top


def _busbar(b: _MeshBuilder, spec: BusbarSpec, path: _BusbarPath, params: ModuleParams) -> None:
    """A busbar swept along its contact path, plus its two end faces."""
    t = spec.thickness_mm
    prof, pn, is_top = _busbar_profile(spec.width_mm, t, spec.edge_radius_mm)
    ps = path.samples(params.coarse_mm, params.bend_steps)
    yz, nn = path.at(ps)
    P, Q = len(ps), len(prof)
    # vertex (i, j): path sample i, profile point j
    x = spec.x_center_mm + np.broadcast_to(prof[:, 0], (P, Q))
    s = np.broadcast_to(prof[:, 1], (P, Q))
    y = yz[:, None, 0] + s * nn[:, None, 0]
    z = yz[:, None, 1] + s * nn[:, None, 1]
    v = np.stack([x, y, z], axis=-1).reshape(-1, 3)
    nu = np.broadcast_to(pn[:, 0], (P, Q))
    ns = np.broadcast_to(pn[:, 1], (P, Q))
    n = np.stack([nu, ns * nn[:, None, 0], ns * nn[:, None, 1]], axis=-1).reshape(-1, 3)
    tri = _grid_triangles(P, Q)
    # label per triangle: cell (i, j) -> two triangles (same order as _grid_triangles)
    ii, jj = np.meshgrid(np.arange(P - 1), np.arange(Q - 1), indexing="ij")
    p_mid = 0.5 * (ps[ii] + ps[ii + 1])
    top_cell = np.asarray(is_top)[jj]
    front = spec.wraps & (p_mid > path.p_edge)
    label = np.where(
        ~top_cell, f"{spec.name}_side", np.where(front, f"{spec.name}_front", spec.name)
    )
    labels = list(np.concatenate([label.ravel(), label.ravel()]))
    b.add(spec.name, v, n, tri, labels)
    # End faces: the cross-section closed along its bottom, fan-triangulated.
    for end, sign in ((0, -1.0), (P - 1, 1.0)):
        ring = v.reshape(P, Q, 3)[end]
        tangent = np.r_[0.0, *(_path_tangent(path, ps[end]))]
        centre = ring.mean(axis=0)
        cap_v = np.vstack([centre, ring])
        cap_n = np.broadcast_to(sign * tangent, cap_v.shape).copy()
        k = np.arange(1, Q)
        cap_t = np.column_stack([np.zeros(Q - 1, dtype=np.int64), k, k + 1])
        cap_t = np.vstack([cap_t, [[0, Q, 1]]])  # close along the bottom edge
        b.add(spec.name, cap_v, cap_n, cap_t, [f"{spec.name}_side"] * len(cap_t))


def _path_tangent(path: _BusbarPath, p: float) -> tuple[float, float]:
    """Unit (dy, dz) tangent of the path at p, in the direction of increasing p."""
    _, nn = path.at(np.array([p]))
    ny, nz = nn[0]
    # p runs towards the front and down: the tangent is the normal turned by +90 degrees
    return (-nz, ny)


def _screw(b: _MeshBuilder, spec: ScrewSpec, rings: int = 10, sectors: int = 32) -> Screw:
    """A spherical-cap screw head of base radius a and height h on the given axis."""
    a, h = spec.head_radius_mm, spec.head_height_mm
    axis = np.asarray(spec.axis, dtype=np.float64)
    axis /= np.linalg.norm(axis)
    base = np.asarray(spec.position_mm, dtype=np.float64)
    rho = (a * a + h * h) / (2 * h)
    centre = base + (h - rho) * axis
    alpha = np.arcsin(a / rho)
    e1 = np.cross(axis, [1.0, 0.0, 0.0] if abs(axis[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(axis, e1)
    theta = np.linspace(0.0, alpha, rings + 1)[1:]
    phi = np.linspace(0.0, 2 * np.pi, sectors, endpoint=False)
    th, ph = np.meshgrid(theta, phi, indexing="ij")
    dirs = (
        np.cos(th)[..., None] * axis
        + (np.sin(th) * np.cos(ph))[..., None] * e1
        + (np.sin(th) * np.sin(ph))[..., None] * e2
    ).reshape(-1, 3)
    dirs = np.vstack([axis, dirs])
    v = centre + rho * dirs
    tris = [
        np.column_stack(
            [
                np.zeros(sectors, dtype=np.int64),
                1 + np.arange(sectors),
                1 + (np.arange(sectors) + 1) % sectors,
            ]
        )
    ]
    for i in range(rings - 1):
        r0 = 1 + i * sectors
        r1 = r0 + sectors
        j = np.arange(sectors)
        jn = (j + 1) % sectors
        tris.append(np.column_stack([r0 + j, r1 + j, r1 + jn]))
        tris.append(np.column_stack([r0 + j, r1 + jn, r0 + jn]))
    tri = np.vstack(tris)
    b.add(spec.name, v, dirs, tri, [spec.name] * len(tri))
    return Screw(spec.name, base, axis, a, h)


def _seam_polyline(
    spec: SeamSpec, bus: BusbarSpec, path: _BusbarPath, step: float = 0.25
) -> np.ndarray:
    """Analytic points of a seam on a busbar's outer surface."""
    uv = np.asarray(spec.path_uv_mm, dtype=np.float64)
    seg = np.linalg.norm(np.diff(uv, axis=0), axis=1)
    pts = []
    for k in range(len(uv) - 1):
        n = max(2, int(np.ceil(seg[k] / step)) + 1)
        f = np.linspace(0.0, 1.0, n)[:, None]
        pts.append(uv[k] + f * (uv[k + 1] - uv[k]))
    uvs = np.unique(np.vstack(pts), axis=0) if len(pts) > 1 else pts[0]
    u, p = uvs[:, 0], np.clip(uvs[:, 1], 0.0, path.total)
    yz, nn = path.at(p)
    t = bus.thickness_mm
    return np.column_stack([bus.x_center_mm + u, yz[:, 0] + t * nn[:, 0], yz[:, 1] + t * nn[:, 1]])


def make_module_cad(params: ModuleParams | None = None) -> ModuleCad:
    """Build the module CAD mesh, its named faces and its weld seams.

    Parameters
    ----------
    params : ModuleParams, optional
        Default :func:`default_module_params`.

    Returns
    -------
    ModuleCad
        In the module frame (mm). About 20 000 triangles for the default module.

    Raises
    ------
    ValueError
        A seam on an unknown busbar, or a busbar that does not fit on the top face.
    """
    params = default_module_params() if params is None else params
    L, D, H, r = params.length_mm, params.depth_mm, params.height_mm, params.edge_radius_mm
    b = _MeshBuilder()
    _rounded_box(b, np.zeros(3), np.array([L, D, H]), r, params.coarse_mm, params.fillet_steps)
    paths: dict[str, _BusbarPath] = {}
    specs = {bb.name: bb for bb in params.busbars}
    for bus in params.busbars:
        if not (bus.width_mm / 2 < bus.x_center_mm < L - bus.width_mm / 2) or bus.y_back_mm > D - r:
            raise ValueError(f"{bus.name}: does not fit on the {L} x {D} mm top face")
        if not bus.wraps and not (r <= bus.y_front_mm < bus.y_back_mm):
            raise ValueError(f"{bus.name}: y_front_mm must lie in [{r}, y_back_mm) on the top face")
        paths[bus.name] = _BusbarPath(bus, H, r)
        _busbar(b, bus, paths[bus.name], params)
    screws = tuple(_screw(b, s) for s in params.screws)

    vertices = np.concatenate(b.v)
    faces = np.concatenate(b.f).astype(np.int64)
    cad = ModuleCad(
        cad_id=params.cad_id,
        vertices=vertices,
        faces=faces,
        vertex_normals=np.concatenate(b.n),
        triangle_face=np.concatenate(b.face).astype(np.int32),
        face_names=tuple(b.face_names),
        vertex_body=np.concatenate(b.body),
        body_names=tuple(b.body_names),
        seams=(),
        screws=screws,
        params=params,
    )
    seams = []
    for spec in params.seams:
        if spec.busbar not in specs:
            raise ValueError(f"seam {spec.seam_id}: unknown busbar {spec.busbar!r}")
        analytic = _seam_polyline(spec, specs[spec.busbar], paths[spec.busbar])
        on_mesh, _, tri = cad.surface.closest(analytic)
        names = faces_crossed(on_mesh, tri, cad.triangle_face, cad.face_names)
        poly = resample_polyline(on_mesh, 0.5)
        poly, _, _ = cad.surface.closest(poly)
        seams.append(
            WeldSeam(spec.seam_id, poly, spec.width_mm, tuple(names), spec.busbar, spec.kind)
        )
    return replace(cad, seams=tuple(seams))


# --------------------------------------------------------------------------- as built
def _small_rotation(rng: np.random.Generator, sigma_rad: float) -> np.ndarray:
    rvec = rng.normal(0.0, sigma_rad, 3)
    angle = np.linalg.norm(rvec)
    if angle == 0:
        return np.eye(3)
    k = rvec / angle
    Kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(angle) * Kx + (1 - np.cos(angle)) * Kx @ Kx


def random_pose(
    rng: np.random.Generator, *, pose_sigma_mm: float = 0.25, pose_sigma_deg: float = 0.2
) -> tuple[np.ndarray, np.ndarray]:
    """A small rigid pose error ``(R (3, 3), t (3,) mm)``: the module's placement in the fixture.

    Each rotation-vector component is normal with sigma ``pose_sigma_deg`` (degrees), each
    translation component normal with sigma ``pose_sigma_mm``.
    """
    return _small_rotation(rng, np.deg2rad(pose_sigma_deg)), rng.normal(0.0, pose_sigma_mm, 3)


@dataclass(frozen=True, eq=False)
class AsBuiltModule:
    """The physical module of one capture, in the (calibrated) module frame.

    Attributes
    ----------
    cad : ModuleCad
        Same topology, faces and seam ids as the nominal CAD; vertices, normals, seams and
        screws where they physically are.
    pose_R : (3, 3) float64
    pose_t : (3,) float64, mm
        Rigid fixture pose error: ``X_physical = pose_R @ X_placed + pose_t``.
    body_offsets_mm : dict of str to (3,) float64
        Placement tolerance of each busbar, applied before the pose (nominal axes).
    """

    cad: ModuleCad
    pose_R: np.ndarray
    pose_t: np.ndarray
    body_offsets_mm: dict[str, np.ndarray]

    def moved(self, R: Any, t: Any) -> AsBuiltModule:
        """The same module after a further rigid motion ``X' = R @ X + t`` (composes the pose)."""
        R = np.asarray(R, dtype=np.float64)
        t = np.asarray(t, dtype=np.float64)
        cad = self.cad.transformed_bodies({name: (R, t) for name in self.cad.body_names})
        return AsBuiltModule(cad, R @ self.pose_R, R @ self.pose_t + t, dict(self.body_offsets_mm))

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready description (for the labels' ``as_built`` field)."""
        return {
            "pose_R": np.round(self.pose_R, 9).tolist(),
            "pose_t_mm": np.round(self.pose_t, 5).tolist(),
            "busbar_offsets_mm": {
                k: np.round(v, 5).tolist() for k, v in self.body_offsets_mm.items()
            },
        }


def as_built(
    cad: ModuleCad,
    rng: np.random.Generator,
    *,
    pose_sigma_mm: float = 0.25,
    pose_sigma_deg: float = 0.2,
    busbar_sigma_mm: float = 0.12,
    busbar_lift_mm: float = 0.2,
) -> AsBuiltModule:
    """The physical module of one capture: nominal CAD plus fixture pose and part tolerances.

    Each busbar is displaced by its own placement error (``x`` and ``y`` normal with sigma
    ``busbar_sigma_mm``; lifted by a uniform ``[0, busbar_lift_mm]`` off the housing, a
    wrapping busbar's tab also off the front face), then the whole module takes a rigid
    pose error (rotation about a random axis, each rotation-vector component normal with
    sigma ``pose_sigma_deg``; translation normal with sigma ``pose_sigma_mm`` per axis).

    Parameters
    ----------
    cad : ModuleCad
        Nominal model.
    rng : numpy.random.Generator
    pose_sigma_mm, pose_sigma_deg, busbar_sigma_mm, busbar_lift_mm : float

    Returns
    -------
    AsBuiltModule
    """
    eye = np.eye(3)
    offsets: dict[str, np.ndarray] = {}
    for bus in cad.params.busbars:
        dx, dy = rng.normal(0.0, busbar_sigma_mm, 2)
        lift = rng.uniform(0.0, busbar_lift_mm)
        if bus.wraps:  # the tab lies on the front face: it can stand off, never sink in
            dy = -abs(dy) * 0.5
        offsets[bus.name] = np.array([dx, dy, lift])
    R, t = random_pose(rng, pose_sigma_mm=pose_sigma_mm, pose_sigma_deg=pose_sigma_deg)
    transforms = {}
    for name in cad.body_names:
        off = offsets.get(name, np.zeros(3))
        transforms[name] = (R @ eye, R @ off + t)
    built = cad.transformed_bodies(transforms)
    return AsBuiltModule(built, R, t, offsets)
