"""Shewhart charts for variables: individuals and moving range, X-bar with R or S.

For a measured quantity (defect length in mm, processing time per part in s).
Limits are at ``L`` standard errors around the centre; the process sigma
(within subgroups) is estimated, unless given, as

- I-MR: ``MR_bar / d2(2)`` from the moving ranges of consecutive points
  (Montgomery 2009, Sec. 6.4);
- X-bar / R: the average of ``R_i / d2(n_i)``, which is ``R_bar / d2(n)`` for
  equal subgroups (Sec. 6.2; "UWAVE-R" in qcc and ASTM E2587);
- X-bar / S: the average of ``S_i / c4(n_i)``, ``S_bar / c4(n)`` for equal
  subgroups (Sec. 6.3; "UWAVE-SD").

The dispersion panels use the same sigma: R has centre ``d2 sigma`` and
standard error ``d3 sigma``, S centre ``c4 sigma`` and standard error
``sigma sqrt(1 - c4**2)``, MR those of a range of two; with the estimated sigma
and equal subgroups these are the textbook ``D3 R_bar, D4 R_bar`` and
``B3 S_bar, B4 S_bar``. Unequal subgroups give per-point limits.
"""

from __future__ import annotations

from collections.abc import Hashable, Sequence

import numpy as np
from numpy.typing import ArrayLike

from inspection.spc._checks import as_series, check_finite, check_positive
from inspection.spc.constants import c4, d2, d3
from inspection.spc.phases import fit_chart
from inspection.spc.result import ChartResult, Panel

__all__ = [
    "as_subgroups",
    "group_by_label",
    "imr_chart",
    "moving_range_sigma",
    "range_sigma",
    "std_sigma",
    "xbar_r_chart",
    "xbar_s_chart",
]

_MIN_POINTS = 2


# -- subgroups ---------------------------------------------------------------------------------


def group_by_label(
    values: ArrayLike, labels: Sequence[Hashable]
) -> tuple[list[np.ndarray], list[Hashable]]:
    """Split a series into subgroups by label, in order of each label's first appearance.

    Parameters
    ----------
    values : (m,) array_like of float
        Observations in time order.
    labels : (m,) sequence
        Subgroup label of each observation (a shift, a day, a batch).

    Returns
    -------
    subgroups : list of (n_i,) float64
        Observations of each subgroup, in their original order.
    order : list
        The label of each subgroup.
    """
    x = np.asarray(values, dtype=np.float64)
    if x.ndim != 1 or len(labels) != x.size:
        raise ValueError(
            f"values and labels must be 1-D of one length, got {x.shape} and {len(labels)}"
        )
    index: dict[Hashable, list[int]] = {}
    for i, label in enumerate(labels):
        index.setdefault(label, []).append(i)
    return [x[idx] for idx in index.values()], list(index)


def as_subgroups(subgroups: ArrayLike | Sequence[ArrayLike], chart: str) -> list[np.ndarray]:
    """Subgroups as a list of finite ``(n_i,)`` float64 arrays.

    Accepts a ``(k, n)`` array (NaN marks a missing observation, as in qcc's
    matrices) or a sequence of 1-D arrays of any lengths.
    """
    if isinstance(subgroups, np.ndarray) and subgroups.ndim == 2:
        rows = list(subgroups.astype(np.float64))
    else:
        try:
            rows = [np.atleast_1d(np.asarray(g, dtype=np.float64)) for g in subgroups]
        except (TypeError, ValueError):
            raise ValueError(f"{chart} chart: subgroups must be sequences of numbers") from None
    if not rows:
        raise ValueError(f"{chart} chart: no subgroups")
    out = []
    for i, g in enumerate(rows):
        if g.ndim != 1:
            raise ValueError(f"{chart} chart: subgroup {i + 1} must be 1-D, got shape {g.shape}")
        if np.isinf(g).any():
            raise ValueError(f"{chart} chart: subgroup {i + 1} holds an infinite value")
        g = g[~np.isnan(g)]
        if g.size == 0:
            raise ValueError(f"{chart} chart: subgroup {i + 1} is empty")
        out.append(g)
    return out


# -- sigma estimators --------------------------------------------------------------------------


def moving_range_sigma(values: np.ndarray, included: np.ndarray | None = None) -> float:
    """Process sigma from the mean moving range of two: ``MR_bar / d2(2)`` (Montgomery 2009, Sec. 6.4).

    Parameters
    ----------
    values : (n,) float64
        Individual observations in time order.
    included : (n,) bool, optional
        Points that may enter. The moving ranges are those of the included
        points in order, as if the removed ones had never been recorded (qcc's
        and Montgomery's practice when a point is removed in Phase I).

    Returns
    -------
    float
    """
    if included is not None:
        values = values[included]
    mr = np.abs(np.diff(values))
    if mr.size == 0:
        raise ValueError("at least 2 points are needed to estimate sigma from moving ranges")
    return float(mr.mean() / d2(2))


