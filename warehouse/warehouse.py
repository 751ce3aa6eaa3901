"""The :class:`Warehouse`: write slices, read them back, query them with DuckDB.

The Parquet dataset under ``root/parquet`` is the durable record; the DuckDB file holds
only views over it and a small snapshot of bookkeeping, and :meth:`Warehouse.rebuild_views`
recreates it from the dataset at any time. Writes never open the DuckDB file, so any
number of processes can write different slices at once (one writer per slice: a lock
file per slice). Queries run on a private in-memory DuckDB connection with the same
views, which keeps two small tables (``runs``, ``eval_paint_counts``) in memory and
refreshes them whenever their slices change (see :data:`warehouse.sql.CACHED_TABLES`).
"""

from __future__ import annotations

import json
import logging
from collections.abc import Callable, Iterable, Mapping, Sequence
from datetime import UTC, date, datetime
from pathlib import Path
from typing import Any

import duckdb
import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.compute as pc

from warehouse import sql
from warehouse.convert import (
    decision_rows,
    decisions_from_table,
    error_rows,
    errors_from_table,
    label_rows,
    labels_from_tables,
    record_locations,
    record_rows,
    records_from_table,
)
from warehouse.schema import (
    GROUPS,
    KEY_TYPES,
    SCHEMA_VERSION,
    TABLES,
    SchemaError,
    to_table,
    validate_table,
)
from warehouse.storage import SliceInfo, SliceStore
from warehouse.versions import (
    InspectionVersion,
    Run,
    check_chart,
    check_station,
    parse_day,
    utc_now,
    version_key,
)

__all__ = ["DEFAULT_ROOT", "DIFF_COLUMNS", "Warehouse"]

log = logging.getLogger(__name__)

#: Default warehouse root: the project's data folder (``make demo`` uses ``data/``).
DEFAULT_ROOT = Path("data") / "warehouse"
DB_NAME = "linesight.duckdb"
DIFF_COLUMNS = (
    "change",
    "day",
    "station",
    "capture_id",
    "part_id",
    "class",
    "old_record_id",
    "new_record_id",
    "old_decision",
    "new_decision",
)
"""Columns of :meth:`Warehouse.diff_versions`, in order."""

Rows = pa.Table | pd.DataFrame | Sequence[Mapping[str, Any]]


def _is_frame(data: Any) -> bool:
    return isinstance(data, pa.Table | pd.DataFrame)


def _const(value: str) -> Any:
    return lambda t: pa.array([value] * t.num_rows, pa.string())


def _check_equal(table: pa.Table, column: str, value: str, where: str) -> None:
    col = table.column(column)
    bad = np.flatnonzero(
        pc.fill_null(pc.not_equal(col, value), True).to_numpy(zero_copy_only=False)
    )
    if len(bad):
        seen = sorted({str(v) for v in pc.take(col, pa.array(bad[:20])).to_pylist()})[:3]
        raise SchemaError(
            f"{where}.{column}: must be {value!r} for every row, found {seen} "
            f"(row(s) {bad[:5].tolist()})"
        )


def _check_subset(table: pa.Table, column: str, allowed: pa.Array, where: str, why: str) -> None:
    col = table.column(column)
    bad = np.flatnonzero(~pc.is_in(col, value_set=allowed).to_numpy(zero_copy_only=False))
    if len(bad):
        seen = sorted({str(v) for v in pc.take(col, pa.array(bad[:20])).to_pylist()})[:3]
        raise SchemaError(f"{where}.{column}: {seen} {why} (row(s) {bad[:5].tolist()})")


def _days_param(days: Any) -> list[date] | None:
    if days is None:
        return None
    if isinstance(days, str | date):
        return [parse_day(days)]
    return [parse_day(d) for d in days]


