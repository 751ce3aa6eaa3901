"""Inspectors: one per capture kind, from a small registry.

An inspector turns one complete :class:`~inspection.io.archive.Capture` into a
:class:`CaptureOutcome` (records-v1 records, a decision, weld masks) by decoding its images
through the capture (the I/O edge) and calling the pure cores in :mod:`inspection`.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from inspection.decisions import decide_paint
from inspection.records import Decision, PaintObservation, PaintRecord, assign_record_ids
from linesight.settings import InspectionSettings

__all__ = [
    "CaptureOutcome",
    "InspectionContext",
    "UnsupportedCapture",
    "get_inspector",
    "INSPECTORS",
    "format_timestamp",
]


class UnsupportedCapture(Exception):
    """A capture of a kind (or mode) this linesight version cannot inspect."""


def format_timestamp(ts: datetime) -> str:
    """ISO 8601 UTC with a ``Z``, to the second (archive-v1 convention)."""
    return ts.astimezone(UTC).strftime("%Y-%m-%dT%H:%M:%SZ")


@dataclass(frozen=True)
class InspectionContext:
    """Everything an inspector needs besides the capture.

    Attributes
    ----------
    settings : InspectionSettings
    inspected_at : datetime or None
        Timestamp written into every record. ``None``: the capture's ``captured_at``, so that
        records are a pure function of (archive, model, settings) and two runs give the same
        records (records-v1). The nightly job passes its scheduled time.
    segmentation : {"model", "oracle"}
        Weld masks from the network or, for evaluating later stages, from ``labels/``.
    model_path : Path or None
        Weld network checkpoint; ``None``: the packaged default.
    overlays_dir : Path or None
        When set, overlay images for people are written there (paint: per segment).
    """

    settings: InspectionSettings = field(default_factory=InspectionSettings)
    inspected_at: datetime | None = None
    segmentation: str = "model"
    model_path: Path | None = None
    overlays_dir: Path | None = None


@dataclass
class CaptureOutcome:
    """What inspecting one capture produced; exactly one of ``decision`` / ``error`` is set."""

    capture_id: str
    path: str
    day: str
    station_id: str
    kind: str
    records: list[dict[str, Any]] = field(default_factory=list)
    decision: dict[str, Any] | None = None
    masks: dict[str, np.ndarray] = field(default_factory=dict)
    error: str | None = None
    processing_s: float = 0.0

    def error_json(self) -> dict[str, str]:
        return {"capture_id": self.capture_id, "path": self.path, "error": self.error or ""}

    @classmethod
    def decided(
        cls,
        capture: Any,
        records: list[Any],
        verdict: str,
        reasons: list[str],
        model_version: str,
        started: float,
        masks: dict[str, np.ndarray] | None = None,
    ) -> CaptureOutcome:
        """The outcome of an inspected capture: its records and records-v1 decision.

        ``records`` are :mod:`inspection.records` records with their ids assigned,
        ``started`` the ``time.perf_counter()`` at the start of the capture's inspection.
        """
        meta = capture.meta
        elapsed = time.perf_counter() - started
        decision = Decision(
            capture_id=meta.capture_id,
            part_id=meta.part_id,
            station_id=meta.station_id,
            decision=verdict,  # type: ignore[arg-type]
            n_defects=len(records),
            reasons=reasons,
            model_version=model_version,
            processing_s=elapsed,
        )
        return cls(
            capture_id=meta.capture_id,
            path=capture.ref.path,
            day=capture.ref.day,
            station_id=meta.station_id,
            kind=meta.kind,
            records=[r.to_json() for r in records],
            decision=decision.to_json(),
            masks=dict(masks or {}),
            processing_s=elapsed,
        )


# --------------------------------------------------------------------------- paint


def inspect_paint(capture, archive, ctx: InspectionContext) -> CaptureOutcome:
    """Inspect one deflectometry capture: every segment, then merge on the part."""
    from inspection.paint import inspect_segment, merge_part_defects

    t0 = time.perf_counter()
    meta = capture.meta
    cfg = ctx.settings.paint
    model_version = ctx.settings.paint_model_version()
    inspected_at = format_timestamp(ctx.inspected_at or meta.captured_at)
    detections: dict[int, list] = {}
    affines: dict[int, np.ndarray] = {}
    colour_cfg = cfg.for_colour(meta.part.colour) if meta.part.colour else cfg
    for seg in meta.segments:
        images = capture.segment_images(seg.segment)
        affine = np.asarray(seg.pixel_to_part_mm, dtype=np.float64)
        mm_per_px = float(np.sqrt(abs(np.linalg.det(affine[:, :2]))))
        result = inspect_segment(
            images,
            meta.pattern.phase_shifts_rad,
            meta.pattern.axis,
            colour_cfg.for_segment(seg.segment).for_pixel_size(mm_per_px, images[0].shape[::-1]),
            keep_maps=ctx.overlays_dir is not None,
        )
        detections[seg.segment] = list(result.defects)
        affines[seg.segment] = affine
        if ctx.overlays_dir is not None:
            _write_paint_overlays(ctx.overlays_dir / meta.capture_id, seg.segment, images, result)
    part_defects = merge_part_defects(detections, affines, cfg)
    records = [
        PaintRecord(
            record_id="",
            capture_id=meta.capture_id,
            part_id=meta.part_id,
            station_id=meta.station_id,
            class_="surface_defect",
            confidence=float(d.confidence),
            model_version=model_version,
            inspected_at=inspected_at,
            part_uv_mm=(float(d.part_uv_mm[0]), float(d.part_uv_mm[1])),
            area_mm2=float(d.area_mm2),
            observations=tuple(
                PaintObservation(
                    segment=int(segment),
                    centroid_px=(float(o.centroid_px[0]), float(o.centroid_px[1])),
                    bbox_px=tuple(int(v) for v in o.bbox_px),
                    area_px=int(o.area_px),
                )
                for segment, o in d.observations
            ),
        )
        for d in part_defects
    ]
    records = assign_record_ids(records)
    verdict, reasons = decide_paint(records, ctx.settings.acceptance)
    return CaptureOutcome.decided(capture, records, verdict, reasons, model_version, t0)


def _write_paint_overlays(folder: Path, segment: int, images, result) -> None:
    from inspection.io.writer import write_png
    from inspection.paint import overlay_detections

    raw = images[0]
    if raw.dtype != np.uint8:
        raw = (raw >> 8).astype(np.uint8)
    write_png(folder / f"seg{segment:02d}_raw.png", overlay_detections(raw, result.defects))
    if result.maps is not None:
        d = np.nan_to_num(result.maps.derivative.astype(np.float32))
        hi = float(np.percentile(d, 99.5)) or 1.0
        d8 = np.clip(d * (255.0 / hi), 0, 255).astype(np.uint8)
        write_png(
            folder / f"seg{segment:02d}_derivative.png", overlay_detections(d8, result.defects)
        )


# --------------------------------------------------------------------------- weld


def inspect_weld(capture, archive, ctx: InspectionContext) -> CaptureOutcome:
    try:
        from linesight.weld_inspector import inspect_weld_capture
    except ModuleNotFoundError:
        raise UnsupportedCapture(
            "dual_view_weld captures are not supported yet by this linesight version"
        ) from None
    return inspect_weld_capture(capture, archive, ctx)


INSPECTORS: dict[str, Callable[..., CaptureOutcome]] = {
    "deflectometry": inspect_paint,
    "dual_view_weld": inspect_weld,
}


def get_inspector(kind: str) -> Callable[..., CaptureOutcome]:
    try:
        return INSPECTORS[kind]
    except KeyError:
        raise UnsupportedCapture(
            f"no inspector for capture kind {kind!r}; known kinds: {sorted(INSPECTORS)}"
        ) from None
