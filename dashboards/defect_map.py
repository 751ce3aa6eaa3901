"""Defect map of one painted part on its unrolled (u, v) surface."""

from __future__ import annotations

import numpy as np
import pandas as pd
import plotly.graph_objects as go

from dashboards._frames import FONT, TEMPLATE, TRUTH_COLOUR, float_column, require_columns
from inspection.paint.merge import pixel_to_part

__all__ = [
    "RECORD_COLUMNS",
    "SEGMENT_COLUMNS",
    "TRUTH_COLUMNS",
    "defect_map_figure",
    "segment_footprint",
]

RECORD_COLUMNS = ("part_id", "capture_id", "u_mm", "v_mm", "area_mm2", "confidence", "record_id")
"""Columns of the paint records frame (one row per records-v1 deflectometry record)."""

SEGMENT_COLUMNS = ("part_id", "capture_id", "segment", "pixel_to_part_mm", "width_px", "height_px")
"""Columns of the optional segments frame (one row per segment of a capture)."""

TRUTH_COLUMNS = ("part_id", "u_mm", "v_mm")
"""Columns the optional truth frame needs (``size_mm``, ``defect_id``, ``type`` are used when present)."""

_CAPTURE_SYMBOLS = ("circle", "square", "diamond", "triangle-up", "pentagon", "hexagon", "star")


def segment_footprint(pixel_to_part_mm: object, width_px: int, height_px: int) -> np.ndarray:
    """Outline of a segment image on the part surface.

    Parameters
    ----------
    pixel_to_part_mm : array_like of shape (2, 3)
        archive-v1 affine from segment pixel ``[x, y, 1]`` to part ``[u, v]`` in mm.
    width_px, height_px : int
        Image size in pixels (> 0).

    Returns
    -------
    (5, 2) float64
        ``(u, v)`` in mm of the image's outer corners (pixel edges at -0.5 and size - 0.5,
        as archive-v1 puts the origin at the centre of the top-left pixel), top-left,
        top-right, bottom-right, bottom-left, and top-left again to close the polygon.
        The affine is applied by :func:`inspection.paint.merge.pixel_to_part`, the same
        map the records were made with.
    """
    a = np.asarray(pixel_to_part_mm, dtype=np.float64)
    if a.shape != (2, 3) or not np.all(np.isfinite(a)):
        raise ValueError(f"pixel_to_part_mm must be a finite 2x3 affine, got shape {a.shape}")
    if width_px <= 0 or height_px <= 0:
        raise ValueError(f"image size must be positive, got {width_px} x {height_px} px")
    x0, y0, x1, y1 = -0.5, -0.5, width_px - 0.5, height_px - 0.5
    corners = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1], [x0, y0]], dtype=np.float64)
    return pixel_to_part(corners, a)


def _footprints(segments: pd.DataFrame, part_id: str) -> list[tuple[int, np.ndarray]]:
    rows = segments[segments["part_id"].astype(str) == part_id]
    seen: dict[tuple, tuple[int, np.ndarray]] = {}
    for k, rec in enumerate(rows.itertuples(index=False)):
        try:
            outline = segment_footprint(rec.pixel_to_part_mm, int(rec.width_px), int(rec.height_px))
        except (TypeError, ValueError) as exc:
            raise ValueError(
                f"defect_map_figure: segments_frame row {k} (capture {rec.capture_id}, "
                f"segment {rec.segment}): {exc}"
            ) from None
        key = (int(rec.segment), *np.round(outline, 2).ravel().tolist())
        seen.setdefault(key, (int(rec.segment), outline))  # same footprint in every capture: once
    return sorted(seen.values(), key=lambda s: s[0])


