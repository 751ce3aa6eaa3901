"""Fusing lifted points into one ordered 3-D polyline per physical defect.

The weld paper (Sec. 3) fuses the reconstructed trajectories "across views" and
aggregates the point-wise covariances "along the fitted trajectory to derive
millimetre-level bounds". Here:

* :func:`cluster_point_sets` groups the lifted chains of both views that belong to one
  defect: chains linked by cross-view correspondences, and chains of the same class whose
  free end comes within ``join_gap_mm`` of another (a defect broken at a CAD edge or an
  occlusion stays one curve: cross-face continuity);
* :func:`order_along_curve` orders an unordered cloud of curve points: points are pooled in
  voxels, a minimum spanning tree joins the voxel centres, and its longest path (the tree's
  diameter) is the curve's spine; a cloud whose tree falls apart (gaps longer than
  ``max_edge_mm``) gives one spine per piece;
* :func:`fuse_curve` projects every point onto the spine (arc length), averages the points
  in ``step_mm`` bins (information-weighted, ``(sum W_i)^-1 sum W_i X_i`` with
  ``W_i = Sigma_i^-1``, or plainly for the baseline), fills short empty bins and bridges
  stretches a chain runs through unlifted (a face seen edge-on), smooths lightly, places the
  ends at the chains' free ends -- the views' copies first brought into register along the
  curve (:func:`view_end_offsets`) -- and resamples at ``step_mm``. A spine is not allowed
  to carry two defects: chains of one view side by side along it (touching defects) are
  ordered again, and it is cut where it passes from one defect to another at a junction;
* :func:`curve_bound` turns per-vertex covariances into the records-v1 ``sigma_mm`` and
  ``bound95_mm``: inner vertices count only the error across the curve (the distance to a
  curve ignores the along-curve component), the two end vertices their full error.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.ndimage import gaussian_filter1d
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components, dijkstra, minimum_spanning_tree
from scipy.spatial import cKDTree

from inspection.weld.lifting._arrays import arc_length, as_points
from inspection.weld.lifting.uncertainty import (
    distance_quantile,
    perpendicular_covariance,
    perpendicular_sigma,
)

__all__ = [
    "FusedCurve",
    "PointSet",
    "cluster_point_sets",
    "curve_bound",
    "fuse_curve",
    "order_along_curve",
    "view_end_offsets",
]

#: A chain's free end is trusted to place the curve's end when its sigma along the curve is
#: at most this many times the best chain end's (and at most 0.3 mm otherwise).
END_TRUST = 2.0
#: Order in which point sources are preferred when a bin's weights tie.
SOURCES = ("triangulated", "monocular", "ray_cast")


@dataclass(frozen=True, eq=False)
class PointSet:
    """3-D points lifted from one centreline chain of one view.

    Attributes
    ----------
    view : str
        Camera name.
    class_name : str
    points_mm : (n, 3) float64, module frame, in chain order
    covariances : (n, 3, 3) float64, mm^2
    sources : tuple of str
        Per point: ``triangulated``, ``ray_cast`` or ``monocular``.
    free_ends : (bool, bool)
        Whether the chain's first / last point is a free end of the defect.
    probability : float or None
        Mean segmenter probability of the chain's mask component.
    key : int
        Identifier of the chain (links refer to it).
    unseen_after : (n,) bool or None
        True where the chain runs on, in the image, from this point to the next through
        pixels that gave no 3-D point (their rays meet the surface at grazing incidence or
        not at all: a face seen edge-on). The defect is continuous there (the mask says so)
        even when the two points are farther apart than any gap the fusion fills, so the
        fused curve bridges it (:func:`fuse_curve`, ``bridge_max_mm``). None: nowhere.
    """

    view: str
    class_name: str
    points_mm: np.ndarray
    covariances: np.ndarray
    sources: tuple[str, ...]
    free_ends: tuple[bool, bool] = (True, True)
    probability: float | None = None
    key: int = 0
    unseen_after: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.points_mm)


@dataclass(frozen=True, eq=False)
class FusedCurve:
    """One fused defect curve.

    Attributes
    ----------
    class_name : str
    polyline_mm : (k, 3) float64, module frame
    covariances : (k, 3, 3) float64, mm^2, per vertex
    sources : tuple of str, per vertex
    views : tuple of str
        Cameras whose points contributed, in name order.
    probability : float or None
    cad_faces : tuple of str or None
        The CAD faces when the fusion already knows them (the baseline's one-face pieces);
        None: found from the polyline.
    """

    class_name: str
    polyline_mm: np.ndarray
    covariances: np.ndarray
    sources: tuple[str, ...]
    views: tuple[str, ...]
    probability: float | None = None
    cad_faces: tuple[str, ...] | None = None

    @property
    def length_mm(self) -> float:
        p = self.polyline_mm
        return float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum()) if len(p) > 1 else 0.0


# --------------------------------------------------------------------------- clustering
class _UnionFind:
    def __init__(self, n: int) -> None:
        self.parent = list(range(n))

    def find(self, i: int) -> int:
        while self.parent[i] != i:
            self.parent[i] = self.parent[self.parent[i]]
            i = self.parent[i]
        return i

    def union(self, i: int, j: int) -> None:
        a, b = self.find(i), self.find(j)
        if a != b:
            self.parent[max(a, b)] = min(a, b)


def cluster_point_sets(
    sets: Sequence[PointSet],
    links: Sequence[tuple[int, int]] = (),
    *,
    join_gap_mm: float = 1.5,
    cannot_link: Sequence[tuple[int, int]] = (),
    join_gap_by_class: Mapping[str, float] | None = None,
) -> list[list[int]]:
    """Group point sets that belong to one defect.

    Parameters
    ----------
    sets : sequence of PointSet
    links : sequence of (int, int)
        Pairs of indices into ``sets`` known to show the same defect (cross-view
        correspondences), strongest first: where ``cannot_link`` forbids a join, the
        links taken earlier win.
    join_gap_mm : float
        Sets of the same class are also joined when a free end of one lies within this
        distance of any point of the other.
    cannot_link : sequence of (int, int)
        Pairs of indices into ``sets`` that are two defects whatever the links say (two
        chains of one view that cross each other): no group holds both.
    join_gap_by_class : mapping of class name to float, optional
        ``join_gap_mm`` for the sets of these classes instead.

    Returns
    -------
    list of list of int
        Indices into ``sets``, each group sorted, groups ordered by their first index.
    """
    n = len(sets)
    uf = _UnionFind(n)
    apart = [(int(i), int(j)) for i, j in cannot_link]

    def join(i: int, j: int) -> None:
        a, b = uf.find(i), uf.find(j)
        if a == b:
            return
        for x, y in apart:
            fx, fy = uf.find(x), uf.find(y)
            if {fx, fy} == {a, b}:
                return
        uf.union(a, b)

    for i, j in links:
        if sets[i].class_name == sets[j].class_name:
            join(int(i), int(j))
    gaps = dict(join_gap_by_class or {})
    if n > 1 and max([join_gap_mm, *gaps.values()]) > 0:
        trees = [cKDTree(s.points_mm) if len(s) else None for s in sets]
        for i, s in enumerate(sets):
            gap = float(gaps.get(s.class_name, join_gap_mm))
            if not len(s) or gap <= 0:
                continue
            ends = [s.points_mm[e] for e, free in zip((0, -1), s.free_ends, strict=True) if free]
            if not ends:
                continue
            for j, other in enumerate(sets):
                if j == i or other.class_name != s.class_name or trees[j] is None:
                    continue
                d, _ = trees[j].query(np.asarray(ends), k=1)
                if np.min(d) <= gap:
                    join(i, j)
    groups: dict[int, list[int]] = {}
    for i in range(n):
        groups.setdefault(uf.find(i), []).append(i)
    return sorted(groups.values(), key=lambda g: g[0])


# --------------------------------------------------------------------------- ordering
def order_along_curve(
    points_mm: Any,
    *,
    weights: Any | None = None,
    voxel_mm: float = 0.5,
    max_edge_mm: float = 3.0,
    links: Any | None = None,
) -> list[np.ndarray]:
    """Spines of a cloud of points sampled along one or more curves.

    Parameters
    ----------
    points_mm : (n, 3) float
    weights : (n,) float, optional
        Weights of the points in their voxel's mean (default equal).
    voxel_mm : float
        Points are first pooled in cubes of this size (their weighted mean).
    max_edge_mm : float
        Longest edge of the spanning tree: farther pieces give separate spines.
    links : (m, 2) int, optional
        Pairs of point indices known to be joined along the curve whatever their distance
        (a stretch of the curve that no view lifted, :attr:`PointSet.unseen_after`): their
        voxels are joined by an edge of the tree's graph.

    Returns
    -------
    list of (k, 3) float64
        One ordered spine per piece, longest first (a single voxel gives a (1, 3) spine).
    """
    p = as_points(points_mm, 3, "points_mm")
    if len(p) == 0:
        return []
    w = np.ones(len(p)) if weights is None else np.asarray(weights, dtype=np.float64).reshape(-1)
    if w.shape != (len(p),) or not np.all(np.isfinite(w)) or np.any(w <= 0):
        raise ValueError(f"weights must be {len(p)} finite numbers > 0")
    key = np.floor(p / voxel_mm).astype(np.int64)
    _, inv, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    inv = inv.ravel()
    cent = np.zeros((len(counts), 3))
    wsum = np.zeros(len(counts))
    np.add.at(cent, inv, w[:, None] * p)
    np.add.at(wsum, inv, w)
    cent /= wsum[:, None]
    m = len(cent)
    if m == 1:
        return [cent]
    pairs = cKDTree(cent).query_pairs(r=max_edge_mm, output_type="ndarray").reshape(-1, 2)
    if links is not None and len(links):
        lk = inv[np.asarray(links, dtype=np.int64).reshape(-1, 2)]
        lk = np.sort(lk[lk[:, 0] != lk[:, 1]], axis=1)
        pairs = np.unique(np.vstack([np.sort(pairs, axis=1), lk]), axis=0)
    if len(pairs) == 0:
        return [cent[i : i + 1] for i in range(m)]
    w = np.linalg.norm(cent[pairs[:, 0]] - cent[pairs[:, 1]], axis=1) + 1e-9
    g = coo_matrix((w, (pairs[:, 0], pairs[:, 1])), shape=(m, m)).tocsr()
    tree = minimum_spanning_tree(g)
    tree = tree + tree.T
    n_comp, comp = connected_components(tree, directed=False)
    spines = []
    for c in range(n_comp):
        nodes = np.flatnonzero(comp == c)
        if len(nodes) == 1:
            spines.append(cent[nodes])
            continue
        d0 = dijkstra(tree, indices=int(nodes[0]))
        u = int(nodes[np.argmax(np.where(np.isfinite(d0[nodes]), d0[nodes], -1))])
        du, pred = dijkstra(tree, indices=u, return_predecessors=True)
        v = int(nodes[np.argmax(np.where(np.isfinite(du[nodes]), du[nodes], -1))])
        path = [v]
        while path[-1] != u:
            path.append(int(pred[path[-1]]))
        spine = cent[path[::-1]]
        if len(spine) >= 3:  # take out the voxel zig-zag, keep the ends
            sm = spine.copy()
            sm[1:-1] = (spine[:-2] + spine[1:-1] + spine[2:]) / 3.0
            spine = sm
        spines.append(spine)
    spines.sort(key=lambda s: -_length(s))
    return spines


def _length(p: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum()) if len(p) > 1 else 0.0


def _project(points: np.ndarray, spine: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Arc-length parameter along ``spine`` and distance of each point (nearest segment).

    Beyond the spine's ends the parameter continues along the end segments' direction.
    """
    if len(spine) == 1:
        return np.zeros(len(points)), np.linalg.norm(points - spine[0], axis=1)
    a, b = spine[:-1], spine[1:]
    ab = b - a
    L = np.linalg.norm(ab, axis=1)
    s0 = np.r_[0.0, np.cumsum(L)][:-1]
    best_s = np.zeros(len(points))
    best_d = np.full(len(points), np.inf)
    for i in range(len(a)):
        t = ((points - a[i]) @ ab[i]) / max(L[i] ** 2, 1e-18)
        lo = 0.0 if i > 0 else -np.inf
        hi = 1.0 if i < len(a) - 1 else np.inf
        tc = np.clip(t, lo, hi)
        d = np.linalg.norm(points - (a[i] + tc[:, None] * ab[i]), axis=1)
        better = d < best_d
        best_d[better] = d[better]
        best_s[better] = s0[i] + tc[better] * L[i]
    return best_s, best_d


# --------------------------------------------------------------------------- fusion
def fuse_curve(
    sets: Sequence[PointSet],
    *,
    weighted: bool = True,
    step_mm: float = 0.5,
    voxel_mm: float = 1.5,
    max_edge_mm: float = 3.0,
    max_offset_mm: float = 2.0,
    smoothing_bins: float = 1.0,
    fill_gap_mm: float = 3.0,
    max_rounds: int = 8,
    bridge_max_mm: float = 0.0,
    bridge_sigma_fraction: float = 0.1,
    max_chain_overlap_mm: float = 1.5,
    stub_max_mm: float = 0.0,
    spur_max_mm: float = 0.0,
    end_bridges: Sequence[tuple[PointSet, int, PointSet, int]] = (),
    bridge_path: Callable[[np.ndarray], np.ndarray] | None = None,
) -> list[FusedCurve]:
    """Fuse the point sets of one defect into ordered, resampled polylines.

    Parameters
    ----------
    sets : sequence of PointSet
        Same class; from one or both views.
    weighted : bool
        Information-weighted bin means (hybrid) or plain means (baseline).
    step_mm : float
        Bin size along the curve and spacing of the result.
    voxel_mm, max_edge_mm : float
        See :func:`order_along_curve`.
    max_offset_mm : float
        Points farther than this from the spine are not used for that spine.
    smoothing_bins : float
        1-sigma of the Gaussian smoothing, in bins (0: none).
    fill_gap_mm : float
        Runs of empty bins up to this length are filled by interpolation; a longer gap
        splits the curve.
    max_rounds : int
        Points farther than ``max_offset_mm`` from every spine found so far are ordered
        again, up to this many times (a branch off the main curve becomes its own curve).
    bridge_max_mm : float
        Two consecutive points of one set with an unseen stretch between them
        (:attr:`PointSet.unseen_after`) at most this far apart are joined through it even
        beyond ``max_edge_mm`` / ``fill_gap_mm``: the curve crosses the stretch on the chord
        (0: never).
    bridge_sigma_fraction : float
        The vertices on such a bridge get an isotropic 1-sigma of this fraction of its
        length added to their covariance (how far the unseen curve may leave the chord).
    max_chain_overlap_mm : float
        Two chains of one view whose points run side by side along one spine for longer
        than this are two defects (one view sees one defect as one chain, or as pieces
        one after the other): the one farther from the spine is left for a later spine
        (:func:`_defer_parallel_chains`; 0: off). Like the junction cuts
        (:func:`_junction_cuts`) and the registration of the views' ends, hybrid
        (``weighted``) only: the baseline keeps the paper's plain fusion.
    stub_max_mm : float
        A later curve shorter than this whose points all come from chains that gave
        most of their points to earlier curves is dropped: the points of a
        chain that lie off its own curve (rays that grazed past an edge onto a face the
        defect is not on) are not a second defect (0: off; hybrid only).
    spur_max_mm : float
        A curve shorter than this whose every chain has an end at a skeleton junction (a
        non-free end) within 1 mm of a point of a longer curve is a branch of the skeleton
        off that curve (the medial axis of a wide blob where a defect
        folds over an edge), not a second defect: dropped (0: off; hybrid only).
    end_bridges : sequence of (PointSet, int, PointSet, int)
        Pairs of points of two of ``sets`` (set, point index) joined on the chord like
        the unseen stretches of ``bridge_max_mm``, whatever their distance: free ends
        facing each other across a stretch no camera sees
        (:func:`.hidden.hidden_end_bridges`). Pairs naming a set not in ``sets`` are
        ignored. Their stretch is always filled as a bridge (``bridge_path``), however
        short.
    bridge_path : callable, optional
        ``bridge_path(points (m, 3)) -> (m, 3)``: where points of a bridge's chord lie on
        the surface (the closest CAD point). A bridge then runs over the surface, as the
        defect does, instead of cutting through the part where it turns over an edge
        (a chord over a right-angled edge is up to 30 % shorter). None: on the chord.

    Returns
    -------
    list of FusedCurve
        One per spine (usually one), longest first.
    """
    sets = [s for s in sets if len(s)]
    if not sets:
        return []
    cls = sets[0].class_name
    P = np.vstack([s.points_mm for s in sets])
    C = np.concatenate([s.covariances for s in sets])
    src = np.concatenate([np.asarray(s.sources, dtype=object) for s in sets])
    member = np.concatenate([np.full(len(s), k) for k, s in enumerate(sets)])
    start = np.r_[0, np.cumsum([len(s) for s in sets])[:-1]]
    probs = [s.probability for s in sets if s.probability is not None]
    tr = np.maximum(np.trace(C, axis1=1, axis2=2), 1e-12)
    out: list[FusedCurve] = []
    taken: list[np.ndarray] = []  # the pooled points of each curve of ``out``
    used = np.zeros(len(P), dtype=bool)
    w = 1.0 / tr if weighted else np.ones(len(P))
    bridges = _bridge_pairs(sets, start, P, bridge_max_mm)
    pos = {id(st): k for k, st in enumerate(sets)}
    extra = [
        (int(start[pos[id(sa)]]) + int(ia) % len(sa), int(start[pos[id(sb)]]) + int(ib) % len(sb))
        for sa, ia, sb, ib in end_bridges
        if id(sa) in pos and id(sb) in pos
    ]
    n_unseen = len(bridges)  # bridges[n_unseen:] are the end bridges
    if extra:
        bridges = np.vstack([bridges, np.asarray(extra, dtype=np.int64)])
    # Round after round: a cluster can hold a branch (two defects that touch, a side
    # scratch) that lies off the first spine; what no spine took is ordered again.
    for _ in range(max_rounds):
        left = np.flatnonzero(~used)
        if len(left) < 2:
            break
        where = np.full(len(P), -1, dtype=np.int64)
        where[left] = np.arange(len(left))
        lk = where[bridges] if len(bridges) else bridges
        lk = lk[np.all(lk >= 0, axis=1)] if len(lk) else lk
        spines = order_along_curve(
            P[left], weights=w[left], voxel_mm=voxel_mm, max_edge_mm=max_edge_mm, links=lk
        )
        progress = False
        for spine in spines:
            s_all, d_all = _project(P, spine)
            near = (d_all <= max_offset_mm) & ~used
            if weighted:  # the baseline keeps the paper's plain fusion
                near = _defer_parallel_chains(
                    near, s_all, d_all, member, sets, max_chain_overlap_mm
                )
            if near.sum() < 2:
                continue
            used_before = used.copy()  # what earlier curves took
            used |= near
            progress = True
            cuts = _junction_cuts(near, s_all, member, sets, start, P) if weighted else []
            edges = [-np.inf, *cuts, np.inf]
            for a_s, b_s in zip(edges[:-1], edges[1:], strict=True):
                part = near & (s_all >= a_s) & (s_all < b_s)
                if part.sum() < 2:
                    continue
                lo_s, hi_s = _curve_ends(s_all, part, sets, start, C, spine, weighted)
                part &= (s_all >= lo_s - 1e-9) & (s_all <= hi_s + 1e-9)
                idx = np.flatnonzero(part)
                if len(idx) < 2:
                    continue
                spans = [
                    (float(min(s_all[a], s_all[b])), float(max(s_all[a], s_all[b])))
                    for a, b in bridges
                    if part[a] and part[b]
                ]
                end_spans = [
                    (float(min(s_all[a], s_all[b])), float(max(s_all[a], s_all[b])))
                    for a, b in bridges[n_unseen:]
                    if part[a] and part[b]
                ]
                if weighted and stub_max_mm > 0 and used_before.any():
                    ks = np.unique(member[idx])
                    spent = all(used_before[member == k].mean() > 0.5 for k in ks)
                    if spent and _length(P[idx][np.argsort(s_all[idx])]) < stub_max_mm:
                        continue
                made = _bin_curve(
                    P[idx],
                    C[idx],
                    src[idx],
                    s_all[idx],
                    lo_s,
                    hi_s,
                    cls,
                    weighted,
                    step_mm,
                    smoothing_bins,
                    fill_gap_mm,
                    sets,
                    member[idx],
                    probs,
                    spans,
                    bridge_sigma_fraction,
                    end_spans,
                    bridge_path,
                )
                out += made
                taken += [idx] * len(made)
        if not progress:
            break
    if weighted and spur_max_mm > 0 and len(out) > 1:
        out = _drop_spurs(out, taken, P, member, sets, spur_max_mm)
    out.sort(key=lambda c: -c.length_mm)
    return out


def _drop_spurs(
    curves: list[FusedCurve],
    taken: list[np.ndarray],
    P: np.ndarray,
    member: np.ndarray,
    sets: Sequence[PointSet],
    spur_max_mm: float,
    reach_mm: float = 1.0,
) -> list[FusedCurve]:
    """``curves`` without those shorter than ``spur_max_mm`` whose every chain has a
    non-free end (a skeleton junction) within ``reach_mm`` of a point of a longer curve
    (``taken``: each curve's pooled point indices)."""
    keep = []
    for k, (c, idx) in enumerate(zip(curves, taken, strict=True)):
        if c.length_mm >= spur_max_mm:
            keep.append(k)
            continue
        longer = [t for m, t in enumerate(taken) if m != k and curves[m].length_mm > c.length_mm]
        other = P[np.concatenate(longer)] if longer else np.zeros((0, 3))
        if not len(other) or not all(
            _ends_on(sets[j], other, reach_mm) for j in np.unique(member[idx])
        ):
            keep.append(k)
    return [curves[k] for k in keep]


def _ends_on(st: PointSet, taken: np.ndarray, reach_mm: float = 1.0) -> bool:
    """Whether a non-free end of ``st`` lies within ``reach_mm`` of a point of ``taken``."""
    for e, free in zip((0, -1), st.free_ends, strict=True):
        near = len(taken) and np.min(np.linalg.norm(taken - st.points_mm[e], axis=1)) <= reach_mm
        if not free and near:
            return True
    return False


def _junction_cuts(
    near: np.ndarray,
    s: np.ndarray,
    member: np.ndarray,
    sets: Sequence[PointSet],
    start: np.ndarray,
    points: np.ndarray | None = None,
    *,
    max_step_mm: float = 2.0,
    cover_mm: float = 1.0,
    min_spread: float = 0.6,
) -> list[float]:
    """Arc lengths where a spine passes from one defect to another at a junction.

    The spanning tree's longest path can run up one defect and down another where
    defects of one class cross or fan out from one spot. A view then shows the spine's
    stretch as two chains one after the other that meet at a junction of the skeleton
    (a chain end that is not free: the skeleton saw the branches there and did not pair
    them as one line). The spine is cut there when no chain of any view runs through the
    spot (``cover_mm`` either side): a defect that one view shows whole is not cut. With
    ``points`` (the pooled points), neither is a defect that folds over a CAD edge there
    (the skeleton of a sharp bend in the image can hold a junction): two pieces whose far
    ends lie at least ``min_spread`` times the sum of their chords apart turn by 90
    degrees or less (a right-angled fold gives 0.71), while two defects fanning out from
    one spot make a V (0.5 at 60 degrees), as :func:`.pipeline.separate_point_sets` tells
    them apart.

    Returns
    -------
    list of float
        Sorted arc lengths along the spine.
    """
    info = {}
    for k in np.unique(member[near]):
        k = int(k)
        sel = near & (member == k)
        if sel.sum() < 2:
            continue
        ends = (int(start[k]), int(start[k] + len(sets[k]) - 1))
        lo, hi = float(s[sel].min()), float(s[sel].max())
        # Which of the chain's ends lies at the low / high side along the spine.
        low_first = s[ends[0]] <= s[ends[1]]
        free_lo = sets[k].free_ends[0 if low_first else 1]
        free_hi = sets[k].free_ends[1 if low_first else 0]
        idx = np.flatnonzero(sel)
        first, last = idx[np.argmin(s[idx])], idx[np.argmax(s[idx])]
        info[k] = (lo, hi, free_lo, free_hi, first, last)
    cuts = []
    keys = sorted(info, key=lambda k: info[k][0])
    for a in keys:
        for b in keys:
            if a == b or sets[a].view != sets[b].view:
                continue
            lo_a, hi_a, _, free_hi_a, far_a, near_a = info[a]
            lo_b, _, free_lo_b, _, near_b, far_b = info[b]
            if not (0.0 <= lo_b - hi_a <= max_step_mm) or (free_hi_a and free_lo_b):
                continue
            if points is not None:
                chords = float(
                    np.linalg.norm(points[near_a] - points[far_a])
                    + np.linalg.norm(points[far_b] - points[near_b])
                )
                spread = float(np.linalg.norm(points[far_b] - points[far_a]))
                if chords > 0 and spread >= min_spread * chords:
                    continue  # one defect bending (over an edge), not a V
            cut = 0.5 * (hi_a + lo_b)
            through = any(v[0] <= cut - cover_mm and v[1] >= cut + cover_mm for v in info.values())
            if not through:
                cuts.append(cut)
    return sorted(set(cuts))


def _defer_parallel_chains(
    near: np.ndarray,
    s: np.ndarray,
    d: np.ndarray,
    member: np.ndarray,
    sets: Sequence[PointSet],
    max_overlap_mm: float,
) -> np.ndarray:
    """``near`` without the chains that run beside another chain of the same view.

    Two defects of one class that touch (share an end and diverge by less than the spine's
    ``max_offset_mm``) fall into one cluster and onto one spine; a view that sees them
    apart has two chains there, side by side along the spine, where one defect gives one
    chain or pieces one after the other. Of two chains of one view whose stretches along
    the spine overlap by more than ``max_overlap_mm``, the one with the larger median
    distance from the spine is taken out of this spine's points (it is ordered again in
    the next round, its own curve).
    """
    if max_overlap_mm <= 0:
        return near
    span: dict[int, tuple[float, float, float]] = {}
    for k in np.unique(member[near]):
        sel = near & (member == k)
        if sel.sum() >= 2:
            span[int(k)] = (float(s[sel].min()), float(s[sel].max()), float(np.median(d[sel])))
    drop: set[int] = set()
    keys = sorted(span, key=lambda k: span[k][2])  # best fitting first
    for i, a in enumerate(keys):
        for b in keys[i + 1 :]:
            if a in drop or b in drop or sets[a].view != sets[b].view:
                continue
            overlap = min(span[a][1], span[b][1]) - max(span[a][0], span[b][0])
            if overlap > max_overlap_mm:
                drop.add(b)
    if not drop:
        return near
    return near & ~np.isin(member, sorted(drop))


def _bridge_pairs(
    sets: Sequence[PointSet], start: np.ndarray, P: np.ndarray, bridge_max_mm: float
) -> np.ndarray:
    """(m, 2) int: indices into the pooled points of the consecutive points of one set with
    an unseen stretch between them, at most ``bridge_max_mm`` apart."""
    out = []
    if bridge_max_mm > 0:
        for k, st in enumerate(sets):
            if st.unseen_after is None:
                continue
            u = np.asarray(st.unseen_after, dtype=bool).reshape(-1)
            if u.shape != (len(st),):
                raise ValueError(
                    f"unseen_after of the {st.view!r} point set has {u.size} entries, "
                    f"expected one per point ({len(st)})"
                )
            j = np.flatnonzero(u[:-1])
            a, b = int(start[k]) + j, int(start[k]) + j + 1
            ok = np.linalg.norm(P[b] - P[a], axis=1) <= bridge_max_mm
            out.append(np.column_stack([a[ok], b[ok]]))
    return np.vstack(out).astype(np.int64) if out else np.zeros((0, 2), dtype=np.int64)


def _spine_tangent(spine: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Unit tangent of the spine at arc lengths ``s`` (end segments beyond the ends)."""
    if len(spine) < 2:
        return np.tile([1.0, 0.0, 0.0], (len(s), 1))
    d = np.diff(spine, axis=0)
    L = np.linalg.norm(d, axis=1)
    arc = np.r_[0.0, np.cumsum(L)]
    k = np.clip(np.searchsorted(arc, s) - 1, 0, len(d) - 1)
    return d[k] / np.maximum(L[k], 1e-12)[:, None]


def _curve_ends(
    s_all: np.ndarray,
    near: np.ndarray,
    sets: Sequence[PointSet],
    start: np.ndarray,
    C: np.ndarray,
    spine: np.ndarray,
    weighted: bool,
) -> tuple[float, float]:
    """Where the fused curve starts and ends along its spine.

    Each chain with a free end proposes that end, with its variance along the curve.
    The views' proposals are first brought into register (:func:`view_end_offsets`: each
    view's copy of the defect is displaced along the curve by its own calibration error,
    so two views that both see both ends see them shifted the same way). Proposals much
    less certain than the best one (:data:`END_TRUST` times, at least 0.3 mm) are then not
    trusted; of the trusted ones, the outermost wins (a view that sees less of the defect,
    e.g. part of it occluded, stops early), averaged by inverse variance with the others
    that agree with it within 3 sigma. A chain end that is not free (a junction, the image
    border) proposes nothing but bounds the extent: the curve reaches at least that far.
    Without a free end, the outermost point.
    """
    s_in = s_all[near]
    lo, hi = float(s_in.min()), float(s_in.max())
    if not weighted:
        return lo, hi
    cands: dict[str, list[tuple[float, float, str]]] = {"lo": [], "hi": []}
    # A chain end that is not free (a junction, the image border) is no evidence of where
    # the defect ends, but the defect runs at least that far.
    bound = {"lo": np.inf, "hi": -np.inf}
    for k, st in enumerate(sets):
        g = [int(start[k]), int(start[k] + len(st) - 1)]
        order = (0, 1) if s_all[g[0]] <= s_all[g[1]] else (1, 0)
        for side, e in zip(("lo", "hi"), order, strict=True):
            if not st.free_ends[e] and near[g[e]]:
                x = float(s_all[g[e]])
                bound[side] = min(bound[side], x) if side == "lo" else max(bound[side], x)
        ok = [bool(st.free_ends[0] and near[g[0]]), bool(st.free_ends[1] and near[g[1]])]
        if not any(ok):
            continue
        for side, e in zip(("lo", "hi"), order, strict=True):
            if not ok[e]:
                continue
            t = _spine_tangent(spine, s_all[g[e] : g[e] + 1])[0]
            var = float(t @ C[g[e]] @ t)
            cands[side].append((float(s_all[g[e]]), max(var, 1e-8), st.view))
    shift = view_end_offsets({side: [(v, s, var) for s, var, v in c] for side, c in cands.items()})
    out = []
    for side, default in (("lo", lo), ("hi", hi)):
        c = [(s - shift.get(v, 0.0), var) for s, var, v in cands[side]]
        if not c:
            out.append(default)
            continue
        sig = np.sqrt([v for _, v in c])
        trusted = [x for x, sg in zip(c, sig, strict=True) if sg <= max(END_TRUST * sig.min(), 0.3)]
        sign = 1.0 if side == "hi" else -1.0
        outer = max(trusted, key=lambda x: sign * x[0])
        agree = [x for x in trusted if abs(x[0] - outer[0]) <= 3.0 * np.sqrt(x[1] + outer[1])]
        w = np.array([1.0 / v for _, v in agree])
        end = float(np.sum(w * np.array([x for x, _ in agree])) / w.sum())
        out.append(min(end, bound["lo"]) if side == "lo" else max(end, bound["hi"]))
    if out[1] <= out[0]:
        return lo, hi
    return out[0], out[1]


def view_end_offsets(
    proposals: dict[str, Sequence[tuple[str, float, float]]], *, max_sigmas: float = 3.0
) -> dict[str, float]:
    """Along-curve displacement of each view's copy of one defect, from its end proposals.

    Each view lifts the defect with its own camera's calibration error, which moves its
    copy of the curve rigidly by a few tenths of a millimetre; along the curve nothing in
    the points shows it, but the ends do. When two views both see both ends and one view's
    ends both lie beyond the other's on the *same* side (shifted, not shorter), the
    smaller of the two end differences is their relative displacement; what one end
    differs beyond it is the view seeing less there (an occlusion), which the outermost
    rule of the extent keeps. A difference larger than ``max_sigmas`` times the two ends'
    combined sigma along the curve is not a calibration shift and is left alone.

    The offsets are then split between the views by their information (inverse mean end
    variance; they sum to zero, weighted): the curve's ends land where the
    information-weighted mean of the views puts them, and its length is the views'
    common length rather than that of their overlap or their union.

    Parameters
    ----------
    proposals : {"lo": [(view, s_mm, var_mm2), ...], "hi": [...]}
        Free-end proposals on each side, arc length along the spine and variance along it.
    max_sigmas : float

    Returns
    -------
    dict of view name to float
        The offset (mm along the spine) to subtract from each view's proposals; views
        without both ends are not in it.
    """
    ends: dict[str, dict[str, tuple[float, float]]] = {}
    for side, sign in (("lo", -1.0), ("hi", 1.0)):
        for view, s, var in proposals.get(side, ()):
            cur = ends.setdefault(view, {}).get(side)
            if cur is None or sign * s > sign * cur[0]:  # the view's outermost end
                ends[view][side] = (float(s), float(var))
    views = sorted(v for v, e in ends.items() if "lo" in e and "hi" in e)
    if len(views) < 2:
        return {}
    rows, rhs = [], []
    for i, a in enumerate(views):
        for b in views[i + 1 :]:
            d_lo = ends[a]["lo"][0] - ends[b]["lo"][0]
            d_hi = ends[a]["hi"][0] - ends[b]["hi"][0]
            if d_lo * d_hi <= 0:
                continue  # one is longer at both ends or equal: a visibility difference
            d = float(np.sign(d_lo) * min(abs(d_lo), abs(d_hi)))
            var = 0.5 * sum(ends[v][s][1] for v in (a, b) for s in ("lo", "hi"))
            if abs(d) > max_sigmas * np.sqrt(var):
                continue
            row = np.zeros(len(views))
            row[i], row[views.index(b)] = 1.0, -1.0
            rows.append(row)
            rhs.append(d)
    if not rows:
        return {}
    info = np.array([2.0 / (ends[v]["lo"][1] + ends[v]["hi"][1]) for v in views])
    A = np.vstack([*rows, info / info.sum()])
    b = np.r_[rhs, 0.0]
    x = np.linalg.lstsq(A, b, rcond=None)[0]
    return {v: float(x[i]) for i, v in enumerate(views)}


def _bin_curve(
    P: np.ndarray,
    C: np.ndarray,
    src: np.ndarray,
    s: np.ndarray,
    lo_s: float,
    hi_s: float,
    cls: str,
    weighted: bool,
    step: float,
    smoothing_bins: float,
    fill_gap_mm: float,
    sets: Sequence[PointSet],
    member: np.ndarray,
    probs: list[float],
    bridge_spans: Sequence[tuple[float, float]] = (),
    bridge_sigma_fraction: float = 0.1,
    end_spans: Sequence[tuple[float, float]] = (),
    bridge_path: Callable[[np.ndarray], np.ndarray] | None = None,
) -> list[FusedCurve]:
    total = hi_s - lo_s
    nb = max(1, int(np.ceil(total / step - 1e-9)))
    width = total / nb if total > 0 else step
    b = np.clip(((s - lo_s) / max(width, 1e-12)).astype(int), 0, nb - 1)
    W = np.linalg.pinv(C + 1e-10 * np.eye(3)) if weighted else np.broadcast_to(np.eye(3), C.shape)
    tr_w = 1.0 / np.maximum(np.trace(C, axis1=1, axis2=2), 1e-12) if weighted else np.ones(len(C))
    Wsum = np.zeros((nb, 3, 3))
    WX = np.zeros((nb, 3))
    np.add.at(Wsum, b, W)
    np.add.at(WX, b, np.einsum("nij,nj->ni", W, P))
    wsum = np.zeros(nb)
    np.add.at(wsum, b, tr_w)
    Cbar = np.zeros((nb, 3, 3))
    np.add.at(Cbar, b, tr_w[:, None, None] * C)
    sbar = np.zeros(nb)
    np.add.at(sbar, b, tr_w * s)
    filled = wsum > 0
    X = np.full((nb, 3), np.nan)
    X[filled] = np.linalg.solve(Wsum[filled], WX[filled][..., None])[..., 0]
    Cbar[filled] /= wsum[filled, None, None]
    sbar[filled] /= wsum[filled]
    # Per-bin source: the one with the largest share of weight.
    share = {name: np.zeros(nb) for name in SOURCES}
    for name in SOURCES:
        sel = src == name
        if sel.any():
            np.add.at(share[name], b[sel], tr_w[sel])
    stack = np.stack([share[name] for name in SOURCES])
    bin_src = np.array(SOURCES, dtype=object)[np.argmax(stack, axis=0)]
    views_of_bin = [set() for _ in range(nb)]
    for k, m in zip(b, member, strict=True):
        views_of_bin[k].add(sets[m].view)

    # Split at long gaps, fill short ones and those a bridge spans (an unseen stretch).
    pieces = []
    gap_bins = max(1, int(np.floor(fill_gap_mm / max(width, 1e-12))))
    cur: list[int] = []
    bridged: list[tuple[int, int]] = []  # (last bin before, first bin after) of a bridge
    run = 0
    for k in range(nb):
        if filled[k]:
            if cur and run > 0:
                s_a, s_b = sbar[cur[-1]], sbar[k]
                if _spanned(end_spans, s_a, s_b, width) or (
                    run > gap_bins and _spanned(bridge_spans, s_a, s_b, width)
                ):
                    bridged.append((cur[-1], k))
                elif run > gap_bins:
                    pieces.append(cur)
                    cur = []
            cur.append(k)
            run = 0
        else:
            run += 1
    if cur:
        pieces.append(cur)
    out = []
    for piece in pieces:
        ks = np.asarray(piece)
        sk = sbar[ks]
        Xk = X[ks]
        Ck = Cbar[ks]
        srck = bin_src[ks]
        views = sorted(set().union(*(views_of_bin[k] for k in ks)))
        # Ends: the curve's extent (``lo_s``, ``hi_s``: the chains' free ends, which can lie
        # a little beyond the points once the views are in register) at its two outer
        # ends; at a gap that splits it, the extent of the points of the piece.
        first_lo = lo_s + ks[0] * width
        last_hi = lo_s + (ks[-1] + 1) * width
        s_in = s[(b >= ks[0]) & (b <= ks[-1])]
        s_lo = lo_s if piece is pieces[0] else max(first_lo, float(s_in.min()))
        s_hi = hi_s if piece is pieces[-1] else min(last_hi, float(s_in.max()))
        if len(ks) >= 2:
            t0 = Xk[1] - Xk[0]
            t1 = Xk[-1] - Xk[-2]
            d0 = max(sk[1] - sk[0], 1e-9)
            d1 = max(sk[-1] - sk[-2], 1e-9)
            start = Xk[0] + (s_lo - sk[0]) * t0 / d0
            end = Xk[-1] + (s_hi - sk[-1]) * t1 / d1
            Xk = np.vstack([start, Xk, end])
            Ck = np.concatenate([Ck[:1], Ck, Ck[-1:]])
            srck = np.r_[srck[:1], srck, srck[-1:]]
            sk = np.r_[s_lo, sk, s_hi]
        # Bridged gaps: vertices on the chord (before smoothing, so that it runs over
        # evenly spaced vertices). Xk has the start vertex before the bins' vertices.
        first = 1 if len(ks) >= 2 else 0
        pos = {int(k): i + first for i, k in enumerate(ks)}
        gaps = [(pos[i], pos[j]) for i, j in bridged if i in pos and j in pos]
        Xk, Ck, srck = _fill_bridges(Xk, Ck, srck, gaps, step, bridge_sigma_fraction, bridge_path)
        # Smooth the inner vertices lightly.
        if smoothing_bins > 0 and len(Xk) > 4:
            sm = gaussian_filter1d(Xk, smoothing_bins, axis=0, mode="nearest")
            Xk = np.vstack([Xk[:1], sm[1:-1], Xk[-1:]])
        poly, Cp, srcp = _resample(Xk, Ck, srck, step)
        prob = float(np.mean(probs)) if probs else None
        out.append(FusedCurve(cls, poly, Cp, tuple(str(v) for v in srcp), tuple(views), prob))
    return out


def _spanned(spans: Sequence[tuple[float, float]], s_a: float, s_b: float, width: float) -> bool:
    """Whether one of ``spans`` (arc-length intervals) covers the gap from ``s_a`` to ``s_b``."""
    return any(lo <= s_a + width and hi >= s_b - width for lo, hi in spans)


def _fill_bridges(
    X: np.ndarray,
    C: np.ndarray,
    src: np.ndarray,
    gaps: Sequence[tuple[int, int]],
    step: float,
    sigma_fraction: float,
    path: Callable[[np.ndarray], np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Vertices every ``step`` on the chord of each bridged gap ``(i, j)`` (vertex indices),
    with the covariances interpolated between its ends plus an isotropic
    ``(sigma_fraction * chord length)^2``; sources from the nearer end. With ``path``,
    every ``step / 4`` on the chord, each vertex moved by ``path`` (onto the surface)."""
    if not gaps:
        return X, C, src
    Xs, Cs, ss = [], [], []
    prev = 0
    for i, j in sorted(gaps):
        Xs.append(X[prev : i + 1])
        Cs.append(C[prev : i + 1])
        ss.append(src[prev : i + 1])
        g = float(np.linalg.norm(X[j] - X[i]))
        n = int(np.ceil(g / step - 1e-9)) * (4 if path is not None else 1)
        if n >= 2:
            f = (np.arange(1, n) / n)[:, None]
            chord = X[i] + f * (X[j] - X[i])
            Xs.append(chord if path is None else np.asarray(path(chord), dtype=np.float64))
            extra = (sigma_fraction * g) ** 2 * np.eye(3)
            Cs.append((1 - f[:, :, None]) * C[i] + f[:, :, None] * C[j] + extra)
            ss.append(np.where(f[:, 0] < 0.5, src[i], src[j]))
        prev = i + 1
    Xs.append(X[prev:])
    Cs.append(C[prev:])
    ss.append(src[prev:])
    return np.vstack(Xs), np.concatenate(Cs), np.concatenate(ss)


def _resample(
    X: np.ndarray, C: np.ndarray, src: np.ndarray, step: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Resample a polyline at equal arc-length steps <= ``step``; covariances and sources
    follow the nearest original vertex."""
    if len(X) < 2:
        return X.copy(), C.copy(), src.copy()
    arc = arc_length(X)
    total = arc[-1]
    if total <= 0:
        return X[:1].copy(), C[:1].copy(), src[:1].copy()
    n = max(1, int(np.ceil(total / step - 1e-9)))
    si = np.linspace(0.0, total, n + 1)
    poly = np.column_stack([np.interp(si, arc, X[:, d]) for d in range(3)])
    nearest = np.clip(np.searchsorted(arc, si), 0, len(X) - 1)
    left = np.clip(nearest - 1, 0, len(X) - 1)
    pick = np.where(np.abs(arc[left] - si) < np.abs(arc[nearest] - si), left, nearest)
    return poly, C[pick], src[pick]


# --------------------------------------------------------------------------- bounds
def curve_bound(
    polyline_mm: Any,
    covariances: Any,
    *,
    level: float = 0.95,
    model_sigma_mm: float = 0.0,
    scale: float = 1.0,
) -> tuple[np.ndarray, float]:
    """records-v1 ``sigma_mm`` per vertex and the curve's ``bound95_mm``.

    Parameters
    ----------
    polyline_mm : (k, 3) float
    covariances : (k, 3, 3) float
        Per-vertex error covariance, mm^2.
    level : float
        Coverage of the bound (0.95).
    model_sigma_mm : float
        Isotropic 1-sigma added for what the first-order model leaves out (centreline
        localisation on the mask, smoothing).
    scale : float
        Factor on the sigmas of the first-order model (its calibration against simulated
        ground truth over re-drawn calibrations, docs/lifting.md).

    Returns
    -------
    sigma_mm : (k,) float64
        Per-axis 1-sigma of each vertex's distance from the true curve (the error
        across the curve, :func:`~inspection.weld.lifting.uncertainty.perpendicular_sigma`).
    bound_mm : float
        The radius holding ``level`` of the vertices' distances from the true curve: inner
        vertices with their error across the curve, the two end vertices with their full
        error (beyond a curve's end the distance is to its end point).
    """
    p = as_points(polyline_mm, 3, "polyline_mm")
    Cv = np.asarray(covariances, dtype=np.float64)
    if Cv.shape != (len(p), 3, 3):
        raise ValueError(f"covariances must have shape ({len(p)}, 3, 3), got {Cv.shape}")
    if len(p) == 0:
        return np.zeros(0), 0.0
    Cv = scale**2 * Cv + (model_sigma_mm**2) * np.eye(3)
    if len(p) == 1:
        return np.sqrt(np.trace(Cv, axis1=1, axis2=2) / 3.0), distance_quantile(Cv, level)
    t = np.gradient(p, axis=0)
    Cp = perpendicular_covariance(Cv, t)
    sigma = perpendicular_sigma(Cp)
    mixed = Cp.copy()
    mixed[0], mixed[-1] = Cv[0], Cv[-1]
    return sigma, distance_quantile(mixed, level)
