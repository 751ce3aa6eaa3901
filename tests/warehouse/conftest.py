"""Tiny hand-made warehouse inputs: records-v1 dicts built with inspection.records."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import pytest

from inspection.records import (
    Decision,
    PaintObservation,
    PaintRecord,
    WeldRecord,
    assign_record_ids,
)
from warehouse import InspectionVersion, Run, Warehouse

V1 = InspectionVersion("model-a", "cfg-1", "0.1.0")
V2 = InspectionVersion("model-b", "cfg-1", "0.1.0")


@dataclass
class Make:
    """Factories for records-v1 dicts (via the records dataclasses, so they are exact)."""

    def paint(
        self,
        capture_id: str,
        uv: tuple[float, float],
        *,
        part_id: str | None = None,
        station: str = "paint-01",
        model: str = V1.model_version,
        segments: tuple[int, ...] = (3,),
        confidence: float = 0.9,
    ) -> dict[str, Any]:
        obs = tuple(
            PaintObservation(s, (100.0 + s, 50.5), (90 + s, 40, 110 + s, 61), 120 + s)
            for s in segments
        )
        rec = PaintRecord(
            record_id="",
            capture_id=capture_id,
            part_id=part_id or capture_id.rsplit("-", 1)[0],
            station_id=station,
            class_="surface_defect",
            confidence=confidence,
            model_version=model,
            inspected_at="2026-12-02T01:00:00Z",
            part_uv_mm=uv,
            area_mm2=2.5,
            observations=obs,
        )
        return assign_record_ids([rec])[0].to_json()

    def weld(
        self,
        capture_id: str,
        polyline: tuple[tuple[float, float, float], ...],
        *,
        class_: str = "scratch",
        station: str = "weld-01",
        model: str = V1.model_version,
    ) -> dict[str, Any]:
        n = len(polyline)
        rec = WeldRecord(
            record_id="",
            capture_id=capture_id,
            part_id=capture_id.rsplit("-", 1)[0],
            station_id=station,
            class_=class_,
            confidence=0.8,
            model_version=model,
            inspected_at="2026-12-02T03:04:05Z",
            polyline_mm=polyline,
            length_mm=5.6,
            cad_faces=("busbar_1", "front"),
            sigma_mm=tuple(0.3 + 0.1 * i for i in range(n)),
            bound95_mm=1.1,
            point_source=tuple(["triangulated", "ray_cast", "monocular"][i % 3] for i in range(n)),
            views=("top", "edge"),
        )
        return assign_record_ids([rec])[0].to_json()

    def decision(
        self,
        capture_id: str,
        decision: str,
        n_defects: int,
        *,
        station: str = "paint-01",
        model: str = V1.model_version,
        processing_s: float = 1.0,
        part_id: str | None = None,
    ) -> dict[str, Any]:
        return Decision(
            capture_id=capture_id,
            part_id=part_id or capture_id.rsplit("-", 1)[0],
            station_id=station,
            decision=decision,
            n_defects=n_defects,
            reasons=("surface_defect",) * (decision == "NOK"),
            model_version=model,
            processing_s=processing_s,
        ).to_json()

    @staticmethod
    def run(run_id: str = "run-1", finished: str = "2026-12-02T02:00:00Z") -> Run:
        return Run(run_id, "2026-12-02T00:00:00Z", finished, "succeeded")


@pytest.fixture(scope="session")
def make() -> Make:
    return Make()


@pytest.fixture
def wh(tmp_path) -> Warehouse:
    w = Warehouse(tmp_path / "wh")
    yield w
    w.close()


@pytest.fixture
def v1() -> InspectionVersion:
    return V1


@pytest.fixture
def v2() -> InspectionVersion:
    return V2
