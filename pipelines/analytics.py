"""The work of the assets that span all days: SPC charts, precision / recall tables,
traceability trends and the dashboard data, read from the warehouse.

Every reader takes the *latest* inspection version of each day and station (the one whose
run finished last, :data:`warehouse.sql` ``latest_versions``): after a backfill with a new
version, the charts show the new results for the days it covered. Queries are the
warehouse's named queries; nothing here writes SQL.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from datetime import datetime
from typing import Any

import numpy as np
import pandas as pd

from dashboards import (
    DashboardData,
    Page,
    WeldScene,
    dashboard_pages,
    data_date_range,
    weld_records_frame,
)
from inspection.io.archive import Archive, CaptureInputError
from inspection.metrics.tables import score_table
from inspection.spc import ChartResult, p_chart, u_chart
from linesight import __version__
from pipelines.values import PrecisionRecall, Site, SpcChart, SpcCharts
from warehouse import Warehouse

__all__ = [
    "DEFAULT_TAKT_S",
    "chart_points",
    "dashboard_data",
    "dashboard_site",
    "latest_records",
    "latest_rows",
    "precision_recall",
    "selection_page",
    "selection_table",
    "spc_charts",
    "traceability_trend",
]

DEFAULT_TAKT_S = {"deflectometry": 45.0, "dual_view_weld": 6.0}
"""Takt per station kind (s): the weld paper's 6 s; the paint cycle of 45 s is a plant value
to configure (the paint paper gives none)."""

_MAX_WELD_SCENES = 6


def _days(values: pd.Series) -> list[str]:
    return pd.to_datetime(values).dt.strftime("%Y-%m-%d").tolist()


def latest_rows(wh: Warehouse, table: str) -> pd.DataFrame:
    """Rows of a version-sliced ``table`` from the latest version of each day and station.

    Slice keys come back as the columns ``day`` (``YYYY-MM-DD`` text), ``station`` and
    ``version``.
    """
    latest = wh.query("latest_versions")
    frames = [
        wh.read(table, day=day, station=st, version=v)
        for day, st, v in zip(
            _days(latest["day"]), latest["station"], latest["version"], strict=True
        )
    ]
    frames = [f for f in frames if len(f)]
    if not frames:
        return wh.read(table, version="0" * 12).assign(day=pd.Series(dtype=object))
    out = pd.concat(frames, ignore_index=True)
    out["day"] = _days(out["day"])
    return out


def latest_records(wh: Warehouse) -> list[dict[str, Any]]:
    """records-v1 records of the latest version of each day and station."""
    latest = wh.query("latest_versions")
    out: list[dict[str, Any]] = []
    for day, st, v in zip(_days(latest["day"]), latest["station"], latest["version"], strict=True):
        out += wh.read_records(day=day, station=st, version=v)
    return out


# --------------------------------------------------------------------------- SPC


def chart_points(result: ChartResult, days: Sequence[str]) -> pd.DataFrame:
    """The rows of the warehouse ``spc_points`` table for one chart, one subgroup per day.

    The main panel is series ``all``; a companion panel (moving range, ...) its own name.
    """
    excluded = set(result.excluded)
    rows = []
    for k, panel in enumerate(result.panels):
        series = "all" if k == 0 else panel.name
        for i in range(result.n_points):

            def num(a: np.ndarray, i: int = i) -> float | None:
                v = float(a[i])
                return v if math.isfinite(v) else None

            rows.append(
                {
                    "series": series,
                    "point": i + 1,
                    "day": days[i],
                    "subgroup": days[i],
                    "n": float(result.sizes[i]),
                    "statistic": num(panel.statistic),
                    "center": num(panel.center),
                    "lcl": num(panel.lcl),
                    "ucl": num(panel.ucl),
                    "rules": list(panel.violations.get(i, ())),
                    "phase": int(result.phase),
                    "excluded": i in excluded,
                }
            )
    frame = pd.DataFrame(rows)
    frame["day"] = pd.to_datetime(frame["day"]).dt.date
    return frame


def spc_charts(wh: Warehouse) -> SpcCharts:
    """Per station: p chart of the daily NOK share and u chart of defects per capture.

    Phase I limits from all days of the latest versions (the unit is the decided capture,
    as metrics-v1's decisions). A station with fewer than two days, or whose chart cannot
    be computed, is listed in ``skipped`` with the reason.
    """
    p_series, u_series = wh.query("p_series"), wh.query("u_series")
    charts: list[SpcChart] = []
    skipped: dict[str, str] = {}
    specs = (
        ("p", p_series, "nonconforming", p_chart, "NOK share of decided captures per day"),
        ("u", u_series, "defects", u_chart, "defect records per decided capture per day"),
    )
    for station in sorted(set(p_series["station"])):
        for chart, frame, counts, fn, what in specs:
            rows = frame[frame["station"] == station].sort_values("day")
            days = _days(rows["day"])
            try:
                result = fn(rows[counts].to_numpy(np.int64), rows["n"].to_numpy(np.float64))
            except ValueError as exc:
                skipped[f"{station}/{chart}"] = str(exc)
                continue
            charts.append(
                SpcChart(
                    station_id=station,
                    version=str(rows["version"].iloc[-1]),
                    chart=chart,
                    title=f"{station}: {chart} chart, {what}",
                    result=result.to_dict(),
                    days=tuple(days),
                    points=chart_points(result, days),
                )
            )
    return SpcCharts(charts=tuple(charts), skipped=skipped)


# --------------------------------------------------------------------------- precision / recall


def _ratio(num: float, den: float) -> float:
    return num / den if den else math.nan


def precision_recall(wh: Warehouse) -> PrecisionRecall:
    """Paint recall / precision / F per segment and per colour, per station, over all days
    (metrics-v1, with the paper-style Average rows of :func:`inspection.metrics.score_table`)."""
    seg, col = wh.query("pr_segment_table"), wh.query("pr_colour_table")
    by_segment, by_colour = {}, {}
    pooled = []
    for station in sorted(set(seg["station"]) | set(col["station"])):
        s = seg[seg["station"] == station][["segment", "samples", "tp", "fp", "fn"]]
        c = col[col["station"] == station][["colour", "samples", "tp", "fp", "fn"]]
        by_segment[station] = score_table(s.reset_index(drop=True), key=("segment",)).to_frame()
        by_colour[station] = score_table(c.reset_index(drop=True), key=("colour",)).to_frame()
        tp, fp, fn = (int(s[k].sum()) for k in ("tp", "fp", "fn"))
        pooled.append(
            {
                "station": station,
                "tp": tp,
                "fp": fp,
                "fn": fn,
                "recall": _ratio(tp, tp + fn),
                "precision": _ratio(tp, tp + fp),
            }
        )
    counts = latest_rows(wh, "eval_paint_counts")
    cells = (
        counts.groupby(["station", "segment", "colour"], as_index=False, dropna=False)[
            ["tp", "fp", "fn"]
        ].sum()
        if len(counts)
        else pd.DataFrame(columns=["station", "segment", "colour", "tp", "fp", "fn"])
    )
    return PrecisionRecall(
        by_segment=by_segment,
        by_colour=by_colour,
        segment_colour=cells,
        pooled=pd.DataFrame(pooled, columns=["station", "tp", "fp", "fn", "recall", "precision"]),
    )


# --------------------------------------------------------------------------- traceability


def traceability_trend(wh: Warehouse) -> pd.DataFrame:
    """Per day and station: traceability coverage, re-inspection rate, lineage share.

    Columns as :func:`dashboards.traceability_trend_figure` takes them: ``day``,
    ``station_id``, ``traceability_coverage``, ``reinspection_rate``,
    ``lineage_complete_share`` (shares in [0, 1]; NaN = NA: no truly defective labelled
    capture, no decision, no record), plus ``decided``, ``defective_captures``,
    ``covered_captures``, ``version``.
    """
    trace, lineage = wh.query("traceability"), wh.query("lineage")
    trace = trace.assign(day=_days(trace["day"]))
    lineage = lineage.assign(day=_days(lineage["day"]))[["day", "station", "complete_share"]]
    merged = trace.merge(lineage, on=["day", "station"], how="left")
    return pd.DataFrame(
        {
            "day": merged["day"],
            "station_id": merged["station"],
            "traceability_coverage": merged["coverage"].astype("float64"),
            "reinspection_rate": merged["reinspection_rate"].astype("float64"),
            "lineage_complete_share": merged["complete_share"].astype("float64"),
            "decided": merged["decided"].astype("int64"),
            "defective_captures": merged["defective_captures"].astype("int64"),
            "covered_captures": merged["covered_captures"].astype("int64"),
            "version": merged["version"],
        }
    ).sort_values(["station_id", "day"], ignore_index=True)


# --------------------------------------------------------------------------- dashboards


def _processing(wh: Warehouse, kinds: Mapping[str, str]) -> pd.DataFrame:
    dec = latest_rows(wh, "decisions")
    return pd.DataFrame(
        {
            "day": dec["day"],
            "capture_id": dec["capture_id"],
            "station_id": dec["station_id"],
            "kind": dec["capture_id"].map(kinds).fillna("unknown"),
            "processing_s": dec["processing_s"].astype("float64"),
        }
    )


def _paint_frames(
    wh: Warehouse, archive: Archive, records: pd.DataFrame, captures: pd.DataFrame, limit: int
) -> tuple[pd.DataFrame | None, pd.DataFrame | None, pd.DataFrame | None, list[str]]:
    paint = records[records["kind"] == "deflectometry"]
    if paint.empty:
        return None, None, None, []
    uv = np.array([list(v) for v in paint["part_uv_mm"]], dtype=np.float64).reshape(-1, 2)
    recs = pd.DataFrame(
        {
            "part_id": paint["part_id"].to_numpy(),
            "capture_id": paint["capture_id"].to_numpy(),
            "u_mm": uv[:, 0],
            "v_mm": uv[:, 1],
            "area_mm2": paint["area_mm2"].astype("float64").to_numpy(),
            "confidence": paint["confidence"].astype("float64").to_numpy(),
            "record_id": paint["record_id"].to_numpy(),
        }
    )
    counts = recs["part_id"].value_counts(sort=False)
    parts = [p for p, _ in sorted(counts.items(), key=lambda kv: (-kv[1], kv[0]))[:limit]]
    segments = []
    refs = {r.capture_id: r for r in archive.capture_refs(days=sorted(set(captures["day"])))}
    mapped = captures[captures["part_id"].isin(parts) & captures["valid"].astype(bool)]
    for cid, part in zip(mapped["capture_id"], mapped["part_id"], strict=True):
        try:
            cap = archive.open_capture(refs[cid], check_images=False)
            for seg in cap.meta.segments:
                w, h = cap.segment_size(seg.segment)
                segments.append((part, cid, seg.segment, seg.pixel_to_part_mm, w, h))
        except (CaptureInputError, KeyError):
            continue
    seg_frame = pd.DataFrame(
        segments,
        columns=["part_id", "capture_id", "segment", "pixel_to_part_mm", "width_px", "height_px"],
    )
    truth = wh.read("label_defects")
    truth = truth[truth["kind"] == "deflectometry"].merge(
        captures[["capture_id", "part_id"]], on="capture_id", how="inner"
    )
    tuv = np.array([list(v) for v in truth["part_uv_mm"]], dtype=np.float64).reshape(-1, 2)
    truth_frame = pd.DataFrame(
        {
            "part_id": truth["part_id"].to_numpy(),
            "u_mm": tuv[:, 0],
            "v_mm": tuv[:, 1],
            "size_mm": truth["size_mm"].astype("float64").to_numpy(),
            "defect_id": truth["defect_id"].to_numpy(),
            "type": truth["type"].to_numpy(),
        }
    )
    return recs, (seg_frame if len(seg_frame) else None), truth_frame, parts


def _weld_scenes(archive: Archive, records: Sequence[dict[str, Any]], captures: pd.DataFrame):
    by_capture: dict[str, list[dict[str, Any]]] = {}
    for r in records:
        if r["kind"] == "dual_view_weld":
            by_capture.setdefault(r["capture_id"], []).append(r)
    info = captures.set_index("capture_id")
    scenes = []
    ranked = sorted(by_capture.items(), key=lambda kv: (-len(kv[1]), kv[0]))
    for cid, recs in ranked[:_MAX_WELD_SCENES]:
        if cid not in info.index or not info.at[cid, "cad_id"]:
            continue
        try:
            cad = archive.cad(info.at[cid, "station_id"], info.at[cid, "cad_id"])
        except CaptureInputError:
            continue
        scenes.append(
            WeldScene(
                title=f"{cid} (part {info.at[cid, 'part_id']})",
                mesh_vertices=np.asarray(cad.vertices, dtype=np.float64),
                mesh_faces=np.asarray(cad.faces, dtype=np.int64),
                face_names=tuple(cad.face_names),
                triangle_face=np.asarray(cad.triangle_face, dtype=np.int64),
                records=weld_records_frame(recs),
            )
        )
    return scenes


def dashboard_data(
    wh: Warehouse,
    archive: Archive,
    spc: SpcCharts,
    pr: PrecisionRecall,
    trace: pd.DataFrame,
    *,
    takt_s: Mapping[str, float] = DEFAULT_TAKT_S,
    max_defect_maps: int = 12,
) -> DashboardData:
    """Everything the standard dashboard pages show, from the warehouse and the archive.

    PR tables are those of the paint station with the most labelled samples when there
    are several (the score page shows one table per view).
    """
    captures = wh.read("captures")
    captures["day"] = _days(captures["day"])
    kinds = dict(zip(captures["capture_id"], captures["kind"].fillna("unknown"), strict=True))
    records_table = latest_rows(wh, "records")
    paint_records, paint_segments, paint_truth, parts = _paint_frames(
        wh, archive, records_table, captures, max_defect_maps
    )
    station = (
        max(pr.by_segment, key=lambda st: (len(pr.by_segment[st]), st)) if pr.by_segment else None
    )
    cells = pr.segment_colour
    if station is not None:
        cells = cells[cells["station"] == station]
    return DashboardData(
        spc_results={c.title: {**c.result, "labels": list(c.days)} for c in spc.charts},
        segment_scores=pr.by_segment.get(station) if station else None,
        colour_scores=pr.by_colour.get(station) if station else None,
        segment_colour_counts=(
            cells[["segment", "colour", "tp", "fp", "fn"]].assign(
                colour=cells["colour"].fillna("unknown")
            )
            if len(cells)
            else None
        ),
        traceability=trace if len(trace) else None,
        processing=_processing(wh, kinds),
        takt_s=dict(takt_s),
        paint_records=paint_records,
        paint_segments=paint_segments,
        paint_truth=paint_truth,
        defect_map_parts=parts,
        weld_scenes=_weld_scenes(archive, latest_records(wh), captures),
    )


def selection_table(wh: Warehouse, limit: int = 50) -> pd.DataFrame:
    """The latest labelling proposals of every day and station, best first (a dashboard table)."""
    sel = latest_rows(wh, "retraining_selection")
    if sel.empty:
        return sel
    cols = ["day", "station", "rank", "capture_id", "part_id", "score", "reason"]
    sel = sel.sort_values(["day", "station", "rank"], ascending=[False, True, True])
    return sel[cols].head(limit).reset_index(drop=True)


def selection_page(wh: Warehouse) -> Page | None:
    """A dashboard page listing the latest labelling proposals, or None when there is none."""
    table = selection_table(wh)
    if table.empty:
        return None
    return Page(
        "labelling",
        "Captures to label next",
        tables=[table],
        description="Retraining data selection: the captures of each day most worth labelling "
        "(low confidence, version disagreement, decisions near a threshold, under-represented "
        "colours / classes / segments). The full manifests are under selection/<day>/.",
    )


def dashboard_site(wh: Warehouse, data: DashboardData, *, generated_at: datetime) -> Site:
    """The site: the standard pages, the labelling proposals and the inspection versions."""
    versions = wh.versions()
    extra = [
        selection_page(wh),
        Page(
            "versions",
            "Inspection versions",
            tables=[versions],
            description="Every inspection version in the warehouse (model, configuration, code).",
        ),
    ]
    models = ", ".join(sorted(set(versions["model_version"]))) or "none"
    return Site(
        pages=[*dashboard_pages(data), *(p for p in extra if p is not None)],
        generated_at=generated_at,
        inspection_version=f"linesight {__version__}; {models}",
        date_range=data_date_range(data),
    )