class Warehouse:
    """The linesight warehouse: a hive-partitioned Parquet dataset plus DuckDB views.

    Parameters
    ----------
    root : path, default ``data/warehouse``
        The warehouse folder (created on first write).
    db_path : path, optional
        The DuckDB file with the views; default ``<root>/linesight.duckdb``.
    exchange : bool, optional
        Atomic folder exchange for slice swaps (default: when available; see
        :mod:`warehouse.storage`).
    on_step : callable, optional
        Called with each commit-protocol step name (fault-injection tests).
    lock_timeout_s : float
        How long a writer waits for a slice held by another writer.

    Notes
    -----
    Every ``write_*`` method replaces exactly one slice, atomically and idempotently: the
    same call twice leaves the same rows; other slices, and other versions of the same
    day and station, are never touched. Writes are safe from many threads and processes
    (one writer per slice at a time, others wait). The query methods share one DuckDB
    connection per ``Warehouse`` object: give each thread its own object.
    """

    def __init__(
        self,
        root: str | Path = DEFAULT_ROOT,
        db_path: str | Path | None = None,
        *,
        exchange: bool | None = None,
        on_step: Callable[[str], None] | None = None,
        lock_timeout_s: float = 600.0,
    ) -> None:
        self.store = SliceStore(
            root, exchange=exchange, on_step=on_step, lock_timeout_s=lock_timeout_s
        )
        self.root = self.store.root
        self.db_path = Path(db_path).absolute() if db_path is not None else self.root / DB_NAME
        self._con: duckdb.DuckDBPyConnection | None = None
        self._empty_views: set[str] = set()
        self._fingerprints: dict[str, frozenset[tuple[str, int, int]]] = {}

    def __enter__(self) -> Warehouse:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Close the private query connection (reopened on the next query)."""
        if self._con is not None:
            self._con.close()
            self._con = None

    def __repr__(self) -> str:
        return f"Warehouse(root={str(self.root)!r}, db_path={str(self.db_path)!r})"

    # ------------------------------------------------------------------ writing

    def write_inspection_slice(
        self,
        day: date | str,
        station: str,
        version: InspectionVersion,
        run: Run,
        records: Rows,
        decisions: Rows,
        errors: Rows = (),
    ) -> SliceInfo:
        """Replace what ``version`` found on ``day`` at ``station``.

        Parameters
        ----------
        day : date or "YYYY-MM-DD"
            The UTC capture day (archive-v1's daily partition).
        station : str
            The station id; every record and decision must carry it as ``station_id``.
        version : InspectionVersion
            Its ``model_version`` must be the one of every record and decision.
        run : Run
            The run that produced the results (its id is stored with every row).
        records : list of records-v1 dicts, or DataFrame / Arrow table of ``records`` columns
            Every defect record of the slice (``run_id`` and ``location_mm`` are derived).
        decisions : list of records-v1 decision dicts, or DataFrame / Arrow table
            One per inspected capture; every record's capture must have one.
        errors : list of errors.jsonl dicts, or DataFrame / Arrow table
            Captures that could not be inspected (no decision).

        Returns
        -------
        SliceInfo
        """
        d, st = parse_day(day), check_station(station)
        if not isinstance(version, InspectionVersion):
            raise TypeError(f"version must be an InspectionVersion, got {type(version).__name__}")
        if not isinstance(run, Run):
            raise TypeError(f"run must be a Run, got {type(run).__name__}")
        keys = {"day": d.isoformat(), "station": st, "version": version.short_hash}
        where = f"inspection slice {d}/{st}/{version.short_hash}"
        fill = {"run_id": _const(run.run_id), "location_mm": record_locations}
        rec = to_table(
            "records", records if _is_frame(records) else record_rows(records), fill=fill
        )
        dec = to_table(
            "decisions",
            decisions if _is_frame(decisions) else decision_rows(decisions),
            fill={"run_id": _const(run.run_id)},
        )
        err = to_table(
            "errors",
            errors if _is_frame(errors) else error_rows(errors),
            fill={"run_id": _const(run.run_id)},
        )
        for name, t in (("records", rec), ("decisions", dec), ("errors", err)):
            validate_table(name, t, where=where)
            _check_equal(t, "run_id", run.run_id, f"{where}: {name}")
        for name, t in (("records", rec), ("decisions", dec)):
            _check_equal(t, "station_id", st, f"{where}: {name}")
            _check_equal(t, "model_version", version.model_version, f"{where}: {name}")
        decided = dec.column("capture_id").combine_chunks()
        _check_subset(
            rec, "capture_id", decided, f"{where}: records", "have no decision in the slice"
        )
        both = pc.is_in(err.column("capture_id"), value_set=decided).to_numpy(zero_copy_only=False)
        if both.any():
            raise SchemaError(
                f"{where}: errors.capture_id {err.column('capture_id')[int(np.argmax(both))]} also has "
                "a decision; a capture is either inspected or reported as an error"
            )
        runs = to_table(
            "runs",
            [
                {
                    "run_id": run.run_id,
                    "model_version": version.model_version,
                    "config_hash": version.config_hash,
                    "code_version": version.code_version,
                    "started_at": run.started_at,
                    "finished_at": run.finished_at,
                    "status": run.status,
                    "n_decisions": dec.num_rows,
                    "n_records": rec.num_rows,
                    "n_errors": err.num_rows,
                }
            ],
        )
        validate_table("runs", runs, where=where)
        meta = {
            "run_id": run.run_id,
            "model_version": version.model_version,
            "config_hash": version.config_hash,
            "code_version": version.code_version,
        }
        return self._write(
            "inspection",
            keys,
            {"runs": runs, "records": rec, "decisions": dec, "errors": err},
            meta,
        )

    def write_captures(self, day: date | str, station: str, captures: Rows) -> SliceInfo:
        """Replace the capture manifest of ``day`` and ``station``.

        ``captures``: rows of the ``captures`` table (see :func:`warehouse.convert.capture_row`).
        Every row's ``station_id`` must be ``station`` and its ``captured_at`` (where known)
        must fall on ``day`` (UTC).
        """
        d, st = parse_day(day), check_station(station)
        where = f"captures slice {d}/{st}"
        t = to_table("captures", captures)
        validate_table("captures", t, where=where)
        _check_equal(t, "station_id", st, f"{where}: captures")
        if t.num_rows:
            days = pc.cast(pc.floor_temporal(t.column("captured_at"), unit="day"), pa.date32())
            wrong = pc.fill_null(pc.not_equal(days, pa.scalar(d, pa.date32())), False)
            bad = np.flatnonzero(wrong.to_numpy(zero_copy_only=False))
            if len(bad):
                raise SchemaError(
                    f"{where}: captures.captured_at of row(s) {bad[:5].tolist()} is not on {d} (UTC)"
                )
        return self._write("captures", {"day": d.isoformat(), "station": st}, {"captures": t})

    def write_labels(
        self,
        day: date | str,
        station: str,
        kind: str,
        labels: Iterable[Any],
    ) -> SliceInfo:
        """Replace the ground truth of ``day`` and ``station``.

        ``labels``: labels.json dicts or ``PaintLabels`` / ``WeldLabels`` of ``kind``
        (``"deflectometry"`` or ``"dual_view_weld"``), one per labelled capture.
        """
        d, st = parse_day(day), check_station(station)
        where = f"labels slice {d}/{st}"
        cap_rows, def_rows = label_rows(kind, labels)
        caps, defects = to_table("label_captures", cap_rows), to_table("label_defects", def_rows)
        validate_table("label_captures", caps, where=where)
        validate_table("label_defects", defects, where=where)
        return self._write(
            "labels",
            {"day": d.isoformat(), "station": st},
            {"label_captures": caps, "label_defects": defects},
        )

    def write_evaluation(
        self,
        day: date | str,
        station: str,
        version: InspectionVersion | str,
        *,
        captures: Rows,
        paint_matches: Rows = (),
        weld_matches: Rows = (),
        weld_truths: Rows = (),
        weld_views: Rows = (),
    ) -> SliceInfo:
        """Replace how ``version`` scored against the labels of ``day`` and ``station``.

        Parameters
        ----------
        captures : rows of ``eval_captures``
            One per labelled capture evaluated (truth, decision, traced).
        paint_matches : rows of ``eval_paint_matches``
            ``inspection.metrics.paint.PaintMatching.to_frame()``.
        weld_matches, weld_truths : rows of ``eval_weld_matches`` / ``eval_weld_truths``
            ``LocalisationMetrics.matches_frame()`` / ``truths_frame()`` (a space-joined
            ``record_ids`` string is split into a list).
        weld_views : rows of ``eval_weld_views``
            Per view: 3x3 confusion counts and the image-level flags.

        The version's inspection slice for the day and station must exist. The
        ``eval_paint_counts`` aggregate is derived here from ``captures`` and
        ``paint_matches``.
        """
        d, st, v = parse_day(day), check_station(station), version_key(version)
        keys = {"day": d.isoformat(), "station": st, "version": v}
        where = f"evaluation slice {d}/{st}/{v}"
        if not (self.store.slice_dir("inspection", keys) / "_slice.json").exists():
            raise SchemaError(
                f"{where}: version {v} has no inspection slice for {d}/{st}; write it first"
            )
        caps = to_table("eval_captures", captures)
        matches = to_table("eval_paint_matches", paint_matches)
        wm = to_table("eval_weld_matches", weld_matches)
        wt = to_table("eval_weld_truths", _split_record_ids(weld_truths))
        wv = to_table("eval_weld_views", weld_views)
        for name, t in (
            ("eval_captures", caps),
            ("eval_paint_matches", matches),
            ("eval_weld_matches", wm),
            ("eval_weld_truths", wt),
            ("eval_weld_views", wv),
        ):
            validate_table(name, t, where=where)
        evaluated = caps.column("capture_id").combine_chunks()
        for name, t in (
            ("eval_paint_matches", matches),
            ("eval_weld_matches", wm),
            ("eval_weld_truths", wt),
            ("eval_weld_views", wv),
        ):
            _check_subset(
                t, "capture_id", evaluated, f"{where}: {name}", "are not in eval_captures"
            )
        counts = self._paint_counts(caps, matches)
        validate_table("eval_paint_counts", counts, where=where)
        return self._write(
            "evaluation",
            keys,
            {
                "eval_captures": caps,
                "eval_paint_matches": matches,
                "eval_paint_counts": counts,
                "eval_weld_matches": wm,
                "eval_weld_truths": wt,
                "eval_weld_views": wv,
            },
        )

    @staticmethod
    def _paint_counts(captures: pa.Table, matches: pa.Table) -> pa.Table:
        con = duckdb.connect()
        try:
            con.register("in_captures", captures)
            con.register("in_matches", matches)
            out = con.sql(sql.PAINT_COUNTS).to_arrow_table()
        finally:
            con.close()
        return to_table("eval_paint_counts", out)

    def write_spc(
        self, station: str, version: InspectionVersion | str, chart: str, points: Rows
    ) -> SliceInfo:
        """Replace one SPC chart (all its series) of ``station`` and ``version``.

        ``points``: rows of ``spc_points`` (series, point from 1, day, statistic, centre,
        limits, rules broken, phase, excluded).
        """
        st, v, c = check_station(station), version_key(version), check_chart(chart)
        t = to_table("spc_points", points)
        validate_table("spc_points", t, where=f"spc slice {st}/{v}/{c}")
        return self._write("spc", {"station": st, "version": v, "chart": c}, {"spc_points": t})

    def write_retraining_selection(
        self, day: date | str, station: str, version: InspectionVersion | str, selection: Rows
    ) -> SliceInfo:
        """Replace the captures selected for labelling / retraining from ``version``'s results."""
        d, st, v = parse_day(day), check_station(station), version_key(version)
        t = to_table("retraining_selection", selection)
        validate_table("retraining_selection", t, where=f"selection slice {d}/{st}/{v}")
        return self._write(
            "selection",
            {"day": d.isoformat(), "station": st, "version": v},
            {"retraining_selection": t},
        )

    def _write(
        self,
        group: str,
        keys: dict[str, str],
        tables: dict[str, pa.Table],
        meta: Mapping[str, Any] | None = None,
    ) -> SliceInfo:
        first = not any(self.store.has_files(t) for t in GROUPS[group].tables)
        info = self.store.write_slice(group, keys, tables, meta=meta)
        if first and self.db_path.exists():
            try:  # the DuckDB file's views of this group were empty: point them at the files
                self.rebuild_views()
            except duckdb.Error as exc:
                log.warning(
                    "could not refresh %s (%s); run Warehouse.rebuild_views()", self.db_path, exc
                )
        return info

    # ------------------------------------------------------------------ reading

    def slices(self, group: str | None = None) -> pd.DataFrame:
        """Live slices: group, keys, write id, when written, rows per table."""
        rows = []
        for g in [group] if group else list(GROUPS):
            if g not in GROUPS:
                raise KeyError(f"unknown group {g!r}; the groups are {sorted(GROUPS)}")
            for m in self.store.iter_slices(g):
                rows.append(
                    {
                        "group": g,
                        **{k: m["keys"].get(k) for k in KEY_TYPES},
                        "write_id": m["write_id"],
                        "written_at": m["written_at"],
                        "rows": m["rows"],
                    }
                )
        cols = ["group", *KEY_TYPES, "write_id", "written_at", "rows"]
        return pd.DataFrame(rows, columns=cols)

    def read_table(
        self,
        table: str,
        *,
        day: date | str | None = None,
        station: str | None = None,
        version: InspectionVersion | str | None = None,
        chart: str | None = None,
    ) -> pa.Table:
        """Rows of ``table`` from the slices matching the given keys, in stored order.

        Each slice is read from one folder snapshot (consistent even during a swap); the
        slice keys are appended as columns. Slices come in key order.
        """
        if table not in TABLES:
            raise KeyError(f"unknown table {table!r}; the tables are {sorted(TABLES)}")
        group = GROUPS[TABLES[table].group]
        want = {
            "day": parse_day(day).isoformat() if day is not None else None,
            "station": station,
            "version": version_key(version) if version is not None else None,
            "chart": chart,
        }
        for k, v in want.items():
            if v is not None and k not in group.keys:
                raise ValueError(
                    f"table {table!r} is not sliced by {k!r} (its keys: {list(group.keys)})"
                )
        parts = []
        key_fields = [pa.field(k, KEY_TYPES[k]) for k in group.keys]
        for m in self.store.iter_slices(group.name):
            keys = m["keys"]
            if any(want[k] is not None and keys[k] != want[k] for k in group.keys):
                continue
            got = self.store.read_slice(group.name, keys)
            if got is None:
                continue
            t = got[1][table]
            for f in key_fields:
                value = parse_day(keys[f.name]) if f.name == "day" else keys[f.name]
                t = t.append_column(f, pa.array([value] * t.num_rows, f.type))
            parts.append(t)
        if not parts:
            schema = pa.schema(list(TABLES[table].schema) + key_fields)
            return schema.empty_table()
        return pa.concat_tables(parts)

    def read(self, table: str, **keys: Any) -> pd.DataFrame:
        """:meth:`read_table` as a DataFrame."""
        return self.read_table(table, **keys).to_pandas()

    def read_records(self, **keys: Any) -> list[dict[str, Any]]:
        """Stored defect records as records-v1 dicts (keys: day, station, version)."""
        return records_from_table(self.read_table("records", **keys))

    def read_decisions(self, **keys: Any) -> list[dict[str, Any]]:
        """Stored decisions as records-v1 dicts (keys: day, station, version)."""
        return decisions_from_table(self.read_table("decisions", **keys))

    def read_errors(self, **keys: Any) -> list[dict[str, Any]]:
        """Stored capture errors as errors.jsonl dicts (keys: day, station, version)."""
        return errors_from_table(self.read_table("errors", **keys))

    def read_labels(self, **keys: Any) -> list[dict[str, Any]]:
        """Stored labels as labels.json dicts (keys: day, station)."""
        return labels_from_tables(
            self.read_table("label_captures", **keys), self.read_table("label_defects", **keys)
        )

    # ------------------------------------------------------------------ querying

    def _connection(self) -> duckdb.DuckDBPyConnection:
        """The private in-memory query connection, with views brought up to date."""
        if self._con is None:
            con = duckdb.connect(":memory:")
            # footers of unchanged files are reused across queries; a swapped file is
            # newer than its cache entry and is read again
            con.execute("SET parquet_metadata_cache = true")
            globs = {
                t: self.store.table_glob(t) if self.store.has_files(t) else None for t in TABLES
            }
            self._fingerprints = {g: self._fingerprint(g) for g in self._cached_groups()}
            for stmt in sql.view_statements(globs, cache=True):
                con.execute(stmt)
            self._empty_views = {t for t, g in globs.items() if g is None}
            self._con = con
            return con
        for t in sorted(self._empty_views):
            if self.store.has_files(t):
                name = sql.files_view(t) if t in sql.CACHED_TABLES else None
                self._con.execute(sql.base_view(t, self.store.table_glob(t), name=name))
                self._empty_views.discard(t)
        for group in self._cached_groups():
            fingerprint = self._fingerprint(group)
            if fingerprint != self._fingerprints.get(group):
                for t in sql.CACHED_TABLES:
                    if TABLES[t].group == group:
                        self._con.execute(sql.refresh_cache(t))
                self._fingerprints[group] = fingerprint
        return self._con

    @staticmethod
    def _cached_groups() -> list[str]:
        return sorted({TABLES[t].group for t in sql.CACHED_TABLES})

    def _fingerprint(self, group: str) -> frozenset[tuple[str, int, int]]:
        """(marker, inode, mtime) of every live slice of ``group``: changes with any write."""
        pattern = "/".join([group, *["*=*"] * len(GROUPS[group].keys), "_slice.json"])
        out = set()
        for path in self.store.parquet_root.glob(pattern):
            try:
                st = path.stat()
            except FileNotFoundError:
                continue
            out.add((str(path), st.st_ino, st.st_mtime_ns))
        return frozenset(out)

    def query(self, name: str, **params: Any) -> pd.DataFrame:
        """Run a named query of :data:`warehouse.sql.QUERIES` with its parameters.

        Parameters
        ----------
        name : str
            e.g. ``"p_series"``, ``"u_series"``, ``"pr_segment_table"``.
        **params
            The query's parameters (``version``, ``start``, ``end``, ``station``, ...);
            days as dates or "YYYY-MM-DD", versions as InspectionVersion or short hash.
            Omitted ones take their defaults (None: no filter / latest version).
        """
        try:
            q = sql.QUERIES[name]
        except KeyError:
            raise KeyError(
                f"unknown query {name!r}; the queries are {sorted(sql.QUERIES)}"
            ) from None
        unknown = sorted(set(params) - set(q.params))
        if unknown:
            raise TypeError(
                f"query {name!r} has no parameter(s) {unknown}; its parameters are {sorted(q.params)}"
            )
        bound = {**q.params, **params}
        for k in ("start", "end"):
            if bound.get(k) is not None:
                bound[k] = parse_day(bound[k])
        if bound.get("version") is not None:
            bound["version"] = version_key(bound["version"])
        return self._connection().execute(q.sql, bound).df()

    def versions(self) -> pd.DataFrame:
        """Every stored inspection version: short hash -> model, config hash, code version."""
        return (
            self._connection()
            .execute('SELECT * FROM "versions" ORDER BY first_started_at, version')
            .df()
        )

    def diff_versions(
        self,
        old: InspectionVersion | str,
        new: InspectionVersion | str,
        *,
        days: Iterable[date | str] | date | str | None = None,
        station: str | None = None,
        tol_mm: float = 1.0,
    ) -> pd.DataFrame:
        """What changed from inspection version ``old`` to ``new``.

        Parameters
        ----------
        old, new : InspectionVersion or short hash
        days : day or iterable of days, optional
            Restrict to these capture days (default: all).
        station : str, optional
        tol_mm : float
            Two records of one capture and class are the same defect when their
            ``location_mm`` anchors are at most this far apart (mm); pairs are taken
            one-to-one, greedily by increasing distance (ties by record ids).

        Returns
        -------
        DataFrame
            One row per change: ``change`` is ``"new"`` (a defect only ``new`` found),
            ``"vanished"`` (only ``old`` found), ``"decision_flip"``, ``"capture_added"`` or
            ``"capture_dropped"`` (decided by one version only; their defects are not
            listed as new / vanished). Columns: change, day, station, capture_id, part_id,
            class, old_record_id, new_record_id, old_decision, new_decision.
        """
        if not np.isfinite(tol_mm) or tol_mm < 0:
            raise ValueError(f"tol_mm must be a non-negative number, got {tol_mm!r}")
        params = {
            "old": version_key(old),
            "new": version_key(new),
            "days": _days_param(days),
            "station": station,
        }
        con = self._connection()
        recs = con.execute(sql.DIFF_RECORDS, params).df()
        pairs = con.execute(sql.DIFF_PAIRS, {**params, "tol_mm": float(tol_mm)}).df()
        caps = con.execute(sql.DIFF_CAPTURES, params).df()
        matched_old: set[str] = set()
        matched_new: set[str] = set()
        for o, n in zip(pairs["old_record_id"], pairs["new_record_id"], strict=True):
            if o not in matched_old and n not in matched_new:
                matched_old.add(o)
                matched_new.add(n)
        old_side = recs[(recs["side"] == "old") & ~recs["record_id"].isin(matched_old)]
        new_side = recs[(recs["side"] == "new") & ~recs["record_id"].isin(matched_new)]
        cols = list(DIFF_COLUMNS)
        frames = [
            pd.DataFrame(
                {
                    "change": "vanished",
                    "day": old_side["day"],
                    "station": old_side["station"],
                    "capture_id": old_side["capture_id"],
                    "part_id": old_side["part_id"],
                    "class": old_side["class"],
                    "old_record_id": old_side["record_id"],
                    "new_record_id": None,
                },
                columns=cols,
            ),
            pd.DataFrame(
                {
                    "change": "new",
                    "day": new_side["day"],
                    "station": new_side["station"],
                    "capture_id": new_side["capture_id"],
                    "part_id": new_side["part_id"],
                    "class": new_side["class"],
                    "old_record_id": None,
                    "new_record_id": new_side["record_id"],
                },
                columns=cols,
            ),
            caps.reindex(columns=cols),
        ]
        frames = [f for f in frames if len(f)]
        if not frames:
            return pd.DataFrame(columns=cols)
        out = pd.concat(frames, ignore_index=True)
        order = {
            "decision_flip": 0,
            "vanished": 1,
            "new": 2,
            "capture_added": 3,
            "capture_dropped": 4,
        }
        out["_o"] = out["change"].map(order)
        out = out.sort_values(
            ["day", "station", "capture_id", "_o", "old_record_id", "new_record_id"], kind="stable"
        )
        out = out.drop(columns="_o").reset_index(drop=True)
        text = cols[2:]
        out[text] = out[text].astype(object).where(out[text].notna(), None)
        return out

    # ------------------------------------------------------------------ maintenance

    def recover(self) -> list[str]:
        """Finish or undo what crashed writers left (see :mod:`warehouse.storage`)."""
        return self.store.recover()

    def rebuild_views(self) -> dict[str, Any]:
        """(Re)create the DuckDB file from the Parquet dataset: views, ``_meta``, ``slices``.

        Recovers crashed writes first. The file's ``slices`` table is a snapshot taken now;
        :meth:`slices` is always live.

        Raises
        ------
        duckdb.IOException
            When another process has the DuckDB file open.
        """
        actions = self.recover()
        self.db_path.parent.mkdir(parents=True, exist_ok=True)
        globs = {t: self.store.table_glob(t) if self.store.has_files(t) else None for t in TABLES}
        con = duckdb.connect(str(self.db_path))
        try:
            con.execute("BEGIN")
            for stmt in sql.view_statements(globs):
                con.execute(stmt)
            con.execute(
                sql.META_TABLE,
                {"root": str(self.root), "schema_version": SCHEMA_VERSION, "rebuilt_at": utc_now()},
            )
            con.execute(sql.SLICES_TABLE)
            n = 0
            for g in GROUPS:
                for m in self.store.iter_slices(g):
                    k = m["keys"]
                    con.execute(
                        sql.SLICES_INSERT,
                        {
                            "grp": g,
                            "day": k.get("day"),
                            "station": k.get("station"),
                            "version": k.get("version"),
                            "chart": k.get("chart"),
                            "write_id": m["write_id"],
                            "written_at": datetime.strptime(
                                m["written_at"], "%Y-%m-%dT%H:%M:%S.%fZ"
                            ).replace(tzinfo=UTC),
                            "rows_json": json.dumps(m["rows"]),
                        },
                    )
                    n += 1
            con.execute("COMMIT")
        finally:
            con.close()
        if self._con is not None:
            self.close()
        return {"db_path": str(self.db_path), "slices": n, "recovered": actions}


def _split_record_ids(rows: Rows) -> Rows:
    """``eval_weld_truths.record_ids`` given as one space-joined string -> a list."""

    def split(v: Any) -> Any:
        return v.split() if isinstance(v, str) else v

    if isinstance(rows, pd.DataFrame):
        if rows.empty:  # an empty frame's columns have no useful dtype: same as no rows
            return []
        if "record_ids" in rows.columns:
            rows = rows.assign(record_ids=[split(v) for v in rows["record_ids"]])
        return rows
    if isinstance(rows, pa.Table):
        return rows
    return [{**r, "record_ids": split(r["record_ids"])} if "record_ids" in r else r for r in rows]