def defect_map_figure(
    records_frame: pd.DataFrame,
    *,
    part_id: str,
    segments_frame: pd.DataFrame | None = None,
    truth_frame: pd.DataFrame | None = None,
    title: str | None = None,
) -> go.Figure:
    """Where on one part its paint defects were found, per capture, on the (u, v) surface.

    Parameters
    ----------
    records_frame : DataFrame
        Deflectometry records (records-v1), any number of parts: ``part_id``,
        ``capture_id``, ``u_mm``, ``v_mm`` (the record's ``part_uv_mm``, mm, the part's
        unrolled surface), ``area_mm2``, ``confidence`` (0..1) and ``record_id``.
    part_id : str
        The part to map; all its captures (re-inspection, rework) are shown.
    segments_frame : DataFrame, optional
        Segment footprints: ``part_id``, ``capture_id``, ``segment``,
        ``pixel_to_part_mm`` (a 2x3 nested list or array per row, archive-v1) and
        ``width_px``, ``height_px`` (the segment image size). Drawn as outlines.
    truth_frame : DataFrame, optional
        Ground-truth defects (labels-v1): ``part_id``, ``u_mm``, ``v_mm`` and, when
        present, ``size_mm``, ``defect_id``, ``type``. Drawn as black open circles.
    title : str, optional
        Figure title; default ``"Defect map, part <part_id>"``.

    Returns
    -------
    plotly.graph_objects.Figure
        Traces, in order: one filled outline per segment footprint (``meta``
        ``{"role": "segment", "segment": n}``), the truth defects (``"truth"``), then one
        marker trace per capture (``"records"``, ``"capture_id"``): marker colour is the
        confidence on a shared 0..1 scale, marker size grows with the defect area, hover
        gives the record id. Axes in mm at equal scale, v growing downward as in the
        segment images.

    Raises
    ------
    ValueError
        When a required column is missing, a value is not numeric, a footprint is not a
        valid affine and size, or ``part_id`` is in none of the frames.
    """
    fn = "defect_map_figure"
    require_columns(records_frame, RECORD_COLUMNS, function=fn, name="records_frame")
    if segments_frame is not None:
        require_columns(segments_frame, SEGMENT_COLUMNS, function=fn, name="segments_frame")
    if truth_frame is not None:
        require_columns(truth_frame, TRUTH_COLUMNS, function=fn, name="truth_frame")
    part_id = str(part_id)
    records = records_frame[records_frame["part_id"].astype(str) == part_id]
    truth = (
        None if truth_frame is None else truth_frame[truth_frame["part_id"].astype(str) == part_id]
    )
    footprints = [] if segments_frame is None else _footprints(segments_frame, part_id)
    if records.empty and not footprints and (truth is None or truth.empty):
        known = sorted(set(records_frame["part_id"].astype(str)))[:10]
        raise ValueError(
            f"{fn}: part {part_id!r} is in none of the frames; parts with records: {known}"
        )

    fig = go.Figure()
    for segment, outline in footprints:
        fig.add_trace(
            go.Scatter(
                x=outline[:, 0],
                y=outline[:, 1],
                mode="lines",
                fill="toself",
                fillcolor="rgba(0, 114, 178, 0.06)",
                line={"color": "rgba(0, 114, 178, 0.5)", "width": 1},
                name=f"segment {segment}",
                legendgroup="segments",
                showlegend=False,
                hoverinfo="name",
                meta={"role": "segment", "segment": segment},
            )
        )
        centre = outline[:4].mean(axis=0)
        fig.add_annotation(
            x=centre[0],
            y=centre[1],
            text=f"seg {segment}",
            showarrow=False,
            font={"size": 10, "color": "#0072B2"},
        )
    if truth is not None and not truth.empty:
        u = float_column(truth, "u_mm", function=fn, name="truth_frame")
        v = float_column(truth, "v_mm", function=fn, name="truth_frame")
        labels = []
        for rec in truth.to_dict("records"):
            parts = [str(rec.get("defect_id", "truth defect"))]
            if "type" in rec:
                parts.append(str(rec["type"]))
            if "size_mm" in rec and pd.notna(rec["size_mm"]):
                parts.append(f"{float(rec['size_mm']):.1f} mm")
            labels.append(", ".join(parts))
        fig.add_trace(
            go.Scatter(
                x=u,
                y=v,
                mode="markers",
                name="truth",
                marker={
                    "symbol": "circle-open",
                    "size": 16,
                    "color": TRUTH_COLOUR,
                    "line": {"width": 1.5},
                },
                text=labels,
                hovertemplate="%{text}<br>u %{x:.1f} mm, v %{y:.1f} mm<extra>truth</extra>",
                meta={"role": "truth"},
            )
        )
    for k, (capture, group) in enumerate(
        records.groupby(records["capture_id"].astype(str), sort=True)
    ):
        u = float_column(group, "u_mm", function=fn, name="records_frame")
        v = float_column(group, "v_mm", function=fn, name="records_frame")
        area = float_column(group, "area_mm2", function=fn, name="records_frame")
        confidence = float_column(group, "confidence", function=fn, name="records_frame")
        diameter = 2.0 * np.sqrt(np.clip(area, 0.0, None) / np.pi)  # equivalent circle, mm
        fig.add_trace(
            go.Scatter(
                x=u,
                y=v,
                mode="markers",
                name=f"capture {capture}",
                marker={
                    "symbol": _CAPTURE_SYMBOLS[k % len(_CAPTURE_SYMBOLS)],
                    "size": np.clip(7.0 + 3.0 * np.nan_to_num(diameter), 7.0, 30.0),
                    "color": confidence,
                    "coloraxis": "coloraxis",
                    "line": {"color": "white", "width": 0.5},
                },
                customdata=np.column_stack([group["record_id"].astype(str), area, confidence]),
                hovertemplate=(
                    "%{customdata[0]}<br>u %{x:.1f} mm, v %{y:.1f} mm<br>"
                    "area %{customdata[1]:.2f} mm²<br>confidence %{customdata[2]:.2f}"
                    f"<extra>{capture}</extra>"
                ),
                meta={"role": "records", "capture_id": capture},
            )
        )
    if records.empty:
        fig.add_annotation(
            text="no defect recorded on this part",
            xref="paper",
            yref="paper",
            x=0.5,
            y=1.02,
            showarrow=False,
        )
    fig.update_layout(
        title=title or f"Defect map, part {part_id}",
        template=TEMPLATE,
        font=FONT,
        xaxis={"title": {"text": "u (mm)"}, "constrain": "domain"},
        yaxis={
            "title": {"text": "v (mm)"},
            "autorange": "reversed",
            "scaleanchor": "x",
            "scaleratio": 1,
        },
        coloraxis={
            "colorscale": "Plasma",
            "cmin": 0.0,
            "cmax": 1.0,
            "colorbar": {"title": {"text": "confidence"}},
        },
        legend={"orientation": "h", "y": -0.15},
        height=560,
        margin={"l": 60, "r": 20, "t": 70, "b": 60},
    )
    return fig
