"""Every SQL statement of linesight: the DuckDB views over the Parquet dataset and the
named, parameterised queries.

Rules kept here:

- Values are bound as named parameters (``$name``); no value is ever formatted into a
  statement. The one literal is the dataset path inside ``CREATE VIEW`` (DDL cannot bind
  parameters); it is quoted by :func:`_literal`, which refuses control characters.
- Identifiers (table and view names) come only from the pinned schema
  (:data:`warehouse.schema.TABLES`) and the fixed names below, and are double-quoted.
- The metrics-v1 ratios are SQL macros defined once (``ls_recall``, ``ls_precision``,
  ``ls_f``): a ratio with a zero denominator is NULL (NA), and F is NULL when P or R is.

Every version-level query takes ``version`` (a 12-hex short hash; NULL: the latest version
of each (day, station) slice, see ``latest_versions``), ``start`` / ``end`` (inclusive
days, NULL: open) and ``station`` (NULL: all).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from warehouse.schema import GROUPS, KEY_TYPES, TABLES, duckdb_type

__all__ = ["Query", "QUERIES", "view_statements", "base_view", "empty_view", "DERIVED_VIEWS"]


def _ident(name: str) -> str:
    """A double-quoted identifier from the allow-list (tables, key columns, fixed views)."""
    allowed = set(TABLES) | set(KEY_TYPES) | set(DERIVED_VIEWS) | {"_meta", "slices"}
    allowed |= {files_view(t) for t in CACHED_TABLES} | {cache_table(t) for t in CACHED_TABLES}
    if name not in allowed:
        raise ValueError(f"{name!r} is not an allowed identifier")
    return f'"{name}"'


def _literal(text: str) -> str:
    """A single-quoted SQL string literal (only for paths in DDL, which cannot bind)."""
    if any(ord(ch) < 32 for ch in text):
        raise ValueError(f"path {text!r} holds control characters; it cannot be used in a view")
    return "'" + text.replace("'", "''") + "'"


def base_view(table: str, glob: str, *, name: str | None = None) -> str:
    """``CREATE VIEW <table>`` over the live Parquet files of the table.

    Columns in the pinned order (table columns, then the slice keys); key types pinned.
    """
    keys = GROUPS[TABLES[table].group].keys
    hive = ", ".join(f"{_literal(k)}: {_literal(duckdb_type(KEY_TYPES[k]))}" for k in keys)
    cols = ", ".join(f'"{c}"' for c in (*TABLES[table].schema.names, *keys))
    return (
        f"CREATE OR REPLACE VIEW {_ident(name or table)} AS SELECT {cols} FROM read_parquet({_literal(glob)}, "
        f"hive_partitioning = true, hive_types = {{{hive}}}, hive_types_autocast = false)"
    )


def empty_view(table: str, *, name: str | None = None) -> str:
    """``CREATE VIEW <table>`` with the pinned columns and no rows (no file exists yet)."""
    spec = TABLES[table]
    cols = [(f.name, duckdb_type(f.type)) for f in spec.schema]
    cols += [(k, duckdb_type(KEY_TYPES[k])) for k in GROUPS[spec.group].keys]
    select = ", ".join(f'CAST(NULL AS {t}) AS "{n}"' for n, t in cols)
    return f"CREATE OR REPLACE VIEW {_ident(name or table)} AS SELECT {select} WHERE false"


MACROS = [
    "CREATE OR REPLACE MACRO ls_ratio(num, den) AS "
    "CASE WHEN den = 0 THEN NULL ELSE CAST(num AS DOUBLE) / den END",
    "CREATE OR REPLACE MACRO ls_n(condition) AS CAST(count_if(condition) AS BIGINT)",
    "CREATE OR REPLACE MACRO ls_sum(x) AS CAST(sum(x) AS BIGINT)",
    "CREATE OR REPLACE MACRO ls_recall(tp, fn) AS ls_ratio(tp, tp + fn)",
    "CREATE OR REPLACE MACRO ls_precision(tp, fp) AS ls_ratio(tp, tp + fp)",
    "CREATE OR REPLACE MACRO ls_f(p, r) AS "
    "CASE WHEN p IS NULL OR r IS NULL OR p + r = 0 THEN NULL ELSE 2 * p * r / (p + r) END",
]

DERIVED_VIEWS: dict[str, str] = {
    "versions": """
        SELECT version,
               any_value(model_version) AS model_version,
               any_value(config_hash) AS config_hash,
               any_value(code_version) AS code_version,
               min(started_at) AS first_started_at,
               max(finished_at) AS last_finished_at,
               count(*) AS n_slices
        FROM runs GROUP BY version""",
    "latest_versions": """
        SELECT day, station, version, run_id, started_at, finished_at, status
        FROM runs WHERE status <> 'failed'
        QUALIFY row_number() OVER (
            PARTITION BY day, station
            ORDER BY finished_at DESC NULLS LAST, started_at DESC, version DESC) = 1""",
    "records_latest": """
        SELECT r.* FROM records r SEMI JOIN latest_versions l USING (day, station, version)""",
    "decisions_latest": """
        SELECT d.* FROM decisions d SEMI JOIN latest_versions l USING (day, station, version)""",
}


#: Small tables that private in-memory query connections hold in memory: ``runs`` (one
#: row per slice, read by every version-level query to pick its slices) and
#: ``eval_paint_counts`` (a few rows per slice, behind the PR tables). Reading them from
#: hundreds of tiny files would dominate those queries. The connection refreshes a
#: table's copy whenever the slice markers of its group change; the table's view then
#: reads the copy. The DuckDB file's views always read the files.
CACHED_TABLES = ("runs", "eval_paint_counts")


def files_view(table: str) -> str:
    """Name of the view over a cached table's files."""
    return f"_files_{table}"


