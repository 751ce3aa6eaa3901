"""Shewhart charts for attributes: p, np (nonconforming items), c, u (nonconformities).

The p and np charts plot the nonconforming items of samples of ``n_i`` items
(NOK parts per day or shift); the u and c charts plot nonconformities (defects)
per inspection unit. Limits are the usual normal approximations at ``L``
standard errors (Montgomery 2009, Sec. 7.2-7.3), per point when the sample size
varies, with the LCL clipped at 0 (and the p chart's UCL at 1, the np chart's
at ``n_i``) as qcc does.

Two formulas carry all four charts: :func:`binomial_limits` (p; np is ``n_i``
times the p chart) and :func:`poisson_limits` (u; c is the u chart of one
inspection unit).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from inspection.spc._checks import as_series, check_counts, check_positive, check_same_length
from inspection.spc.phases import fit_chart
from inspection.spc.result import ChartResult, Panel

__all__ = ["binomial_limits", "c_chart", "np_chart", "p_chart", "poisson_limits", "u_chart"]

_MIN_POINTS = 2


def binomial_limits(
    p: float, sizes: np.ndarray, nsigmas: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Centre line, limits and standard error of the fraction nonconforming (p chart).

    ``se_i = sqrt(p (1 - p) / n_i)``, limits ``p +/- L se_i`` clipped to
    ``[0, 1]`` (Montgomery 2009, Sec. 7.2.1; variable ``n_i``: Sec. 7.2.2).

    Parameters
    ----------
    p : float
        Fraction nonconforming, in [0, 1].
    sizes : (n,) float64
        Items inspected per sample.
    nsigmas : float
        Limit width ``L``.

    Returns
    -------
    center, lcl, ucl, se : (n,) float64
        Fractions.
    """
    se = np.sqrt(p * (1.0 - p) / sizes)
    center = np.full(sizes.shape, p)
    return center, np.maximum(0.0, p - nsigmas * se), np.minimum(1.0, p + nsigmas * se), se


