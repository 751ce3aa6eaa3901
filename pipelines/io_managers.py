"""IO managers: where the assets' values go.

:class:`WarehouseIOManager` stores each value twice, by design:

- the **warehouse slices** the value stands for (the durable, queryable record: captures,
  labels, inspection, evaluation, selection and SPC slices; idempotent per partition and
  inspection version, see ``docs/warehouse.md``), plus the labelling manifest files an
  annotation tool takes;
- a **pickle of the value** under ``<outputs>/objects/<asset>/<partition>.pickle``, which is
  what the next asset loads: exactly the value produced, weld masks included (the
  warehouse has no table for masks).

:class:`SiteIOManager` writes the dashboards asset's :class:`~pipelines.values.Site` as the
static site (``dashboards.build_site``) under ``<outputs>/dashboards/``.
"""

import os
import pickle
from collections.abc import Callable
from pathlib import Path
from typing import Any

import dagster as dg
import duckdb
import pandas as pd

from dashboards import build_site
from pipelines.resources import OutputsResource, WarehouseResource
from pipelines.stages import complete_fingerprint
from pipelines.values import (
    DayEvaluation,
    DayInspection,
    DayLabels,
    DayManifest,
    DayRecords,
    DaySelection,
    Site,
    SpcCharts,
)
from warehouse import Warehouse

__all__ = [
    "MANIFEST_NAME",
    "SiteIOManager",
    "WarehouseIOManager",
    "store_in_warehouse",
    "write_selection_manifest",
]

MANIFEST_NAME = "labelling_manifest"
"""File stem of the labelling manifest (``.parquet`` and ``.csv``) of each day."""

Metadata = dict[str, Any]