def cache_table(table: str) -> str:
    """Name of a cached table's in-memory copy."""
    return f"_cache_{table}"


def refresh_cache(table: str) -> str:
    """Statement that refills a cached table's copy from its files."""
    return f"CREATE OR REPLACE TABLE {_ident(cache_table(table))} AS SELECT * FROM {_ident(files_view(table))}"


def view_statements(globs: Mapping[str, str | None], *, cache: bool = False) -> list[str]:
    """All DDL that sets up a connection: macros, one view per table, derived views.

    ``globs`` maps each table to its file glob, or to None when it has no file yet. With
    ``cache`` (private in-memory connections), the :data:`CACHED_TABLES` read in-memory
    copies that :func:`refresh_cache` fills from their files.
    """
    stmts = list(MACROS)
    for table in TABLES:
        glob = globs.get(table)
        name = files_view(table) if cache and table in CACHED_TABLES else None
        stmts.append(base_view(table, glob, name=name) if glob else empty_view(table, name=name))
        if name:
            stmts.append(refresh_cache(table))
            stmts.append(
                f"CREATE OR REPLACE VIEW {_ident(table)} AS SELECT * FROM {_ident(cache_table(table))}"
            )
    for name, body in DERIVED_VIEWS.items():
        stmts.append(f"CREATE OR REPLACE VIEW {_ident(name)} AS {body}")
    return stmts


META_TABLE = (
    'CREATE OR REPLACE TABLE "_meta" AS SELECT CAST($root AS VARCHAR) AS root, '
    "CAST($schema_version AS INTEGER) AS schema_version, CAST($rebuilt_at AS TIMESTAMPTZ) AS rebuilt_at"
)
SLICES_TABLE = (
    'CREATE OR REPLACE TABLE "slices" (grp VARCHAR, day DATE, station VARCHAR, version VARCHAR, '
    "chart VARCHAR, write_id VARCHAR, written_at TIMESTAMPTZ, rows_json VARCHAR)"
)
SLICES_INSERT = 'INSERT INTO "slices" VALUES ($grp, $day, $station, $version, $chart, $write_id, $written_at, $rows_json)'


# --------------------------------------------------------------------------- named queries


