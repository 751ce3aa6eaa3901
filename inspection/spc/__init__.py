"""Statistical process control: control charts, run rules, Phase I / II (pure).

Arrays in, :class:`ChartResult` out; no files, clocks or configuration. Charts:

========  ==============================  ==========================================
name      function                        plots
========  ==============================  ==========================================
p         :func:`p_chart`                 fraction nonconforming, variable n
np        :func:`np_chart`                number nonconforming
c         :func:`c_chart`                 nonconformities per inspection unit
u         :func:`u_chart`                 nonconformities per unit, variable n
imr       :func:`imr_chart`               individuals and moving range
xbar-r    :func:`xbar_r_chart`            subgroup means and ranges
xbar-s    :func:`xbar_s_chart`            subgroup means and standard deviations
ewma      :func:`ewma_chart`              EWMA of observations or subgroup means
cusum     :func:`cusum_chart`             tabular CUSUM, upper and lower arms
========  ==============================  ==========================================

Run rules (Western Electric 1-4, Nelson 1-8) are in :mod:`inspection.spc.rules`;
the definitions and how they apply to each chart are in ``docs/spc.md``.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping

from inspection.spc.attributes import c_chart, np_chart, p_chart, u_chart
from inspection.spc.result import SCHEMA, ChartResult, Panel, ProcessParameters
from inspection.spc.rules import RULE_SETS, Rule, evaluate_rules, rule_set
from inspection.spc.timeweighted import cusum_chart, ewma_chart
from inspection.spc.variables import group_by_label, imr_chart, xbar_r_chart, xbar_s_chart

__all__ = [
    "CHARTS",
    "RULE_SETS",
    "SCHEMA",
    "ChartResult",
    "Panel",
    "ProcessParameters",
    "Rule",
    "c_chart",
    "chart_function",
    "cusum_chart",
    "evaluate_rules",
    "ewma_chart",
    "group_by_label",
    "imr_chart",
    "np_chart",
    "p_chart",
    "rule_set",
    "u_chart",
    "xbar_r_chart",
    "xbar_s_chart",
]

CHARTS: Mapping[str, Callable[..., ChartResult]] = {
    "p": p_chart,
    "np": np_chart,
    "c": c_chart,
    "u": u_chart,
    "imr": imr_chart,
    "xbar-r": xbar_r_chart,
    "xbar-s": xbar_s_chart,
    "ewma": ewma_chart,
    "cusum": cusum_chart,
}
"""Chart functions by name (the names of ``linesight spc CHART``)."""


def chart_function(name: str) -> Callable[..., ChartResult]:
    """The chart function of a name; ``KeyError`` lists the valid names."""
    try:
        return CHARTS[name]
    except KeyError:
        raise KeyError(f"unknown chart {name!r}; valid: {', '.join(CHARTS)}") from None
