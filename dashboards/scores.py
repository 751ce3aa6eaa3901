"""Detection-score views: the recall / precision tables and the segment x colour heatmap."""

from __future__ import annotations

import numpy as np
import pandas as pd
import plotly.graph_objects as go

from dashboards._frames import FONT, TEMPLATE, float_column, require_columns
from inspection.metrics.tables import (
    AVERAGE_LABEL,
    COLUMN_HEADERS,
    COUNT_COLUMNS,
    MEAN_F_LABEL,
    RATIO_COLUMNS,
    f_measure,
    format_ratio,
    precision_ratio,
    recall_ratio,
)

__all__ = ["HEATMAP_COLUMNS", "TABLE_COLUMNS", "pr_table_figure", "segment_colour_heatmap"]

TABLE_COLUMNS = (*COUNT_COLUMNS, *RATIO_COLUMNS)
"""Columns :func:`pr_table_figure` needs (besides at least one key column before them)."""

HEATMAP_COLUMNS = ("segment", "colour", *COUNT_COLUMNS)
"""Columns :func:`segment_colour_heatmap` needs."""

_SUMMARY_LABELS = (AVERAGE_LABEL, MEAN_F_LABEL)
_SUMMARY_FILL = "#EEF2F7"
_ROW_FILL = "white"


def pr_table_figure(
    frame: pd.DataFrame, *, title: str | None = None, decimals: int = 2
) -> go.Figure:
    """The recall / precision / F table of ``ScoreTable.to_frame()`` as a plotly table.

    Parameters
    ----------
    frame : DataFrame
        One row per group, then optionally the summary rows (``"Average"``, ``"Mean of
        non-NA F-measure"`` in the first column): key column(s) first (``segment``,
        ``colour``, ``part``), optional descriptive columns (``samples``), then ``tp``,
        ``fp``, ``fn`` (integers, ``<NA>`` in summary rows) and ``recall``, ``precision``,
        ``f_measure`` (float in [0, 1], NaN = NA). Column order is kept.
    title : str, optional
        Figure title.
    decimals : int
        Decimals of the ratios (rounded half up, as the paper prints them).

    Returns
    -------
    plotly.graph_objects.Figure
        One ``Table`` trace. A NA ratio of a group row reads ``"NA"``; a value the summary
        rows do not define (their counts, the mean-of-F row's recall and precision) is
        blank; summary rows are shaded.

    Raises
    ------
    ValueError
        When a required column is missing or a ratio is not numeric.
    """
    require_columns(frame, TABLE_COLUMNS, function="pr_table_figure")
    columns = list(frame.columns)
    if columns.index(COUNT_COLUMNS[0]) == 0:
        raise ValueError(
            "pr_table_figure: frame needs a key column (segment, colour, part) before 'tp'"
        )
    first = frame[columns[0]].astype(object)
    summary = first.isin(_SUMMARY_LABELS).to_numpy()
    cells = []
    for c in columns:
        if c in RATIO_COLUMNS:
            values = float_column(frame, c, function="pr_table_figure")
            text = [
                "" if (s and np.isnan(v)) else format_ratio(v, decimals)
                for v, s in zip(values, summary, strict=True)
            ]
        else:
            text = [
                ("" if s else "NA") if pd.isna(v) else str(v)
                for v, s in zip(frame[c].astype(object), summary, strict=True)
            ]
        cells.append(text)
    fill = [_SUMMARY_FILL if s else _ROW_FILL for s in summary]
    fig = go.Figure(
        go.Table(
            header={
                "values": [f"<b>{COLUMN_HEADERS.get(c, c)}</b>" for c in columns],
                "fill_color": "#DDE4EE",
                "align": ["left"] + ["right"] * (len(columns) - 1),
                "font": {"size": 13},
            },
            cells={
                "values": cells,
                "fill_color": [fill] * len(columns),
                "align": ["left"] + ["right"] * (len(columns) - 1),
                "height": 24,
            },
            columnwidth=[1.8 if c == columns[0] else 1 for c in columns],
        )
    )
    fig.update_layout(
        title=title,
        template=TEMPLATE,
        font=FONT,
        height=(60 if title else 20) + 25 * (len(frame) + 1) + 10,
        margin={"l": 10, "r": 10, "t": 50 if title else 10, "b": 10},
    )
    return fig


