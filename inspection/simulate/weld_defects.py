"""Synthetic weld defects on the as-built module surface: scratches and missing welds.

Both are defined in 3-D on the module surface first (the weld paper, Sec. 3: "defects are
first defined in 3D on the module surface"); the renderer then draws them and derives the
per-view masks from the same 3-D footprint.

* **Scratches** are cubic B-spline curves on the mesh
  (:func:`inspection.weld.surface_curves.sample_surface_curve`) with randomised start,
  length, width, curvature and heading. Where they start is drawn from a mix of regions so
  that many run along a seam over the top-front edge onto the front, some lie where only
  one camera sees them (far back on the top face: edge camera only, at grazing incidence;
  low on the front face: top camera only), and the rest anywhere in view.
* **Missing welds** are gaps in a seam's bead: a stretch of the seam's centre line; on the
  wrapping seams they are often placed over the bend, so they cross two faces.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from inspection.weld.cad import ModuleCad
from inspection.weld.surface_curves import (
    faces_crossed,
    polyline_length,
    resample_polyline,
    sample_surface_curve,
)

__all__ = [
    "SCRATCH_REGIONS",
    "SeamTrack",
    "TruthDefect",
    "missing_weld",
    "random_scratch",
    "seam_tracks",
]

LABEL_STEP_MM = 0.25  # spacing of the polylines written to labels.json
DENSE_STEP_MM = 0.05  # spacing used for rendering and masks

# region -> (weight, scratch length range mm)
SCRATCH_REGIONS: dict[str, tuple[float, tuple[float, float]]] = {
    "seam_edge": (0.30, (6.0, 20.0)),  # along a wrapping seam, over the top-front edge
    "seam": (0.14, (2.0, 10.0)),  # on any bead
    "edge": (0.20, (4.0, 16.0)),  # near the top-front edge, heading over it
    "top": (0.12, (3.0, 18.0)),  # top face and busbars in view
    "front": (0.08, (3.0, 14.0)),  # upper front face and tabs (edge camera)
    "back": (0.08, (4.0, 18.0)),  # far back on the top face: edge camera only
    "front_low": (0.08, (4.0, 18.0)),  # low on the front face: top camera only
}


@dataclass(frozen=True, eq=False)
class TruthDefect:
    """A ground-truth defect on the as-built module.

    Attributes
    ----------
    defect_id : str
    defect_class : {"scratch", "missing_weld"}
    polyline_mm : (k, 3) float64
        Reference trajectory on the as-built surface, module frame, at most 0.25 mm steps
        (labels.json ``polyline_mm``).
    dense_mm : (j, 3) float64
        The same curve every 0.05 mm (rendering and masks).
    width_mm : float
        Scratch width, or the bead width of a missing weld.
    cad_faces : tuple of str
        CAD faces crossed, in order.
    seam_id : str or None
        The seam a missing weld (or a scratch placed on a bead) belongs to.
    region : str
        Where the generator placed it (see ``SCRATCH_REGIONS``; ``seam`` for missing welds).
    contrast : float
        Scratches: groove reflectance used by the renderer.
    """

    defect_id: str
    defect_class: str
    polyline_mm: np.ndarray
    dense_mm: np.ndarray
    width_mm: float
    cad_faces: tuple[str, ...]
    seam_id: str | None = None
    region: str = ""
    contrast: float = 0.3

    @property
    def length_mm(self) -> float:
        return polyline_length(self.dense_mm)

    def transformed(self, R: np.ndarray, t: np.ndarray) -> TruthDefect:
        """The defect after a rigid motion ``X' = R @ X + t`` of the module."""
        return TruthDefect(
            self.defect_id,
            self.defect_class,
            self.polyline_mm @ R.T + t,
            self.dense_mm @ R.T + t,
            self.width_mm,
            self.cad_faces,
            self.seam_id,
            self.region,
            self.contrast,
        )

    def to_label_dict(
        self,
        visible_in: list[str] | None = None,
        decimals: int = 4,
        in_view_length_mm: float | None = None,
    ) -> dict[str, Any]:
        """The archive-v1 labels.json ``defects`` entry (plus documented extra fields)."""
        out: dict[str, Any] = {
            "defect_id": self.defect_id,
            "class": self.defect_class,
            "polyline_mm": np.round(self.polyline_mm, decimals).tolist(),
            "cad_faces": list(self.cad_faces),
            "length_mm": round(self.length_mm, 3),
            "width_mm": round(float(self.width_mm), 3),
        }
        if self.seam_id is not None:
            out["seam_id"] = self.seam_id
        if visible_in is not None:
            out["visible_in"] = list(visible_in)
        if in_view_length_mm is not None:
            out["in_view_length_mm"] = round(float(in_view_length_mm), 3)
        return out


