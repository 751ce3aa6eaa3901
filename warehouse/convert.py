"""records-v1 and labels.json dicts to warehouse rows, and back.

The records-v1 JSON of every stored record and decision can be rebuilt exactly from its
row (:func:`records_from_table`, :func:`decisions_from_table`, :func:`errors_from_table`):
same keys, same order, same values. Timestamps are stored as UTC instants and written back
in the records-v1 form ``YYYY-MM-DDTHH:MM:SSZ`` (with a fraction only when there is one).
Labels are validated through the archive-v1 models and rebuilt as those models dump them.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from datetime import UTC, datetime
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
from pydantic import ValidationError

from inspection.io.models import LABELS_SCHEMA, PaintCapture, PaintLabels, WeldCapture, WeldLabels
from inspection.records import DECISION_SCHEMA, DEFECT_SCHEMA
from warehouse.schema import SchemaError

__all__ = [
    "record_rows",
    "records_from_table",
    "decision_rows",
    "decisions_from_table",
    "error_rows",
    "errors_from_table",
    "label_rows",
    "labels_from_tables",
    "capture_row",
    "record_locations",
    "format_timestamp",
]

_COMMON = (
    "schema",
    "record_id",
    "capture_id",
    "part_id",
    "station_id",
    "kind",
    "class",
    "confidence",
    "model_version",
    "inspected_at",
)
_PAINT = ("part_uv_mm", "area_mm2", "observations")
_WELD = ("polyline_mm", "length_mm", "cad_faces", "uncertainty", "point_source", "views")
_OBSERVATION = ("segment", "centroid_px", "bbox_px", "area_px")
_UNCERTAINTY = ("sigma_mm", "bound95_mm")
_DECISION = (
    "schema",
    "capture_id",
    "part_id",
    "station_id",
    "decision",
    "n_defects",
    "reasons",
    "model_version",
    "processing_s",
)
_ERROR = ("capture_id", "path", "error")


def format_timestamp(value: datetime) -> str:
    """A UTC instant in records-v1 form: ``2026-12-02T01:00:00Z`` (fraction if non-zero)."""
    v = value.astimezone(UTC)
    return v.replace(tzinfo=None).isoformat(timespec="auto") + "Z"


def _exact_keys(obj: Any, keys: Sequence[str], where: str) -> Mapping[str, Any]:
    if not isinstance(obj, Mapping):
        raise SchemaError(f"{where}: expected a JSON object, got {type(obj).__name__}")
    missing = [k for k in keys if k not in obj]
    extra = [k for k in obj if k not in keys]
    if missing or extra:
        parts = []
        if missing:
            parts.append(f"missing field(s) {missing}")
        if extra:
            parts.append(f"unknown field(s) {extra}")
        raise SchemaError(f"{where}: {' and '.join(parts)}")
    return obj


def _where(kind: str, i: int, obj: Any, id_key: str) -> str:
    ident = obj.get(id_key) if isinstance(obj, Mapping) else None
    return f"{kind}[{i}]" + (f" ({id_key} {ident})" if ident is not None else "")


# --------------------------------------------------------------------------- records


def record_rows(records: Iterable[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """records-v1 defect-record dicts -> rows of the ``records`` table (no derived columns).

    Raises
    ------
    SchemaError
        A record with a wrong ``schema`` or ``kind``, or missing / unknown fields, named by
        its position and ``record_id``.
    """
    rows: list[dict[str, Any]] = []
    for i, rec in enumerate(records):
        where = _where("records", i, rec, "record_id")
        if not isinstance(rec, Mapping):
            raise SchemaError(f"{where}: expected a JSON object, got {type(rec).__name__}")
        if rec.get("schema") != DEFECT_SCHEMA:
            raise SchemaError(
                f"{where}: schema must be {DEFECT_SCHEMA!r}, got {rec.get('schema')!r}"
            )
        kind = rec.get("kind")
        if kind == "deflectometry":
            _exact_keys(rec, _COMMON + _PAINT, where)
            obs = rec["observations"]
            if not isinstance(obs, list):
                raise SchemaError(f"{where}: observations must be a list")
            for j, o in enumerate(obs):
                _exact_keys(o, _OBSERVATION, f"{where} observations[{j}]")
        elif kind == "dual_view_weld":
            _exact_keys(rec, _COMMON + _WELD, where)
            _exact_keys(rec["uncertainty"], _UNCERTAINTY, f"{where} uncertainty")
        else:
            raise SchemaError(
                f"{where}: kind must be 'deflectometry' or 'dual_view_weld', got {kind!r}"
            )
        row = {k: rec[k] for k in _COMMON[1:]}
        if kind == "deflectometry":
            row.update({k: rec[k] for k in _PAINT})
        else:
            row.update({k: rec[k] for k in _WELD if k != "uncertainty"})
            row["sigma_mm"] = rec["uncertainty"]["sigma_mm"]
            row["bound95_mm"] = rec["uncertainty"]["bound95_mm"]
        rows.append(row)
    return rows


def records_from_table(table: pa.Table) -> list[dict[str, Any]]:
    """Rows of the ``records`` table -> records-v1 dicts, exactly as ``to_json`` writes them."""
    out: list[dict[str, Any]] = []
    for r in table.to_pylist():
        d: dict[str, Any] = {"schema": DEFECT_SCHEMA}
        d.update({k: r[k] for k in _COMMON[1:-1]})
        d["inspected_at"] = format_timestamp(r["inspected_at"])
        if r["kind"] == "deflectometry":
            d["part_uv_mm"] = r["part_uv_mm"]
            d["area_mm2"] = r["area_mm2"]
            d["observations"] = [{k: o[k] for k in _OBSERVATION} for o in r["observations"]]
        else:
            d["polyline_mm"] = r["polyline_mm"]
            d["length_mm"] = r["length_mm"]
            d["cad_faces"] = r["cad_faces"]
            d["uncertainty"] = {"sigma_mm": r["sigma_mm"], "bound95_mm": r["bound95_mm"]}
            d["point_source"] = r["point_source"]
            d["views"] = r["views"]
        out.append(d)
    return out


def record_locations(table: pa.Table) -> pa.Array:
    """The ``location_mm`` anchor of each record, vectorised.

    Parameters
    ----------
    table : pyarrow.Table
        ``records`` columns ``kind``, ``part_uv_mm`` (list of 2 float64) and
        ``polyline_mm`` (list of (3,) float64 vertices).

    Returns
    -------
    pyarrow.Array of list<float64>, one ``[a, b, c]`` per row (mm)
        Paint: ``[u, v, 0]`` on the unrolled part surface. Weld: the mean polyline vertex
        in the module frame. Used only to pair the same defect across two inspection
        versions of one capture (same kind, same frame), see ``diff_versions``.
    """
    n = table.num_rows
    out = np.full((n, 3), np.nan)
    kind = table.column("kind").to_numpy(zero_copy_only=False)
    paint = np.flatnonzero(kind == "deflectometry")
    weld = np.flatnonzero(kind == "dual_view_weld")
    if len(paint):
        uv = table.column("part_uv_mm").take(pa.array(paint)).combine_chunks()
        lens = pc.list_value_length(uv).to_numpy(zero_copy_only=False)
        if np.any(np.nan_to_num(lens.astype(float), nan=-1) != 2):
            bad = paint[np.nan_to_num(lens.astype(float), nan=-1) != 2]
            raise SchemaError(
                f"records.part_uv_mm: each entry needs exactly 2 values (row(s) {bad[:5].tolist()})"
            )
        flat = pc.list_flatten(uv).to_numpy(zero_copy_only=False).reshape(-1, 2)
        out[paint, :2] = flat
        out[paint, 2] = 0.0
    if len(weld):
        poly = table.column("polyline_mm").take(pa.array(weld)).combine_chunks()
        n_vertices = pc.list_value_length(poly).to_numpy(zero_copy_only=False)
        n_vertices = np.nan_to_num(n_vertices.astype(float), nan=0).astype(np.int64)
        if np.any(n_vertices < 1):
            bad = weld[n_vertices < 1]
            raise SchemaError(
                f"records.polyline_mm: weld records need at least one vertex (row(s) {bad[:5].tolist()})"
            )
        vertices = pc.list_flatten(poly)
        vlen = pc.list_value_length(vertices).to_numpy(zero_copy_only=False)
        if np.any(np.nan_to_num(vlen.astype(float), nan=-1) != 3):
            parents = pc.list_parent_indices(poly).to_numpy(zero_copy_only=False)
            bad = weld[np.unique(parents[np.nan_to_num(vlen.astype(float), nan=-1) != 3])]
            raise SchemaError(
                f"records.polyline_mm[]: each vertex needs exactly 3 values (row(s) {bad[:5].tolist()})"
            )
        xyz = pc.list_flatten(vertices).to_numpy(zero_copy_only=False).reshape(-1, 3)
        starts = np.concatenate([[0], np.cumsum(n_vertices)[:-1]])
        out[weld] = np.add.reduceat(xyz, starts, axis=0) / n_vertices[:, None]
    offsets = pa.array(np.arange(0, 3 * n + 1, 3, dtype=np.int32))
    arr = pa.ListArray.from_arrays(offsets, pa.array(out.reshape(-1)))
    return arr


# --------------------------------------------------------------------------- decisions, errors


def decision_rows(decisions: Iterable[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """records-v1 decision dicts -> rows of the ``decisions`` table (no ``run_id``)."""
    rows = []
    for i, d in enumerate(decisions):
        where = _where("decisions", i, d, "capture_id")
        _exact_keys(d, _DECISION, where)
        if d["schema"] != DECISION_SCHEMA:
            raise SchemaError(f"{where}: schema must be {DECISION_SCHEMA!r}, got {d['schema']!r}")
        rows.append({k: d[k] for k in _DECISION[1:]})
    return rows


def decisions_from_table(table: pa.Table) -> list[dict[str, Any]]:
    """Rows of the ``decisions`` table -> records-v1 decision dicts."""
    return [
        {"schema": DECISION_SCHEMA, **{k: r[k] for k in _DECISION[1:]}} for r in table.to_pylist()
    ]


def error_rows(errors: Iterable[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """records-v1 ``errors.jsonl`` dicts -> rows of the ``errors`` table (no ``run_id``)."""
    rows = []
    for i, e in enumerate(errors):
        _exact_keys(e, _ERROR, _where("errors", i, e, "capture_id"))
        rows.append({k: e[k] for k in _ERROR})
    return rows


def errors_from_table(table: pa.Table) -> list[dict[str, Any]]:
    """Rows of the ``errors`` table -> ``errors.jsonl`` dicts."""
    return [{k: r[k] for k in _ERROR} for r in table.to_pylist()]


# --------------------------------------------------------------------------- labels


def label_rows(
    kind: str, labels: Iterable[PaintLabels | WeldLabels | Mapping[str, Any]]
) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """labels.json content of one kind -> rows of ``label_captures`` and ``label_defects``.

    Parameters
    ----------
    kind : {"deflectometry", "dual_view_weld"}
    labels : iterable of PaintLabels / WeldLabels, or labels.json dicts
        Dicts are validated with the archive-v1 model of ``kind``; unknown extra fields
        are dropped (archive-v1 ignores them).
    """
    model = {"deflectometry": PaintLabels, "dual_view_weld": WeldLabels}.get(kind)
    if model is None:
        raise SchemaError(f"labels kind must be 'deflectometry' or 'dual_view_weld', got {kind!r}")
    captures: list[dict[str, Any]] = []
    defects: list[dict[str, Any]] = []
    for i, lab in enumerate(labels):
        if isinstance(lab, Mapping):
            try:
                lab = model.model_validate(lab)
            except ValidationError as exc:
                raise SchemaError(
                    f"labels[{i}] ({lab.get('capture_id')}): not a valid {kind} labels.json: {exc}"
                ) from None
        if not isinstance(lab, model):
            raise SchemaError(
                f"labels[{i}]: expected {model.__name__} for kind {kind!r}, got {type(lab).__name__}"
            )
        masks = None
        if isinstance(lab, WeldLabels):
            masks = [{"camera": c, "path": p} for c, p in lab.masks.items()]
        captures.append(
            {
                "capture_id": lab.capture_id,
                "kind": kind,
                "n_defects": len(lab.defects),
                "masks": masks,
            }
        )
        for d in lab.defects:
            row: dict[str, Any] = {
                "capture_id": lab.capture_id,
                "defect_id": d.defect_id,
                "kind": kind,
            }
            if isinstance(lab, PaintLabels):
                row.update(
                    {
                        "type": d.type,
                        "part_uv_mm": list(d.part_uv_mm),
                        "size_mm": d.size_mm,
                        "seen_in": [s.model_dump() for s in d.seen_in],
                    }
                )
            else:
                row.update(
                    {
                        "class": d.class_,
                        "polyline_mm": [list(p) for p in d.polyline_mm],
                        "cad_faces": list(d.cad_faces),
                    }
                )
            defects.append(row)
    return captures, defects


def labels_from_tables(captures: pa.Table, defects: pa.Table) -> list[dict[str, Any]]:
    """``label_captures`` + ``label_defects`` rows -> labels.json dicts (in stored order).

    The dicts equal ``model.model_dump(by_alias=True)`` of the archive-v1 labels model.
    """
    by_capture: dict[str, list[dict[str, Any]]] = {}
    for d in defects.to_pylist():
        by_capture.setdefault(d["capture_id"], []).append(d)
    out = []
    for c in captures.to_pylist():
        rows = by_capture.get(c["capture_id"], [])
        if c["kind"] == "deflectometry":
            out.append(
                {
                    "schema": LABELS_SCHEMA,
                    "capture_id": c["capture_id"],
                    "defects": [
                        {
                            "defect_id": d["defect_id"],
                            "type": d["type"],
                            "part_uv_mm": d["part_uv_mm"],
                            "size_mm": d["size_mm"],
                            "seen_in": d["seen_in"],
                        }
                        for d in rows
                    ],
                }
            )
        else:
            out.append(
                {
                    "schema": LABELS_SCHEMA,
                    "capture_id": c["capture_id"],
                    "masks": {m["camera"]: m["path"] for m in c["masks"] or []},
                    "defects": [
                        {
                            "defect_id": d["defect_id"],
                            "class": d["class"],
                            "polyline_mm": d["polyline_mm"],
                            "cad_faces": d["cad_faces"],
                        }
                        for d in rows
                    ],
                }
            )
    return out


# --------------------------------------------------------------------------- captures


def capture_row(
    *,
    folder: str,
    files: Iterable[tuple[str, int] | Mapping[str, Any]],
    capture: PaintCapture | WeldCapture | None = None,
    capture_id: str | None = None,
    station_id: str | None = None,
    complete: bool = True,
    error: str | None = None,
) -> dict[str, Any]:
    """One row of the ``captures`` manifest.

    Parameters
    ----------
    folder : str
        The capture folder relative to the archive root (posix), e.g.
        ``"captures/2026-12-01/paint-01/BMP-000123-081502"``.
    files : iterable of (path, size_bytes) or {"path", "size_bytes"}
        The folder's files, paths relative to the folder.
    capture : PaintCapture or WeldCapture, optional
        The parsed ``capture.json``; None when it is missing or unreadable (then give
        ``capture_id`` (the folder name) and ``station_id``).
    complete : bool
        ``capture.json`` exists (archive-v1's completeness rule).
    error : str, optional
        Why the capture is not valid; None when the reader accepted it.
    """
    file_list = [
        {"path": f["path"], "size_bytes": f["size_bytes"]}
        if isinstance(f, Mapping)
        else {"path": f[0], "size_bytes": f[1]}
        for f in files
    ]
    row: dict[str, Any] = {
        "capture_id": capture_id,
        "part_id": None,
        "station_id": station_id,
        "kind": None,
        "captured_at": None,
        "family": None,
        "model": None,
        "colour": None,
        "cad_id": None,
        "calibration_id": None,
        "folder": folder,
        "files": file_list,
        "segments": None,
        "complete": bool(complete),
        "valid": capture is not None and error is None,
        "error": error,
    }
    if capture is not None:
        row.update(
            {
                "capture_id": capture.capture_id,
                "part_id": capture.part_id,
                "station_id": capture.station_id,
                "kind": capture.kind,
                "captured_at": capture.captured_at,
                "family": capture.part.family,
                "model": capture.part.model,
                "colour": capture.part.colour,
                "cad_id": capture.part.cad_id,
            }
        )
        if isinstance(capture, PaintCapture):
            row["segments"] = [s.segment for s in capture.segments]
        else:
            row["calibration_id"] = capture.calibration_id
    if row["capture_id"] is None or row["station_id"] is None:
        raise SchemaError(
            f"captures row for {folder}: give capture_id and station_id when capture is None"
        )
    return row