def range_sigma(subgroups: Sequence[np.ndarray]) -> float:
    """Process sigma from subgroup ranges: the mean of ``R_i / d2(n_i)`` ("UWAVE-R").

    For equal subgroup sizes this is ``R_bar / d2(n)`` (Montgomery 2009, Sec. 6.2).

    Parameters
    ----------
    subgroups : sequence of (n_i,) float64, n_i >= 2
    """
    return float(np.mean([np.ptp(g) / d2(g.size) for g in subgroups]))


def std_sigma(subgroups: Sequence[np.ndarray]) -> float:
    """Process sigma from subgroup standard deviations: the mean of ``S_i / c4(n_i)`` ("UWAVE-SD").

    For equal subgroup sizes this is ``S_bar / c4(n)`` (Montgomery 2009, Sec. 6.3).

    Parameters
    ----------
    subgroups : sequence of (n_i,) float64, n_i >= 2
    """
    return float(np.mean([np.std(g, ddof=1) / c4(g.size) for g in subgroups]))


def _nonzero_sigma(sigma: float, chart: str, source: str) -> float:
    if sigma <= 0:
        raise ValueError(
            f"{chart} chart: the sigma estimate from {source} is 0 (all values equal within the estimate); "
            "the measurement resolution may be too coarse, or give --sigma"
        )
    return sigma


def _known(chart: str, center: float | None, sigma: float | None, nsigmas: float) -> tuple:
    c = None if center is None else check_finite(center, chart, "center")
    s = None if sigma is None else check_positive(sigma, chart, "sigma")
    L = check_positive(nsigmas, chart, "nsigmas")
    estimated = tuple(name for name, v in (("center", c), ("sigma", s)) if v is None)
    return c, s, L, estimated


# -- charts ------------------------------------------------------------------------------------


def imr_chart(
    values: ArrayLike,
    *,
    center: float | None = None,
    sigma: float | None = None,
    nsigmas: float = 3.0,
    rules: str = "we",
    exclude: Sequence[str] | None = None,
    max_iterations: int = 10,
) -> ChartResult:
    """Individuals and moving range (I-MR) chart.

    Parameters
    ----------
    values : (n,) array_like of float
        One observation per point, in time order (e.g. processing time per part, s).
    center, sigma : float, optional
        Known process mean and standard deviation. Both given: Phase II.
        Either missing: estimated in Phase I (mean of the included points,
        ``MR_bar / d2(2)``).
    nsigmas : float
        Limit width ``L``.
    rules : {"we", "nelson", "none"}
        Rule set for the individuals panel; the MR panel is tested with the
        beyond-limits rule only (successive moving ranges share a point, so run
        rules do not hold there).
    exclude : sequence of str, optional
        Rules whose violations on the *individuals* panel remove points in
        Phase I (default: beyond limits). An MR beyond its limit is flagged
        but removes nothing: it spans two points and would remove the good
        one with the bad.
    max_iterations : int
        Phase I estimation passes at most.

    Returns
    -------
    ChartResult
        Panels ``i`` and ``mr``; ``mr`` is NaN at the first point.
    """
    chart = "imr"
    x = as_series(values, chart, "values")
    c0, s0, L, estimated = _known(chart, center, sigma, nsigmas)
    mr = np.concatenate([[np.nan], np.abs(np.diff(x))])
    d2_2, d3_2 = d2(2), d3(2)

    def build(included: np.ndarray) -> tuple[tuple[Panel, ...], float, float]:
        mu = c0 if c0 is not None else float(x[included].mean())
        s = (
            s0
            if s0 is not None
            else _nonzero_sigma(moving_range_sigma(x, included), chart, "moving ranges")
        )
        ones = np.ones_like(x)
        i_panel = Panel("i", x, mu * ones, (mu - L * s) * ones, (mu + L * s) * ones, s * ones)
        mr_center, mr_se = d2_2 * s, d3_2 * s
        mr_panel = Panel(
            "mr",
            mr,
            mr_center * ones,
            max(0.0, mr_center - L * mr_se) * ones,
            (mr_center + L * mr_se) * ones,
            mr_se * ones,
        )
        return (i_panel, mr_panel), mu, s

    return fit_chart(
        chart,
        build,
        np.ones_like(x),
        estimated=estimated,
        rules=rules,
        nsigmas=L,
        design={"nsigmas": L, "sigma_estimator": "MR/d2" if s0 is None else "given"},
        run_rules=(True, False),
        exclusion_panels=(0,),
        exclude=exclude,
        max_iterations=max_iterations,
        min_points=_MIN_POINTS,
    )


