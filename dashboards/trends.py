"""Daily trends: traceability and re-inspection per station, processing time against takt."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import pandas as pd
import plotly.graph_objects as go
from plotly.subplots import make_subplots

from dashboards._frames import (
    FLAG_COLOUR,
    FONT,
    SERIES_COLOURS,
    TAKT_COLOUR,
    TEMPLATE,
    day_column,
    float_column,
    require_columns,
    share_column,
)

__all__ = [
    "KIND_TITLES",
    "PROCESSING_COLUMNS",
    "TRACEABILITY_COLUMNS",
    "processing_time_figure",
    "traceability_trend_figure",
]

TRACEABILITY_COLUMNS = (
    "day",
    "station_id",
    "traceability_coverage",
    "reinspection_rate",
    "lineage_complete_share",
)
"""Columns :func:`traceability_trend_figure` needs."""

PROCESSING_COLUMNS = ("day", "capture_id", "station_id", "kind", "processing_s")
"""Columns :func:`processing_time_figure` needs."""

KIND_TITLES: Mapping[str, str] = {
    "deflectometry": "Paint (deflectometry)",
    "dual_view_weld": "Weld (dual view)",
}
"""Subplot title of each station kind of archive-v1."""

_SHARES = (
    ("traceability_coverage", "Traceability coverage: defective parts with a matched record"),
    ("reinspection_rate", "Re-inspection rate: decided captures decided NOK"),
    ("lineage_complete_share", "Lineage complete: share of records with their full lineage"),
)


def _colour(i: int) -> str:
    return SERIES_COLOURS[i % len(SERIES_COLOURS)]


def traceability_trend_figure(frame: pd.DataFrame, *, title: str | None = None) -> go.Figure:
    """Traceability coverage, re-inspection rate and lineage completeness per day and station.

    The shares are those of metrics-v1 ("Decisions and traceability"), computed upstream
    (warehouse) per day and station; this figure only plots them.

    Parameters
    ----------
    frame : DataFrame
        One row per (day, station): ``day`` (date, timestamp or ``YYYY-MM-DD``),
        ``station_id`` (str), and the shares in [0, 1] (NaN = NA, e.g. no defective part
        that day): ``traceability_coverage``, ``reinspection_rate``,
        ``lineage_complete_share``.
    title : str, optional
        Figure title.

    Returns
    -------
    plotly.graph_objects.Figure
        Three subplots sharing the day axis, one per share, one line per station in
        each (NA days are gaps); y axes in percent from 0 to 100 %. Trace ``meta`` is
        ``{"metric": column, "station_id": id}``.

    Raises
    ------
    ValueError
        When a required column is missing, a day is not a date, a share is outside
        [0, 1] or a (day, station) appears twice.
    """
    fn = "traceability_trend_figure"
    require_columns(frame, TRACEABILITY_COLUMNS, function=fn)
    data = pd.DataFrame(
        {"day": day_column(frame, function=fn), "station_id": frame["station_id"].astype(str)}
    )
    for column, _ in _SHARES:
        data[column] = share_column(frame, column, function=fn)
    dup = data.duplicated(["day", "station_id"])
    if dup.any():
        day, station = data.loc[dup, ["day", "station_id"]].iloc[0]
        raise ValueError(f"{fn}: frame has two rows for day {day}, station {station}")
    data = data.sort_values(["station_id", "day"])
    stations = list(dict.fromkeys(sorted(data["station_id"])))
    fig = make_subplots(
        rows=len(_SHARES),
        cols=1,
        shared_xaxes=True,
        vertical_spacing=0.07,
        subplot_titles=[t for _, t in _SHARES],
    )
    for row, (column, _) in enumerate(_SHARES, start=1):
        for i, station in enumerate(stations):
            rows = data[data["station_id"] == station]
            fig.add_trace(
                go.Scatter(
                    x=rows["day"],
                    y=[None if np.isnan(v) else v for v in rows[column]],
                    mode="lines+markers",
                    name=station,
                    line={"color": _colour(i), "width": 1.8},
                    marker={"size": 6},
                    legendgroup=station,
                    showlegend=row == 1,
                    hovertemplate="%{x}<br>%{y:.1%}<extra>" + station + "</extra>",
                    meta={"metric": column, "station_id": station},
                ),
                row=row,
                col=1,
            )
        fig.update_yaxes(tickformat=".0%", range=[0, 1.05], row=row, col=1)
    fig.update_xaxes(type="category", categoryorder="category ascending")
    fig.update_layout(
        title=title,
        template=TEMPLATE,
        font=FONT,
        height=760,
        hovermode="x unified",
        margin={"l": 60, "r": 20, "t": 80 if title else 40, "b": 40},
        legend={"title": {"text": "station"}},
    )
    return fig


def _takt_of(kinds: list[str], takt_s: float | Mapping[str, float]) -> dict[str, float]:
    if isinstance(takt_s, Mapping):
        missing = [k for k in kinds if k not in takt_s]
        if missing:
            raise ValueError(
                f"processing_time_figure: takt_s has no takt for kind(s) {missing}; it has {sorted(takt_s)}"
            )
        takt = {k: float(takt_s[k]) for k in kinds}
    else:
        takt = dict.fromkeys(kinds, float(takt_s))
    bad = {k: v for k, v in takt.items() if not np.isfinite(v) or v <= 0}
    if bad:
        raise ValueError(
            f"processing_time_figure: takt must be a positive number of seconds, got {bad}"
        )
    return takt


def processing_time_figure(
    frame: pd.DataFrame,
    takt_s: float | Mapping[str, float],
    *,
    title: str | None = None,
) -> go.Figure:
    """Processing time per capture, per day and station, against the line's takt.

    Parameters
    ----------
    frame : DataFrame
        One row per inspected capture: ``day``, ``capture_id``, ``station_id``, ``kind``
        (``deflectometry`` or ``dual_view_weld``, or any other station kind) and
        ``processing_s`` (seconds, finite, >= 0; from ``decisions.jsonl``).
    takt_s : float or mapping of kind to float
        The time available per part, in s: one number for every kind, or one per kind
        (e.g. ``{"deflectometry": 45.0, "dual_view_weld": 6.0}``: paint per part against
        its cycle, weld against the 6 s takt).
    title : str, optional
        Figure title.

    Returns
    -------
    plotly.graph_objects.Figure
        One subplot per kind: per station, a box per day (``meta`` ``{"kind", "station_id",
        "role": "box"}``), the captures over takt as red markers with their capture id
        (``role`` ``"over_takt"``), and the takt as a dashed horizontal line across the
        subplot (a layout shape, its annotation giving the takt and the share over it).

    Raises
    ------
    ValueError
        When a required column is missing, a time is negative or not finite, a day is
        not a date, or a kind has no takt.
    """
    fn = "processing_time_figure"
    require_columns(frame, PROCESSING_COLUMNS, function=fn)
    if frame.empty:
        raise ValueError(f"{fn}: frame has no rows")
    seconds = float_column(frame, "processing_s", function=fn)
    if not np.all(np.isfinite(seconds)) or np.any(seconds < 0):
        raise ValueError(f"{fn}: column 'processing_s' must hold finite times >= 0 s")
    data = pd.DataFrame(
        {
            "day": day_column(frame, function=fn).to_numpy(),
            "capture_id": frame["capture_id"].astype(str).to_numpy(),
            "station_id": frame["station_id"].astype(str).to_numpy(),
            "kind": frame["kind"].astype(str).to_numpy(),
            "processing_s": seconds,
        }
    ).sort_values(["kind", "station_id", "day"], kind="stable")
    kinds = list(dict.fromkeys(sorted(data["kind"])))
    takt = _takt_of(kinds, takt_s)
    fig = make_subplots(
        rows=len(kinds),
        cols=1,
        vertical_spacing=0.12,
        subplot_titles=[KIND_TITLES.get(k, k) for k in kinds],
    )
    station_colour = {s: _colour(i) for i, s in enumerate(sorted(data["station_id"].unique()))}
    for row, kind in enumerate(kinds, start=1):
        rows = data[data["kind"] == kind]
        for station, group in rows.groupby("station_id", sort=True):
            fig.add_trace(
                go.Box(
                    x=group["day"],
                    y=group["processing_s"],
                    name=station,
                    marker={"color": station_colour[station]},
                    boxpoints=False,
                    legendgroup=station,
                    offsetgroup=station,
                    hovertemplate="%{x}<br>%{y:.2f} s<extra>" + station + "</extra>",
                    meta={"kind": kind, "station_id": station, "role": "box"},
                ),
                row=row,
                col=1,
            )
        over = rows[rows["processing_s"] > takt[kind]]
        if not over.empty:
            fig.add_trace(
                go.Scatter(
                    x=over["day"],
                    y=over["processing_s"],
                    mode="markers",
                    name="over takt",
                    marker={"color": FLAG_COLOUR, "symbol": "x", "size": 8},
                    text=over["capture_id"] + " (" + over["station_id"] + ")",
                    hovertemplate="%{text}<br>%{x}<br>%{y:.2f} s<extra>over takt</extra>",
                    legendgroup="over_takt",
                    meta={"kind": kind, "role": "over_takt"},
                ),
                row=row,
                col=1,
            )
        share = len(over) / len(rows)
        fig.add_hline(
            y=takt[kind],
            line={"color": TAKT_COLOUR, "dash": "dash", "width": 2},
            annotation_text=f"takt {takt[kind]:g} s; {len(over)} of {len(rows)} over ({share:.1%})",
            annotation_position="top left",
            row=row,
            col=1,
        )
        fig.update_yaxes(title_text="processing time (s)", rangemode="tozero", row=row, col=1)
        fig.update_xaxes(type="category", categoryorder="category ascending", row=row, col=1)
    # One legend entry per station and one for "over takt".
    seen: set[str] = set()
    for trace in fig.data:
        group = trace.legendgroup
        trace.showlegend = group not in seen
        seen.add(group)
    fig.update_layout(
        title=title,
        template=TEMPLATE,
        font=FONT,
        boxmode="group",
        height=140 + 340 * len(kinds),
        margin={"l": 60, "r": 20, "t": 80 if title else 40, "b": 40},
    )
    return fig
