"""The pinned schema of every warehouse table, and validation of data against it.

Every table belongs to one *group*; a group is the unit of atomic replacement (a *slice*):
all tables of one slice live in one folder and are swapped into place together (see
:mod:`warehouse.storage`). A group's slice keys are its hive partition columns:

================  ==============================  ==========================================
group             slice keys                      tables
================  ==============================  ==========================================
``inspection``    ``day, station, version``       runs, records, decisions, errors
``evaluation``    ``day, station, version``       eval_captures, eval_paint_matches,
                                                  eval_paint_counts, eval_weld_matches,
                                                  eval_weld_truths, eval_weld_views
``selection``     ``day, station, version``       retraining_selection
``captures``      ``day, station``                captures
``labels``        ``day, station``                label_captures, label_defects
``spc``           ``station, version, chart``     spc_points
================  ==============================  ==========================================

``day`` is the UTC capture day (archive-v1's daily partition), ``station`` the station id,
``version`` the 12-hex short hash of an :class:`~warehouse.versions.InspectionVersion`,
``chart`` an SPC chart name. Slice keys are not stored inside the Parquet files; they come
from the folder names (hive partitioning) and appear as columns in every DuckDB view.

Each column carries its description in the field metadata (``doc``), so the schema is the
single source of the table documentation (:func:`describe_tables`).
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

__all__ = [
    "SCHEMA_VERSION",
    "SchemaError",
    "Group",
    "TableSpec",
    "GROUPS",
    "TABLES",
    "KEY_TYPES",
    "to_table",
    "validate_table",
    "duckdb_type",
    "describe_tables",
]

SCHEMA_VERSION = 1

KINDS = frozenset({"deflectometry", "dual_view_weld"})
DEFECT_CLASSES = frozenset({"surface_defect", "scratch", "missing_weld"})
WELD_CLASSES = frozenset({"scratch", "missing_weld"})
POINT_SOURCES = frozenset({"triangulated", "ray_cast", "monocular"})
OUTCOMES = frozenset({"TP", "FP", "FN"})
DECISIONS = frozenset({"OK", "NOK"})
RUN_STATUSES = frozenset({"succeeded", "partial", "failed"})

STR = pa.string()
F64 = pa.float64()
I64 = pa.int64()
BOOL = pa.bool_()
DATE = pa.date32()
TS = pa.timestamp("us", tz="UTC")

#: Types of the slice-key (hive partition) columns, pinned so that DuckDB never guesses
#: (a short hash made only of digits would otherwise be read as an integer).
KEY_TYPES: dict[str, pa.DataType] = {"day": DATE, "station": STR, "version": STR, "chart": STR}


class SchemaError(ValueError):
    """Data does not fit a table's pinned schema; the message names table, column, rows."""


def _f(name: str, type_: pa.DataType, doc: str) -> pa.Field:
    return pa.field(name, type_, nullable=True, metadata={"doc": doc})


def _list(t: pa.DataType) -> pa.DataType:
    return pa.list_(t)


OBSERVATION = pa.struct(
    [
        pa.field("segment", I64),
        pa.field("centroid_px", _list(F64)),
        pa.field("bbox_px", _list(I64)),
        pa.field("area_px", I64),
    ]
)
SEEN_IN = pa.struct(
    [
        pa.field("segment", I64),
        pa.field("centroid_px", _list(F64)),
        pa.field("bbox_px", _list(I64)),
    ]
)
CAPTURE_FILE = pa.struct([pa.field("path", STR), pa.field("size_bytes", I64)])
MASK_FILE = pa.struct([pa.field("camera", STR), pa.field("path", STR)])


@dataclass(frozen=True)
class TableSpec:
    """One table: its pinned Arrow schema and the rules a write must satisfy.

    Paths in the rule mappings address nested values: ``"observations[].bbox_px"`` is the
    ``bbox_px`` list of every observation, ``"polyline_mm[]"`` every polyline vertex.
    """

    name: str
    group: str
    doc: str
    schema: pa.Schema
    required: frozenset[str] = frozenset()
    derived: frozenset[str] = frozenset()  # filled by the warehouse when absent from input
    unique: tuple[str, ...] = ()
    allowed: Mapping[str, frozenset[str]] = field(default_factory=dict)
    lengths: Mapping[str, int] = field(default_factory=dict)
    same_length: tuple[tuple[str, str], ...] = ()
    non_negative: frozenset[str] = frozenset()
    by_kind: Mapping[str, frozenset[str]] = field(default_factory=dict)

    @property
    def columns(self) -> list[str]:
        return list(self.schema.names)


@dataclass(frozen=True)
class Group:
    """A slice kind: the tables replaced together and the keys that name one slice."""

    name: str
    keys: tuple[str, ...]
    tables: tuple[str, ...]
    doc: str