@dataclass(frozen=True)
class Query:
    """A named, parameterised query; ``params`` holds every parameter and its default."""

    name: str
    doc: str
    sql: str
    params: Mapping[str, Any] = field(default_factory=dict)


_SLICE_PARAMS = {"version": None, "start": None, "end": None, "station": None}

# Filters on the slice keys, applied to every scan (so hive pruning can skip files) and
# again to the selected slices.
_KEYS = """(CAST($start AS DATE) IS NULL OR day >= CAST($start AS DATE))
      AND (CAST($end AS DATE) IS NULL OR day <= CAST($end AS DATE))
      AND ($station IS NULL OR station = $station)"""

# The (day, station, version) slices a version-level query reads: the given version, or
# the latest version of each (day, station). Queries aggregate each big table per slice
# first and join the few aggregated rows with ``sel`` afterwards (joining millions of rows
# with ``sel`` before aggregating costs several times more).
_SEL = f"""
sel AS (
    SELECT day, station, version FROM latest_versions WHERE $version IS NULL AND {_KEYS}
    UNION ALL
    SELECT day, station, version FROM runs WHERE version = $version AND {_KEYS}
)"""

_PR_COLUMNS = """
    ls_recall(tp, fn) AS recall,
    ls_precision(tp, fp) AS precision,
    ls_f(ls_precision(tp, fp), ls_recall(tp, fn)) AS f"""

_PR_CUMULATIVE = """
    ls_recall(cum_tp, cum_fn) AS cum_recall,
    ls_precision(cum_tp, cum_fp) AS cum_precision,
    ls_f(ls_precision(cum_tp, cum_fp), ls_recall(cum_tp, cum_fn)) AS cum_f"""

_CUM = """CAST(sum(tp) OVER w AS BIGINT) AS cum_tp, CAST(sum(fp) OVER w AS BIGINT) AS cum_fp,
           CAST(sum(fn) OVER w AS BIGINT) AS cum_fn"""


_DECISIONS_PER_SLICE = f"""
dec AS (
    SELECT day, station, version, count(*) AS n, ls_n(decision = 'NOK') AS nok
    FROM decisions WHERE {_KEYS} GROUP BY ALL)"""

_COUNTS_PER_SLICE = f"""
counts AS (
    SELECT day, station, version, segment, colour, ls_sum(samples) AS samples,
           ls_sum(tp) AS tp, ls_sum(fp) AS fp, ls_sum(fn) AS fn
    FROM eval_paint_counts WHERE {_KEYS} GROUP BY ALL),
counts_sel AS (SELECT c.* FROM counts c JOIN sel USING (day, station, version))"""

_COLOUR_SAMPLES = f"""
colour_samples AS (
    SELECT e.day, e.station, e.colour, count(*) AS samples
    FROM (SELECT day, station, version, colour FROM eval_captures
          WHERE kind = 'deflectometry' AND {_KEYS}) e
    JOIN sel USING (day, station, version) GROUP BY ALL)"""

