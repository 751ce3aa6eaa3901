"""Defect masks to ordered one-pixel centrelines ("chains"), per class.

The weld paper (Sec. 3) reduces the decoded masks of thin, elongated defects to
one-pixel-wide centrelines "by applying a morphological opening to remove isolated noise,
followed by an iterative thinning (skeletonization) operator". Here, per class and per
8-connected component of the mask:

1. **clean-up** (:func:`clean_mask`): an opening *by reconstruction*: a component is kept
   (with its exact shape) when anything of it survives an erosion by a disk and it has
   at least ``min_area_px`` pixels. A plain opening would also erase scratches thinner
   than the disk, which at binned resolutions are one or two pixels wide;
2. **thinning**: ``skimage.morphology.skeletonize`` (Zhang-Suen);
3. **graph walk** (:func:`skeleton_chains`): skeleton pixels become a graph (8-neighbours,
   without the diagonal edges that duplicate a 4-neighbour path); it is cut into branches
   at end points and junctions, spurs (branches from a junction to a free end shorter
   than ``spur_px + spur_width_factor * local half-width``, the size of the medial-axis
   branches into the corners of a wide mask) are pruned, and at each remaining junction
   the two branches that continue each other most straightly are joined, so crossing
   defects stay whole;
4. **ordering and ends**: each chain is smoothed lightly, resampled at equal arc-length
   steps and extended at its free ends to where the defect ends. Thinning stops half a
   width short of a flat end (the medial axis ends at the centre of the largest inscribed
   disk), so the end is moved along the chain's end tangent to the mask boundary and then
   back by the half-width for round ends (a scratch: the tool tip's round cap) or not at
   all for flat ends (a missing weld: the bead is cut square across).

skan (a skeleton-graph library) is not a project dependency and its graph is not
junction-pairing aware, so the walk is written here on numpy and OpenCV labelling.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np
from skimage.morphology import skeletonize

from inspection.weld.lifting._arrays import as_label_mask

__all__ = [
    "CLASS_IDS",
    "PixelChain",
    "SkeletonSettings",
    "clean_mask",
    "mask_chains",
    "resample_chain",
    "skeleton_chains",
]

#: Mask values of the defect classes (archive-v1 labels and records-v1 masks).
CLASS_IDS: dict[str, int] = {"scratch": 1, "missing_weld": 2}

_OFFSETS = np.array([(-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)])


@dataclass(frozen=True)
class SkeletonSettings:
    """Parameters of mask clean-up and centreline extraction (pixels of the mask).

    Attributes
    ----------
    opening_radius_px : int
        Disk radius of the opening by reconstruction (0: area filter only).
    min_area_px : int
        Smaller components are noise.
    min_extent_px : float
        Components at least this long are kept even when thinner than the opening disk.
    spur_px : float
        Spurs shorter than ``spur_px + spur_width_factor * half-width`` are pruned.
    spur_width_factor : float
    join_angle_deg : float
        Two branches at a junction are joined when they continue each other within this
        angle of a straight line.
    step_px : float
        Spacing of the chain points, px of arc length.
    smoothing_px : float
        Width (1-sigma, px of arc length) of the Gaussian that smooths the pixel staircase.
    min_length_px : float
        Shorter chains (after end extension) are dropped.
    border_margin_px : float
        A chain end within this many pixels plus its half-width of the image border is
        not a free end: the defect may go on outside the field of view (0: off).
    absorb : mapping of class name to class name
        The first class's mask takes in the pixels of the second that fill a gap in it
        narrower than ``absorb_px``: a scratch across a missing weld is labelled scratch
        there and would cut the missing weld in two side-by-side pieces (two chains of one
        defect); the scratch itself keeps its pixels.
    absorb_px : float
        Diameter of the closing that finds such gaps, px (0: off).
    end_caps : mapping of class name to {"round", "flat"}
        How the defect ends (see the module docstring).
    """

    opening_radius_px: int = 1
    min_area_px: int = 4
    min_extent_px: float = 12.0
    spur_px: float = 3.0
    spur_width_factor: float = 2.0
    join_angle_deg: float = 45.0
    step_px: float = 1.5
    smoothing_px: float = 1.5
    min_length_px: float = 3.0
    border_margin_px: float = 2.0
    absorb: Mapping[str, str] = field(default_factory=lambda: {"missing_weld": "scratch"})
    absorb_px: float = 15.0
    end_caps: Mapping[str, str] = field(
        default_factory=lambda: {"scratch": "round", "missing_weld": "flat"}
    )

    def __post_init__(self) -> None:
        bad = {k: v for k, v in self.end_caps.items() if v not in ("round", "flat")}
        if bad:
            raise ValueError(f"end_caps values must be 'round' or 'flat', got {bad}")
        if self.opening_radius_px < 0 or self.min_area_px < 0:
            raise ValueError("opening_radius_px and min_area_px must be >= 0")
        if not (self.step_px > 0 and self.smoothing_px >= 0):
            raise ValueError("step_px must be > 0 and smoothing_px >= 0")

    def scaled(self, factor: float) -> SkeletonSettings:
        """The same settings for an image ``factor`` times the linear size (radius rounded)."""
        from dataclasses import replace

        return replace(
            self,
            opening_radius_px=int(round(self.opening_radius_px * factor)),
            min_area_px=int(round(self.min_area_px * factor * factor)),
            min_extent_px=self.min_extent_px * factor,
            spur_px=self.spur_px * factor,
            step_px=max(0.5, self.step_px * factor),
            smoothing_px=self.smoothing_px * factor,
            min_length_px=self.min_length_px * factor,
            border_margin_px=self.border_margin_px * factor,
            absorb_px=self.absorb_px * factor,
        )


@dataclass(frozen=True, eq=False)
class PixelChain:
    """An ordered centreline of one defect in one view.

    Attributes
    ----------
    class_name : str
        ``scratch`` or ``missing_weld``.
    pixels : (n, 2) float64
        Raw (distorted) pixel coordinates ``[x, y]`` in order along the defect, about
        ``step_px`` apart.
    half_width_px : (n,) float64
        Half the mask width at each point (distance transform), px.
    free_ends : (2,) bool
        Whether the first / last point is a free end of the defect (not a junction).
    probability : float or None
        Mean segmenter probability over the component's pixels; None without one.
    component : int
        Index of the mask component (per class) the chain came from.
    """

    class_name: str
    pixels: np.ndarray
    half_width_px: np.ndarray
    free_ends: tuple[bool, bool]
    probability: float | None
    component: int

    def __len__(self) -> int:
        return len(self.pixels)

    @property
    def length_px(self) -> float:
        return (
            float(np.linalg.norm(np.diff(self.pixels, axis=0), axis=1).sum())
            if len(self.pixels) > 1
            else 0.0
        )


# --------------------------------------------------------------------------- clean-up
def clean_mask(
    binary: Any, *, opening_radius_px: int = 1, min_area_px: int = 4, min_extent_px: float = 12.0
) -> np.ndarray:
    """Remove isolated noise from a binary mask: opening by reconstruction plus an area filter.

    Parameters
    ----------
    binary : (H, W) bool or integer
        Non-zero is foreground.
    opening_radius_px : int
        Radius of the erosion disk; a component survives when any pixel of it survives the
        erosion (and it is then kept whole). 0 skips the erosion.
    min_area_px : int
        Components with fewer pixels are removed.
    min_extent_px : float
        A component whose bounding box is at least this long survives the erosion test
        even when it is thinner than the disk: a thin scratch seen at grazing incidence is
        one or two pixels wide but long, not noise.

    Returns
    -------
    (H, W) bool
    """
    m = np.asarray(binary)
    if m.ndim != 2:
        raise ValueError(f"binary must be a 2-D mask, got shape {m.shape}")
    m8 = (m != 0).astype(np.uint8)
    n, labels, stats, _ = cv2.connectedComponentsWithStats(m8, connectivity=8)
    keep = np.zeros(n, dtype=bool)
    keep[1:] = stats[1:, cv2.CC_STAT_AREA] >= max(1, min_area_px)
    if opening_radius_px > 0 and n > 1:
        r = int(opening_radius_px)
        disk = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
        eroded = cv2.erode(m8, disk, borderType=cv2.BORDER_CONSTANT, borderValue=0)
        survived = np.zeros(n, dtype=bool)
        survived[np.unique(labels[eroded > 0])] = True
        extent = np.maximum(stats[:, cv2.CC_STAT_WIDTH], stats[:, cv2.CC_STAT_HEIGHT])
        keep &= survived | (extent >= min_extent_px)
    keep[0] = False
    return keep[labels]


# --------------------------------------------------------------------------- graph walk
def _neighbour_graph(skel: np.ndarray) -> tuple[np.ndarray, list[list[int]]]:
    """Skeleton pixel coordinates (k, 2) as (row, col) and their adjacency lists.

    A diagonal edge is dropped when a 4-neighbour path of two steps joins the same pixels
    (the staircase corners thinning leaves), so interior pixels have exactly two neighbours.
    """
    rc = np.argwhere(skel)
    idx = np.full(skel.shape, -1, dtype=np.int64)
    idx[rc[:, 0], rc[:, 1]] = np.arange(len(rc))
    H, W = skel.shape
    adj: list[list[int]] = [[] for _ in range(len(rc))]
    for dr, dc in _OFFSETS:
        r2, c2 = rc[:, 0] + dr, rc[:, 1] + dc
        inside = (r2 >= 0) & (r2 < H) & (c2 >= 0) & (c2 < W)
        j = np.full(len(rc), -1, dtype=np.int64)
        j[inside] = idx[r2[inside], c2[inside]]
        ok = j >= 0
        if dr != 0 and dc != 0:
            ra, ca = rc[:, 0] + dr, rc[:, 1]
            rb, cb = rc[:, 0], rc[:, 1] + dc
            in_a = (ra >= 0) & (ra < H)
            in_b = (cb >= 0) & (cb < W)
            via_a = np.zeros(len(rc), dtype=bool)
            via_b = np.zeros(len(rc), dtype=bool)
            via_a[in_a] = skel[ra[in_a], ca[in_a]]
            via_b[in_b] = skel[rb[in_b], cb[in_b]]
            ok &= ~(via_a | via_b)
        for i in np.flatnonzero(ok):
            adj[i].append(int(j[i]))
    return rc, adj


@dataclass
class _Branch:
    path: list[int]  # pixel indices, first and last are node pixels (or the cycle start)
    ends: tuple[int, int]  # node ids at the two ends (-1: none, a cycle)


def _branches(adj: list[list[int]]) -> tuple[list[_Branch], np.ndarray, list[list[int]]]:
    """Cut the skeleton graph at end points and junction clusters.

    Returns the branches, the node id of every pixel (-1 for interior pixels) and the
    pixels of each node (a junction cluster can hold several pixels).
    """
    k = len(adj)
    deg = np.array([len(a) for a in adj], dtype=np.int64)
    is_node = deg != 2
    node_of = np.full(k, -1, dtype=np.int64)
    nodes: list[list[int]] = []
    for i in np.flatnonzero(is_node):  # junction pixels that touch form one node
        if node_of[i] >= 0:
            continue
        nid = len(nodes)
        stack, members = [int(i)], []
        node_of[i] = nid
        while stack:
            p = stack.pop()
            members.append(p)
            if deg[p] >= 3:
                for q in adj[p]:
                    if is_node[q] and deg[q] >= 3 and node_of[q] < 0:
                        node_of[q] = nid
                        stack.append(q)
        nodes.append(members)
    visited = np.zeros(k, dtype=bool)
    branches: list[_Branch] = []
    seen_direct: set[tuple[int, int]] = set()
    for nid, members in enumerate(nodes):
        for p in members:
            for q in adj[p]:
                if node_of[q] == nid:
                    continue
                if node_of[q] >= 0:  # node next to node: a two-pixel branch
                    key = (min(p, q), max(p, q))
                    if key not in seen_direct:
                        seen_direct.add(key)
                        branches.append(_Branch([p, q], (nid, int(node_of[q]))))
                    continue
                if visited[q]:
                    continue
                path = [p, q]
                prev, cur = p, q
                visited[cur] = True
                while node_of[cur] < 0:
                    nxt = [r for r in adj[cur] if r != prev]
                    if not nxt:  # pragma: no cover - cannot happen with deg == 2
                        break
                    prev, cur = cur, nxt[0]
                    path.append(cur)
                    if node_of[cur] < 0:
                        if visited[cur]:  # pragma: no cover - defensive
                            break
                        visited[cur] = True
                branches.append(_Branch(path, (nid, int(node_of[cur]))))
    # Cycles (components without any node): cut at their first pixel.
    for i in range(k):
        if visited[i] or is_node[i]:
            continue
        path = [i]
        visited[i] = True
        prev, cur = -1, i
        while True:
            nxt = [r for r in adj[cur] if r != prev and not visited[r]]
            if not nxt:
                break
            prev, cur = cur, nxt[0]
            visited[cur] = True
            path.append(cur)
        path.append(i)
        branches.append(_Branch(path, (-1, -1)))
    return branches, node_of, nodes


def _prune(skel: np.ndarray, dt: np.ndarray, settings: SkeletonSettings) -> np.ndarray:
    """Remove short spurs (free end to junction) until none is left."""
    skel = skel.copy()
    for _ in range(20):
        rc, adj = _neighbour_graph(skel)
        if len(rc) == 0:
            return skel
        branches, _, nodes = _branches(adj)
        deg_node = [0] * len(nodes)
        for b in branches:
            for e in b.ends:
                if e >= 0:
                    deg_node[e] += 1
        removed = False
        for b in branches:
            a, z = b.ends
            if a < 0 or len(branches) <= 1:
                continue
            end_free = [len(nodes[e]) == 1 and deg_node[e] == 1 for e in (a, z)]
            if end_free[0] == end_free[1]:
                continue  # both free (a whole chain) or both junctions (an inner branch)
            junction = z if end_free[0] else a
            jr, jc = rc[nodes[junction][0]]
            limit = settings.spur_px + settings.spur_width_factor * float(dt[jr, jc])
            if len(b.path) - 1 < limit:
                inner = b.path[1:] if not end_free[0] else b.path[:-1]
                pts = rc[[p for p in inner if p not in nodes[junction]]]
                skel[pts[:, 0], pts[:, 1]] = False
                removed = True
        if not removed:
            return skel
        skel = skeletonize(skel)
    return skel


def _pair_across_crossings(
    branches: list[_Branch],
    ports: dict[int, list[tuple[int, int]]],
    partner: dict[tuple[int, int], tuple[int, int]],
    dirs: dict[tuple[int, int], np.ndarray],
    rc: np.ndarray,
    nodes: list[list[int]],
    dt: np.ndarray,
    cos_limit: float,
) -> None:
    """Pair the four arms of a shallow crossing of two lines (``partner``, in place).

    Two thin lines crossing at a shallow angle do not meet in one skeleton junction: the
    skeleton of the X is two junctions joined by a short inner branch, each with two
    outer arms. Pairing each junction on its own joins one arm to the inner branch, and
    which one depends on a few pixels: a line may run in on one defect and out on the
    other, and the other two arms are left as chains ending at the junctions (one defect
    seen as two pieces). Here, where an inner branch at most ``8 * max(4, 2 * dt)`` px
    long joins two junctions of three arms each and both junctions paired their arms
    with it, the four outer arms are paired across the crossing as two straight lines:
    of the two ways to pair the first junction's arms with the second's, the one whose
    worse pair is straighter, if both its pairs continue each other within the join
    angle and each pair's line passes through both junctions (the step between them lies
    within ``4 dt + 2`` px of it, about two line widths: two side branches at different
    places of one line are not in line, not a crossing). One pair runs through the inner branch, the other steps over the crossing
    from one junction to the other (the chain walk jumps the few pixels between them).
    """
    for bi, b in enumerate(branches):
        n1, n2 = b.ends
        if n1 < 0 or n2 < 0 or n1 == n2:
            continue
        m1, m2 = (bi, 0), (bi, 1)
        if m1 not in partner or m2 not in partner:
            continue  # the inner branch is not part of a through line
        r1, c1 = rc[nodes[n1][0]]
        r2, c2 = rc[nodes[n2][0]]
        half = float(max(dt[r1, c1], dt[r2, c2]))
        if len(b.path) - 1 > 8.0 * max(4.0, 2.0 * half):
            continue
        step = np.array([r2 - r1, c2 - c1], dtype=np.float64)
        arms1 = [p for p in ports.get(n1, []) if p[0] != bi]
        arms2 = [q for q in ports.get(n2, []) if q[0] != bi]
        if len(arms1) != 2 or len(arms2) != 2 or not all(a in dirs for a in arms1 + arms2):
            continue
        if {a[0] for a in arms1} & {a[0] for a in arms2}:
            continue  # an arm that runs from one junction to the other: a loop, not an X
        options = []
        for q_first in (arms2, arms2[::-1]):
            pairs = list(zip(arms1, q_first, strict=True))
            worst = max(float(dirs[p] @ dirs[q]) for p, q in pairs)
            # Each line passes through both junctions (they lie where the two lines
            # overlap): the step from one to the other is within about two line widths
            # of it. Two side branches at different places of one line are not in line.
            off = 0.0
            for p, q in pairs:
                u = dirs[q] - dirs[p]
                u = u / max(float(np.linalg.norm(u)), 1e-9)
                off = max(off, abs(float(u[0] * step[1] - u[1] * step[0])))
            options.append((worst, off, pairs))
        worst, off, pairs = min(options, key=lambda o: o[0])
        if worst > cos_limit or off > 4.0 * half + 2.0:
            continue
        for a in (*arms1, *arms2, m1, m2):
            partner.pop(a, None)
        (pa, qa), (pb, qb) = pairs
        # the first line through the inner branch, the second over the crossing
        partner[pa], partner[m1] = m1, pa
        partner[qa], partner[m2] = m2, qa
        partner[pb], partner[qb] = qb, pb


def _direction(rc: np.ndarray, path: list[int], reach: int) -> np.ndarray:
    """Unit direction (row, col) leaving the first pixel of ``path``, over ``reach`` pixels."""
    j = min(len(path) - 1, max(1, reach))
    v = (rc[path[j]] - rc[path[0]]).astype(np.float64)
    n = np.linalg.norm(v)
    return v / n if n > 0 else v


def skeleton_chains(
    binary: Any, settings: SkeletonSettings | None = None
) -> list[tuple[np.ndarray, tuple[bool, bool]]]:
    """Ordered one-pixel centrelines of a binary mask.

    Parameters
    ----------
    binary : (H, W) bool
        The (cleaned) mask of one defect class, or a crop of it.
    settings : SkeletonSettings, optional

    Returns
    -------
    list of ((n, 2) float64, (bool, bool))
        Each chain's pixel centres ``[x, y]`` in order (one per skeleton pixel, before
        smoothing and resampling), and whether its first / last pixel is a free end.
    """
    s = SkeletonSettings() if settings is None else settings
    m = np.asarray(binary) != 0
    if m.ndim != 2:
        raise ValueError(f"binary must be a 2-D mask, got shape {m.shape}")
    if not m.any():
        return []
    dt = cv2.distanceTransform(np.pad(m, 1).astype(np.uint8), cv2.DIST_L2, 5)[1:-1, 1:-1]
    skel = _prune(skeletonize(m), dt, s)
    rc, adj = _neighbour_graph(skel)
    if len(rc) == 0:
        return []
    if len(rc) == 1:
        p = rc[0, ::-1].astype(np.float64)[None, :]
        return [(p, (True, True))]
    branches, _, nodes = _branches(adj)
    deg_node = [0] * len(nodes)
    for b in branches:
        for e in b.ends:
            if e >= 0:
                deg_node[e] += 1

    # Pair branches at each junction: most nearly straight continuation first.
    cos_limit = -np.cos(np.deg2rad(s.join_angle_deg))
    partner: dict[tuple[int, int], tuple[int, int]] = {}  # (branch, end 0|1) -> (branch, end)
    ports: dict[int, list[tuple[int, int]]] = {}
    for bi, b in enumerate(branches):
        for end, nid in enumerate(b.ends):
            if nid >= 0 and deg_node[nid] >= 3:
                ports.setdefault(nid, []).append((bi, end))
    all_dirs: dict[tuple[int, int], np.ndarray] = {}
    for nid, plist in ports.items():
        jr, jc = rc[nodes[nid][0]]
        reach = int(max(4, 2 * dt[jr, jc]))
        dirs = {}
        for bi, end in plist:
            path = branches[bi].path if end == 0 else branches[bi].path[::-1]
            dirs[(bi, end)] = _direction(rc, path, reach)
        pairs = []
        for i in range(len(plist)):
            for j in range(i + 1, len(plist)):
                if plist[i][0] == plist[j][0]:
                    continue  # a loop back to the same junction
                c = float(dirs[plist[i]] @ dirs[plist[j]])
                if c <= cos_limit:
                    pairs.append((c, plist[i], plist[j]))
        for _, p, q in sorted(pairs):
            if p not in partner and q not in partner:
                partner[p] = q
                partner[q] = p
        all_dirs.update(dirs)
    _pair_across_crossings(branches, ports, partner, all_dirs, rc, nodes, dt, cos_limit)

    def free(bi: int, end: int) -> bool:
        nid = branches[bi].ends[end]
        return nid < 0 or deg_node[nid] == 1

    chains = []
    used = [False] * len(branches)
    order = sorted(range(len(branches)), key=lambda i: (any((i, e) in partner for e in (0, 1)), i))
    for start in order:
        if used[start]:
            continue
        # Walk backwards to a chain end first, so that the chain starts at an end.
        bi, end = start, 0
        for _ in range(len(branches)):
            if (bi, end) not in partner:
                break
            nb, ne = partner[(bi, end)]
            if used[nb] or nb == start:
                break  # a closed loop of joined branches: start anywhere
            bi, end = nb, 1 - ne
        # Now walk forwards from (bi, end) through the partners.
        pix: list[int] = []
        first_free = free(bi, end)
        last_free = True
        while True:
            used[bi] = True
            path = branches[bi].path if end == 0 else branches[bi].path[::-1]
            pix.extend(path if not pix else path[1:])
            out_end = 1 - end
            last_free = free(bi, out_end)
            nxt = partner.get((bi, out_end))
            if nxt is None or used[nxt[0]]:
                break
            bi, end = nxt
        pts = rc[pix][:, ::-1].astype(np.float64)
        keep = np.r_[True, np.any(np.diff(pts, axis=0) != 0, axis=1)]
        chains.append((pts[keep], (bool(first_free), bool(last_free))))
    return chains


# --------------------------------------------------------------------------- resampling
def resample_chain(points: Any, step_px: float, smoothing_px: float = 0.0) -> np.ndarray:
    """A pixel chain smoothed (Gaussian over arc length) and resampled at equal steps.

    The end points are kept in place; a chain of one point is returned as is.

    Parameters
    ----------
    points : (n, 2) float
        Ordered pixel positions.
    step_px : float
        Largest spacing of the result, px.
    smoothing_px : float
        1-sigma of the smoothing Gaussian, px of arc length (0: none).

    Returns
    -------
    (k, 2) float64
    """
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    if len(p) < 2:
        return p.copy()
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
    s = np.r_[0.0, np.cumsum(seg)]
    total = s[-1]
    if total <= 0:
        return p[:1].copy()
    fine = np.linspace(0.0, total, max(2, int(np.ceil(total / 0.5)) + 1))
    q = np.column_stack([np.interp(fine, s, p[:, d]) for d in range(2)])
    if smoothing_px > 0 and len(q) > 4:
        from scipy.ndimage import gaussian_filter1d

        sig = smoothing_px / (fine[1] - fine[0])
        sm = gaussian_filter1d(q, sig, axis=0, mode="nearest")
        # Keep the ends: fade the smoothing out over one sigma at each end.
        w = np.clip(np.minimum(fine, total - fine) / max(smoothing_px, 1e-9), 0.0, 1.0)[:, None]
        q = w * sm + (1 - w) * q
    n = max(1, int(np.ceil(total / step_px - 1e-9)))
    out_s = np.linspace(0.0, total, n + 1)
    qs = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(q, axis=0), axis=1))]
    out_s = out_s * (qs[-1] / total)
    return np.column_stack([np.interp(out_s, qs, q[:, d]) for d in range(2)])


def _extend_end(
    pts: np.ndarray,
    mask: np.ndarray,
    half: float,
    cap: str,
    step: float,
    cap_scale: Callable[[np.ndarray, np.ndarray], float] | None = None,
) -> tuple[np.ndarray, np.ndarray | None]:
    """The straightened last point of a chain and the new end beyond it (or None).

    The end's direction is a line fitted to the chain a little back from the end (thinning
    bends the last half-width of a skeleton towards a corner); the last point is replaced
    by its projection onto that line, and the march along the line starts there. A round
    cap ends ``half * cap_scale(end, direction)`` short of the mask boundary (the factor
    clipped to [1/4, 4]; 1 without ``cap_scale``); that can lie behind the straightened end
    (at most half the chain back), and the new end is then inside the chain.
    """
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    total = float(seg.sum())
    if total <= 0:
        return pts[-1], None
    back = np.r_[0.0, np.cumsum(seg[::-1])]  # arc distance from the end, for pts[::-1]
    rev = pts[::-1]
    a = min(half, total / 3.0)
    b = min(a + 2.0 * max(3.0, half), total)
    sel = (back >= a) & (back <= b)
    if sel.sum() < 2:
        sel = back <= b
    fit = rev[sel]
    c = fit.mean(axis=0)
    u = np.linalg.svd(fit - c, full_matrices=False)[2][0]
    if np.dot(pts[-1] - c, u) < 0:
        u = -u
    end = c + np.dot(pts[-1] - c, u) * u
    H, W = mask.shape
    limit = 3.0 * half + 4.0
    s_in = 0.0
    s_b = 0.0
    for k in np.arange(step, limit + step, step):
        x, y = end + k * u
        xi, yi = int(round(x)), int(round(y))
        if not (0 <= xi < W and 0 <= yi < H) or not mask[yi, xi]:
            s_b = s_in + 0.5 * step if (0 <= xi < W and 0 <= yi < H) else s_in
            break
        s_in = k
    else:
        s_b = s_in
    r = 1.0
    if cap == "round" and cap_scale is not None and half > 0:
        r = float(np.clip(cap_scale(end, u), 0.25, 4.0))
    target = s_b - (half * r if cap == "round" else 0.0)
    if r > 1.0 and target < -0.3:
        # A cap longer in the image than wide (foreshortening across the chain): the
        # skeleton reaches into it, so the end moves back along the chain.
        return end, end + max(target, -total / 2.0) * u
    if target <= 0.3:
        return end, None
    return end, end + target * u


def mask_chains(
    mask: Any,
    *,
    settings: SkeletonSettings | None = None,
    probability: Any | None = None,
    classes: Mapping[str, int] = CLASS_IDS,
    guides: Mapping[str, Sequence[Any]] | None = None,
    guide_search_mm: float = 2.0,
    cap_scale: Callable[[np.ndarray, np.ndarray, float], float] | None = None,
) -> list[PixelChain]:
    """Centreline chains of every defect in a class mask.

    Parameters
    ----------
    mask : (H, W) uint8
        Class mask in raw pixels (0 background, 1 scratch, 2 missing weld).
    settings : SkeletonSettings, optional
    probability : (H, W) float, optional
        The segmenter's probability of the predicted class per pixel, in [0, 1].
    classes : mapping of class name to mask value
    guides : mapping of class name to list of SeamGuide, optional
        For these classes a component's centreline is first sought along a seam
        (:func:`~inspection.weld.lifting.guided.guided_chain`); the skeleton is the fallback.
    guide_search_mm : float
        The CAD tolerance for the guided search, mm.
    cap_scale : callable ``(pixel (2,), direction (2,), half_px) -> float``, optional
        The image's anisotropy at a chain end: (mm per px across the chain) / (mm per px
        along it), ``pixel`` raw, ``direction`` the unit direction out of the end. A round
        cap is a half-width long *on the part*, so it is ``half_px`` times this long in the
        image (:func:`~inspection.weld.lifting.pipeline.foreshortening` computes it from
        the CAD). Default 1: the image scale taken as the same in all directions.

    Returns
    -------
    list of PixelChain
        In a fixed order: by class, then by component (OpenCV labelling order), then
        chain order within the component.
    """
    s = SkeletonSettings() if settings is None else settings
    m = as_label_mask(mask, "mask")
    prob = None
    if probability is not None:
        prob = np.asarray(probability, dtype=np.float64)
        if prob.shape != m.shape:
            raise ValueError(f"probability has shape {prob.shape}, but the mask is {m.shape}")
    out: list[PixelChain] = []
    # Work on the bounding box of the defect pixels only (masks are sparse).
    rows = np.flatnonzero(m.any(axis=1))
    if len(rows) == 0:
        return out
    cols = np.flatnonzero(m.any(axis=0))
    pad = 4
    r0, r1 = max(0, rows[0] - pad), min(m.shape[0], rows[-1] + 1 + pad)
    c0, c1 = max(0, cols[0] - pad), min(m.shape[1], cols[-1] + 1 + pad)
    origin = np.array([c0, r0], dtype=np.float64)
    frame = (m.shape[1], m.shape[0])  # the full image (W, H), before the crop
    m = m[r0:r1, c0:c1]
    if prob is not None:
        prob = prob[r0:r1, c0:c1]
    if guides:
        guides = {k: [_shift_guide(g, origin) for g in v] for k, v in guides.items()}
    H, W = m.shape
    for name, value in classes.items():
        own = m == value
        other = s.absorb.get(name)
        if other in classes and s.absorb_px >= 2 and own.any():
            own = _absorb(own, m == classes[other], s.absorb_px)
        binary = clean_mask(
            own,
            opening_radius_px=s.opening_radius_px,
            min_area_px=s.min_area_px,
            min_extent_px=s.min_extent_px,
        )
        if not binary.any():
            continue
        n, labels, stats, _ = cv2.connectedComponentsWithStats(
            binary.astype(np.uint8), connectivity=8
        )
        cap = s.end_caps.get(name, "round")
        for comp in range(1, n):
            x0, y0, w, h = (int(v) for v in stats[comp, :4])
            pad = 2
            xa, ya = max(0, x0 - pad), max(0, y0 - pad)
            xb, yb = min(W, x0 + w + pad), min(H, y0 + h + pad)
            crop = labels[ya:yb, xa:xb] == comp
            dt = cv2.distanceTransform(np.pad(crop, 1).astype(np.uint8), cv2.DIST_L2, 5)[1:-1, 1:-1]
            p_mean = float(prob[ya:yb, xa:xb][crop].mean()) if prob is not None else None
            guided = None
            if guides and guides.get(name):
                from inspection.weld.lifting.guided import guided_chain

                guided = guided_chain(crop, (xa, ya), list(guides[name]), search_mm=guide_search_mm)
            if guided is not None:
                candidates = [(guided, (True, True), "flat")]
            else:
                candidates = [(p, f, cap) for p, f in skeleton_chains(crop, s)]
            for pts, free_ends, end_cap in candidates:
                pts = resample_chain(pts, 0.5, s.smoothing_px) if len(pts) > 1 else pts
                hw = _half_width(dt, pts)
                free_ends = _free_inside_frame(
                    pts + np.array([xa, ya], dtype=np.float64) + origin,
                    hw,
                    free_ends,
                    frame,
                    s.border_margin_px,
                )
                if len(pts) > 1:
                    for which in (1, 0):  # last end, then first end
                        if not free_ends[which]:
                            continue
                        seq = pts if which == 1 else pts[::-1]
                        tail = (
                            hw[-max(3, len(hw) // 4) :]
                            if which == 1
                            else hw[: max(3, len(hw) // 4)]
                        )
                        half = max(0.0, float(np.median(tail)) - 0.5)
                        scale = None
                        if cap_scale is not None:
                            shift = np.array([xa, ya], dtype=np.float64) + origin

                            def scale(p, u, shift=shift, half=half):
                                return cap_scale(p + shift, u, half)

                        last, new = _extend_end(seq, crop, half, end_cap, 0.25, scale)
                        outward = seq[-1] - seq[max(0, len(seq) - 4)]
                        if new is not None and np.dot(new - last, outward) < 0:
                            # Moved back: the points beyond the new end go.
                            behind = (seq - new) @ (last - new) < 0
                            seq = np.vstack([seq[behind], new])
                            pts = seq if which == 1 else seq[::-1]
                            continue
                        if which == 1:
                            pts = np.vstack([pts[:-1], last] + ([new] if new is not None else []))
                        else:
                            pts = np.vstack(([new] if new is not None else []) + [last, pts[1:]])
                elif len(pts) == 1 and (crop.sum() > 1):
                    pts = _blob_axis(crop)
                pts = resample_chain(pts, s.step_px, 0.0)
                length = (
                    float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum())
                    if len(pts) > 1
                    else 0.0
                )
                if length < s.min_length_px:
                    continue
                hw = _half_width(dt, pts)
                pts = pts + np.array([xa, ya], dtype=np.float64) + origin
                out.append(PixelChain(name, pts, hw, free_ends, p_mean, comp - 1))
    return out


def _absorb(own: np.ndarray, other: np.ndarray, width_px: float) -> np.ndarray:
    """``own`` with the pixels of ``other`` that fill a gap in it narrower than
    ``width_px`` (a morphological closing of ``own``, restricted to ``other``)."""
    d = int(round(width_px)) | 1
    k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (d, d))
    closed = cv2.morphologyEx(own.astype(np.uint8), cv2.MORPH_CLOSE, k).astype(bool)
    return own | (closed & other)


def _free_inside_frame(
    pts: np.ndarray,
    half_width: np.ndarray,
    free_ends: tuple[bool, bool],
    frame: tuple[int, int],
    margin_px: float,
) -> tuple[bool, bool]:
    """``free_ends`` without the ends that lie at the image border.

    A chain that runs out of the image ends where the field of view ends, not where the
    defect does: that end says nothing about the defect's extent (the fusion takes the
    extent from the other view, :func:`~inspection.weld.lifting.fusion.fuse_curve`), and
    it gets no end cap.

    Parameters
    ----------
    pts : (n, 2) float
        The chain's points, full-image pixel coordinates ``[x, y]``.
    half_width : (n,) float
        Half the mask width at each point, px.
    free_ends : (bool, bool)
    frame : (W, H)
        The image size.
    margin_px : float
        An end within ``margin_px + half_width`` of a border is not free (0: off).
    """
    if margin_px <= 0 or len(pts) == 0:
        return free_ends
    w, h = frame
    out = list(free_ends)
    for which, i in ((0, 0), (1, len(pts) - 1)):
        if not out[which]:
            continue
        x, y = pts[i]
        d = min(x, y, (w - 1) - x, (h - 1) - y)
        if d <= margin_px + float(half_width[i]):
            out[which] = False
    return (bool(out[0]), bool(out[1]))


def _shift_guide(guide: Any, origin: np.ndarray) -> Any:
    """The guide in the coordinates of a crop whose top-left pixel is ``origin``."""
    from dataclasses import replace

    return replace(guide, pixels=guide.pixels - origin)


def _half_width(dt: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Distance transform (px) at chain points, nearest pixel."""
    if len(pts) == 0:
        return np.zeros(0)
    H, W = dt.shape
    xi = np.clip(np.round(pts[:, 0]).astype(int), 0, W - 1)
    yi = np.clip(np.round(pts[:, 1]).astype(int), 0, H - 1)
    return dt[yi, xi].astype(np.float64)


def _blob_axis(crop: np.ndarray) -> np.ndarray:
    """The principal axis of a small blob, end to end (a chain for a defect a few pixels long)."""
    yx = np.argwhere(crop).astype(np.float64)
    c = yx.mean(axis=0)
    u = np.linalg.svd(yx - c, full_matrices=False)[2][0]
    proj = (yx - c) @ u
    a, b = c + proj.min() * u, c + proj.max() * u
    return np.array([a[::-1], b[::-1]])