_RECORD_PAINT = frozenset({"part_uv_mm", "area_mm2", "observations"})
_RECORD_WELD = frozenset(
    {
        "polyline_mm",
        "length_mm",
        "cad_faces",
        "sigma_mm",
        "bound95_mm",
        "point_source",
        "views",
    }
)

_SPECS: list[TableSpec] = [
    # ---------------------------------------------------------------- inspection
    TableSpec(
        name="runs",
        group="inspection",
        doc="The inspection run that wrote the slice (one row per slice).",
        schema=pa.schema(
            [
                _f("run_id", STR, "Id of the inspection run (one run may write many slices)."),
                _f("model_version", STR, "Model version of the inspection version."),
                _f("config_hash", STR, "Hash of the inspection configuration."),
                _f("code_version", STR, "Version of the linesight code."),
                _f("started_at", TS, "When the run started (UTC)."),
                _f("finished_at", TS, "When the run finished (UTC); null if it did not."),
                _f("status", STR, "succeeded | partial | failed."),
                _f("n_decisions", I64, "Decisions in the slice (captures inspected)."),
                _f("n_records", I64, "Defect records in the slice."),
                _f("n_errors", I64, "Captures that could not be inspected."),
            ]
        ),
        required=frozenset(
            {
                "run_id",
                "model_version",
                "config_hash",
                "code_version",
                "started_at",
                "status",
                "n_decisions",
                "n_records",
                "n_errors",
            }
        ),
        unique=("run_id",),
        allowed={"status": RUN_STATUSES},
        non_negative=frozenset({"n_decisions", "n_records", "n_errors"}),
    ),
    TableSpec(
        name="records",
        group="inspection",
        doc=(
            "Defect records (records-v1 linesight.defect/1), both kinds in one table: "
            "paint columns are null on weld rows and weld columns null on paint rows."
        ),
        schema=pa.schema(
            [
                _f("record_id", STR, "Stable record id (records-v1)."),
                _f("capture_id", STR, "Capture the defect was found in."),
                _f("part_id", STR, "Part id the record is filed under."),
                _f("station_id", STR, "Station id (equals the slice's station)."),
                _f("kind", STR, "deflectometry | dual_view_weld."),
                _f("class", STR, "surface_defect | scratch | missing_weld."),
                _f("confidence", F64, "Detector confidence, 0..1."),
                _f("model_version", STR, "Model version (equals the slice version's)."),
                _f("inspected_at", TS, "When the record was made (UTC)."),
                _f("run_id", STR, "Run that wrote the slice (derived)."),
                _f(
                    "location_mm",
                    _list(F64),
                    "Derived anchor for version diffs: paint [u, v, 0] on the part "
                    "surface; weld the mean polyline vertex, module frame (mm).",
                ),
                _f("part_uv_mm", _list(F64), "Paint: [u, v] on the unrolled part (mm)."),
                _f("area_mm2", F64, "Paint: defect area (mm^2)."),
                _f(
                    "observations",
                    _list(OBSERVATION),
                    "Paint: one per segment that saw it: segment, centroid_px [x, y], "
                    "bbox_px [x0, y0, x1, y1] inclusive, area_px.",
                ),
                _f("polyline_mm", _list(_list(F64)), "Weld: (k, 3) curve, module frame (mm)."),
                _f("length_mm", F64, "Weld: curve length (mm)."),
                _f("cad_faces", _list(STR), "Weld: CAD faces the curve runs over."),
                _f("sigma_mm", _list(F64), "Weld: 1-sigma per polyline vertex (mm)."),
                _f("bound95_mm", F64, "Weld: 95 % confidence radius (mm)."),
                _f(
                    "point_source",
                    _list(STR),
                    "Weld: per vertex triangulated | ray_cast | monocular.",
                ),
                _f("views", _list(STR), "Weld: cameras that saw the defect."),
            ]
        ),
        required=frozenset(
            {
                "record_id",
                "capture_id",
                "part_id",
                "station_id",
                "kind",
                "class",
                "confidence",
                "model_version",
                "inspected_at",
                "run_id",
                "location_mm",
            }
        ),
        derived=frozenset({"run_id", "location_mm"}),
        unique=("record_id",),
        allowed={
            "kind": KINDS,
            "class": DEFECT_CLASSES,
            "point_source[]": POINT_SOURCES,
        },
        lengths={
            "location_mm": 3,
            "part_uv_mm": 2,
            "observations[].centroid_px": 2,
            "observations[].bbox_px": 4,
            "polyline_mm[]": 3,
        },
        same_length=(("sigma_mm", "polyline_mm"), ("point_source", "polyline_mm")),
        non_negative=frozenset(
            {
                "confidence",
                "area_mm2",
                "length_mm",
                "bound95_mm",
                "sigma_mm[]",
                "observations[].area_px",
            }
        ),
        by_kind={"deflectometry": _RECORD_PAINT, "dual_view_weld": _RECORD_WELD},
    ),
    TableSpec(
        name="decisions",
        group="inspection",
        doc="One OK/NOK decision per inspected capture (records-v1 linesight.decision/1).",
        schema=pa.schema(
            [
                _f("capture_id", STR, "Capture decided."),
                _f("part_id", STR, "Part id of the capture."),
                _f("station_id", STR, "Station id (equals the slice's station)."),
                _f("decision", STR, "OK | NOK."),
                _f("n_defects", I64, "Number of defects behind the decision."),
                _f("reasons", _list(STR), "Why NOK (empty for OK)."),
                _f("model_version", STR, "Model version (equals the slice version's)."),
                _f("processing_s", F64, "Processing time of the capture (s)."),
                _f("run_id", STR, "Run that wrote the slice (derived)."),
            ]
        ),
        required=frozenset(
            {
                "capture_id",
                "part_id",
                "station_id",
                "decision",
                "n_defects",
                "reasons",
                "model_version",
                "processing_s",
                "run_id",
            }
        ),
        derived=frozenset({"run_id"}),
        unique=("capture_id",),
        allowed={"decision": DECISIONS},
        non_negative=frozenset({"n_defects", "processing_s"}),
    ),
    TableSpec(
        name="errors",
        group="inspection",
        doc="Captures that could not be inspected (records-v1 errors.jsonl).",
        schema=pa.schema(
            [
                _f("capture_id", STR, "Capture id (folder name when capture.json is unreadable)."),
                _f("path", STR, "Capture folder relative to the archive root (posix)."),
                _f("error", STR, "The specific reason."),
                _f("run_id", STR, "Run that wrote the slice (derived)."),
            ]
        ),
        required=frozenset({"capture_id", "path", "error", "run_id"}),
        derived=frozenset({"run_id"}),
        unique=("capture_id",),
    ),
    # ---------------------------------------------------------------- captures / labels
    TableSpec(
        name="captures",
        group="captures",
        doc="The capture manifest: every capture folder of the archive, with its files.",
        schema=pa.schema(
            [
                _f("capture_id", STR, "Capture id (folder name when capture.json is unreadable)."),
                _f("part_id", STR, "Part id; null when capture.json is unreadable."),
                _f("station_id", STR, "Station id (equals the slice's station)."),
                _f("kind", STR, "deflectometry | dual_view_weld; null when unknown."),
                _f("captured_at", TS, "capture.json captured_at (UTC)."),
                _f("family", STR, "part.family."),
                _f("model", STR, "part.model."),
                _f("colour", STR, "part.colour (paint)."),
                _f("cad_id", STR, "part.cad_id (weld)."),
                _f("calibration_id", STR, "calibration_id (weld)."),
                _f("folder", STR, "Capture folder relative to the archive root (posix)."),
                _f(
                    "files",
                    _list(CAPTURE_FILE),
                    "Files of the folder: path (relative), size_bytes.",
                ),
                _f("segments", _list(I64), "Paint: the segment numbers capture.json declares."),
                _f("complete", BOOL, "capture.json exists (archive-v1 completeness)."),
                _f("valid", BOOL, "The capture passed the reader's checks."),
                _f("error", STR, "Why it is not valid; null when valid."),
            ]
        ),
        required=frozenset({"capture_id", "station_id", "folder", "files", "complete", "valid"}),
        unique=("capture_id",),
        allowed={"kind": KINDS},
        non_negative=frozenset({"files[].size_bytes"}),
    ),
    TableSpec(
        name="label_captures",
        group="labels",
        doc="Labelled captures (one row per labels.json), also those with no defect.",
        schema=pa.schema(
            [
                _f("capture_id", STR, "Capture the labels belong to."),
                _f("kind", STR, "deflectometry | dual_view_weld."),
                _f("n_defects", I64, "Truth defects listed."),
                _f("masks", _list(MASK_FILE), "Weld: mask file per camera (relative path)."),
            ]
        ),
        required=frozenset({"capture_id", "kind", "n_defects"}),
        unique=("capture_id",),
        allowed={"kind": KINDS},
        non_negative=frozenset({"n_defects"}),
    ),
    TableSpec(
        name="label_defects",
        group="labels",
        doc="Ground-truth defects (labels.json defects), both kinds in one table.",
        schema=pa.schema(
            [
                _f("capture_id", STR, "Capture the defect is in."),
                _f("defect_id", STR, "Truth defect id (unique within its capture)."),
                _f("kind", STR, "deflectometry | dual_view_weld."),
                _f("class", STR, "Weld: scratch | missing_weld; null for paint."),
                _f("type", STR, "Paint: informational defect type."),
                _f("part_uv_mm", _list(F64), "Paint: [u, v] (mm)."),
                _f("size_mm", F64, "Paint: size (mm)."),
                _f(
                    "seen_in",
                    _list(SEEN_IN),
                    "Paint: segments showing it: segment, centroid_px, bbox_px (inclusive).",
                ),
                _f("polyline_mm", _list(_list(F64)), "Weld: reference curve, module frame (mm)."),
                _f("cad_faces", _list(STR), "Weld: CAD faces of the curve."),
            ]
        ),
        required=frozenset({"capture_id", "defect_id", "kind"}),
        unique=("capture_id", "defect_id"),
        allowed={"kind": KINDS, "class": WELD_CLASSES},
        lengths={
            "part_uv_mm": 2,
            "seen_in[].centroid_px": 2,
            "seen_in[].bbox_px": 4,
            "polyline_mm[]": 3,
        },
        non_negative=frozenset({"size_mm"}),
        by_kind={
            "deflectometry": frozenset({"part_uv_mm", "seen_in"}),
            "dual_view_weld": frozenset({"class", "polyline_mm", "cad_faces"}),
        },
    ),
    # ---------------------------------------------------------------- evaluation
    TableSpec(
        name="eval_captures",
        group="evaluation",
        doc="One row per evaluated (labelled) capture: truth, decision, traceability.",
        schema=pa.schema(
            [
                _f("capture_id", STR, "Labelled capture."),
                _f("part_id", STR, "Its part id (capture.json)."),
                _f("kind", STR, "deflectometry | dual_view_weld."),
                _f("colour", STR, "Paint colour as the evaluation grouped it."),
                _f("segments", _list(I64), "Paint: declared segments."),
                _f("n_truth", I64, "Truth defects in labels.json."),
                _f("truth_nok", BOOL, "labels.json lists a defect (metrics-v1)."),
                _f("decision", STR, "OK | NOK; null when the capture has no decision."),
                _f(
                    "traced",
                    BOOL,
                    "A matched record of the capture is filed under its part id (metrics-v1).",
                ),
            ]
        ),
        required=frozenset({"capture_id", "part_id", "kind", "n_truth", "truth_nok", "traced"}),
        unique=("capture_id",),
        allowed={"kind": KINDS, "decision": DECISIONS},
        non_negative=frozenset({"n_truth"}),
    ),
    TableSpec(
        name="eval_paint_matches",
        group="evaluation",
        doc=(
            "Paint matching per (capture, segment) of metrics-v1: one row per truth "
            "(TP or FN) and per unmatched observation (FP)."
        ),
        schema=pa.schema(
            [
                _f("capture_id", STR, "Capture."),
                _f("segment", I64, "Segment number."),
                _f("outcome", STR, "TP | FP | FN."),
                _f("defect_id", STR, "Truth defect (TP, FN)."),
                _f("record_id", STR, "Record whose observation it is (TP, FP)."),
                _f("observation", I64, "Index of the observation in the record (TP, FP)."),
                _f("distance_px", F64, "Centroid distance (TP)."),
                _f("radius_px", F64, "Match radius of the truth (TP, FN)."),
            ]
        ),
        required=frozenset({"capture_id", "segment", "outcome"}),
        allowed={"outcome": OUTCOMES},
        non_negative=frozenset({"distance_px", "radius_px", "observation"}),
    ),
    TableSpec(
        name="eval_paint_counts",
        group="evaluation",
        doc=(
            "Derived from eval_paint_matches and eval_captures when the slice is written: "
            "TP/FP/FN and samples per (segment, colour), so PR queries read a few rows."
        ),
        schema=pa.schema(
            [
                _f("segment", I64, "Segment number."),
                _f("colour", STR, "Colour of eval_captures (null when not given)."),
                _f("samples", I64, "Evaluated captures of that colour declaring the segment."),
                _f("tp", I64, "Matched truths."),
                _f("fp", I64, "Unmatched observations."),
                _f("fn", I64, "Unmatched truths."),
            ]
        ),
        required=frozenset({"segment", "samples", "tp", "fp", "fn"}),
        derived=frozenset({"segment", "colour", "samples", "tp", "fp", "fn"}),
        unique=("segment", "colour"),
        non_negative=frozenset({"samples", "tp", "fp", "fn"}),
    ),
    TableSpec(
        name="eval_weld_matches",
        group="evaluation",
        doc="Weld 3D matching of metrics-v1: one row per record matched to a truth.",
        schema=pa.schema(
            [
                _f("capture_id", STR, "Capture."),
                _f("record_id", STR, "Matched record."),
                _f("defect_id", STR, "Truth it matches."),
                _f("class", STR, "scratch | missing_weld."),
                _f("n_samples", I64, "Record samples (0.5 mm steps)."),
                _f("n_within", I64, "Samples within 3 mm of the truth."),
                _f("mean_error_mm", F64, "Mean point-to-curve error (mm)."),
                _f("max_error_mm", F64, "Largest point-to-curve error (mm)."),
                _f("n_within_bound95", I64, "Samples whose error <= the record's bound95_mm."),
            ]
        ),
        required=frozenset(
            {"capture_id", "record_id", "defect_id", "class", "n_samples", "n_within"}
        ),
        unique=("record_id",),
        allowed={"class": WELD_CLASSES},
        non_negative=frozenset(
            {"n_samples", "n_within", "mean_error_mm", "max_error_mm", "n_within_bound95"}
        ),
    ),
    TableSpec(
        name="eval_weld_truths",
        group="evaluation",
        doc="Weld 3D outcome per truth defect of metrics-v1.",
        schema=pa.schema(
            [
                _f("capture_id", STR, "Capture."),
                _f("defect_id", STR, "Truth defect."),
                _f("class", STR, "scratch | missing_weld."),
                _f("length_mm", F64, "Truth curve length (mm)."),
                _f("record_ids", _list(STR), "Records matching it (empty: missed)."),
                _f("matched_length_mm", F64, "Sum of the matched records' length_mm."),
                _f("length_error_pct", F64, "Length error in % of the truth; null unmatched."),
                _f("cross_face", BOOL, "The truth runs over two or more CAD faces."),
                _f("continuous", BOOL, "Cross-face truth reconstructed as one curve."),
                _f("longest_gap_mm", F64, "Longest truth stretch > 3 mm from its record."),
            ]
        ),
        required=frozenset({"capture_id", "defect_id", "class", "record_ids", "cross_face"}),
        unique=("capture_id", "defect_id"),
        allowed={"class": WELD_CLASSES},
        non_negative=frozenset(
            {"length_mm", "matched_length_mm", "length_error_pct", "longest_gap_mm"}
        ),
    ),
    TableSpec(
        name="eval_weld_views",
        group="evaluation",
        doc="Weld 2D segmentation per view: pooled-ready confusion counts (metrics-v1).",
        schema=pa.schema(
            [
                _f("capture_id", STR, "Capture."),
                _f("camera", STR, "View (camera name)."),
                _f(
                    "confusion",
                    _list(I64),
                    "3x3 pixel confusion, row-major [truth][predicted], classes 0, 1, 2.",
                ),
                _f("truth_defective", BOOL, "Truth mask has a non-zero pixel."),
                _f("predicted_defective", BOOL, "Predicted mask has a >= 20 px component."),
                _f("has_prediction", BOOL, "A predicted mask existed (else all background)."),
            ]
        ),
        required=frozenset(
            {
                "capture_id",
                "camera",
                "confusion",
                "truth_defective",
                "predicted_defective",
                "has_prediction",
            }
        ),
        unique=("capture_id", "camera"),
        lengths={"confusion": 9},
        non_negative=frozenset({"confusion[]"}),
    ),
    TableSpec(
        name="retraining_selection",
        group="selection",
        doc="Captures selected for labelling / retraining from a version's results.",
        schema=pa.schema(
            [
                _f("capture_id", STR, "Selected capture."),
                _f("part_id", STR, "Its part id."),
                _f("reason", STR, "Why it was selected."),
                _f("score", F64, "Selection score (higher first)."),
                _f("rank", I64, "Rank in the selection (1 = first)."),
            ]
        ),
        required=frozenset({"capture_id", "reason"}),
        unique=("capture_id",),
    ),
    # ---------------------------------------------------------------- spc
    TableSpec(
        name="spc_points",
        group="spc",
        doc="Points of SPC charts: statistic, limits and the run rules each point breaks.",
        schema=pa.schema(
            [
                _f("series", STR, "Series key within the chart (e.g. 'all', 'colour=white')."),
                _f("point", I64, "Point number, from 1 (as qcc and Minitab)."),
                _f("day", DATE, "Day of the subgroup, when it is a day."),
                _f("subgroup", STR, "Subgroup label (day, shift, ...)."),
                _f("n", F64, "Sample size of the point (attribute charts)."),
                _f("statistic", F64, "The plotted statistic."),
                _f("center", F64, "Centre line at the point."),
                _f("lcl", F64, "Lower control limit at the point (null: none)."),
                _f("ucl", F64, "Upper control limit at the point (null: none)."),
                _f("rules", _list(STR), "Rules the point breaks (empty: none)."),
                _f("phase", I64, "1 (limits estimated) or 2 (frozen limits)."),
                _f("excluded", BOOL, "Removed from the Phase-I limit estimation."),
            ]
        ),
        required=frozenset(
            {"series", "point", "statistic", "center", "rules", "phase", "excluded"}
        ),
        unique=("series", "point"),
        non_negative=frozenset({"n"}),
    ),
]