@dataclass(frozen=True, eq=False)
class SeamTrack:
    """A seam's centre line resampled densely on the (as-built) surface.

    Attributes
    ----------
    seam_id : str
    points_mm : (k, 3) float64, every ~0.05 mm
    arc_mm : (k,) float64, arc length from the first point
    triangle_ids : (k,) int64
    width_mm : float
    """

    seam_id: str
    points_mm: np.ndarray
    arc_mm: np.ndarray
    triangle_ids: np.ndarray
    width_mm: float

    def stretch(self, s0: float, s1: float) -> tuple[np.ndarray, np.ndarray]:
        """Points and triangle ids with arc length in [s0, s1] (endpoints interpolated)."""
        inner = (self.arc_mm > s0) & (self.arc_mm < s1)
        ends = [
            np.array([np.interp(s, self.arc_mm, self.points_mm[:, d]) for d in range(3)])
            for s in (s0, s1)
        ]
        idx = np.flatnonzero(inner)
        pts = np.vstack([ends[0], self.points_mm[idx], ends[1]])
        tri = np.r_[
            self.triangle_ids[np.searchsorted(self.arc_mm, s0).clip(0, len(self.arc_mm) - 1)],
            self.triangle_ids[idx],
            self.triangle_ids[np.searchsorted(self.arc_mm, s1).clip(0, len(self.arc_mm) - 1)],
        ]
        return pts, tri


def seam_tracks(cad: ModuleCad) -> list[SeamTrack]:
    """Dense centre lines of every seam of a (placed or as-built) CAD.

    The seam polylines' vertices lie on the surface (0.5 mm apart); the dense samples
    between them are on their chords (within ~0.003 mm of the surface on the busbar
    bends) and take the triangle of the nearest vertex.
    """
    out = []
    for seam in cad.seams:
        _, _, vtri = cad.surface.closest(seam.polyline_mm)
        pts = resample_polyline(seam.polyline_mm, DENSE_STEP_MM)
        arc = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))]
        varc = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(seam.polyline_mm, axis=0), axis=1))]
        nearest = np.clip(
            np.round(np.interp(arc, varc, np.arange(len(varc)))).astype(int), 0, len(vtri) - 1
        )
        out.append(SeamTrack(seam.seam_id, pts, arc, vtri[nearest], seam.width_mm))
    return out


def _box_triangles(cad: ModuleCad, faces: list[str], lo: tuple, hi: tuple) -> np.ndarray:
    names = [f for f in faces if f in cad.face_names]
    tri = cad.triangles_of(*names) if names else np.zeros(0, dtype=np.int64)
    c = cad.surface.centroids[tri]
    inside = np.all((c >= np.asarray(lo)) & (c <= np.asarray(hi)), axis=1)
    return tri[inside]


def _finish(
    cad: ModuleCad,
    defect_id: str,
    cls: str,
    dense: np.ndarray,
    tri: np.ndarray,
    width: float,
    seam_id: str | None,
    region: str,
    contrast: float,
) -> TruthDefect:
    names = faces_crossed(dense, tri, cad.triangle_face, cad.face_names)
    label = resample_polyline(dense, LABEL_STEP_MM)
    label, _, _ = cad.surface.closest(label)
    return TruthDefect(defect_id, cls, label, dense, width, tuple(names), seam_id, region, contrast)


