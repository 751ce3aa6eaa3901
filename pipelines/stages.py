"""The work of the daily assets: manifest, labels, inspection, slices, evaluation, selection.

The assets in :mod:`pipelines.assets` are thin: each calls one function here, which calls
the archive reader (:mod:`inspection.io.archive`), the batch runner (:mod:`linesight.runner`),
the metrics (:mod:`inspection.metrics`, through :func:`linesight.evaluation.evaluate_inputs`)
and the selection scoring (:mod:`inspection.selection`). Nothing here writes storage:
that is the IO manager's job (:mod:`pipelines.io_managers`).
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa

from inspection.decisions import AcceptanceRules, Seam
from inspection.io.archive import Archive, CaptureInputError, CaptureRef
from inspection.io.models import PaintLabels
from inspection.metrics import (
    PaintCaptureInfo,
    labels_truth_nok,
    paint_predictions_from_records,
    paint_truths_from_labels,
    view_segmentation_stats,
    weld_predictions_from_records,
    weld_truths_from_labels,
)
from inspection.metrics.paint import normalise_colour
from inspection.selection import (
    CANDIDATE_COLUMNS,
    SelectionRules,
    label_facet_counts,
    paint_size_margins,
    select_captures,
    weld_scratch_margins,
)
from linesight.evaluation import EvaluationInputs, EvaluationReport, evaluate_inputs
from linesight.inspectors import CaptureOutcome
from pipelines.values import (
    DayLabels,
    DayManifest,
    DayRecords,
    StationEvaluation,
    StationLabels,
    StationSlice,
)
from warehouse import InspectionVersion, Run, SchemaError, Warehouse, capture_row
from warehouse.convert import decision_rows, error_rows, record_locations, record_rows
from warehouse.schema import to_table, validate_table
from warehouse.warehouse import DIFF_COLUMNS

__all__ = [
    "UNKNOWN_KIND",
    "build_manifest",
    "complete_fingerprint",
    "day_labels",
    "day_records",
    "evaluate_station",
    "label_counts",
    "lost_captures",
    "records_frame",
    "records_v1_problems",
    "selection_candidates",
    "select_day",
    "station_kinds",
    "truth_mask_reader",
    "version_changes",
]

UNKNOWN_KIND = "unknown"
"""Kind of a station whose ``station.json`` cannot be used (its captures are errors)."""


# --------------------------------------------------------------------------- manifest


def _folder_files(folder: Path) -> list[tuple[str, int]]:
    """(path relative to the folder, size in bytes) of every file below it, sorted."""
    out = []
    for path in sorted(folder.rglob("*")):
        try:
            if path.is_file():
                out.append((path.relative_to(folder).as_posix(), path.stat().st_size))
        except OSError:  # vanished while listing: the next manifest sees it
            continue
    return out


def _manifest_row(archive: Archive, ref: CaptureRef) -> dict[str, Any]:
    files = _folder_files(ref.folder)
    complete = (ref.folder / "capture.json").is_file()
    base = {"folder": ref.path, "files": files, "complete": complete}
    try:
        meta = archive.open_capture(ref, check_images=False).meta
    except CaptureInputError as exc:
        return capture_row(
            **base, capture_id=ref.capture_id, station_id=ref.station_id, error=str(exc)
        )
    try:
        archive.open_capture(ref, check_images=True)
    except CaptureInputError as exc:
        return capture_row(**base, capture=meta, error=str(exc))
    return capture_row(**base, capture=meta)


def build_manifest(archive: Archive, day: str) -> DayManifest:
    """Every capture folder of ``day``, complete or not, as rows of the ``captures`` table.

    Parameters
    ----------
    archive : Archive
    day : str
        ``YYYY-MM-DD``; a day without a folder gives an empty manifest.

    Returns
    -------
    DayManifest
        ``valid`` is False and ``error`` says why for every folder the reader refuses
        (incomplete ones included: ``capture.json`` is missing).
    """
    rows = [_manifest_row(archive, ref) for ref in archive.capture_refs(days=[day])]
    columns = list(capture_row(folder="", files=[], capture_id="", station_id="").keys())
    frame = pd.DataFrame(rows, columns=columns)
    return DayManifest(day=day, archive_root=str(archive.root), captures=frame)


def complete_fingerprint(folders: Iterable[str]) -> str:
    """Short hash of a day's complete capture folders (sorted relative paths).

    The sensor compares it with what the latest ``capture_manifest`` of the day recorded.
    """
    blob = "\n".join(sorted(folders)).encode()
    return hashlib.sha256(blob).hexdigest()[:16]


def station_kinds(archive: Archive, stations: Iterable[str]) -> dict[str, str]:
    """Station id -> kind from ``station.json`` (:data:`UNKNOWN_KIND` when unusable)."""
    return {
        st: archive.stations[st].kind if st in archive.stations else UNKNOWN_KIND
        for st in sorted(stations)
    }


def day_labels(archive: Archive, day: str) -> DayLabels:
    """The ground truth of ``day``: valid labels per station, invalid ones as problems.

    Every station with a capture folder that day and a usable ``station.json`` has an entry
    (possibly empty, so that a rewrite of the day replaces labels that were removed).
    Labels of incomplete captures are kept: metrics-v1 counts such a capture in the "no
    decision" column (it was lost or failed).
    """
    found: dict[str, dict[str, list]] = {}
    for ref in archive.capture_refs(days=[day]):
        if ref.station_id not in archive.stations:
            continue
        entry = found.setdefault(ref.station_id, {"labels": [], "problems": []})
        try:
            labels = archive.labels(ref)
        except CaptureInputError as exc:
            entry["problems"].append({"path": ref.path, "error": str(exc)})
            continue
        if labels is not None:
            entry["labels"].append(labels)
    stations = {
        st: StationLabels(
            kind=archive.stations[st].kind,
            labels=tuple(e["labels"]),
            problems=tuple(e["problems"]),
        )
        for st, e in sorted(found.items())
    }
    return DayLabels(day=day, stations=stations)


# --------------------------------------------------------------------------- inspection


def _deduplicated(outcomes: Iterable[CaptureOutcome]) -> list[CaptureOutcome]:
    """archive-v1: capture ids are unique; a second folder with a decided id becomes an error."""
    seen: dict[str, str] = {}
    out = []
    for o in outcomes:
        if o.error is None and o.capture_id in seen:
            o = CaptureOutcome(
                capture_id=o.capture_id,
                path=o.path,
                day=o.day,
                station_id=o.station_id,
                kind=o.kind,
                error=f"capture.json: capture_id {o.capture_id!r} is not unique: "
                f"{seen[o.capture_id]} has it too",
            )
        elif o.error is None:
            seen[o.capture_id] = o.path
        out.append(o)
    return out


def day_records(
    day: str,
    run: Run,
    outcomes: Sequence[CaptureOutcome],
    stations: Mapping[str, str],
    version_for: Callable[[str, str | None], InspectionVersion],
) -> DayRecords:
    """Split a day's outcomes into one warehouse inspection slice per station.

    Parameters
    ----------
    day : str
    run : Run
    outcomes : sequence of CaptureOutcome
        In archive order, one per capture folder.
    stations : mapping of str to str
        Station id -> kind, for every station with a capture folder that day.
    version_for : callable (kind, model_version or None) -> InspectionVersion
        The inspection version of a station's results; ``model_version`` is the one its
        decisions carry (None when every capture failed).

    Raises
    ------
    ValueError
        The decisions of one station carry different model versions (one slice holds one
        inspection version).
    """
    by_station: dict[str, list[CaptureOutcome]] = {st: [] for st in stations}
    for o in _deduplicated(outcomes):
        by_station.setdefault(o.station_id, []).append(o)
    slices: dict[str, StationSlice] = {}
    masks: dict[str, dict[str, np.ndarray]] = {}
    for st, items in sorted(by_station.items()):
        decided = [o for o in items if o.error is None]
        models = sorted({str(o.decision["model_version"]) for o in decided if o.decision})
        if len(models) > 1:
            raise ValueError(
                f"station {st} on {day}: decisions carry several model versions {models}; "
                "one inspection slice holds one version"
            )
        kind = stations.get(st, UNKNOWN_KIND)
        slices[st] = StationSlice(
            station_id=st,
            kind=kind,
            version=version_for(kind, models[0] if models else None),
            records=tuple(r for o in decided for r in o.records),
            decisions=tuple(o.decision for o in decided if o.decision is not None),
            errors=tuple(o.error_json() for o in items if o.error is not None),
        )
        for o in decided:
            if o.masks:
                masks[o.capture_id] = dict(o.masks)
    return DayRecords(day=day, run=run, slices=slices, masks=masks)


def lost_captures(
    manifest: DayManifest, decided: Iterable[str], errors: Iterable[str]
) -> list[str]:
    """Capture folders of the manifest that are neither decided nor reported as an error.

    Parameters
    ----------
    manifest : DayManifest
    decided, errors : iterable of str
        Capture ids with a decision, and capture ids of ``errors`` rows.

    Returns
    -------
    list of str
        Folders (relative paths) of the lost captures, sorted; empty when none is lost.
        A complete folder counts by its capture id; an incomplete one must be an error.
    """
    decided, errors = set(decided), set(errors)
    lost = []
    for cid, folder, complete in zip(
        manifest.captures["capture_id"],
        manifest.captures["folder"],
        manifest.captures["complete"],
        strict=True,
    ):
        reported = cid in errors or folder.rsplit("/", 1)[-1] in errors
        if not (reported or (complete and cid in decided)):
            lost.append(folder)
    return sorted(lost)


# --------------------------------------------------------------------------- evaluation


def _manifest_index(manifest: DayManifest) -> dict[str, dict[str, Any]]:
    return {r["capture_id"]: r for r in manifest.captures.to_dict("records")}


def evaluate_station(
    labels: StationLabels,
    manifest: DayManifest,
    station: StationSlice,
    masks: Mapping[str, Mapping[str, np.ndarray]],
    truth_mask: Callable[[str, str], np.ndarray | None],
) -> StationEvaluation:
    """Score one station's slice against its labels (metrics-v1) as evaluation rows.

    Builds the same :class:`linesight.evaluation.EvaluationInputs` that
    ``linesight evaluate`` builds from files, from the pipeline's values instead.

    Parameters
    ----------
    labels : StationLabels
    manifest : DayManifest
        For part ids, colours and declared segments.
    station : StationSlice
    masks : mapping
        Predicted weld masks, capture id -> camera -> (H, W) uint8.
    truth_mask : callable (capture id, camera) -> (H, W) uint8 or None
        Reads a labelled weld mask (raises CaptureInputError when it is invalid).
    """
    index = _manifest_index(manifest)
    by_capture: dict[str, list[dict[str, Any]]] = {}
    for r in station.records:
        by_capture.setdefault(str(r["capture_id"]), []).append(r)
    inputs = EvaluationInputs(
        records=list(station.records),
        decisions=list(station.decisions),
        label_problems=[dict(p) for p in labels.problems],
    )
    for lab in labels.labels:
        cid = lab.capture_id
        row = index.get(cid, {})
        part_id = row.get("part_id") or cid
        recs = by_capture.get(cid, [])
        inputs.labels.append(lab)
        inputs.part_ids[cid] = part_id
        if isinstance(lab, PaintLabels):
            truths = paint_truths_from_labels(lab)
            inputs.paint_truths += truths
            inputs.paint_predictions += paint_predictions_from_records(recs)
            segments = row.get("segments")
            segs = tuple(int(s) for s in segments) if segments is not None else ()
            if not segs:
                segs = tuple(sorted({t.segment for t in truths}))
            inputs.paint_captures.append(PaintCaptureInfo(cid, part_id, row.get("colour"), segs))
            continue
        inputs.weld_truths += weld_truths_from_labels(lab)
        inputs.weld_predictions += weld_predictions_from_records(recs)
        inputs.weld_captures.append(cid)
        for camera in sorted(lab.masks):
            try:
                truth = truth_mask(cid, camera)
            except CaptureInputError as exc:
                inputs.label_problems.append({"path": row.get("folder", cid), "error": str(exc)})
                continue
            if truth is None:
                continue
            pred = masks.get(cid, {}).get(camera)
            if pred is not None and pred.shape != truth.shape:
                pred = None  # metrics-v1: a missing (or unusable) prediction is all background
            stats = view_segmentation_stats(truth, pred, capture_id=cid, camera=camera)
            inputs.weld_views.append(stats)
    report = evaluate_inputs(inputs)
    return StationEvaluation(
        station_id=station.station_id,
        version=station.version,
        captures=_eval_captures(inputs, station, report),
        paint_matches=(
            report.paint.matching.to_frame() if report.paint is not None else pd.DataFrame()
        ),
        weld_matches=report.weld_3d.matches_frame() if report.weld_3d else pd.DataFrame(),
        weld_truths=report.weld_3d.truths_frame() if report.weld_3d else pd.DataFrame(),
        weld_views=_weld_view_rows(inputs, masks),
        summary=report.summary_json(),
    )


def truth_mask_reader(archive: Archive, day: str) -> Callable[[str, str], np.ndarray | None]:
    """``(capture id, camera) -> labelled weld mask`` of ``day``, for :func:`evaluate_station`.

    The mask is checked against the camera's calibrated image size when the capture opens.
    """
    refs = {r.capture_id: r for r in archive.capture_refs(days=[day])}

    def read(capture_id: str, camera: str) -> np.ndarray | None:
        try:
            capture = archive.open_capture(refs[capture_id], check_images=False)
        except CaptureInputError:
            return archive.label_mask(refs[capture_id], camera)
        return archive.label_mask(capture, camera)

    return read


def _eval_captures(
    inputs: EvaluationInputs, station: StationSlice, report: EvaluationReport
) -> pd.DataFrame:
    """Rows of ``eval_captures``: one per labelled capture."""
    truth_nok = labels_truth_nok(inputs.labels)
    decided = {d["capture_id"]: d["decision"] for d in station.decisions}
    uncovered = set(report.traceability.uncovered_capture_ids)
    info = {c.capture_id: c for c in inputs.paint_captures}
    rows = []
    for lab in inputs.labels:
        cid = lab.capture_id
        paint = cid in info
        rows.append(
            {
                "capture_id": cid,
                "part_id": inputs.part_ids[cid],
                "kind": "deflectometry" if paint else "dual_view_weld",
                "colour": normalise_colour(info[cid].colour) if paint else None,
                "segments": list(info[cid].segments) if paint else None,
                "n_truth": len(lab.defects),
                "truth_nok": truth_nok[cid],
                "decision": decided.get(cid),
                "traced": truth_nok[cid] and cid not in uncovered,
            }
        )
    return pd.DataFrame(rows)


def _weld_view_rows(
    inputs: EvaluationInputs, masks: Mapping[str, Mapping[str, np.ndarray]]
) -> pd.DataFrame:
    """Rows of ``eval_weld_views``: 3x3 pixel confusion (row-major) and image-level flags."""
    rows = [
        {
            "capture_id": v.capture_id,
            "camera": v.camera,
            "confusion": np.asarray(v.confusion, dtype=np.int64).reshape(-1).tolist(),
            "truth_defective": bool(v.truly_defective),
            "predicted_defective": bool(v.predicted_defective),
            "has_prediction": v.camera in masks.get(v.capture_id, {}),
        }
        for v in inputs.weld_views
    ]
    return pd.DataFrame(rows)


# --------------------------------------------------------------------------- selection


def records_frame(records: Iterable[Mapping[str, Any]]) -> pd.DataFrame:
    """records-v1 records as the frame :mod:`inspection.selection` takes.

    Columns: ``capture_id``, ``record_id``, ``class``, ``confidence``, ``segments`` (paint:
    the segments of its observations; weld: empty), ``area_mm2`` (paint; NaN for weld),
    ``polyline_mm`` and ``length_mm`` (weld; None / NaN for paint).
    """
    rows = []
    for r in records:
        paint = r.get("kind") == "deflectometry"
        rows.append(
            {
                "capture_id": r["capture_id"],
                "record_id": r["record_id"],
                "class": r["class"],
                "confidence": float(r["confidence"]),
                "segments": sorted({int(o["segment"]) for o in r.get("observations", [])}),
                "area_mm2": float(r["area_mm2"]) if paint else math.nan,
                "polyline_mm": None if paint else r.get("polyline_mm"),
                "length_mm": math.nan if paint else float(r.get("length_mm", math.nan)),
            }
        )
    columns = [
        "capture_id",
        "record_id",
        "class",
        "confidence",
        "segments",
        "area_mm2",
        "polyline_mm",
        "length_mm",
    ]
    return pd.DataFrame(rows, columns=columns)


def selection_candidates(
    manifest: DayManifest, day_records: DayRecords, labels: DayLabels
) -> pd.DataFrame:
    """Decided captures of the day as :func:`inspection.selection.select_captures` candidates.

    ``images`` are the capture's PNG files relative to the archive root.
    """
    index = _manifest_index(manifest)
    labelled = labels.labelled_ids()
    rows = []
    for st, sl in sorted(day_records.slices.items()):
        for d in sl.decisions:
            cid = d["capture_id"]
            row = index.get(cid, {})
            folder = row.get("folder", "")
            images = [
                f"{folder}/{f['path']}"
                for f in row.get("files", [])
                if str(f["path"]).lower().endswith(".png")
            ]
            rows.append(
                {
                    "capture_id": cid,
                    "part_id": d["part_id"],
                    "station_id": st,
                    "kind": sl.kind,
                    "day": manifest.day,
                    "folder": folder,
                    "images": images,
                    "colour": row.get("colour"),
                    "labelled": cid in labelled,
                }
            )
    return pd.DataFrame(rows, columns=list(CANDIDATE_COLUMNS))


def label_counts(wh: Warehouse) -> pd.DataFrame:
    """:func:`inspection.selection.label_facet_counts` of every label in the warehouse."""
    caps = wh.read("label_captures")
    defects = wh.read("label_defects")
    colours = wh.read("captures")[["capture_id", "colour"]].drop_duplicates("capture_id")
    labelled = caps[["capture_id"]].merge(colours, on="capture_id", how="left")
    segs = [
        sorted({int(s["segment"]) for s in seen}) if seen is not None else []
        for seen in defects["seen_in"]
    ]
    return label_facet_counts(
        labelled,
        pd.DataFrame(
            {"capture_id": defects["capture_id"], "class": defects["class"], "segments": segs}
        ),
    )


def version_changes(
    wh: Warehouse, day: str, versions: Mapping[str, InspectionVersion]
) -> pd.DataFrame:
    """What changed on ``day`` from each station's previous inspection version to its current.

    The previous version of a station is the other version whose slice of that day was
    written last; stations inspected by one version only have no rows.

    Returns
    -------
    DataFrame
        :meth:`warehouse.Warehouse.diff_versions` rows plus ``old_version`` and
        ``new_version`` (short hashes).
    """
    slices = wh.slices("inspection")
    frames = []
    for st, current in sorted(versions.items()):
        mine = slices[(slices["day"] == day) & (slices["station"] == st)]
        others = mine[mine["version"] != current.short_hash].sort_values("written_at")
        if others.empty:
            continue
        old = str(others["version"].iloc[-1])
        diff = wh.diff_versions(old, current, days=[day], station=st)
        if len(diff):
            frames.append(diff.assign(old_version=old, new_version=current.short_hash))
    if not frames:
        cols = [*DIFF_COLUMNS, "old_version", "new_version"]
        return pd.DataFrame(columns=cols)
    return pd.concat(frames, ignore_index=True)


def _weld_seams(
    archive: Archive, manifest: DayManifest, capture_ids: Iterable[str]
) -> dict[str, list[Seam]]:
    index = _manifest_index(manifest)
    out: dict[str, list[Seam]] = {}
    for cid in capture_ids:
        row = index.get(cid)
        if row is None or not row.get("cad_id"):
            continue
        try:
            info = archive.cad(row["station_id"], row["cad_id"]).info
        except CaptureInputError:
            continue
        out[cid] = [
            Seam(s.seam_id, np.asarray(s.polyline_mm, dtype=np.float64)) for s in info.weld_seams
        ]
    return out


def select_day(
    archive: Archive,
    manifest: DayManifest,
    day_records: DayRecords,
    labels: DayLabels,
    changes: pd.DataFrame,
    counts: pd.DataFrame,
    acceptance: AcceptanceRules,
    *,
    budget: int,
    rules: SelectionRules | None = None,
) -> pd.DataFrame:
    """The day's labelling manifest (:func:`inspection.selection.select_captures`) with
    ``archive_root`` added, so that an annotation tool finds the images."""
    records = records_frame(r for s in day_records.slices.values() for r in s.records)
    weld = records[records["class"].isin(["scratch", "missing_weld"])]
    margins = pd.concat(
        [
            paint_size_margins(records, acceptance.paint_min_size_mm),
            weld_scratch_margins(
                weld,
                _weld_seams(archive, manifest, sorted(set(weld["capture_id"]))),
                acceptance.weld_scratch_fraction,
            ),
        ],
        ignore_index=True,
    )
    manifest_frame = select_captures(
        selection_candidates(manifest, day_records, labels),
        budget=budget,
        records=records,
        margins=margins,
        changes=changes,
        label_counts=counts,
        rules=rules,
    )
    return manifest_frame.assign(archive_root=manifest.archive_root)


def records_v1_problems(station: StationSlice, inspected_at: str) -> list[str]:
    """What in a station's slice breaks records-v1 (empty when it is all valid).

    Checked: the warehouse's pinned ``records`` / ``decisions`` / ``errors`` schemas (exact
    fields, types, allowed values, list lengths, unique ids), confidence in [0, 1], every
    record's capture decided with the same part, station and model version, each
    decision's ``n_defects`` equal to its records, and ``inspected_at`` equal to the
    partition's (so that a re-run gives identical records).
    """
    where = f"station {station.station_id}"
    problems: list[str] = []
    fill = {"run_id": lambda t: pa.array(["check"] * t.num_rows, pa.string())}
    for name, rows, convert, extra in (
        ("records", station.records, record_rows, {"location_mm": record_locations}),
        ("decisions", station.decisions, decision_rows, {}),
        ("errors", station.errors, error_rows, {}),
    ):
        try:
            validate_table(name, to_table(name, convert(rows), fill={**fill, **extra}), where=where)
        except SchemaError as exc:
            problems.append(str(exc))
    decisions = {d.get("capture_id"): d for d in station.decisions}
    n_records: dict[str, int] = {}
    for r in station.records:
        rid, cid = r.get("record_id"), r.get("capture_id")
        n_records[cid] = n_records.get(cid, 0) + 1
        conf = r.get("confidence")
        if not (isinstance(conf, int | float) and 0.0 <= conf <= 1.0):
            problems.append(f"{where}: record {rid}: confidence {conf!r} is not in [0, 1]")
        if r.get("inspected_at") != inspected_at:
            problems.append(
                f"{where}: record {rid}: inspected_at {r.get('inspected_at')!r} is not the "
                f"partition's {inspected_at!r}"
            )
        d = decisions.get(cid)
        if d is None:
            problems.append(f"{where}: record {rid}: its capture {cid} has no decision")
            continue
        for key in ("part_id", "station_id", "model_version"):
            if r.get(key) != d.get(key):
                problems.append(
                    f"{where}: record {rid}: {key} {r.get(key)!r} differs from its "
                    f"decision's {d.get(key)!r}"
                )
    for cid, d in decisions.items():
        if d.get("n_defects") != n_records.get(cid, 0):
            problems.append(
                f"{where}: decision of {cid}: n_defects {d.get('n_defects')!r} but "
                f"{n_records.get(cid, 0)} record(s)"
            )
    return problems