TABLES: dict[str, TableSpec] = {s.name: s for s in _SPECS}

GROUPS: dict[str, Group] = {
    g.name: g
    for g in [
        Group(
            "inspection",
            ("day", "station", "version"),
            ("runs", "records", "decisions", "errors"),
            "What one inspection version found for one day and station.",
        ),
        Group(
            "evaluation",
            ("day", "station", "version"),
            (
                "eval_captures",
                "eval_paint_matches",
                "eval_paint_counts",
                "eval_weld_matches",
                "eval_weld_truths",
                "eval_weld_views",
            ),
            "How that version scored against the labels of the day and station.",
        ),
        Group(
            "selection",
            ("day", "station", "version"),
            ("retraining_selection",),
            "Captures chosen for labelling / retraining from that version's results.",
        ),
        Group(
            "captures",
            ("day", "station"),
            ("captures",),
            "The archive's capture manifest (version-independent).",
        ),
        Group(
            "labels",
            ("day", "station"),
            ("label_captures", "label_defects"),
            "Ground truth (version-independent).",
        ),
        Group(
            "spc",
            ("station", "version", "chart"),
            ("spc_points",),
            "One SPC chart (all its series) of one station and version.",
        ),
    ]
}

for _g in GROUPS.values():
    for _t in _g.tables:
        assert TABLES[_t].group == _g.name, (_t, _g.name)


