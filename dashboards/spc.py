"""Control chart figure from a ``linesight.spc/1`` result (``ChartResult.to_dict()``)."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import plotly.graph_objects as go
from plotly.subplots import make_subplots

from dashboards._frames import (
    CENTER_COLOUR,
    EXCLUDED_COLOUR,
    FLAG_COLOUR,
    FONT,
    LIMIT_COLOUR,
    STATISTIC_COLOUR,
    TEMPLATE,
    nan_to_none,
)
from inspection.spc import RULE_SETS, SCHEMA

__all__ = ["PANEL_TITLES", "spc_chart_figure"]

PANEL_TITLES: Mapping[str, str] = {
    "p": "p: fraction nonconforming",
    "np": "np: number nonconforming",
    "c": "c: nonconformities per unit",
    "u": "u: nonconformities per unit",
    "i": "Individuals",
    "mr": "Moving range",
    "xbar": "X-bar: subgroup mean",
    "r": "R: subgroup range",
    "s": "S: subgroup standard deviation",
    "ewma": "EWMA",
    "cusum_upper": "CUSUM upper arm C+",
    "cusum_lower": "CUSUM lower arm C-",
}
"""Subplot title of each panel name of ``linesight.spc/1``."""

_RULE_TEXT = {rule.name: rule.description for rules in RULE_SETS.values() for rule in rules}
_PANEL_FIELDS = ("name", "statistic", "center", "lcl", "ucl")


def _series(panel: Mapping[str, Any], key: str, n: int, where: str) -> np.ndarray:
    values = panel[key]
    if not isinstance(values, Sequence) or isinstance(values, str) or len(values) != n:
        got = len(values) if isinstance(values, Sequence) else type(values).__name__
        raise ValueError(
            f"spc_chart_figure: {where}.{key} must be a list of {n} numbers, got {got}"
        )
    try:
        return np.array([math.nan if v is None else float(v) for v in values], dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"spc_chart_figure: {where}.{key} must hold numbers or null") from None


def _flagged(panel: Mapping[str, Any], n: int, where: str) -> dict[int, list[str]]:
    """1-based ``flagged`` entries -> 0-based index -> rule names."""
    out: dict[int, list[str]] = {}
    for entry in panel.get("flagged", []):
        point = entry.get("point") if isinstance(entry, Mapping) else None
        if not isinstance(point, int) or not 1 <= point <= n:
            raise ValueError(
                f"spc_chart_figure: {where}.flagged has point {point!r}; points are numbered 1..{n}"
            )
        out[point - 1] = [str(r) for r in entry.get("rules", [])]
    return out


def _check_result(result: Any) -> tuple[int, list[Mapping[str, Any]]]:
    if not isinstance(result, Mapping) or result.get("schema") != SCHEMA:
        raise ValueError(f"spc_chart_figure: result is not a {SCHEMA} document (field 'schema')")
    panels = result.get("panels")
    if not isinstance(panels, Sequence) or not panels:
        raise ValueError("spc_chart_figure: result.panels must be a non-empty list")
    n = result.get("n_points")
    if not isinstance(n, int) or n < 1:
        raise ValueError(f"spc_chart_figure: result.n_points must be a positive integer, got {n!r}")
    for k, panel in enumerate(panels):
        missing = [f for f in _PANEL_FIELDS if not isinstance(panel, Mapping) or f not in panel]
        if missing:
            raise ValueError(
                f"spc_chart_figure: result.panels[{k}] is missing {missing}; "
                f"required: {list(_PANEL_FIELDS)}"
            )
    return n, list(panels)


def _rule_lines(rules: Sequence[str]) -> str:
    return "<br>".join(
        f"{r}: {_RULE_TEXT[r.split(':')[-1]]}" if r.split(":")[-1] in _RULE_TEXT else r
        for r in rules
    )


def spc_chart_figure(
    result: Mapping[str, Any],
    *,
    labels: Sequence[str] | None = None,
    title: str | None = None,
    height_per_panel: int = 300,
) -> go.Figure:
    """A control chart: statistic, centre line, limits and flagged points, one subplot per panel.

    Parameters
    ----------
    result : mapping
        A ``linesight.spc/1`` document, as made by ``ChartResult.to_dict()`` or written by
        ``linesight spc``: ``n_points``, ``panels`` (each with ``name``, ``statistic``,
        ``center``, ``lcl``, ``ucl`` as lists of ``n_points`` numbers or null, and
        ``flagged`` as ``[{"point": 1-based, "rules": [...]}]``), optionally ``chart``,
        ``phase``, ``rules``, ``excluded`` (1-based) and ``labels``.
    labels : sequence of str, optional
        Label of each point for the x axis (a day, a shift); default ``result["labels"]``
        when present, else the point numbers 1..n.
    title : str, optional
        Figure title; default names the chart, its phase and rule set.
    height_per_panel : int
        Height of each subplot in px.

    Returns
    -------
    plotly.graph_objects.Figure
        Per panel, in this order: the statistic (lines+markers), the centre line, the
        UCL and LCL (dashed step lines, ``hvh``, so per-point limits show as steps; a null
        limit is a gap, e.g. a CUSUM arm's lower side), then, when any, the points
        excluded from the Phase I estimate (grey open circles) and the flagged points (red
        markers whose hover lists the rules broken). Trace ``meta`` holds
        ``{"panel": name, "role": ...}`` with role one of ``statistic``, ``center``,
        ``ucl``, ``lcl``, ``excluded``, ``flagged``.

    Raises
    ------
    ValueError
        When ``result`` is not a ``linesight.spc/1`` document, a panel lacks a field or a
        series has the wrong length, a flagged point is out of range, or ``labels`` has
        the wrong length.
    """
    n, panels = _check_result(result)
    if labels is None:
        labels = result.get("labels")
    if labels is not None:
        labels = [str(v) for v in labels]
        if len(labels) != n:
            raise ValueError(f"spc_chart_figure: {len(labels)} labels for {n} points")
    x = np.arange(1, n + 1)
    point_text = labels if labels is not None else [f"point {i}" for i in x]
    excluded = {
        int(p) - 1 for p in result.get("excluded", []) if isinstance(p, int) and 1 <= p <= n
    }

    titles = [PANEL_TITLES.get(str(p["name"]), str(p["name"])) for p in panels]
    fig = make_subplots(
        rows=len(panels), cols=1, shared_xaxes=True, subplot_titles=titles, vertical_spacing=0.08
    )
    flag_legend = True
    for row, panel in enumerate(panels, start=1):
        name = str(panel["name"])
        where = f"result.panels[{row - 1}]"
        stat, center, lcl, ucl = (
            _series(panel, k, n, where) for k in ("statistic", "center", "lcl", "ucl")
        )
        first = row == 1

        def meta(role: str, name: str = name) -> dict[str, str]:
            return {"panel": name, "role": role}

        fig.add_trace(
            go.Scatter(
                x=x,
                y=nan_to_none(stat),
                mode="lines+markers",
                name="statistic",
                line={"color": STATISTIC_COLOUR, "width": 1.5},
                marker={"size": 5},
                text=point_text,
                hovertemplate="%{text}<br>%{y:.4g}<extra>" + name + "</extra>",
                legendgroup="statistic",
                showlegend=first,
                meta=meta("statistic"),
            ),
            row=row,
            col=1,
        )
        for role, values, colour, dash in (
            ("center", center, CENTER_COLOUR, "solid"),
            ("ucl", ucl, LIMIT_COLOUR, "dash"),
            ("lcl", lcl, LIMIT_COLOUR, "dash"),
        ):
            fig.add_trace(
                go.Scatter(
                    x=x,
                    y=nan_to_none(values),
                    mode="lines",
                    name=role.upper() if role != "center" else "centre",
                    line={"color": colour, "width": 1.2, "dash": dash, "shape": "hvh"},
                    text=point_text,
                    hovertemplate="%{text}<br>%{y:.4g}<extra>" + role.upper() + "</extra>",
                    legendgroup=role,
                    showlegend=first and role != "lcl",
                    meta=meta(role),
                ),
                row=row,
                col=1,
            )
        if excluded:
            idx = sorted(excluded)
            fig.add_trace(
                go.Scatter(
                    x=x[idx],
                    y=nan_to_none(stat[idx]),
                    mode="markers",
                    name="excluded from estimate",
                    marker={
                        "color": "rgba(0,0,0,0)",
                        "size": 12,
                        "line": {"color": EXCLUDED_COLOUR, "width": 2},
                    },
                    text=[point_text[i] for i in idx],
                    hovertemplate="%{text}<br>excluded from the Phase I estimate<extra></extra>",
                    legendgroup="excluded",
                    showlegend=first,
                    meta=meta("excluded"),
                ),
                row=row,
                col=1,
            )
        flagged = _flagged(panel, n, where)
        if flagged:
            idx = sorted(flagged)
            fig.add_trace(
                go.Scatter(
                    x=x[idx],
                    y=nan_to_none(stat[idx]),
                    mode="markers",
                    name="flagged",
                    marker={
                        "color": FLAG_COLOUR,
                        "size": 10,
                        "symbol": "diamond",
                        "line": {"color": "white", "width": 1},
                    },
                    text=[f"{point_text[i]}<br>{_rule_lines(flagged[i])}" for i in idx],
                    hovertemplate="%{text}<br>%{y:.4g}<extra>flagged</extra>",
                    legendgroup="flagged",
                    showlegend=flag_legend,
                    meta=meta("flagged"),
                ),
                row=row,
                col=1,
            )
            flag_legend = False
    if labels is not None:
        step = max(1, n // 20)
        fig.update_xaxes(tickmode="array", tickvals=x[::step], ticktext=labels[::step])
    fig.update_xaxes(title_text="point" if labels is None else None, row=len(panels), col=1)
    chart = result.get("chart", "control")
    default = f"{chart} chart, Phase {result.get('phase', '?')}, rules {result.get('rules', '?')}"
    fig.update_layout(
        title=title or default,
        template=TEMPLATE,
        font=FONT,
        hovermode="closest",
        height=120 + height_per_panel * len(panels),
        margin={"l": 60, "r": 20, "t": 80, "b": 50},
    )
    return fig
