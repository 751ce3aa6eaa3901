"""The standard pages of the site, from the frames the warehouse (or the demo) provides."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from dashboards.defect_map import defect_map_figure
from dashboards.html import Page
from dashboards.scores import pr_table_figure, segment_colour_heatmap
from dashboards.spc import spc_chart_figure
from dashboards.trends import processing_time_figure, traceability_trend_figure
from dashboards.weld3d import weld_3d_figure

__all__ = ["DashboardData", "WeldScene", "dashboard_pages", "data_date_range"]


@dataclass(frozen=True)
class WeldScene:
    """One module's CAD mesh and the weld records to show on it.

    Attributes
    ----------
    title : str
        Figure title (e.g. the capture or part id).
    mesh_vertices : (V, 3) float64
        mm, module frame.
    mesh_faces : (F, 3) int64
        Triangles.
    face_names : tuple of str
        CAD face names.
    triangle_face : (F,) int64
        Face index per triangle.
    records : DataFrame
        Weld records, see :func:`dashboards.weld3d.weld_records_frame`.
    """

    title: str
    mesh_vertices: np.ndarray
    mesh_faces: np.ndarray
    face_names: tuple[str, ...]
    triangle_face: np.ndarray
    records: pd.DataFrame


@dataclass(frozen=True)
class DashboardData:
    """Everything the standard pages show; a page whose data is None (or empty) is left out.

    Attributes
    ----------
    spc_results : mapping of str to dict
        Chart title -> ``linesight.spc/1`` document (``ChartResult.to_dict()``).
    segment_scores, colour_scores : DataFrame or None
        ``ScoreTable.to_frame()`` per segment and per part colour.
    segment_colour_counts : DataFrame or None
        ``segment``, ``colour``, ``tp``, ``fp``, ``fn``.
    traceability : DataFrame or None
        See :func:`dashboards.trends.traceability_trend_figure`.
    processing : DataFrame or None
        See :func:`dashboards.trends.processing_time_figure`.
    takt_s : mapping of str to float
        Takt (or cycle) per station kind, s.
    paint_records, paint_segments, paint_truth : DataFrame or None
        See :func:`dashboards.defect_map.defect_map_figure`.
    defect_map_parts : sequence of str
        Parts to map; empty: the parts with the most records (see ``dashboard_pages``).
    weld_scenes : sequence of WeldScene
        3-D weld views.
    """

    spc_results: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    segment_scores: pd.DataFrame | None = None
    colour_scores: pd.DataFrame | None = None
    segment_colour_counts: pd.DataFrame | None = None
    traceability: pd.DataFrame | None = None
    processing: pd.DataFrame | None = None
    takt_s: Mapping[str, float] = field(default_factory=dict)
    paint_records: pd.DataFrame | None = None
    paint_segments: pd.DataFrame | None = None
    paint_truth: pd.DataFrame | None = None
    defect_map_parts: Sequence[str] = ()
    weld_scenes: Sequence[WeldScene] = ()


def _present(frame: pd.DataFrame | None) -> bool:
    return frame is not None and not frame.empty


def data_date_range(data: DashboardData) -> tuple[str, str] | None:
    """First and last ``day`` (``YYYY-MM-DD``) of the dated frames, or None when there is none."""
    days: list[str] = []
    for frame in (data.traceability, data.processing):
        if _present(frame) and "day" in frame.columns:
            d = pd.to_datetime(frame["day"], utc=True, format="mixed").dt.strftime("%Y-%m-%d")
            days += [d.min(), d.max()]
    return (min(days), max(days)) if days else None


def _parts_to_map(data: DashboardData, limit: int) -> tuple[list[str], int]:
    if data.defect_map_parts:
        return [str(p) for p in data.defect_map_parts], 0
    counts = data.paint_records["part_id"].astype(str).value_counts(sort=False)
    ranked = sorted(counts.items(), key=lambda kv: (-kv[1], kv[0]))
    return [p for p, _ in ranked[:limit]], max(0, len(ranked) - limit)


def dashboard_pages(data: DashboardData, *, max_defect_maps: int = 12) -> list[Page]:
    """The standard pages, in overview order: SPC, scores, traceability, processing time,
    paint defect maps, weld 3-D; each only when its data is present.

    Parameters
    ----------
    data : DashboardData
    max_defect_maps : int
        When ``data.defect_map_parts`` is empty, map this many parts, those with the most
        records first (ties by part id); the page says how many were left out.

    Returns
    -------
    list of Page
    """
    pages: list[Page] = []
    if data.spc_results:
        pages.append(
            Page(
                "spc",
                "SPC charts",
                [spc_chart_figure(result, title=name) for name, result in data.spc_results.items()],
                description="Control charts with their centre lines and control limits; red diamonds "
                "are points that broke a run rule (hover for the rules).",
            )
        )
    score_figs = []
    if _present(data.segment_scores):
        score_figs.append(pr_table_figure(data.segment_scores, title="Detection by segment"))
    if _present(data.colour_scores):
        score_figs.append(pr_table_figure(data.colour_scores, title="Detection by part colour"))
    if _present(data.segment_colour_counts):
        score_figs.append(
            segment_colour_heatmap(
                data.segment_colour_counts, title="F-measure by segment and colour"
            )
        )
    if score_figs:
        pages.append(
            Page(
                "scores",
                "Detection scores",
                score_figs,
                description="Recall, precision and F-measure against the labels (metrics-v1), per "
                "segment and per part colour; NA where a ratio has no denominator.",
            )
        )
    if _present(data.traceability):
        pages.append(
            Page(
                "traceability",
                "Traceability and re-inspection",
                [traceability_trend_figure(data.traceability)],
                description="Per day and station: share of defective parts with a matching record, "
                "share of captures decided NOK, share of records with complete lineage.",
            )
        )
    if _present(data.processing):
        pages.append(
            Page(
                "processing",
                "Processing time against takt",
                [processing_time_figure(data.processing, data.takt_s)],
                description="Processing time per capture by day and station; the dashed line is the "
                "takt (or cycle) of the station kind, red crosses the captures over it.",
            )
        )
    if _present(data.paint_records):
        parts, left_out = _parts_to_map(data, max_defect_maps)
        figs = [
            defect_map_figure(
                data.paint_records,
                part_id=p,
                segments_frame=data.paint_segments,
                truth_frame=data.paint_truth,
            )
            for p in parts
        ]
        note = f" {left_out} more part(s) with records are not shown." if left_out else ""
        pages.append(
            Page(
                "defect-maps",
                "Paint defect maps",
                figs,
                description="Each part's defects on its unrolled (u, v) surface, per capture, with the "
                "segment footprints; colour is confidence, size the defect area." + note,
            )
        )
    if data.weld_scenes:
        pages.append(
            Page(
                "weld-3d",
                "Weld defects in 3-D",
                [
                    weld_3d_figure(
                        s.mesh_vertices,
                        s.mesh_faces,
                        s.face_names,
                        s.triangle_face,
                        s.records,
                        title=s.title,
                    )
                    for s in data.weld_scenes
                ],
                description="The module's CAD mesh with each reconstructed defect curve and the tube "
                "of radius bound95_mm that holds the true curve with 95 % confidence.",
            )
        )
    return pages