_QUERIES = [
    Query(
        "p_series",
        "Daily p-chart input: decided captures n, NOK captures and their share p.",
        f"""WITH {_SEL}, {_DECISIONS_PER_SLICE}
SELECT day, station, version, n, nok AS nonconforming, nok / n AS p
FROM dec JOIN sel USING (day, station, version)
ORDER BY station, day""",
        _SLICE_PARAMS,
    ),
    Query(
        "u_series",
        "Daily u-chart input: defect records per decided capture (optionally of one class).",
        f"""WITH {_SEL}, {_DECISIONS_PER_SLICE},
defects AS (
    SELECT day, station, version, count(*) AS defects FROM records
    WHERE {_KEYS} AND ($defect_class IS NULL OR "class" = $defect_class) GROUP BY ALL)
SELECT day, station, version, dec.n, coalesce(defects.defects, 0) AS defects,
       coalesce(defects.defects, 0) / dec.n AS u
FROM dec JOIN sel USING (day, station, version) LEFT JOIN defects USING (day, station, version)
ORDER BY station, day""",
        {**_SLICE_PARAMS, "defect_class": None},
    ),
    Query(
        "c_np_inputs",
        "Daily c- and np-chart inputs: n decided captures, np NOK captures, c defect records.",
        f"""WITH {_SEL}, {_DECISIONS_PER_SLICE},
defects AS (SELECT day, station, version, count(*) AS c FROM records WHERE {_KEYS} GROUP BY ALL)
SELECT day, station, version, dec.n, dec.nok AS np, coalesce(defects.c, 0) AS c
FROM dec JOIN sel USING (day, station, version) LEFT JOIN defects USING (day, station, version)
ORDER BY station, day""",
        _SLICE_PARAMS,
    ),
    Query(
        "pr_segment",
        "Paint TP/FP/FN, recall, precision, F per segment, per day and cumulative.",
        f"""WITH {_SEL}, {_COUNTS_PER_SLICE},
daily AS (
    SELECT day, station, segment, ls_sum(samples) AS samples,
           ls_sum(tp) AS tp, ls_sum(fp) AS fp, ls_sum(fn) AS fn
    FROM counts_sel GROUP BY ALL),
cum AS (
    SELECT *, {_CUM} FROM daily
    WINDOW w AS (PARTITION BY station, segment ORDER BY day ROWS UNBOUNDED PRECEDING))
SELECT day, station, segment, samples, tp, fp, fn, {_PR_COLUMNS},
       cum_tp, cum_fp, cum_fn, {_PR_CUMULATIVE}
FROM cum ORDER BY station, segment, day""",
        _SLICE_PARAMS,
    ),
    Query(
        "pr_segment_table",
        "Paint PR table per segment (metrics-v1 / paper Table 2), pooled over the days.",
        f"""WITH {_SEL}, {_COUNTS_PER_SLICE},
pooled AS (
    SELECT station, segment, ls_sum(samples) AS samples,
           ls_sum(tp) AS tp, ls_sum(fp) AS fp, ls_sum(fn) AS fn
    FROM counts_sel GROUP BY ALL)
SELECT station, segment, samples, tp, fp, fn, {_PR_COLUMNS}
FROM pooled ORDER BY station, segment""",
        _SLICE_PARAMS,
    ),
    Query(
        "pr_colour",
        "Paint TP/FP/FN, recall, precision, F per part colour, per day and cumulative.",
        f"""WITH {_SEL}, {_COUNTS_PER_SLICE}, {_COLOUR_SAMPLES},
outcomes AS (
    SELECT day, station, colour, ls_sum(tp) AS tp, ls_sum(fp) AS fp, ls_sum(fn) AS fn
    FROM counts_sel GROUP BY ALL),
daily AS (
    SELECT day, station, colour, coalesce(s.samples, 0) AS samples,
           coalesce(o.tp, 0) AS tp, coalesce(o.fp, 0) AS fp, coalesce(o.fn, 0) AS fn
    FROM outcomes o FULL JOIN colour_samples s USING (day, station, colour)),
cum AS (
    SELECT *, {_CUM} FROM daily
    WINDOW w AS (PARTITION BY station, colour ORDER BY day ROWS UNBOUNDED PRECEDING))
SELECT day, station, colour, samples, tp, fp, fn, {_PR_COLUMNS},
       cum_tp, cum_fp, cum_fn, {_PR_CUMULATIVE}
FROM cum ORDER BY station, colour NULLS LAST, day""",
        _SLICE_PARAMS,
    ),
    Query(
        "pr_colour_table",
        "Paint PR table per part colour (paper Table 3 layout), pooled over days and segments.",
        f"""WITH {_SEL}, {_COUNTS_PER_SLICE}, {_COLOUR_SAMPLES},
outcomes AS (
    SELECT station, colour, ls_sum(tp) AS tp, ls_sum(fp) AS fp, ls_sum(fn) AS fn
    FROM counts_sel GROUP BY ALL),
samples AS (SELECT station, colour, ls_sum(samples) AS samples FROM colour_samples GROUP BY ALL),
pooled AS (
    SELECT station, colour, coalesce(s.samples, 0) AS samples,
           coalesce(o.tp, 0) AS tp, coalesce(o.fp, 0) AS fp, coalesce(o.fn, 0) AS fn
    FROM outcomes o FULL JOIN samples s USING (station, colour))
SELECT station, colour, samples, tp, fp, fn, {_PR_COLUMNS}
FROM pooled ORDER BY station, colour NULLS LAST""",
        _SLICE_PARAMS,
    ),
    Query(
        "decision_confusion",
        "Per day: labelled captures by truth (NOK / OK) and decision (NOK, OK, none).",
        f"""WITH {_SEL},
agg AS (
    SELECT day, station, version, truth_nok,
           ls_n(decision = 'NOK') AS predicted_nok,
           ls_n(decision = 'OK') AS predicted_ok,
           ls_n(decision IS NULL) AS no_decision
    FROM eval_captures WHERE {_KEYS} GROUP BY ALL)
SELECT day, station, truth_nok, predicted_nok, predicted_ok, no_decision
FROM agg JOIN sel USING (day, station, version)
ORDER BY station, day, truth_nok DESC""",
        _SLICE_PARAMS,
    ),
    Query(
        "traceability",
        "Per day: re-inspection rate (NOK share of decided captures) and traceability "
        "coverage (truly defective captures / parts with a traced matching record).",
        f"""WITH {_SEL}, {_DECISIONS_PER_SLICE},
parts AS (
    SELECT day, station, version, part_id,
           ls_n(truth_nok) AS defective_captures, ls_n(truth_nok AND traced) AS covered_captures
    FROM eval_captures WHERE {_KEYS} GROUP BY ALL),
cap AS (
    SELECT day, station, version,
           ls_sum(defective_captures) AS defective_captures,
           ls_sum(covered_captures) AS covered_captures,
           ls_n(defective_captures > 0) AS defective_parts,
           ls_n(covered_captures > 0) AS covered_parts
    FROM parts GROUP BY ALL)
SELECT day, station, version, dec.n AS decided, dec.nok AS decided_nok,
       ls_ratio(dec.nok, dec.n) AS reinspection_rate,
       coalesce(cap.defective_captures, 0) AS defective_captures,
       coalesce(cap.covered_captures, 0) AS covered_captures,
       ls_ratio(cap.covered_captures, cap.defective_captures) AS coverage,
       coalesce(cap.defective_parts, 0) AS defective_parts,
       coalesce(cap.covered_parts, 0) AS covered_parts,
       ls_ratio(cap.covered_parts, cap.defective_parts) AS part_coverage
FROM dec JOIN sel USING (day, station, version) LEFT JOIN cap USING (day, station, version)
ORDER BY station, day""",
        _SLICE_PARAMS,
    ),
    Query(
        "processing_time",
        "Per day: processing time per decided capture (s): n, mean, median, p95, max.",
        f"""WITH {_SEL},
agg AS (
    SELECT day, station, version, count(*) AS n,
           avg(processing_s) AS mean_s,
           quantile_cont(processing_s, 0.5) AS median_s,
           quantile_cont(processing_s, 0.95) AS p95_s,
           max(processing_s) AS max_s
    FROM decisions WHERE {_KEYS} GROUP BY ALL)
SELECT agg.* FROM agg JOIN sel USING (day, station, version)
ORDER BY station, day""",
        _SLICE_PARAMS,
    ),
    Query(
        "weld_segmentation",
        "Per day: pooled 2D pixel confusion of weld views -> pixel accuracy, IoU per "
        "class, mIoU (mean of the non-NA IoUs), as metrics-v1.",
        f"""WITH {_SEL},
agg AS (
    SELECT day, station, version, count(*) AS views,
           {", ".join(f"ls_sum(confusion[{i + 1}]) AS c{i}" for i in range(9))}
    FROM eval_weld_views WHERE {_KEYS} GROUP BY ALL),
cm AS (SELECT agg.* FROM agg JOIN sel USING (day, station, version)),
iou AS (
    SELECT *, ls_ratio(c0 + c4 + c8, c0 + c1 + c2 + c3 + c4 + c5 + c6 + c7 + c8) AS pixel_accuracy,
           ls_ratio(c0, (c0 + c1 + c2) + (c0 + c3 + c6) - c0) AS iou_background,
           ls_ratio(c4, (c3 + c4 + c5) + (c1 + c4 + c7) - c4) AS iou_scratch,
           ls_ratio(c8, (c6 + c7 + c8) + (c2 + c5 + c8) - c8) AS iou_missing_weld
    FROM cm)
SELECT day, station, version, views, pixel_accuracy, iou_background, iou_scratch, iou_missing_weld,
       list_avg(list_filter([iou_background, iou_scratch, iou_missing_weld], lambda x: x IS NOT NULL))
           AS miou
FROM iou ORDER BY station, day""",
        _SLICE_PARAMS,
    ),
    Query(
        "latest_versions",
        "The latest inspection version of each (day, station): the one whose run finished last.",
        f"""SELECT * FROM latest_versions WHERE {_KEYS} ORDER BY station, day""",
        {"start": None, "end": None, "station": None},
    ),
    Query(
        "lineage",
        "Per day: share of records with complete lineage: a valid, complete capture in the "
        "manifest with its files, the run that wrote them, and a decision of that capture.",
        f"""WITH {_SEL},
rec AS (SELECT r.day, r.station, r.version, r.capture_id, r.run_id
        FROM (SELECT day, station, version, capture_id, run_id FROM records WHERE {_KEYS}) r
        JOIN sel USING (day, station, version)),
caps AS (SELECT day, station, capture_id FROM captures
         WHERE complete AND valid AND len(files) > 0 AND {_KEYS}),
runs_ AS (SELECT day, station, version, run_id FROM runs WHERE {_KEYS}),
dec AS (SELECT day, station, version, capture_id FROM decisions WHERE {_KEYS})
SELECT rec.day, rec.station, rec.version, count(*) AS n_records,
       ls_n(c.capture_id IS NOT NULL AND ru.run_id IS NOT NULL AND d.capture_id IS NOT NULL)
           AS n_complete,
       n_complete / count(*) AS complete_share
FROM rec
LEFT JOIN caps c ON c.day = rec.day AND c.station = rec.station AND c.capture_id = rec.capture_id
LEFT JOIN runs_ ru ON ru.day = rec.day AND ru.station = rec.station
                  AND ru.version = rec.version AND ru.run_id = rec.run_id
LEFT JOIN dec d ON d.day = rec.day AND d.station = rec.station
               AND d.version = rec.version AND d.capture_id = rec.capture_id
GROUP BY ALL ORDER BY rec.station, rec.day""",
        _SLICE_PARAMS,
    ),
    Query(
        "spc_chart",
        "The points of one stored SPC chart, in point order.",
        """SELECT * FROM spc_points
WHERE station = $station AND version = $version AND chart = $chart
  AND ($series IS NULL OR series = $series)
ORDER BY series, point""",
        {"station": None, "version": None, "chart": None, "series": None},
    ),
]