# --------------------------------------------------------------------------- conversion


def _column_array(spec: TableSpec, name: str, values: Any, n_rows: int) -> pa.Array:
    """One input column as an Arrow array of the pinned type, with a clear error."""
    type_ = spec.schema.field(name).type
    try:
        if isinstance(values, pa.ChunkedArray):
            values = values.combine_chunks()
        if isinstance(values, pa.Array):
            if values.type.equals(type_):
                return values
            return pc.cast(values, type_)
        if hasattr(values, "to_numpy") and type_ == TS:  # pandas column of datetimes / strings
            values = list(values)
        if type_ == TS:
            values = [_timestamp(v) for v in values]
        return pa.array(values, type=type_, from_pandas=True)
    except (
        pa.ArrowInvalid,
        pa.ArrowTypeError,
        pa.ArrowNotImplementedError,
        TypeError,
        ValueError,
    ) as exc:
        raise SchemaError(
            f"{spec.name}.{name}: values cannot be stored as {type_}: {exc}"
        ) from None


def _timestamp(v: Any) -> Any:
    """Accept ISO 8601 strings with a zone and zone-aware datetimes; reject naive ones."""
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return None
    if isinstance(v, str):
        from datetime import datetime

        try:
            v = datetime.fromisoformat(v)
        except ValueError:
            raise ValueError(f"{v!r} is not an ISO 8601 timestamp") from None
    if hasattr(v, "to_pydatetime"):
        v = v.to_pydatetime()
    if getattr(v, "tzinfo", None) is None:
        raise ValueError(f"timestamp {v!r} has no time zone (write ISO 8601 UTC, e.g. ...Z)")
    return v