def _xbar_chart(
    chart: str,
    subgroups: ArrayLike | Sequence[ArrayLike],
    center: float | None,
    sigma: float | None,
    nsigmas: float,
    rules: str,
    exclude: Sequence[str] | None,
    max_iterations: int,
) -> ChartResult:
    groups = as_subgroups(subgroups, chart)
    small = [i + 1 for i, g in enumerate(groups) if g.size < 2]
    if small:
        raise ValueError(
            f"{chart} chart: subgroups need at least 2 observations; subgroup(s) {', '.join(map(str, small[:5]))} "
            "have 1 (use the imr chart for individual values)"
        )
    c0, s0, L, estimated = _known(chart, center, sigma, nsigmas)
    sizes = np.array([g.size for g in groups], dtype=np.float64)
    means = np.array([g.mean() for g in groups])
    by_range = chart == "xbar-r"
    if by_range:
        spread = np.array([np.ptp(g) for g in groups])
        k_center = np.array([d2(g.size) for g in groups])
        k_se = np.array([d3(g.size) for g in groups])
        estimator, spread_name = range_sigma, "r"
    else:
        spread = np.array([np.std(g, ddof=1) for g in groups])
        k_center = np.array([c4(g.size) for g in groups])
        k_se = np.sqrt(1.0 - k_center**2)
        estimator, spread_name = std_sigma, "s"

    def build(included: np.ndarray) -> tuple[tuple[Panel, ...], float, float]:
        kept = [g for g, keep in zip(groups, included, strict=True) if keep]
        mu = (
            c0
            if c0 is not None
            else float((sizes[included] * means[included]).sum() / sizes[included].sum())
        )
        s = (
            s0
            if s0 is not None
            else _nonzero_sigma(estimator(kept), chart, "subgroup " + spread_name.upper())
        )
        se = s / np.sqrt(sizes)
        ones = np.ones_like(sizes)
        xbar = Panel("xbar", means, mu * ones, mu - L * se, mu + L * se, se)
        cl, sp_se = k_center * s, k_se * s
        spread_panel = Panel(
            spread_name, spread, cl, np.maximum(0.0, cl - L * sp_se), cl + L * sp_se, sp_se
        )
        return (xbar, spread_panel), mu, s

    return fit_chart(
        chart,
        build,
        sizes,
        estimated=estimated,
        rules=rules,
        nsigmas=L,
        design={
            "nsigmas": L,
            "sigma_estimator": ("mean(R/d2)" if by_range else "mean(S/c4)")
            if s0 is None
            else "given",
        },
        run_rules=(True, False),
        exclusion_panels=(0, 1),
        exclude=exclude,
        max_iterations=max_iterations,
        min_points=_MIN_POINTS,
    )


def xbar_r_chart(
    subgroups: ArrayLike | Sequence[ArrayLike],
    *,
    center: float | None = None,
    sigma: float | None = None,
    nsigmas: float = 3.0,
    rules: str = "we",
    exclude: Sequence[str] | None = None,
    max_iterations: int = 10,
) -> ChartResult:
    """X-bar and R chart.

    Parameters
    ----------
    subgroups : (k, n) array_like or sequence of (n_i,) array_like
        Observations per subgroup (NaN = missing in a 2-D array), subgroups in
        time order, each of at least 2 observations.
    center, sigma : float, optional
        Known process mean and standard deviation of one observation. Both
        given: Phase II. Either missing: estimated in Phase I (grand mean;
        mean of ``R_i / d2(n_i)``).
    nsigmas : float
        Limit width ``L``.
    rules : {"we", "nelson", "none"}
        Rule set for the X-bar panel; the R panel is tested with the
        beyond-limits rule only (its distribution is skewed, so the zone
        rules' false-alarm rates do not hold).
    exclude : sequence of str, optional
        Rules whose violations remove a subgroup in Phase I, on either panel
        (default: beyond limits).
    max_iterations : int
        Phase I estimation passes at most.

    Returns
    -------
    ChartResult
        Panels ``xbar`` and ``r``.
    """
    return _xbar_chart("xbar-r", subgroups, center, sigma, nsigmas, rules, exclude, max_iterations)


def xbar_s_chart(
    subgroups: ArrayLike | Sequence[ArrayLike],
    *,
    center: float | None = None,
    sigma: float | None = None,
    nsigmas: float = 3.0,
    rules: str = "we",
    exclude: Sequence[str] | None = None,
    max_iterations: int = 10,
) -> ChartResult:
    """X-bar and S chart; sigma estimated as the mean of ``S_i / c4(n_i)``.

    Parameters and result as :func:`xbar_r_chart`, with panels ``xbar`` and ``s``.
    """
    return _xbar_chart("xbar-s", subgroups, center, sigma, nsigmas, rules, exclude, max_iterations)