def _atomic_write(path: Path, write: Callable[[Path], None]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def _null_nan(frame: pd.DataFrame) -> pd.DataFrame | tuple[()]:
    """NaN -> None in float columns (the warehouse refuses NaN; null is NA).

    An empty frame becomes ``()``: the warehouse types an empty DataFrame's columns as
    float64, which list columns (``record_ids``) cannot take.
    """
    if frame.empty:
        return ()
    frame = frame.copy()
    for c in frame.columns:
        if pd.api.types.is_float_dtype(frame[c]):
            frame[c] = frame[c].astype(object).where(frame[c].notna(), None)
    return frame


# --------------------------------------------------------------------------- per value type


def _store_manifest(wh: Warehouse, v: DayManifest) -> Metadata:
    for st in v.stations():
        rows = v.captures[v.captures["station_id"] == st]
        wh.write_captures(v.day, st, rows.to_dict("records"))
    return {
        "captures": len(v.captures),
        "complete": int(v.captures["complete"].sum()),
        "invalid": int((~v.captures["valid"].astype(bool)).sum()),
        "stations": ", ".join(v.stations()),
        "complete_fingerprint": complete_fingerprint(v.complete()["folder"]),
    }


def _store_labels(wh: Warehouse, v: DayLabels) -> Metadata:
    for st, s in v.stations.items():
        wh.write_labels(v.day, st, s.kind, s.labels)
    return {
        "labelled_captures": sum(len(s.labels) for s in v.stations.values()),
        "label_problems": sum(len(s.problems) for s in v.stations.values()),
    }


def _describe_inspection(wh: Warehouse, v: DayInspection) -> Metadata:
    """Nothing to store (the slices come from ``records_and_decisions``); metadata only."""
    return {
        "captures": len(v.outcomes),
        "errors": sum(o.error is not None for o in v.outcomes),
        "workers": v.workers,
        "inspected_at": v.inspected_at,
        "processing_s": round(sum(o.processing_s for o in v.outcomes), 3),
    }


def _store_records(wh: Warehouse, v: DayRecords) -> Metadata:
    for st, s in v.slices.items():
        wh.write_inspection_slice(
            v.day, st, s.version, v.run, list(s.records), list(s.decisions), list(s.errors)
        )
    return {
        "records": sum(len(s.records) for s in v.slices.values()),
        "decisions": sum(len(s.decisions) for s in v.slices.values()),
        "errors": sum(len(s.errors) for s in v.slices.values()),
        "nok": sum(d["decision"] == "NOK" for s in v.slices.values() for d in s.decisions),
        "versions": dg.MetadataValue.json({st: s.version.short_hash for st, s in v.slices.items()}),
    }


def _store_evaluation(wh: Warehouse, v: DayEvaluation) -> Metadata:
    for st, e in v.stations.items():
        wh.write_evaluation(
            v.day,
            st,
            e.version,
            captures=_null_nan(e.captures),
            paint_matches=_null_nan(e.paint_matches),
            weld_matches=_null_nan(e.weld_matches),
            weld_truths=_null_nan(e.weld_truths),
            weld_views=_null_nan(e.weld_views),
        )
    return {
        "evaluated_captures": sum(len(e.captures) for e in v.stations.values()),
        "summary": dg.MetadataValue.json({st: e.summary for st, e in v.stations.items()}),
    }


def _store_selection(wh: Warehouse, v: DaySelection) -> Metadata:
    m = v.manifest
    for st, version in v.versions.items():
        rows = m[m["station_id"] == st]
        wh.write_retraining_selection(
            v.day,
            st,
            version,
            pd.DataFrame(
                {
                    "capture_id": rows["capture_id"],
                    "part_id": rows["part_id"],
                    "reason": ["; ".join(r) for r in rows["reasons"]],
                    "score": rows["score"].astype("float64"),
                    "rank": rows["rank"].astype("int64"),
                }
            ),
        )
    return {"selected": len(m), "budget": v.budget}


def _store_spc(wh: Warehouse, v: SpcCharts) -> Metadata:
    for c in v.charts:
        wh.write_spc(c.station_id, c.version, c.chart, c.points)
    flagged = {c.title: len(c.result.get("flagged", [])) for c in v.charts}
    # once per all-days run: the DuckDB file of views people query ad hoc is (re)built
    try:
        duckdb_file = str(wh.rebuild_views()["db_path"])
    except duckdb.Error as exc:  # someone holds the file open: the Parquet data is written
        duckdb_file = f"not rebuilt ({exc}); run Warehouse.rebuild_views()"
    return {
        "charts": len(v.charts),
        "flagged_points": dg.MetadataValue.json(flagged),
        "skipped": dg.MetadataValue.json(dict(v.skipped)),
        "duckdb": duckdb_file,
    }


_STORES: dict[type, Callable[[Warehouse, Any], Metadata]] = {
    DayManifest: _store_manifest,
    DayLabels: _store_labels,
    DayInspection: _describe_inspection,
    DayRecords: _store_records,
    DayEvaluation: _store_evaluation,
    DaySelection: _store_selection,
    SpcCharts: _store_spc,
}


def store_in_warehouse(wh: Warehouse, value: Any) -> Metadata:
    """Write the warehouse slices ``value`` stands for; values of other types are not
    stored there (they are handed on as pickles only). Returns materialisation metadata."""
    store = _STORES.get(type(value))
    return store(wh, value) if store is not None else {}


def write_selection_manifest(folder: Path, selection: DaySelection) -> list[Path]:
    """Write the day's labelling manifest as Parquet and CSV (lists joined by ``|``)."""
    m = selection.manifest
    parquet, csv = folder / f"{MANIFEST_NAME}.parquet", folder / f"{MANIFEST_NAME}.csv"
    _atomic_write(parquet, lambda p: m.to_parquet(p, index=False))
    flat = m.assign(
        **{c: ["|".join(map(str, v)) for v in m[c]] for c in ("images", "reason_codes", "reasons")}
    )
    _atomic_write(csv, lambda p: flat.to_csv(p, index=False))
    return [parquet, csv]


# --------------------------------------------------------------------------- IO managers


class WarehouseIOManager(dg.ConfigurableIOManager):
    """Writes each value's warehouse slices and hands the value itself to the next asset."""

    warehouse: dg.ResourceDependency[WarehouseResource]
    outputs: dg.ResourceDependency[OutputsResource]

    def _path(self, asset_key: dg.AssetKey, partition: str | None) -> Path:
        name = f"{partition}.pickle" if partition else "value.pickle"
        return self.outputs.objects_dir.joinpath(*asset_key.path, name)

    def handle_output(self, context: dg.OutputContext, obj: Any) -> None:
        partition = context.asset_partition_key if context.has_asset_partitions else None
        metadata = store_in_warehouse(self.warehouse.open(), obj)
        if isinstance(obj, DaySelection):
            files = write_selection_manifest(self.outputs.selection_dir / obj.day, obj)
            metadata["manifest"] = dg.MetadataValue.path(str(files[0]))
        path = self._path(context.asset_key, partition)
        _atomic_write(path, lambda p: p.write_bytes(pickle.dumps(obj, protocol=5)))
        context.add_output_metadata({**metadata, "value": dg.MetadataValue.path(str(path))})

    def load_input(self, context: dg.InputContext) -> Any:
        partition = context.asset_partition_key if context.has_asset_partitions else None
        path = self._path(context.asset_key, partition)
        try:
            return pickle.loads(path.read_bytes())
        except FileNotFoundError:
            where = f" partition {partition}" if partition else ""
            raise dg.Failure(
                f"{context.asset_key.to_user_string()}{where} has not been materialised "
                f"with this data folder ({path} is missing); materialise it first"
            ) from None


class SiteIOManager(dg.ConfigurableIOManager):
    """Writes a :class:`~pipelines.values.Site` as the static dashboard site."""

    outputs: dg.ResourceDependency[OutputsResource]

    def handle_output(self, context: dg.OutputContext, obj: Site) -> None:
        if not isinstance(obj, Site):
            raise TypeError(f"SiteIOManager stores a Site, got {type(obj).__name__}")
        written = build_site(
            self.outputs.dashboards_dir,
            obj.pages,
            generated_at=obj.generated_at,
            inspection_version=obj.inspection_version,
            date_range=obj.date_range,
        )
        context.add_output_metadata(
            {
                "index": dg.MetadataValue.path(str(written[0])),
                "pages": ", ".join(p.slug for p in obj.pages),
            }
        )

    def load_input(self, context: dg.InputContext) -> Any:
        raise NotImplementedError(
            f"the dashboards are a site for people ({self.outputs.dashboards_dir}/index.html), "
            "not an input for other assets"
        )