def to_table(
    name: str,
    data: pa.Table | Any | Sequence[Mapping[str, Any]],
    *,
    fill: Mapping[str, Callable[[pa.Table], pa.Array]] | None = None,
) -> pa.Table:
    """Turn input rows into an Arrow table of table ``name``'s pinned schema.

    Parameters
    ----------
    name : str
        A key of :data:`TABLES`.
    data : pyarrow.Table, pandas.DataFrame or sequence of dict
        Rows with the table's columns. Optional (nullable) columns and derived columns
        may be left out: they become null, or are computed by ``fill``.
    fill : mapping of column to callable, optional
        Computes a derived column from the other columns when it is absent.

    Raises
    ------
    SchemaError
        Unknown or missing columns, or values that do not convert to the column type.
    """
    spec = _spec(name)
    if isinstance(data, pa.Table):
        cols = {c: data.column(c) for c in data.column_names}
        n = data.num_rows
    elif hasattr(data, "columns") and hasattr(data, "__getitem__") and hasattr(data, "index"):
        cols = {str(c): data[c] for c in data.columns}
        n = len(data)
    else:
        rows = list(data)
        n = len(rows)
        keys: dict[str, None] = {}
        for i, r in enumerate(rows):
            if not isinstance(r, Mapping):
                raise SchemaError(f"{name}: row {i} is a {type(r).__name__}, not a mapping")
            keys.update(dict.fromkeys(r))
        cols = {k: [r.get(k) for r in rows] for k in keys}
        if not rows:
            cols = {}
    unknown = [c for c in cols if c not in spec.schema.names]
    if unknown:
        raise SchemaError(f"{name}: unknown column(s) {unknown}; the columns are {spec.columns}")
    missing = [
        c for c in spec.columns if c not in cols and c in spec.required and c not in spec.derived
    ]
    if missing and n > 0:
        raise SchemaError(f"{name}: missing required column(s) {missing}")
    arrays: dict[str, pa.Array] = {}
    for c in spec.columns:
        if c in cols:
            arrays[c] = _column_array(spec, c, cols[c], n)
        elif c not in spec.derived or n == 0:
            arrays[c] = pa.nulls(n, spec.schema.field(c).type)
    table = pa.table(
        {c: a for c, a in arrays.items()},
        schema=pa.schema([spec.schema.field(c) for c in arrays]),
    )
    for c in spec.columns:
        if c not in arrays:
            if fill is None or c not in fill:
                raise SchemaError(f"{name}: missing column {c!r} (derived, but no rule given)")
            arr = fill[c](table)
            table = table.append_column(
                spec.schema.field(c), pc.cast(arr, spec.schema.field(c).type)
            )
    return table.select(spec.columns).cast(spec.schema)