def poisson_limits(
    u: float, sizes: np.ndarray, nsigmas: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Centre line, limits and standard error of nonconformities per unit (u chart).

    ``se_i = sqrt(u / n_i)``, limits ``u +/- L se_i`` with the LCL clipped at 0
    (Montgomery 2009, Sec. 7.3.1; variable ``n_i``: Sec. 7.3.2). With ``n_i = 1``
    this is the c chart.

    Parameters
    ----------
    u : float
        Nonconformities per inspection unit, >= 0.
    sizes : (n,) float64
        Inspection units per sample.
    nsigmas : float
        Limit width ``L``.

    Returns
    -------
    center, lcl, ucl, se : (n,) float64
        Nonconformities per unit.
    """
    se = np.sqrt(u / sizes)
    center = np.full(sizes.shape, u)
    return center, np.maximum(0.0, u - nsigmas * se), u + nsigmas * se, se


def _binomial_input(
    chart: str, counts: ArrayLike, sizes: ArrayLike
) -> tuple[np.ndarray, np.ndarray]:
    x = as_series(counts, chart, "counts")
    n = as_series(sizes, chart, "sizes")
    check_same_length(x, n, chart, "counts and sizes")
    check_counts(x, chart)
    bad = np.flatnonzero((n < 1) | (n != np.round(n)))
    if bad.size:
        raise ValueError(
            f"{chart} chart: sizes must be whole numbers >= 1; point {bad[0] + 1} is {n[bad[0]]:g}"
        )
    bad = np.flatnonzero(x > n)
    if bad.size:
        i = bad[0]
        raise ValueError(
            f"{chart} chart: point {i + 1} has {x[i]:g} nonconforming of only {n[i]:g} inspected"
        )
    return x, n


def _fraction(center: float | None, chart: str) -> float | None:
    if center is None:
        return None
    p = check_positive(center, chart, "center (fraction nonconforming)")
    if p >= 1.0:
        raise ValueError(f"{chart} chart: center (fraction nonconforming) must be below 1, got {p}")
    return p


def _binomial_chart(
    chart: str,
    counts: ArrayLike,
    sizes: ArrayLike,
    center: float | None,
    nsigmas: float,
    rules: str,
    exclude: Sequence[str] | None,
    max_iterations: int,
) -> ChartResult:
    x, n = _binomial_input(chart, counts, sizes)
    p0 = _fraction(center, chart)
    nsigmas = check_positive(nsigmas, chart, "nsigmas")
    scale = n if chart == "np" else np.ones_like(n)  # np chart: the p chart times n_i

    def build(included: np.ndarray) -> tuple[tuple[Panel, ...], float, None]:
        p = p0 if p0 is not None else float(x[included].sum() / n[included].sum())
        cl, lcl, ucl, se = binomial_limits(p, n, nsigmas)
        panel = Panel(chart, x / n * scale, cl * scale, lcl * scale, ucl * scale, se * scale)
        return (panel,), p, None

    return fit_chart(
        chart,
        build,
        n,
        estimated=() if p0 is not None else ("center",),
        rules=rules,
        nsigmas=nsigmas,
        design={"nsigmas": nsigmas},
        run_rules=(True,),
        exclusion_panels=(0,),
        exclude=exclude,
        max_iterations=max_iterations,
        min_points=_MIN_POINTS,
    )


def p_chart(
    counts: ArrayLike,
    sizes: ArrayLike,
    *,
    center: float | None = None,
    nsigmas: float = 3.0,
    rules: str = "we",
    exclude: Sequence[str] | None = None,
    max_iterations: int = 10,
) -> ChartResult:
    """p chart: fraction nonconforming per sample, limits per sample size.

    Parameters
    ----------
    counts : (n,) array_like of int
        Nonconforming items per sample (e.g. NOK parts per shift).
    sizes : (n,) array_like of int
        Items inspected per sample (may vary).
    center : float, optional
        Known fraction nonconforming ``p0`` in (0, 1): Phase II. Without it,
        Phase I estimates ``p_bar = sum(counts) / sum(sizes)`` iteratively.
    nsigmas : float
        Limit width ``L`` in standard errors.
    rules : {"we", "nelson", "none"}
        Rule set to flag points with.
    exclude : sequence of str, optional
        Rules whose violations remove points in Phase I (default: the
        beyond-limits rule; ``()``: estimate once from all points).
    max_iterations : int
        Phase I estimation passes at most.

    Returns
    -------
    ChartResult
        One panel ``p``; ``center`` is ``p_bar`` (or ``p0``), ``sigma`` None.

    Examples
    --------
    >>> r = p_chart([12, 15, 8], [50, 50, 50])
    >>> round(r.center, 4)
    0.2333
    """
    return _binomial_chart("p", counts, sizes, center, nsigmas, rules, exclude, max_iterations)


def np_chart(
    counts: ArrayLike,
    sizes: ArrayLike,
    *,
    center: float | None = None,
    nsigmas: float = 3.0,
    rules: str = "we",
    exclude: Sequence[str] | None = None,
    max_iterations: int = 10,
) -> ChartResult:
    """np chart: number nonconforming per sample (centre ``n_i p``).

    Parameters and result as :func:`p_chart`; ``center`` is still the
    *fraction* nonconforming ``p``, and the panel ``np`` plots counts.
    """
    return _binomial_chart("np", counts, sizes, center, nsigmas, rules, exclude, max_iterations)


def _poisson_chart(
    chart: str,
    counts: ArrayLike,
    sizes: ArrayLike | None,
    center: float | None,
    nsigmas: float,
    rules: str,
    exclude: Sequence[str] | None,
    max_iterations: int,
) -> ChartResult:
    x = as_series(counts, chart, "counts")
    check_counts(x, chart)
    if sizes is None:
        n = np.ones_like(x)
    else:
        n = as_series(sizes, chart, "sizes")
        check_same_length(x, n, chart, "counts and sizes")
        bad = np.flatnonzero(n <= 0)
        if bad.size:
            raise ValueError(
                f"{chart} chart: sizes must be > 0; point {bad[0] + 1} is {n[bad[0]]:g}"
            )
    u0 = (
        None
        if center is None
        else check_positive(center, chart, "center (nonconformities per unit)")
    )
    nsigmas = check_positive(nsigmas, chart, "nsigmas")

    def build(included: np.ndarray) -> tuple[tuple[Panel, ...], float, None]:
        u = u0 if u0 is not None else float(x[included].sum() / n[included].sum())
        cl, lcl, ucl, se = poisson_limits(u, n, nsigmas)
        return (Panel(chart, x / n, cl, lcl, ucl, se),), u, None

    return fit_chart(
        chart,
        build,
        n,
        estimated=() if u0 is not None else ("center",),
        rules=rules,
        nsigmas=nsigmas,
        design={"nsigmas": nsigmas},
        run_rules=(True,),
        exclusion_panels=(0,),
        exclude=exclude,
        max_iterations=max_iterations,
        min_points=_MIN_POINTS,
    )


def c_chart(
    counts: ArrayLike,
    *,
    center: float | None = None,
    nsigmas: float = 3.0,
    rules: str = "we",
    exclude: Sequence[str] | None = None,
    max_iterations: int = 10,
) -> ChartResult:
    """c chart: nonconformities per inspection unit of constant size.

    Parameters
    ----------
    counts : (n,) array_like of int
        Nonconformities (defects) found on each inspection unit.
    center : float, optional
        Known mean ``c0 > 0``: Phase II. Without it, Phase I estimates ``c_bar``.
    nsigmas, rules, exclude, max_iterations
        As :func:`p_chart`.

    Returns
    -------
    ChartResult
        One panel ``c``; ``center`` is ``c_bar`` (or ``c0``).
    """
    return _poisson_chart("c", counts, None, center, nsigmas, rules, exclude, max_iterations)


def u_chart(
    counts: ArrayLike,
    sizes: ArrayLike,
    *,
    center: float | None = None,
    nsigmas: float = 3.0,
    rules: str = "we",
    exclude: Sequence[str] | None = None,
    max_iterations: int = 10,
) -> ChartResult:
    """u chart: nonconformities per unit, limits per sample size.

    Parameters
    ----------
    counts : (n,) array_like of int
        Nonconformities found per sample (e.g. paint defects per shift).
    sizes : (n,) array_like of float
        Inspection units per sample (parts, or m^2 of surface), > 0, may vary.
    center : float, optional
        Known nonconformities per unit ``u0 > 0``: Phase II. Without it, Phase I
        estimates ``u_bar = sum(counts) / sum(sizes)``.
    nsigmas, rules, exclude, max_iterations
        As :func:`p_chart`.

    Returns
    -------
    ChartResult
        One panel ``u``; ``center`` is ``u_bar`` (or ``u0``).
    """
    return _poisson_chart("u", counts, sizes, center, nsigmas, rules, exclude, max_iterations)
