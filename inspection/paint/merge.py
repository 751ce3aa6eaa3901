"""Merging a part's segment detections into part-level defects (paint paper, section 4.3).

Each segment's ``pixel_to_part_mm`` (archive-v1: a 2x3 affine from segment pixel
``[x, y, 1]`` to part-surface ``[u, v]`` mm) maps detections onto the unrolled part.
Segments overlap, so one physical defect can be detected in two or more segments; those
detections become one part defect that keeps every observation.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from inspection.paint.config import PaintConfig
from inspection.paint.segment import SegmentDefect

__all__ = ["PartDefect", "merge_part_defects", "pixel_to_part"]


@dataclass(frozen=True)
class PartDefect:
    """A defect on the whole part (records-v1 deflectometry record, without ids).

    Attributes
    ----------
    part_uv_mm : (float, float)
        Position on the unrolled part surface (mm): the confidence-weighted mean of its
        observations mapped through their segments' ``pixel_to_part_mm``.
    area_mm2 : float
        Pixel area times the affine's area scale ``|det|``, averaged over observations.
    confidence : float
        The largest confidence of its observations.
    observations : tuple of (int, SegmentDefect)
        ``(segment, detection)``, sorted by segment.
    """

    part_uv_mm: tuple[float, float]
    area_mm2: float
    confidence: float
    observations: tuple[tuple[int, SegmentDefect], ...]


def _check_affine(a: np.ndarray, segment: int) -> np.ndarray:
    m = np.asarray(a, dtype=np.float64)
    if m.shape != (2, 3):
        raise ValueError(f"pixel_to_part_mm[{segment}]: expected a 2x3 affine, got shape {m.shape}")
    if not np.all(np.isfinite(m)):
        raise ValueError(f"pixel_to_part_mm[{segment}]: contains non-finite values")
    if abs(np.linalg.det(m[:, :2])) < 1e-12:
        raise ValueError(f"pixel_to_part_mm[{segment}]: the affine is singular (zero area scale)")
    return m


def pixel_to_part(points_px: np.ndarray, pixel_to_part_mm: np.ndarray) -> np.ndarray:
    """Map segment pixels to part-surface coordinates.

    Parameters
    ----------
    points_px : ndarray of shape (n, 2), float
        ``(x, y)`` segment pixels.
    pixel_to_part_mm : ndarray of shape (2, 3)
        archive-v1 affine.

    Returns
    -------
    ndarray of shape (n, 2), float64
        ``(u, v)`` in mm.
    """
    p = np.asarray(points_px, dtype=np.float64).reshape(-1, 2)
    a = np.asarray(pixel_to_part_mm, dtype=np.float64)
    return p @ a[:, :2].T + a[:, 2]


def merge_part_defects(
    detections: Mapping[int, Sequence[SegmentDefect]],
    pixel_to_part_mm: Mapping[int, np.ndarray],
    config: PaintConfig = PaintConfig(),
) -> list[PartDefect]:
    """Merge segment detections into part defects; duplicates in overlaps become one.

    Two detections of *different* segments are the same defect when their part positions
    are closer than ``config.merge_radius_mm`` plus half the smaller detection's extent on
    the part (half its bounding-box diagonal in mm). Merging is single-linkage, greedy by
    increasing distance, and never puts two detections of one segment into one defect
    (those were already kept apart by the segment's own fusing). The result is
    deterministic: defects sorted by ``(u, v)``, observations by segment.

    Parameters
    ----------
    detections : mapping of segment number to sequence of SegmentDefect
    pixel_to_part_mm : mapping of segment number to ndarray of shape (2, 3)
        Every segment with detections needs its affine.
    config : PaintConfig
        ``merge_radius_mm``.

    Returns
    -------
    list of PartDefect
    """
    obs: list[tuple[int, SegmentDefect]] = []
    uv_list: list[np.ndarray] = []
    half_extent: list[float] = []
    scale: list[float] = []
    for segment in sorted(detections):
        dets = detections[segment]
        if not dets:
            continue
        if segment not in pixel_to_part_mm:
            raise ValueError(
                f"pixel_to_part_mm: no affine for segment {segment}, which has detections"
            )
        a = _check_affine(pixel_to_part_mm[segment], segment)
        area_scale = float(abs(np.linalg.det(a[:, :2])))
        for d in dets:
            obs.append((int(segment), d))
            uv_list.append(pixel_to_part(np.array(d.centroid_px), a)[0])
            x0, y0, x1, y1 = d.bbox_px
            corners = pixel_to_part(np.array([[x0, y0], [x1 + 1, y1 + 1]], float), a)
            half_extent.append(0.5 * float(np.linalg.norm(corners[1] - corners[0])))
            scale.append(area_scale)
    if not obs:
        return []
    uv = np.array(uv_list)
    n = len(obs)
    parent = list(range(n))
    members: dict[int, set[int]] = {i: {obs[i][0]} for i in range(n)}

    def find(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    dist = np.linalg.norm(uv[:, None, :] - uv[None, :, :], axis=-1)
    ii, jj = np.triu_indices(n, k=1)
    pairs = sorted(
        (float(dist[i, j]), int(i), int(j))
        for i, j in zip(ii, jj, strict=True)
        if obs[i][0] != obs[j][0]
        and dist[i, j] <= config.merge_radius_mm + min(half_extent[i], half_extent[j])
    )
    for _, i, j in pairs:
        ri, rj = find(i), find(j)
        if ri == rj or members[ri] & members[rj]:
            continue
        parent[rj] = ri
        members[ri] |= members.pop(rj)

    groups: dict[int, list[int]] = {}
    for i in range(n):
        groups.setdefault(find(i), []).append(i)
    out = []
    for idx in groups.values():
        conf = np.array([obs[i][1].confidence for i in idx])
        wts = conf if conf.sum() > 0 else np.ones_like(conf)
        u, v = (wts[:, None] * uv[idx]).sum(axis=0) / wts.sum()
        area = float(np.mean([obs[i][1].area_px * scale[i] for i in idx]))
        ordered = tuple(sorted((obs[i] for i in idx), key=lambda o: (o[0], o[1].centroid_px)))
        out.append(PartDefect((float(u), float(v)), area, float(conf.max()), ordered))
    out.sort(key=lambda p: (p.part_uv_mm[0], p.part_uv_mm[1]))
    return out