def _spec(name: str) -> TableSpec:
    try:
        return TABLES[name]
    except KeyError:
        raise KeyError(f"unknown table {name!r}; the tables are {sorted(TABLES)}") from None


# --------------------------------------------------------------------------- validation


def _rows_hint(rows: np.ndarray, limit: int = 5) -> str:
    shown = ", ".join(str(int(r)) for r in rows[:limit])
    more = f" and {len(rows) - limit} more" if len(rows) > limit else ""
    return f"row(s) {shown}{more}"


def _resolve(table: pa.Table, path: str) -> tuple[pa.Array, np.ndarray]:
    """The values a rule path addresses and, for each value, its row in ``table``."""
    parts = re.findall(r"[^.\[\]]+|\[\]", path)
    arr: pa.Array = table.column(parts[0]).combine_chunks()
    rows = np.arange(len(arr))
    for part in parts[1:]:
        if part == "[]":
            parents = pc.list_parent_indices(arr).to_numpy(zero_copy_only=False)
            rows = rows[parents]
            arr = pc.list_flatten(arr)
        else:
            arr = pc.struct_field(arr, part)
    return arr, rows


def _mask(flags: pa.Array | pa.ChunkedArray) -> np.ndarray:
    """A boolean Arrow array as a numpy mask; null counts as False."""
    return np.asarray(pc.fill_null(flags, False).to_numpy(zero_copy_only=False), dtype=bool)


