"""The dual-view weld inspector: one capture in, records-v1 weld records and a decision out.

``inspect_weld_capture`` is what :func:`linesight.inspectors.inspect_weld` calls. It reads
through the capture (the I/O edge: masks, calibration, CAD), and calls the pure cores:

1. masks from a **segmenter** of :data:`SEGMENTERS` (``ctx.segmentation``): ``oracle``
   takes the ground-truth masks from ``labels/`` (archive-v1 allows it only in an
   explicitly requested oracle mode, to evaluate the later stages alone); ``model`` is
   the segmentation network;
2. :func:`inspection.weld.lifting.lift_defects` with the method of the ``[weld]``
   settings (``lifting = "hybrid" | "baseline"``);
3. :class:`inspection.records.WeldRecord` per defect curve, stable record ids, and the
   OK/NOK decision of :func:`inspection.decisions.decide_weld` with the CAD's seams.

The Embree scene and closest-point index of each CAD are built once per process and
kept (:func:`cad_surface`).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

from inspection.decisions import Seam, decide_weld
from inspection.records import Decision, WeldRecord, assign_record_ids
from inspection.weld.camera import Camera
from inspection.weld.lifting import (
    CadSurface,
    CalibrationSigma,
    LiftedDefect,
    LiftingSettings,
    ViewInput,
    lift_defects,
)
from linesight.inspectors import (
    CaptureOutcome,
    InspectionContext,
    UnsupportedCapture,
    format_timestamp,
)

__all__ = ["SEGMENTERS", "SegmenterOutput", "cad_surface", "get_segmenter", "inspect_weld_capture"]

#: Per view: the class mask (H, W) uint8 and, when the segmenter has one, its probability map.
SegmenterOutput = dict[str, tuple[np.ndarray, np.ndarray | None]]

_SURFACES: dict[tuple[str, str, int], CadSurface] = {}
_MAX_SURFACES = 8


def cad_surface(capture: Any) -> CadSurface:
    """The capture's CAD as a :class:`CadSurface`, built once per (station, CAD id) per process."""
    cad = capture.cad
    key = (capture.station_id, cad.cad_id, int(len(cad.faces)))
    surf = _SURFACES.get(key)
    if surf is None:
        if len(_SURFACES) >= _MAX_SURFACES:
            _SURFACES.pop(next(iter(_SURFACES)))
        surf = CadSurface.from_cad_model(cad)
        _ = surf.intersector  # build the Embree scene now, once
        _SURFACES[key] = surf
    return surf


# --------------------------------------------------------------------------- segmenters
def oracle_masks(capture: Any, archive: Any, ctx: InspectionContext) -> tuple[SegmenterOutput, str]:
    """Ground-truth masks of every view (``--segmentation oracle``); model tag ``oracle``."""
    out: SegmenterOutput = {}
    for camera in capture.cameras:
        mask = archive.label_mask(capture, camera)
        if mask is None:
            raise UnsupportedCapture(
                f"capture {capture.capture_id}: no ground-truth mask for camera {camera!r} under "
                "labels/; --segmentation oracle needs labelled captures"
            )
        out[camera] = (mask, None)
    return out, "oracle"


def model_masks(capture: Any, archive: Any, ctx: InspectionContext) -> tuple[SegmenterOutput, str]:
    """Masks from the weld segmentation network (not packaged in this linesight version)."""
    raise UnsupportedCapture(
        "weld segmentation with the network (--segmentation model) is not available in this "
        "linesight version: no packaged weld model; run `linesight inspect ... --segmentation "
        "oracle` to inspect labelled captures with their ground-truth masks"
    )


SEGMENTERS: dict[str, Callable[[Any, Any, InspectionContext], tuple[SegmenterOutput, str]]] = {
    "oracle": oracle_masks,
    "model": model_masks,
}


def get_segmenter(
    name: str,
) -> Callable[[Any, Any, InspectionContext], tuple[SegmenterOutput, str]]:
    """The segmenter registered as ``name``; ``KeyError`` lists the valid names."""
    try:
        return SEGMENTERS[name]
    except KeyError:
        raise KeyError(f"unknown weld segmentation {name!r}; valid: {sorted(SEGMENTERS)}") from None