def random_scratch(
    cad: ModuleCad,
    rng: np.random.Generator,
    *,
    defect_id: str,
    tracks: list[SeamTrack] | None = None,
    region: str | None = None,
    view_x_mm: tuple[float, float] = (56.0, 144.0),
    max_tries: int = 8,
) -> TruthDefect:
    """A random scratch on the surface of ``cad`` (a placed / as-built module).

    Parameters
    ----------
    cad : ModuleCad
    rng : numpy.random.Generator
    defect_id : str
    tracks : list of SeamTrack, optional
        Seam centre lines (default computed from ``cad``).
    region : str, optional
        One of ``SCRATCH_REGIONS``; default drawn with the regions' weights.
    view_x_mm : (float, float)
        Range of ``x`` the cameras see well (start points are drawn inside it).
    max_tries : int
        Redraws when a walk ends much shorter than asked (it ran under a busbar).

    Returns
    -------
    TruthDefect
        ``defect_class == "scratch"``.
    """
    tracks = seam_tracks(cad) if tracks is None else tracks
    names = list(SCRATCH_REGIONS)
    if region is None:
        w = np.array([SCRATCH_REGIONS[n][0] for n in names])
        region = str(rng.choice(names, p=w / w.sum()))
    if region not in SCRATCH_REGIONS:
        raise KeyError(f"unknown scratch region {region!r}; regions are {names}")
    p = cad.params
    H, D = p.height_mm, p.depth_mm
    x0, x1 = view_x_mm
    busbars = [b.name for b in p.busbars]
    tops = ["top", *busbars]
    fronts = ["front", *(f"{b}_front" for b in busbars)]
    best = None
    for _ in range(max_tries):
        lo, hi = SCRATCH_REGIONS[region][1]
        length = float(rng.uniform(lo, hi))
        width = float(rng.uniform(0.12, 0.4))
        curvature = float(rng.normal(0.0, 0.03))
        start = direction = pool = None
        seam_id = None
        if region in ("seam_edge", "seam"):
            cands = [t for t in tracks if region == "seam" or len(set(_faces_of(cad, t))) > 1]
            track = cands[int(rng.integers(len(cands)))]
            seam_id = track.seam_id
            if region == "seam_edge":  # start on the top part, a few mm before the edge
                edge_s = _edge_arc(cad, track)
                s0 = max(0.0, edge_s - rng.uniform(2.0, 0.6 * length))
            else:
                s0 = rng.uniform(0.0, track.arc_mm[-1])
            i = int(np.searchsorted(track.arc_mm, s0).clip(1, len(track.arc_mm) - 1))
            start = track.points_mm[i] + rng.normal(0.0, 0.25 * track.width_mm) * _across(
                cad, track, i
            )
            tangent = track.points_mm[i] - track.points_mm[i - 1]
            spread = 0.25 if region == "seam_edge" else 0.6
            direction = _turn(cad, track, i, tangent, rng.normal(0.0, spread))
        elif region == "edge":
            pool = _box_triangles(cad, tops, (x0, -1.0, H - 1.0), (x1, 7.0, H + 3.0))
            direction = np.array([rng.normal(0.0, 0.5), -1.0, 0.0])
        elif region == "top":
            pool = _box_triangles(cad, tops, (x0, 4.0, H - 1.0), (x1, 50.0, H + 3.0))
        elif region == "front":
            pool = _box_triangles(cad, fronts, (x0, -3.0, H - 35.0), (x1, 1.0, H - 4.0))
        elif region == "back":
            pool = _box_triangles(cad, tops, (x0, 66.0, H - 1.0), (x1, D - 8.0, H + 3.0))
        else:  # front_low
            pool = _box_triangles(cad, fronts, (x0, -3.0, 12.0), (x1, 1.0, H - 50.0))
        if pool is not None and len(pool) == 0:
            raise ValueError(f"scratch region {region!r} has no surface in view on this CAD")
        try:
            curve = sample_surface_curve(
                cad.surface,
                rng,
                length_mm=length,
                curvature=curvature,
                start=start,
                direction=direction,
                triangles=pool,
                step_mm=DENSE_STEP_MM,
            )
        except ValueError:
            continue
        got = polyline_length(curve.points_mm) if len(curve.points_mm) > 1 else 0.0
        if best is None or got > best[0]:
            best = (got, curve, width, seam_id)
        if got >= 0.7 * length:
            break
    if best is None or best[0] < 1.0:
        raise RuntimeError(
            f"could not place a scratch in region {region!r} after {max_tries} tries"
        )
    _, curve, width, seam_id = best
    contrast = float(rng.uniform(0.2, 0.45))
    return _finish(
        cad,
        defect_id,
        "scratch",
        curve.points_mm,
        curve.triangle_ids,
        width,
        seam_id,
        region,
        contrast,
    )


