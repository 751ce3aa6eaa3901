"""The weld paper's per-view baseline lifting (Sec. 5).

The paper compares its hybrid method with a baseline that "performs 3D lifting using only
well-conditioned multi-view triangulation with simple averaging across views", sharing
the same images, CAD model and calibration. Here that is, per view and per chain:

* the same centreline chains and the same cross-view partners as the hybrid method
  (:func:`~inspection.weld.lifting.correspondence.match_through_cad`; the CAD only picks
  the partner among the epipolar crossings);
* triangulation with the same conditioning rules but *unweighted* reprojection error
  (both observations as points, identity covariance), and **only** triangulated points:
  no ray-cast or monocular fallback where a view sees the defect alone or the geometry is
  ill-conditioned, so such stretches are missing;
* no fusion across CAD faces or gaps: each chain's points are cut where they change CAD
  face or leave a gap longer than ``baseline_gap_mm``;
* "simple averaging across views": the pieces of the two views that overlap (same class
  and face, at least half of the smaller within ``join_gap_mm`` of the other) are averaged
  with plain means along the curve.

Uncertainties are the same first-order model (Eq. 6) for the unweighted estimate, so the
records are complete; the baseline's bound is not recalibrated.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from scipy.spatial import cKDTree

from inspection.weld.lifting.fusion import FusedCurve, PointSet, cluster_point_sets, fuse_curve
from inspection.weld.lifting.raycast import CadSurface
from inspection.weld.lifting.uncertainty import CalibrationSigma

__all__ = ["lift_baseline"]


def _pieces(X: np.ndarray, faces: np.ndarray, gap_mm: float) -> list[np.ndarray]:
    """Index runs of consecutive points on one face without gaps longer than ``gap_mm``."""
    if len(X) == 0:
        return []
    step = np.linalg.norm(np.diff(X, axis=0), axis=1)
    cut = np.flatnonzero((step > gap_mm) | (faces[1:] != faces[:-1])) + 1
    return [r for r in np.split(np.arange(len(X)), cut) if len(r)]


def lift_baseline(
    views: list, surface: CadSurface, sigma: CalibrationSigma, settings
) -> list[FusedCurve]:
    """Baseline curves of one capture (see the module docstring).

    Parameters
    ----------
    views : list of ViewChains
        From :func:`~inspection.weld.lifting.pipeline.extract_chains`.
    surface : CadSurface
    sigma : CalibrationSigma
    settings : LiftingSettings

    Returns
    -------
    list of FusedCurve
    """
    from inspection.weld.lifting.pipeline import _triangulate_pair

    sets: list[PointSet] = []
    face_of: list[int] = []
    for a, va in enumerate(views):
        for ci, chain in enumerate(va.chains):
            for b, vb in enumerate(views):
                if b == a:
                    continue
                idx, _, X, C, _ = _triangulate_pair(
                    va, ci, vb, surface, sigma, settings, weighted=False
                )
                if len(idx) == 0:
                    continue
                tri = va.hits[ci].triangle_ids[idx]
                faces = surface.triangle_face[tri]
                gaps = np.r_[False, np.diff(idx) > 1]
                for r in _pieces(X, faces, settings.baseline_gap_mm):
                    # A run over dropped (ill-conditioned) chain points is a gap, too.
                    for rr in np.split(r, np.flatnonzero(gaps[r][1:]) + 1):
                        if len(rr) < 2:
                            continue
                        sets.append(
                            PointSet(
                                va.name,
                                chain.class_name,
                                X[rr],
                                C[rr],
                                ("triangulated",) * len(rr),
                                (False, False),
                                chain.probability,
                                key=len(sets),
                            )
                        )
                        face_of.append(int(faces[rr[0]]))
    # Pair overlapping pieces of different views (same class and face).
    links = []
    trees = [cKDTree(s.points_mm) for s in sets]
    for i, si in enumerate(sets):
        for j in range(i + 1, len(sets)):
            sj = sets[j]
            if si.view == sj.view or si.class_name != sj.class_name or face_of[i] != face_of[j]:
                continue
            small, big = (i, j) if len(si) <= len(sj) else (j, i)
            d, _ = trees[big].query(sets[small].points_mm, k=1)
            if np.mean(d <= settings.join_gap_mm) >= 0.5:
                links.append((i, j))
    groups = cluster_point_sets(sets, links, join_gap_mm=0.0)
    curves: list[FusedCurve] = []
    for g in groups:
        face = (surface.face_names[face_of[g[0]]],)
        curves += [
            replace(c, cad_faces=face)
            for c in fuse_curve(
                [sets[k] for k in g],
                weighted=False,
                step_mm=settings.step_mm,
                max_edge_mm=settings.baseline_gap_mm,
                smoothing_bins=settings.smoothing_bins,
                fill_gap_mm=settings.baseline_gap_mm,
            )
        ]
    return curves
