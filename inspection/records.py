"""Defect records and decisions of ``shared/spec/records-v1.md``, as plain dataclasses.

These are the stable, exported contract: ``to_json`` gives exactly the records-v1 fields
(common fields, then the fields of the record's kind), in a fixed order, so that two runs
on the same input serialise to the same bytes.
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, Literal

__all__ = [
    "DEFECT_SCHEMA",
    "DECISION_SCHEMA",
    "PaintObservation",
    "PaintRecord",
    "WeldRecord",
    "DefectRecord",
    "Decision",
    "record_id",
    "assign_record_ids",
]

DEFECT_SCHEMA = "linesight.defect/1"
DECISION_SCHEMA = "linesight.decision/1"

Kind = Literal["deflectometry", "dual_view_weld"]
DefectClass = Literal["surface_defect", "scratch", "missing_weld"]
PointSource = Literal["triangulated", "ray_cast", "monocular"]


def _r(x: float, nd: int) -> float:
    """Round for export; ``-0.0`` becomes ``0.0`` so serialisation is stable."""
    v = round(float(x), nd)
    return 0.0 if v == 0 else v


@dataclass(frozen=True)
class PaintObservation:
    """One observation of a paint defect in one segment image (segment pixels)."""

    segment: int
    centroid_px: tuple[float, float]
    bbox_px: tuple[int, int, int, int]  # [x0, y0, x1, y1], inclusive
    area_px: int

    def to_json(self) -> dict[str, Any]:
        return {
            "segment": int(self.segment),
            "centroid_px": [_r(self.centroid_px[0], 2), _r(self.centroid_px[1], 2)],
            "bbox_px": [int(v) for v in self.bbox_px],
            "area_px": int(self.area_px),
        }


@dataclass(frozen=True)
class _RecordBase:
    record_id: str
    capture_id: str
    part_id: str
    station_id: str
    class_: DefectClass
    confidence: float
    model_version: str
    inspected_at: str  # ISO 8601 UTC, e.g. "2026-12-02T01:00:00Z"

    kind: Kind = field(init=False)

    def _common_json(self) -> dict[str, Any]:
        return {
            "schema": DEFECT_SCHEMA,
            "record_id": self.record_id,
            "capture_id": self.capture_id,
            "part_id": self.part_id,
            "station_id": self.station_id,
            "kind": self.kind,
            "class": self.class_,
            "confidence": _r(self.confidence, 4),
            "model_version": self.model_version,
            "inspected_at": self.inspected_at,
        }


@dataclass(frozen=True)
class PaintRecord(_RecordBase):
    """A deflectometry defect on the whole part, after merging the segments that saw it."""

    part_uv_mm: tuple[float, float] = (0.0, 0.0)
    area_mm2: float = 0.0
    observations: tuple[PaintObservation, ...] = ()

    kind: Kind = field(init=False, default="deflectometry")

    def identity_key(self) -> str:
        """What makes this defect *this* defect within its capture (for :func:`record_id`)."""
        return f"uv={self.part_uv_mm[0]:.1f},{self.part_uv_mm[1]:.1f}"

    def to_json(self) -> dict[str, Any]:
        d = self._common_json()
        d.update(
            {
                "part_uv_mm": [_r(self.part_uv_mm[0], 2), _r(self.part_uv_mm[1], 2)],
                "area_mm2": _r(self.area_mm2, 3),
                "observations": [o.to_json() for o in self.observations],
            }
        )
        return d


@dataclass(frozen=True)
class WeldRecord(_RecordBase):
    """A reconstructed 3-D weld defect curve in the module frame (mm)."""

    polyline_mm: tuple[tuple[float, float, float], ...] = ()
    length_mm: float = 0.0
    cad_faces: tuple[str, ...] = ()
    sigma_mm: tuple[float, ...] = ()
    bound95_mm: float = 0.0
    point_source: tuple[PointSource, ...] = ()
    views: tuple[str, ...] = ()

    kind: Kind = field(init=False, default="dual_view_weld")

    def __post_init__(self) -> None:
        n = len(self.polyline_mm)
        if len(self.sigma_mm) != n or len(self.point_source) != n:
            raise ValueError(
                f"sigma_mm ({len(self.sigma_mm)}) and point_source ({len(self.point_source)}) "
                f"need one entry per polyline vertex ({n})"
            )

    def identity_key(self) -> str:
        a, b = self.polyline_mm[0], self.polyline_mm[-1]
        ends = sorted([tuple(round(v, 0) for v in a), tuple(round(v, 0) for v in b)])
        return f"ends={ends}"

    def to_json(self) -> dict[str, Any]:
        d = self._common_json()
        d.update(
            {
                "polyline_mm": [[_r(c, 3) for c in p] for p in self.polyline_mm],
                "length_mm": _r(self.length_mm, 3),
                "cad_faces": list(self.cad_faces),
                "uncertainty": {
                    "sigma_mm": [_r(s, 4) for s in self.sigma_mm],
                    "bound95_mm": _r(self.bound95_mm, 4),
                },
                "point_source": list(self.point_source),
                "views": list(self.views),
            }
        )
        return d


DefectRecord = PaintRecord | WeldRecord


@dataclass(frozen=True)
class Decision:
    """The OK/NOK decision for one inspected capture."""

    capture_id: str
    part_id: str
    station_id: str
    decision: Literal["OK", "NOK"]
    n_defects: int
    reasons: tuple[str, ...]
    model_version: str
    processing_s: float

    def to_json(self) -> dict[str, Any]:
        return {
            "schema": DECISION_SCHEMA,
            "capture_id": self.capture_id,
            "part_id": self.part_id,
            "station_id": self.station_id,
            "decision": self.decision,
            "n_defects": int(self.n_defects),
            "reasons": list(self.reasons),
            "model_version": self.model_version,
            "processing_s": _r(self.processing_s, 3),
        }


def record_id(capture_id: str, model_version: str, class_: str, key: str) -> str:
    """Stable record id: same capture, same defect, same model version -> same id.

    A SHA-256 over the capture id, the model version, the class and the defect's identity
    key (its rounded location), shortened to 20 hex digits and prefixed ``d-``.
    """
    h = hashlib.sha256(f"{capture_id}\x1f{model_version}\x1f{class_}\x1f{key}".encode()).hexdigest()
    return f"d-{h[:20]}"


def assign_record_ids(records: Sequence[DefectRecord]) -> list[DefectRecord]:
    """Give each record its :func:`record_id`; two records of one capture with the same
    identity key (rare: two defects within 0.1 mm) get ordinal suffixes in list order."""
    out: list[DefectRecord] = []
    seen: dict[str, int] = {}
    for rec in records:
        rid = record_id(rec.capture_id, rec.model_version, rec.class_, rec.identity_key())
        n = seen.get(rid, 0)
        seen[rid] = n + 1
        out.append(replace(rec, record_id=rid if n == 0 else f"{rid}-{n + 1}"))
    return out


def records_to_json(records: Iterable[DefectRecord]) -> list[dict[str, Any]]:
    return [r.to_json() for r in records]
