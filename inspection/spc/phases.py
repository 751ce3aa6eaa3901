"""Phase I (estimate limits, remove out-of-control points, re-estimate) and Phase II (frozen limits).

Every chart describes itself by a *build* function: given a boolean mask of
the points that may enter the estimate, it returns its panels (statistic,
centre line, limits and standard error for **all** points) and the process
centre and sigma it used. In Phase II the parameters are given and the mask
is ignored. :func:`fit_chart` runs the iteration and the rules around it, so
the Phase I procedure is written once for every chart.

Phase I (trial control limits, Montgomery 2009, Ch. 6): estimate the parameters from
the points still included; flag the included points that break one of the
*exclusion* rules (by default the beyond-limits rule) on one of the exclusion
panels; remove them and re-estimate, until no included point is flagged or the
pass limit is reached. The rules are tested on the whole series in time order,
removed points included, with the limits of the current pass. A point once
removed stays removed. The reported limits are those of the last pass, and all
points, removed ones included, are tested against them with the full rule set.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from inspection.spc.result import ChartResult, Panel
from inspection.spc.rules import Rule, evaluate_rules, limit_rule, rule_set, select_rules

__all__ = ["Build", "fit_chart"]

Build = Callable[[np.ndarray], tuple[tuple[Panel, ...], float, float | None]]
"""``build(included) -> (panels, center, sigma)``; ``included`` is an ``(n,)`` bool mask."""


def _flagged(panel: Panel, rules: Sequence[Rule], nsigmas: float) -> np.ndarray:
    hits = evaluate_rules(
        panel.statistic, panel.center, panel.lcl, panel.ucl, panel.se, rules, nsigmas=nsigmas
    )
    mask = np.zeros(panel.statistic.shape, dtype=bool)
    mask[list(hits)] = True
    return mask


def fit_chart(
    chart: str,
    build: Build,
    sizes: np.ndarray,
    *,
    estimated: tuple[str, ...],
    rules: str,
    nsigmas: float,
    design: Mapping[str, Any],
    run_rules: tuple[bool, ...],
    exclusion_panels: tuple[int, ...],
    exclude: Sequence[str] | None,
    max_iterations: int,
    min_points: int,
) -> ChartResult:
    """Estimate (Phase I) or apply (Phase II) a chart's limits and flag the points.

    Parameters
    ----------
    chart : str
        Chart name for the result.
    build : Build
        The chart's build function (see module docstring).
    sizes : (n,) float64
        Sample size per point.
    estimated : tuple of str
        Parameters estimated from the data (``"center"``, ``"sigma"``); empty
        means Phase II (all given), and ``build`` is called once.
    rules : str
        Rule set name (``we``, ``nelson``, ``none``).
    nsigmas : float
        Limit width ``L``, for the zone edges.
    design : mapping
        Design parameters to report.
    run_rules : tuple of bool
        Per panel: test the whole rule set (True) or only the beyond-limits
        rule (False; dispersion panels and EWMA / CUSUM statistics).
    exclusion_panels : tuple of int
        Panels whose flagged points are removed in Phase I; empty for a
        single estimation pass (EWMA, CUSUM).
    exclude : sequence of str or None
        Names of the rules that remove points in Phase I (None: the set's
        beyond-limits rule; empty: none, a single pass).
    max_iterations : int
        Estimation passes at most (1: estimate once and remove nothing).
    min_points : int
        Fewest points an estimate may rest on.

    Returns
    -------
    ChartResult

    Raises
    ------
    ValueError
        If ``max_iterations < 1``, an exclusion rule is not in the set, or
        Phase I would leave fewer than ``min_points`` points.
    """
    all_rules = rule_set(rules)
    n = sizes.shape[0]
    if max_iterations < 1:
        raise ValueError(f"max_iterations must be at least 1, got {max_iterations}")
    if not estimated:
        panels, center, sigma = build(np.ones(n, dtype=bool))
        excluded: tuple[int, ...] = ()
        exclude_names: tuple[str, ...] = ()
        iterations, converged = 0, True
    else:
        if n < min_points:
            raise ValueError(f"{chart} chart: Phase I needs at least {min_points} points, got {n}")
        excluders = (limit_rule(rules),) if exclude is None else select_rules(rules, exclude)
        if not exclusion_panels:
            excluders = ()
        exclude_names = tuple(r.name for r in excluders)
        included = np.ones(n, dtype=bool)
        converged = True
        for iterations in range(1, max_iterations + 1):
            panels, center, sigma = build(included)
            new = np.zeros(n, dtype=bool)
            if excluders:
                for k in exclusion_panels:
                    new |= _flagged(panels[k], excluders, nsigmas)
            new &= included
            if not new.any():
                break
            if iterations == max_iterations:
                converged = False
                break
            included &= ~new
            if included.sum() < min_points:
                raise ValueError(
                    f"{chart} chart: Phase I removed {int((~included).sum())} of {n} points "
                    f"(rules {', '.join(exclude_names)}), leaving fewer than {min_points} to estimate from"
                )
        excluded = tuple(int(i) for i in np.flatnonzero(~included))
    checked = []
    for panel, full in zip(panels, run_rules, strict=True):
        tested = all_rules if full else (limit_rule(rules),)
        hits = evaluate_rules(
            panel.statistic, panel.center, panel.lcl, panel.ucl, panel.se, tested, nsigmas=nsigmas
        )
        checked.append(
            Panel(panel.name, panel.statistic, panel.center, panel.lcl, panel.ucl, panel.se, hits)
        )
    return ChartResult(
        chart=chart,
        panels=tuple(checked),
        sizes=sizes,
        center=float(center),
        sigma=None if sigma is None else float(sigma),
        phase=1 if estimated else 2,
        rules=rules,
        design=dict(design),
        estimated=tuple(estimated),
        excluded=excluded,
        exclude_rules=exclude_names,
        iterations=iterations,
        converged=converged,
    )