_QUERIES.append(
    Query(
        "row_counts",
        "Rows per table over all live slices (all versions).",
        "\nUNION ALL\n".join(
            f"SELECT '{t}' AS table_name, count(*) AS n_rows FROM {_ident(t)}" for t in TABLES
        ),
    )
)

QUERIES: dict[str, Query] = {q.name: q for q in _QUERIES}

# --------------------------------------------------------------------------- version diff

_DIFF_FILTER = """
      AND ($days IS NULL OR list_contains(CAST($days AS DATE[]), day))
      AND ($station IS NULL OR station = $station)"""

_DIFF_CTE = f"""
o_dec AS (SELECT day, station, capture_id, part_id, decision FROM decisions
          WHERE version = $old {_DIFF_FILTER}),
n_dec AS (SELECT day, station, capture_id, part_id, decision FROM decisions
          WHERE version = $new {_DIFF_FILTER}),
both_caps AS (SELECT day, station, capture_id FROM o_dec JOIN n_dec USING (day, station, capture_id)),
o_rec AS (SELECT day, station, capture_id, part_id, record_id, "class", location_mm FROM records
          WHERE version = $old {_DIFF_FILTER}),
n_rec AS (SELECT day, station, capture_id, part_id, record_id, "class", location_mm FROM records
          WHERE version = $new {_DIFF_FILTER})"""

