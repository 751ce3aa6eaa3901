"""The dual-view weld inspector: one capture in, records-v1 weld records and a decision out.

``inspect_weld_capture`` is what :func:`linesight.inspectors.inspect_weld` calls. It reads
through the capture (the I/O edge: masks, calibration, CAD), and calls the pure cores:

1. masks from a **segmenter** of :data:`SEGMENTERS` (``ctx.segmentation``): ``model``
   (the default) is the weld segmentation network of :mod:`linesight.weld_model`, the
   checkpoint ``ctx.model_path`` (``--model``) or the packaged
   ``linesight/models/weld-default.pt``; ``oracle`` takes the ground-truth masks from
   ``labels/`` (archive-v1 allows it only in an explicitly requested oracle mode, to
   evaluate the later stages alone);
2. :func:`inspection.weld.lifting.lift_defects` with the method of the ``[weld]``
   settings (``lifting = "hybrid" | "baseline"``) and the single-view lifter of
   ``[weld] single_view``: ``"ray_cast"`` (default, the lifting stage's CAD ray cast) or
   ``"monocular"`` (the network's depth head aligned to the CAD,
   :func:`linesight.weld_model.monocular_lifter`; ``model`` segmentation only). With the
   hybrid method the views carry their raw frames, so the lifting first aligns the CAD to
   the module as each view sees it (:mod:`inspection.weld.lifting.alignment`; ``[weld]
   lifting_params.align_cad``);
3. :class:`inspection.records.WeldRecord` per defect curve, stable record ids, and the
   OK/NOK decision of :func:`inspection.decisions.decide_weld` with the CAD's seams.

The Embree scene and closest-point index of each CAD are built once per process and
kept (:func:`cad_surface`).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from inspection.decisions import Seam, decide_weld
from inspection.io.archive import CaptureInputError
from inspection.records import WeldRecord, assign_record_ids
from inspection.weld.camera import Camera
from inspection.weld.lifting import (
    CadSurface,
    CalibrationSigma,
    LiftedDefect,
    LiftingSettings,
    StationOffset,
    ViewInput,
    align_images,
    corrected_calibration,
    estimate_station_offsets,
    lift_defects,
)
from inspection.weld.lifting.station import recalibration_notice
from linesight import weld_model
from linesight.inspectors import (
    CaptureOutcome,
    InspectionContext,
    UnsupportedCapture,
    format_timestamp,
)

__all__ = [
    "SEGMENTERS",
    "SegmenterOutput",
    "Segmentation",
    "cad_surface",
    "get_segmenter",
    "station_offsets",
    "inspect_weld_capture",
    "model_masks",
    "oracle_masks",
]

#: Per view: the class mask (H, W) uint8 and, when the segmenter has one, its probability map.
SegmenterOutput = dict[str, tuple[np.ndarray, np.ndarray | None]]
#: ``(surface, [weld] settings) -> single-view lifter`` (None: the lifting stage's ray cast).
SingleViewFactory = Callable[[CadSurface, Mapping[str, Any]], Any]


@dataclass(frozen=True, eq=False)
class Segmentation:
    """What a segmenter hands the inspector for one capture.

    Attributes
    ----------
    masks : SegmenterOutput
        Per camera: class mask (H, W) uint8 in raw pixels (0 background, 1 scratch,
        2 missing weld) and the probability of that class (H, W) float32, or None.
    model_tag : str
        The segmenter's part of the records' ``model_version`` (``oracle``, the network's
        card ``version``).
    single_view : SingleViewFactory or None
        Builds the single-view lifter of ``[weld] single_view``; None when the segmenter
        has only masks (``ray_cast`` is then the one mode it supports).
    images : dict of camera -> (H, W, 3) uint8, optional
        Raw RGB frames the segmenter already decoded; the inspector decodes the others for
        the lifting's per-capture CAD alignment.
    """

    masks: SegmenterOutput
    model_tag: str
    single_view: SingleViewFactory | None = None
    images: Mapping[str, np.ndarray] = field(default_factory=dict)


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


_STATIONS: dict[tuple, dict[str, StationOffset]] = {}
_LOG = logging.getLogger("linesight.weld")
_MAX_STATIONS = 16


def station_offsets(
    capture: Any, archive: Any, settings: LiftingSettings
) -> dict[str, StationOffset]:
    """The station-level extrinsics check for the capture's station, calibration and CAD.

    Reads the first ``settings.station_check_captures`` complete dual-view captures of the
    archive with the same station, calibration id and CAD id (days in order from the
    calibration's ``valid_from``, then by capture time; the capture itself may be one of
    them), registers the CAD to each of
    their views with the file's calibration (:func:`inspection.weld.lifting.align_images`),
    and returns each camera's mean pose (:func:`inspection.weld.lifting.estimate_station_offsets`;
    at least half of the captures must align a camera). Empty when the check is off, the
    archive holds fewer such captures, or too few align: the file's calibration is then
    used unchanged. The sample is fixed once the archive holds that many captures, so the
    records of a capture do not depend on which days a run selects. A capture that cannot
    be read is skipped here (it is reported when it is inspected). Computed once per
    process and kept. Where a camera's mean pose contradicts the calibration file's stated
    uncertainty (:func:`inspection.weld.lifting.station.recalibration_notice`), a warning
    on the ``linesight.weld`` logger (stderr by default) asks for a re-calibration.
    """
    n = int(settings.station_check_captures)
    if n <= 0 or settings.method != "hybrid" or not settings.align_cad:
        return {}
    meta = capture.meta
    key = (
        str(archive.root),
        meta.station_id,
        meta.calibration_id,
        capture.cad.cad_id,
        n,
        repr(settings.alignment),
    )
    if key in _STATIONS:
        return _STATIONS[key]
    chosen: list[tuple[str, str, Any]] = []
    valid_from = getattr(capture.calibration, "valid_from", None)
    first_day = valid_from.date().isoformat() if valid_from is not None else ""
    for day in archive.days():
        if day < first_day:  # no capture of this calibration can be older than it
            continue
        for ref in archive.capture_refs(days=[day], stations=[meta.station_id]):
            try:
                other = archive.open_capture(ref, check_images=False)
            except CaptureInputError:
                continue
            m = other.meta
            if (
                other.kind == capture.kind
                and m.calibration_id == meta.calibration_id
                and other.cad.cad_id == capture.cad.cad_id
            ):
                chosen.append((str(m.captured_at), m.capture_id, other))
        if len(chosen) >= n:
            break
    offsets: dict[str, StationOffset] = {}
    if len(chosen) >= n:
        chosen.sort(key=lambda c: (c[0], c[1]))
        surface = cad_surface(capture)
        calibration = capture.calibration
        cameras = {
            name: Camera.from_calibration(name, calibration.cameras[name])
            for name in capture.cameras
        }
        sigma = CalibrationSigma.from_calibration(calibration)
        poses: dict[str, list] = {name: [] for name in cameras}
        for _, _, other in chosen[:n]:
            try:
                images = {name: other.view_image(name) for name in cameras}
            except CaptureInputError:
                continue
            for name, result in align_images(
                images, cameras, surface, sigma, settings.alignment
            ).items():
                if result.pose is not None:
                    poses[name].append(result.pose)
        offsets = estimate_station_offsets(poses, min_captures=max(2, n // 2))
        for name, off in offsets.items():
            notice = recalibration_notice(
                off,
                cameras[name],
                sigma.camera(name),
                where=f"station {meta.station_id}, calibration {meta.calibration_id}",
            )
            if notice:
                _LOG.warning(notice)
    if len(_STATIONS) >= _MAX_STATIONS:
        _STATIONS.pop(next(iter(_STATIONS)))
    _STATIONS[key] = offsets
    return offsets


# --------------------------------------------------------------------------- segmenters
def oracle_masks(capture: Any, archive: Any, ctx: InspectionContext) -> Segmentation:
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
    return Segmentation(out, "oracle")


def model_masks(capture: Any, archive: Any, ctx: InspectionContext) -> Segmentation:
    """Masks, confidence and depth from the weld segmentation network (``--segmentation
    model``): the checkpoint ``ctx.model_path`` or the packaged default model.

    Raises
    ------
    UnsupportedCapture
        The checkpoint is missing or unreadable (the message names the file), or a camera
        has no weld window.
    """
    try:
        seg = weld_model.segment_capture(capture, ctx.model_path, surface=cad_surface(capture))
    except (weld_model.ModelLoadError, ValueError) as exc:
        raise UnsupportedCapture(f"weld segmentation model: {exc}") from None
    return Segmentation(seg.outputs(), seg.model.tag, seg.single_view_lifter, seg.images)


Segmenter = Callable[[Any, Any, InspectionContext], Segmentation]

SEGMENTERS: dict[str, Segmenter] = {
    "oracle": oracle_masks,
    "model": model_masks,
}


def get_segmenter(name: str) -> Segmenter:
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
        The segmentation mode cannot run (model file missing or corrupt; oracle without
        labels; ``single_view = "monocular"`` without the network), or the ``[weld]``
        settings are invalid.
    CaptureInputError
        A mask or image of the capture cannot be read (from the archive reader).
    """
    t0 = time.perf_counter()
    meta = capture.meta
    weld = ctx.settings.weld
    try:
        settings = LiftingSettings.from_weld_settings(weld)
        segmenter = get_segmenter(ctx.segmentation)
        mode = str(weld.get("single_view", "ray_cast"))
        if mode not in weld_model.SINGLE_VIEW_MODES:
            raise ValueError(
                f"unknown [weld] single_view {mode!r}; valid: {list(weld_model.SINGLE_VIEW_MODES)}"
            )
    except (KeyError, TypeError, ValueError) as exc:
        raise UnsupportedCapture(f"weld settings: {exc}") from None
    segmentation = segmenter(capture, archive, ctx)
    masks = segmentation.masks
    calibration = capture.calibration
    views: dict[str, ViewInput] = {}
    align = settings.align_cad and settings.method == "hybrid"
    for name in capture.cameras:
        cam_cal = calibration.cameras.get(name)
        if cam_cal is None:  # the reader checks this; never trust it blindly
            raise UnsupportedCapture(
                f"capture {meta.capture_id}: calibration {calibration.calibration_id} has no camera {name!r}"
            )
        camera = Camera.from_calibration(name, cam_cal)
        mask, prob = masks[name]
        image = None
        if align:  # the frame the CAD is aligned to (lifting.alignment)
            image = segmentation.images.get(name)
            if image is None:
                image = capture.view_image(name)
        views[name] = ViewInput(camera, mask, prob, image=image)
    surface = cad_surface(capture)
    single_view = None
    if mode != "ray_cast":
        if segmentation.single_view is None:
            raise UnsupportedCapture(
                f"weld settings: [weld] single_view = {mode!r} needs the network's depth "
                f"(--segmentation model), not --segmentation {ctx.segmentation}"
            )
        try:
            single_view = segmentation.single_view(surface, weld)
        except ValueError as exc:
            raise UnsupportedCapture(f"weld settings: {exc}") from None
    sigma = CalibrationSigma.from_calibration(calibration)
    offsets = station_offsets(capture, archive, settings) if align else {}
    if offsets:
        cams, sigma = corrected_calibration({n: v.camera for n, v in views.items()}, sigma, offsets)
        views = {n: replace(v, camera=cams[n]) for n, v in views.items()}
    defects = lift_defects(views, surface, sigma, settings, single_view=single_view)

    model_version = ctx.settings.weld_model_version(segmentation.model_tag)
    inspected_at = format_timestamp(ctx.inspected_at or meta.captured_at)
    records = _records(defects, capture, model_version, inspected_at)
    seams = [
        Seam(s.seam_id, np.asarray(s.polyline_mm, dtype=np.float64))
        for s in capture.cad.info.weld_seams
    ]
    verdict, reasons = decide_weld(records, seams, ctx.settings.acceptance)
    raw_masks = {name: np.ascontiguousarray(m, dtype=np.uint8) for name, (m, _) in masks.items()}
    return CaptureOutcome.decided(
        capture, records, verdict, reasons, model_version, t0, masks=raw_masks
    )