def _faces_of(cad: ModuleCad, track: SeamTrack) -> list[int]:
    return list(np.unique(cad.triangle_face[track.triangle_ids]))


def _edge_arc(cad: ModuleCad, track: SeamTrack) -> float:
    """Arc length where a wrapping seam leaves its first face (the top-front edge)."""
    face = cad.triangle_face[track.triangle_ids]
    change = np.flatnonzero(face != face[0])
    return float(track.arc_mm[change[0]]) if len(change) else float(track.arc_mm[-1])


def _across(cad: ModuleCad, track: SeamTrack, i: int) -> np.ndarray:
    n = cad.surface.normals_at(track.points_mm[i][None], [track.triangle_ids[i]])[0]
    t = track.points_mm[i] - track.points_mm[i - 1]
    a = np.cross(n, t)
    return a / max(np.linalg.norm(a), 1e-12)


def _turn(
    cad: ModuleCad, track: SeamTrack, i: int, tangent: np.ndarray, angle: float
) -> np.ndarray:
    n = cad.surface.normals_at(track.points_mm[i][None], [track.triangle_ids[i]])[0]
    t = tangent / max(np.linalg.norm(tangent), 1e-12)
    return np.cos(angle) * t + np.sin(angle) * np.cross(n, t)


def _free_stretch(
    cad: ModuleCad, track: SeamTrack, rng: np.random.Generator, used: list[tuple[float, float]]
) -> tuple[float, float] | None:
    """A random missing stretch (s0, s1) of a seam that keeps 1 mm from the ``used`` ones."""
    total = float(track.arc_mm[-1])
    crossing = len(set(_faces_of(cad, track))) > 1
    for _ in range(20):
        length = float(rng.uniform(2.5, max(2.5, min(9.0, 0.6 * total))))
        if crossing and rng.random() < 0.45:  # over the bend
            mid = _edge_arc(cad, track) + rng.uniform(-0.3, 0.3) * length
        else:
            mid = rng.uniform(0.5 * length, max(0.5 * length, total - 0.5 * length))
        s0, s1 = max(0.0, mid - 0.5 * length), min(total, mid + 0.5 * length)
        if all(s1 < a - 1.0 or s0 > b + 1.0 for a, b in used):
            return s0, s1
    return None


def missing_weld(
    cad: ModuleCad,
    rng: np.random.Generator,
    *,
    defect_id: str,
    tracks: list[SeamTrack] | None = None,
    seam_id: str | None = None,
    taken: dict[str, list[tuple[float, float]]] | None = None,
) -> tuple[TruthDefect, tuple[float, float]]:
    """A missing stretch of weld bead on one seam.

    Parameters
    ----------
    cad : ModuleCad
        Placed / as-built module.
    rng : numpy.random.Generator
    defect_id : str
    tracks : list of SeamTrack, optional
    seam_id : str, optional
        Default: a random seam.
    taken : dict of seam id to list of (s0, s1), optional
        Stretches already missing; the new one does not overlap them (updated in place).

    Returns
    -------
    defect : TruthDefect
        ``defect_class == "missing_weld"``; ``polyline_mm`` is the missing stretch of the
        seam's centre line.
    interval : (s0, s1)
        The stretch as arc lengths (mm) along the seam's :class:`SeamTrack`.
    """
    tracks = seam_tracks(cad) if tracks is None else tracks
    by_id = {t.seam_id: t for t in tracks}
    if seam_id is not None and seam_id not in by_id:
        raise KeyError(f"no seam {seam_id!r}; seams are {list(by_id)}")
    order = (
        [seam_id]
        if seam_id is not None
        else [tracks[i].seam_id for i in rng.permutation(len(tracks))]
    )
    taken = {} if taken is None else taken
    for sid in order:  # the first seam (in random order) with room for another gap
        found = _free_stretch(cad, by_id[sid], rng, taken.get(sid, []))
        if found is not None:
            seam_id, (s0, s1) = sid, found
            break
    else:
        raise RuntimeError(f"no room for another missing stretch on seam(s) {order}")
    track = by_id[seam_id]
    taken.setdefault(seam_id, []).append((s0, s1))
    pts, tri = track.stretch(s0, s1)
    pts, _, tri = cad.surface.closest(pts)
    defect = _finish(cad, defect_id, "missing_weld", pts, tri, track.width_mm, seam_id, "seam", 0.0)
    return defect, (s0, s1)