#: Records of both versions in captures decided by both (the defect diff's candidates).
DIFF_RECORDS = f"""WITH {_DIFF_CTE}
SELECT 'old' AS side, r.day, r.station, r.capture_id, r.part_id, r.record_id, r."class"
FROM o_rec r SEMI JOIN both_caps USING (day, station, capture_id)
UNION ALL
SELECT 'new' AS side, r.day, r.station, r.capture_id, r.part_id, r.record_id, r."class"
FROM n_rec r SEMI JOIN both_caps USING (day, station, capture_id)
ORDER BY day, station, capture_id, side, record_id"""

#: Pairs (old record, new record) of one capture and class whose anchors are within tol_mm.
DIFF_PAIRS = f"""WITH {_DIFF_CTE}
SELECT o.record_id AS old_record_id, n.record_id AS new_record_id,
       sqrt((o.location_mm[1] - n.location_mm[1]) ** 2 + (o.location_mm[2] - n.location_mm[2]) ** 2
            + (o.location_mm[3] - n.location_mm[3]) ** 2) AS distance_mm
FROM o_rec o JOIN n_rec n USING (day, station, capture_id, "class")
WHERE distance_mm <= $tol_mm
ORDER BY distance_mm, old_record_id, new_record_id"""

#: Decision flips and captures decided by only one of the two versions.
DIFF_CAPTURES = f"""WITH {_DIFF_CTE}
SELECT 'decision_flip' AS change, day, station, capture_id, n.part_id,
       o.decision AS old_decision, n.decision AS new_decision
FROM o_dec o JOIN n_dec n USING (day, station, capture_id) WHERE o.decision <> n.decision
UNION ALL
SELECT 'capture_added', day, station, capture_id, part_id, NULL, decision
FROM n_dec ANTI JOIN o_dec USING (day, station, capture_id)
UNION ALL
SELECT 'capture_dropped', day, station, capture_id, part_id, decision, NULL
FROM o_dec ANTI JOIN n_dec USING (day, station, capture_id)"""