def segment_colour_heatmap(
    frame: pd.DataFrame, *, title: str | None = None, decimals: int = 2
) -> go.Figure:
    """F-measure per (segment, part colour) as a heatmap, with the counts in the hover.

    Rows of the same (segment, colour) are pooled (counts summed) before the ratios are
    computed with the paint paper's Eq. 5-7 (:func:`inspection.metrics.tables.recall_ratio`,
    :func:`~inspection.metrics.tables.precision_ratio`,
    :func:`~inspection.metrics.tables.f_measure`).

    Parameters
    ----------
    frame : DataFrame
        Columns ``segment`` (segment number), ``colour`` (part colour, free text), ``tp``,
        ``fp``, ``fn`` (whole counts >= 0).
    title : str, optional
        Figure title.
    decimals : int
        Decimals of the F value printed in each cell.

    Returns
    -------
    plotly.graph_objects.Figure
        One ``Heatmap`` trace: y the segments (ascending), x the colours (in order of first
        appearance), z the F-measure on a fixed 0..1 colour scale. A cell whose F is NA, or
        a (segment, colour) with no row, is blank (``None``); its hover still gives the
        counts and which ratio is NA.

    Raises
    ------
    ValueError
        When a required column is missing, a count is not a whole number >= 0, or the
        frame is empty.
    """
    require_columns(frame, HEATMAP_COLUMNS, function="segment_colour_heatmap")
    if frame.empty:
        raise ValueError("segment_colour_heatmap: frame has no rows")
    counts = frame[list(HEATMAP_COLUMNS)].copy()
    for c in COUNT_COLUMNS:
        values = float_column(frame, c, function="segment_colour_heatmap")
        if (
            not np.all(np.isfinite(values))
            or np.any(values < 0)
            or np.any(values != np.round(values))
        ):
            raise ValueError(f"segment_colour_heatmap: column {c!r} must hold whole counts >= 0")
        counts[c] = values.astype(np.int64)
    counts["colour"] = counts["colour"].astype(str)
    pooled = counts.groupby(["segment", "colour"], sort=False, as_index=False)[
        list(COUNT_COLUMNS)
    ].sum()
    segments = sorted(pooled["segment"].unique().tolist())
    colours = list(dict.fromkeys(pooled["colour"]))
    tp, fp, fn = (pooled[c].to_numpy() for c in COUNT_COLUMNS)
    recall = recall_ratio(tp, fn)
    precision = precision_ratio(tp, fp)
    f = f_measure(precision, recall)

    z: list[list[float | None]] = [[None] * len(colours) for _ in segments]
    text = [[""] * len(colours) for _ in segments]
    hover = [[f"segment {s}, {c}<br>no inspections" for c in colours] for s in segments]
    row_of = {s: i for i, s in enumerate(segments)}
    col_of = {c: j for j, c in enumerate(colours)}
    for k, (s, c) in enumerate(zip(pooled["segment"], pooled["colour"], strict=True)):
        i, j = row_of[s], col_of[c]
        if np.isfinite(f[k]):
            z[i][j] = float(f[k])
            text[i][j] = format_ratio(f[k], decimals)
        hover[i][j] = (
            f"segment {s}, {c}<br>F {format_ratio(f[k], decimals)} "
            f"(recall {format_ratio(recall[k], decimals)}, precision {format_ratio(precision[k], decimals)})"
            f"<br>TP {tp[k]}, FP {fp[k]}, FN {fn[k]}"
        )
    fig = go.Figure(
        go.Heatmap(
            z=z,
            x=colours,
            y=[str(s) for s in segments],
            text=text,
            texttemplate="%{text}",
            hovertext=hover,
            hovertemplate="%{hovertext}<extra></extra>",
            zmin=0.0,
            zmax=1.0,
            colorscale="Viridis",
            colorbar={"title": {"text": "F-measure"}},
            xgap=2,
            ygap=2,
        )
    )
    fig.update_layout(
        title=title,
        template=TEMPLATE,
        font=FONT,
        xaxis={"title": {"text": "part colour"}, "type": "category", "side": "top"},
        yaxis={"title": {"text": "segment"}, "type": "category", "autorange": "reversed"},
        height=max(300, 120 + 28 * len(segments)),
        margin={"l": 70, "r": 20, "t": 110 if title else 70, "b": 20},
    )
    return fig