# --------------------------------------------------------------------------- inspector
def _records(
    defects: list[LiftedDefect], capture: Any, model_version: str, inspected_at: str
) -> list[WeldRecord]:
    meta = capture.meta
    recs = [
        WeldRecord(
            record_id="",
            capture_id=meta.capture_id,
            part_id=meta.part_id,
            station_id=meta.station_id,
            class_=d.class_name,  # type: ignore[arg-type]
            confidence=float(d.confidence),
            model_version=model_version,
            inspected_at=inspected_at,
            polyline_mm=tuple(tuple(float(c) for c in p) for p in d.polyline_mm),
            length_mm=float(d.length_mm),
            cad_faces=tuple(d.cad_faces),
            sigma_mm=tuple(float(s) for s in d.sigma_mm),
            bound95_mm=float(d.bound95_mm),
            point_source=tuple(d.point_source),  # type: ignore[arg-type]
            views=tuple(d.views),
        )
        for d in defects
    ]
    return assign_record_ids(recs)  # type: ignore[return-value]


def inspect_weld_capture(capture: Any, archive: Any, ctx: InspectionContext) -> CaptureOutcome:
    """Inspect one dual-view weld capture (see the module docstring).

    Parameters
    ----------
    capture : inspection.io.archive.Capture
        A complete, validated ``dual_view_weld`` capture.
    archive : inspection.io.archive.Archive
        Its archive (for oracle masks).
    ctx : InspectionContext

    Returns
    -------
    CaptureOutcome
        Records-v1 weld records, the decision and the predicted masks (raw size, uint8).

    Raises
    ------
    UnsupportedCapture
        The segmentation mode cannot run (no model; oracle without labels), or the
        ``[weld]`` settings are invalid.
    CaptureInputError
        A mask or image of the capture cannot be read (from the archive reader).
    """
    t0 = time.perf_counter()
    meta = capture.meta
    try:
        settings = LiftingSettings.from_weld_settings(ctx.settings.weld)
        segmenter = get_segmenter(ctx.segmentation)
    except (KeyError, TypeError, ValueError) as exc:
        raise UnsupportedCapture(f"weld settings: {exc}") from None
    masks, model_tag = segmenter(capture, archive, ctx)
    calibration = capture.calibration
    views: dict[str, ViewInput] = {}
    for name in capture.cameras:
        cam_cal = calibration.cameras.get(name)
        if cam_cal is None:  # the reader checks this; never trust it blindly
            raise UnsupportedCapture(
                f"capture {meta.capture_id}: calibration {calibration.calibration_id} has no camera {name!r}"
            )
        camera = Camera.from_calibration(name, cam_cal)
        mask, prob = masks[name]
        views[name] = ViewInput(camera, mask, prob)
    surface = cad_surface(capture)
    sigma = CalibrationSigma.from_calibration(calibration)
    defects = lift_defects(views, surface, sigma, settings)

    model_version = ctx.settings.weld_model_version(model_tag)
    inspected_at = format_timestamp(ctx.inspected_at or meta.captured_at)
    records = _records(defects, capture, model_version, inspected_at)
    seams = [
        Seam(s.seam_id, np.asarray(s.polyline_mm, dtype=np.float64))
        for s in capture.cad.info.weld_seams
    ]
    verdict, reasons = decide_weld(records, seams, ctx.settings.acceptance)
    elapsed = time.perf_counter() - t0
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
    return CaptureOutcome(
        capture_id=meta.capture_id,
        path=capture.ref.path,
        day=capture.ref.day,
        station_id=meta.station_id,
        kind=meta.kind,
        records=[r.to_json() for r in records],
        decision=decision.to_json(),
        masks={name: np.ascontiguousarray(m, dtype=np.uint8) for name, (m, _) in masks.items()},
        processing_s=elapsed,
    )
