"""Acceptance rules: defect records -> OK/NOK decision with reasons (records-v1, "Decision").

The rules are configuration with documented defaults (records-v1):

* paint: any surface defect at or above ``paint_min_size_mm`` (equivalent diameter of its
  area, ``2 * sqrt(area / pi)``) makes the part NOK;
* welds: any missing weld, or scratches whose total length on one seam exceeds
  ``weld_scratch_fraction`` (3 %) of that seam's length, make the module NOK. Each record is
  assigned to the seam nearest to it (mean distance of its vertices to the seam polyline).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, fields
from typing import Any

import numpy as np

from inspection.records import PaintRecord, WeldRecord

__all__ = [
    "AcceptanceRules",
    "Seam",
    "decide_paint",
    "decide_weld",
    "equivalent_diameter_mm",
    "nearest_seam",
    "polyline_length_mm",
    "point_polyline_distance_mm",
]

_MAX_REASONS = 20


@dataclass(frozen=True)
class AcceptanceRules:
    """Acceptance-rule parameters.

    Attributes
    ----------
    paint_min_size_mm : float
        A paint defect whose equivalent diameter is at or above this size (mm) makes the
        part NOK. Default 0.3 mm: every detected defect of the paper's size range (0.5-6 mm).
    weld_scratch_fraction : float
        Scratches whose total length on one seam exceeds this fraction of the seam's length
        make the module NOK (the weld paper's 3 % rule). Default 0.03.
    weld_missing_is_nok : bool
        Any missing weld makes the module NOK. Default True.
    """

    paint_min_size_mm: float = 0.3
    weld_scratch_fraction: float = 0.03
    weld_missing_is_nok: bool = True

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> AcceptanceRules:
        valid = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - valid)
        if unknown:
            raise ValueError(f"unknown acceptance rule(s) {unknown}; valid keys: {sorted(valid)}")
        return cls(**dict(data))


@dataclass(frozen=True)
class Seam:
    """A weld seam of the CAD: id and centreline (k, 3) mm, module frame."""

    seam_id: str
    polyline_mm: np.ndarray

    @property
    def length_mm(self) -> float:
        return polyline_length_mm(self.polyline_mm)


def equivalent_diameter_mm(area_mm2: float) -> float:
    """Diameter of the circle with the given area (mm)."""
    return 2.0 * math.sqrt(max(float(area_mm2), 0.0) / math.pi)


def polyline_length_mm(points: np.ndarray) -> float:
    """Arc length of a polyline ``points : (k, d)``."""
    p = np.asarray(points, dtype=np.float64)
    if len(p) < 2:
        return 0.0
    return float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum())


def point_polyline_distance_mm(points: np.ndarray, polyline: np.ndarray) -> np.ndarray:
    """Distance of each point ``(n, 3)`` to the polyline ``(k, 3)`` as a curve (its segments)."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    q = np.asarray(polyline, dtype=np.float64).reshape(-1, 3)
    if len(q) == 1:
        return np.linalg.norm(p - q[0], axis=1)
    a, b = q[:-1], q[1:]
    ab = b - a
    denom = np.maximum((ab * ab).sum(axis=1), 1e-12)
    t = np.clip(((p[:, None, :] - a[None]) * ab[None]).sum(axis=2) / denom[None], 0.0, 1.0)
    closest = a[None] + t[..., None] * ab[None]
    return np.linalg.norm(p[:, None, :] - closest, axis=2).min(axis=1)


def nearest_seam(polyline_mm: np.ndarray, seams: Sequence[Seam]) -> Seam | None:
    """The seam whose centreline is nearest (mean vertex distance) to a defect polyline."""
    if not seams:
        return None
    d = [float(point_polyline_distance_mm(polyline_mm, s.polyline_mm).mean()) for s in seams]
    return seams[int(np.argmin(d))]


def _clip(reasons: list[str]) -> tuple[str, ...]:
    if len(reasons) <= _MAX_REASONS:
        return tuple(reasons)
    return tuple(reasons[:_MAX_REASONS] + [f"... and {len(reasons) - _MAX_REASONS} more"])


def decide_paint(
    records: Sequence[PaintRecord], rules: AcceptanceRules = AcceptanceRules()
) -> tuple[str, tuple[str, ...]]:
    """Paint acceptance: ``("NOK", reasons)`` when a defect is at or above the size limit."""
    reasons = []
    for r in records:
        d = equivalent_diameter_mm(r.area_mm2)
        if d >= rules.paint_min_size_mm:
            u, v = r.part_uv_mm
            reasons.append(
                f"surface_defect of {d:.1f} mm at (u, v) = ({u:.1f}, {v:.1f}) mm "
                f"(limit {rules.paint_min_size_mm:g} mm)"
            )
    return ("NOK" if reasons else "OK"), _clip(reasons)


def decide_weld(
    records: Sequence[WeldRecord], seams: Sequence[Seam], rules: AcceptanceRules = AcceptanceRules()
) -> tuple[str, tuple[str, ...]]:
    """Weld acceptance: any missing weld, or too much scratch length on one seam -> NOK."""
    reasons: list[str] = []
    scratch_len: dict[str, float] = {}
    seam_by_id = {s.seam_id: s for s in seams}
    for r in records:
        seam = nearest_seam(np.asarray(r.polyline_mm), seams)
        sid = seam.seam_id if seam is not None else "?"
        if r.class_ == "missing_weld" and rules.weld_missing_is_nok:
            reasons.append(f"missing_weld on seam {sid} ({r.length_mm:.1f} mm)")
        elif r.class_ == "scratch":
            scratch_len[sid] = scratch_len.get(sid, 0.0) + float(r.length_mm)
    for sid in sorted(scratch_len):
        total = scratch_len[sid]
        seam = seam_by_id.get(sid)
        if seam is None:
            continue
        limit = rules.weld_scratch_fraction * seam.length_mm
        if total > limit:
            reasons.append(
                f"scratches of {total:.1f} mm on seam {sid} exceed "
                f"{100 * rules.weld_scratch_fraction:g} % of its {seam.length_mm:.1f} mm"
            )
    return ("NOK" if reasons else "OK"), _clip(reasons)