def _float_paths(type_: pa.DataType, prefix: str) -> Iterable[str]:
    if pa.types.is_floating(type_):
        yield prefix
    elif pa.types.is_list(type_):
        yield from _float_paths(type_.value_type, prefix + "[]")
    elif pa.types.is_struct(type_):
        for i in range(type_.num_fields):
            f = type_.field(i)
            yield from _float_paths(f.type, f"{prefix}.{f.name}")


def validate_table(name: str, table: pa.Table, *, where: str | None = None) -> None:
    """Check a table of the pinned schema against its rules.

    Checks: required columns have no nulls; values in their allowed sets; fixed list
    lengths; paired list lengths; numbers finite and, where stated, non-negative; the
    unique key holds; kind-specific columns are filled for their kind and null otherwise.

    Raises
    ------
    SchemaError
        Naming ``where`` (e.g. the slice), the table, the column and the first rows.
    """
    spec = _spec(name)
    label = f"{where}: {name}" if where else name
    if not table.schema.equals(spec.schema, check_metadata=False):
        raise SchemaError(f"{label}: schema differs from the pinned one:\n{table.schema}")

    def fail(column: str, problem: str, rows: np.ndarray) -> None:
        raise SchemaError(f"{label}.{column}: {problem} ({_rows_hint(rows)})")

    for c in spec.columns:
        if c in spec.required:
            bad = np.flatnonzero(_mask(pc.is_null(table.column(c))))
            if len(bad):
                fail(c, f"{len(bad)} null value(s) in a required column", bad)
    for c in spec.columns:
        for path in _float_paths(spec.schema.field(c).type, c):
            arr, rows = _resolve(table, path)
            bad = np.flatnonzero(_mask(pc.invert(pc.is_finite(arr))))
            if len(bad):
                fail(path, "values must be finite numbers (no NaN or infinity)", rows[bad])
    for path, allowed in spec.allowed.items():
        arr, rows = _resolve(table, path)
        outside = pc.and_(
            pc.is_valid(arr), pc.invert(pc.is_in(arr, value_set=pa.array(sorted(allowed))))
        )
        bad = np.flatnonzero(_mask(outside))
        if len(bad):
            seen = sorted({str(v) for v in pc.take(arr, pa.array(bad[:50])).to_pylist()})[:5]
            fail(path, f"value(s) {seen} not in {sorted(allowed)}", rows[bad])
    for path, n in spec.lengths.items():
        arr, rows = _resolve(table, path)
        bad = np.flatnonzero(_mask(pc.not_equal(pc.list_value_length(arr), n)))
        if len(bad):
            fail(path, f"each entry needs exactly {n} values", rows[bad])
    for a, b in spec.same_length:
        differ = pc.not_equal(
            pc.list_value_length(table.column(a)), pc.list_value_length(table.column(b))
        )
        bad = np.flatnonzero(_mask(differ))
        if len(bad):
            fail(a, f"needs one entry per entry of {b}", bad)
    for path in spec.non_negative:
        arr, rows = _resolve(table, path)
        bad = np.flatnonzero(_mask(pc.less(arr, 0)))
        if len(bad):
            fail(path, "values must not be negative", rows[bad])
    if spec.by_kind:
        kinds = table.column("kind")
        for kind, cols in spec.by_kind.items():
            is_kind = _mask(pc.equal(kinds, kind))
            others = set().union(*(v for k, v in spec.by_kind.items() if k != kind)) - cols
            for c in sorted(cols):
                bad = np.flatnonzero(is_kind & _mask(pc.is_null(table.column(c))))
                if len(bad):
                    fail(c, f"required for kind {kind!r} but null", bad)
            for c in sorted(others):
                bad = np.flatnonzero(is_kind & _mask(pc.is_valid(table.column(c))))
                if len(bad):
                    fail(c, f"belongs to another kind; must be null for kind {kind!r}", bad)
    if spec.unique and table.num_rows:
        keys = table.select(list(spec.unique))
        counts = keys.group_by(list(spec.unique)).aggregate([([], "count_all")])
        dup = counts.filter(pc.greater(counts.column("count_all"), 1))
        if dup.num_rows:
            example = {k: dup.column(k)[0].as_py() for k in spec.unique}
            raise SchemaError(
                f"{label}: {dup.num_rows} duplicate key(s) {list(spec.unique)}, e.g. {example}; "
                "each key must appear once in a slice"
            )