DIFF_PARAMS = {"old": None, "new": None, "days": None, "station": None}

# --------------------------------------------------------------------------- derived tables

#: ``eval_paint_counts`` of one evaluation slice, from its ``eval_captures`` (registered as
#: ``in_captures``) and ``eval_paint_matches`` (``in_matches``): samples = evaluated paint
#: captures of the colour that declare the segment; TP/FP/FN counted per (segment, colour).
PAINT_COUNTS = """
WITH declared AS (
    SELECT DISTINCT capture_id, colour, unnest(segments) AS segment
    FROM in_captures WHERE kind = 'deflectometry' AND segments IS NOT NULL),
samples AS (SELECT segment, colour, count(*) AS samples FROM declared GROUP BY ALL),
outcomes AS (
    SELECT m.segment, c.colour, count_if(m.outcome = 'TP') AS tp,
           count_if(m.outcome = 'FP') AS fp, count_if(m.outcome = 'FN') AS fn
    FROM in_matches m JOIN in_captures c USING (capture_id) GROUP BY ALL)
SELECT CAST(coalesce(s.segment, o.segment) AS BIGINT) AS segment,
       coalesce(s.colour, o.colour) AS colour,
       CAST(coalesce(s.samples, 0) AS BIGINT) AS samples,
       CAST(coalesce(o.tp, 0) AS BIGINT) AS tp,
       CAST(coalesce(o.fp, 0) AS BIGINT) AS fp,
       CAST(coalesce(o.fn, 0) AS BIGINT) AS fn
FROM samples s FULL JOIN outcomes o
  ON s.segment = o.segment AND s.colour IS NOT DISTINCT FROM o.colour
ORDER BY segment, colour NULLS LAST"""