# --------------------------------------------------------------------------- DuckDB types


def duckdb_type(type_: pa.DataType) -> str:
    """The DuckDB SQL type of an Arrow type of the pinned schemas (for empty views)."""
    if type_ == STR:
        return "VARCHAR"
    if type_ == F64:
        return "DOUBLE"
    if type_ == I64:
        return "BIGINT"
    if type_ == BOOL:
        return "BOOLEAN"
    if type_ == DATE:
        return "DATE"
    if type_ == TS:
        return "TIMESTAMP WITH TIME ZONE"
    if pa.types.is_list(type_):
        return duckdb_type(type_.value_type) + "[]"
    if pa.types.is_struct(type_):
        inner = ", ".join(
            f'"{type_.field(i).name}" {duckdb_type(type_.field(i).type)}'
            for i in range(type_.num_fields)
        )
        return f"STRUCT({inner})"
    raise TypeError(f"no DuckDB type for {type_}")


# --------------------------------------------------------------------------- docs


def describe_tables() -> str:
    """Markdown description of every group, table and column (for ``docs/warehouse.md``)."""
    out: list[str] = []
    for g in GROUPS.values():
        out.append(f"### Group `{g.name}` — slice keys {', '.join(f'`{k}`' for k in g.keys)}\n")
        out.append(g.doc + "\n")
        for t in g.tables:
            spec = TABLES[t]
            out.append(f"#### `{t}`\n\n{spec.doc}\n")
            out.append("| column | type | required | description |")
            out.append("|---|---|---|---|")
            for f in spec.schema:
                req = "yes" if f.name in spec.required else ""
                if f.name in spec.derived:
                    req = (req + " (derived)").strip()
                doc = (f.metadata or {}).get(b"doc", b"").decode().replace("|", "\\|")
                out.append(f"| `{f.name}` | `{duckdb_type(f.type)}` | {req} | {doc} |")
            rules = []
            if spec.unique:
                rules.append(f"unique key: {', '.join(spec.unique)}")
            for k, kinds_cols in spec.by_kind.items():
                rules.append(f"{k} rows need {', '.join(sorted(kinds_cols))}")
            if rules:
                out.append("\nRules: " + "; ".join(rules) + ".")
            out.append("")
    return "\n".join(out)
