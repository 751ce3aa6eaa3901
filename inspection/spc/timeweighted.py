"""Time-weighted charts for small sustained shifts: EWMA and tabular CUSUM.

Both chart individual observations or subgroup means ``x_bar_i`` of ``n_i``
observations against a target ``mu0`` with process sigma ``sigma`` (standard
error ``sigma / sqrt(n_i)``). Given both, the chart is in Phase II, the way
these charts are meant to be used (Montgomery 2009, Ch. 9). Either missing,
it is estimated once from all points (grand mean; ``MR_bar / d2(2)`` for
individuals, mean of ``R_i / d2(n_i)`` for subgroups). There is no iterative
exclusion: a point beyond an EWMA or CUSUM limit carries the history of the
points before it, so removing it alone would not remove the cause.

Only the beyond-limits test is applied to these statistics: successive EWMA
and CUSUM values are strongly autocorrelated by construction, so the run and
zone rules, which assume independent points, do not apply.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from inspection.spc._checks import as_series, check_finite, check_positive
from inspection.spc.phases import fit_chart
from inspection.spc.result import ChartResult, Panel
from inspection.spc.variables import as_subgroups, moving_range_sigma, range_sigma

__all__ = ["cusum_chart", "ewma_chart", "ewma_statistic", "ewma_variance", "tabular_cusum"]


def ewma_statistic(x: np.ndarray, lam: float, start: float) -> np.ndarray:
    """Exponentially weighted moving average ``z_i = lam x_i + (1 - lam) z_{i-1}``, ``z_0 = start``.

    Montgomery (2009), Sec. 9.2.1.

    Parameters
    ----------
    x : (n,) float64
        Observations or subgroup means.
    lam : float
        Weight of the newest observation, in (0, 1].
    start : float
        ``z_0``, the target ``mu0``.

    Returns
    -------
    z : (n,) float64
    """
    z = np.empty_like(x)
    prev = start
    for i, xi in enumerate(x):
        prev = lam * xi + (1.0 - lam) * prev
        z[i] = prev
    return z


def ewma_variance(var_x: np.ndarray, lam: float, *, asymptotic: bool = False) -> np.ndarray:
    """Variance of the EWMA statistic at each point.

    Exact: ``v_i = (1 - lam)**2 v_{i-1} + lam**2 var_x_i`` with ``v_0 = 0``, which
    for a constant ``var_x = sigma**2 / n`` is Montgomery's (2009, Sec. 9.2.1)
    ``sigma**2 / n * lam / (2 - lam) * (1 - (1 - lam)**(2 i))``; the recursion
    also holds for subgroup sizes that vary. Asymptotic: ``lam / (2 - lam) var_x_i``.

    Parameters
    ----------
    var_x : (n,) float64
        Variance of each observation or subgroup mean (``sigma**2 / n_i``).
    lam : float
        EWMA weight in (0, 1].
    asymptotic : bool
        Return the steady-state variance instead of the exact one.

    Returns
    -------
    (n,) float64
    """
    if asymptotic:
        return lam / (2.0 - lam) * var_x
    v = np.empty_like(var_x)
    prev = 0.0
    for i, vx in enumerate(var_x):
        prev = (1.0 - lam) ** 2 * prev + lam**2 * vx
        v[i] = prev
    return v


def tabular_cusum(y: np.ndarray, k: float) -> tuple[np.ndarray, np.ndarray]:
    """Upper and lower tabular CUSUM of standardised observations.

    ``C+_i = max(0, y_i - k + C+_{i-1})``, ``C-_i = max(0, -k - y_i + C-_{i-1})``,
    ``C+_0 = C-_0 = 0`` (Montgomery 2009, Sec. 9.1.2, in units of the standard
    error so that ``k`` and the decision interval ``h`` are in sigma). The sums
    are not reset after a signal, as in Montgomery's tables.

    Parameters
    ----------
    y : (n,) float64
        Standardised observations ``(x_bar_i - mu0) / (sigma / sqrt(n_i))``.
    k : float
        Reference value (slack), in sigma; half the shift to detect.

    Returns
    -------
    upper, lower : (n,) float64
        ``C+`` and ``C-``, both >= 0.
    """
    upper = np.empty_like(y)
    lower = np.empty_like(y)
    cp = cm = 0.0
    for i, yi in enumerate(y):
        cp = max(0.0, yi - k + cp)
        cm = max(0.0, -k - yi + cm)
        upper[i], lower[i] = cp, cm
    return upper, lower


def _means(
    data: ArrayLike | Sequence[ArrayLike], chart: str
) -> tuple[np.ndarray, np.ndarray, list[np.ndarray] | None]:
    """(means, sizes, subgroups or None for individuals)."""
    try:
        flat = np.asarray(data, dtype=np.float64)
    except (TypeError, ValueError):
        flat = None  # ragged: a sequence of subgroups
    if flat is not None and flat.ndim == 1:
        x = as_series(flat, chart, "values")
        return x, np.ones_like(x), None
    groups = as_subgroups(data, chart)
    sizes = np.array([g.size for g in groups], dtype=np.float64)
    means = np.array([g.mean() for g in groups])
    if (sizes == 1).all():
        return means, sizes, None
    return means, sizes, groups


def _target_and_sigma(
    chart: str,
    means: np.ndarray,
    sizes: np.ndarray,
    groups: list[np.ndarray] | None,
    center: float | None,
    sigma: float | None,
) -> tuple[float, float, tuple[str, ...], str]:
    mu = (
        float((sizes * means).sum() / sizes.sum())
        if center is None
        else check_finite(center, chart, "center")
    )
    if sigma is not None:
        s, estimator = check_positive(sigma, chart, "sigma"), "given"
    elif groups is None:
        if means.size < 2:
            raise ValueError(f"{chart} chart: estimating sigma needs at least 2 points; give sigma")
        s, estimator = moving_range_sigma(means), "MR/d2"
    else:
        multi = [g for g in groups if g.size >= 2]
        if not multi:
            raise ValueError(
                f"{chart} chart: no subgroup of 2 or more observations to estimate sigma from; give sigma"
            )
        s, estimator = range_sigma(multi), "mean(R/d2)"
    if s <= 0:
        raise ValueError(f"{chart} chart: the sigma estimate is 0 (all values equal); give sigma")
    estimated = tuple(name for name, v in (("center", center), ("sigma", sigma)) if v is None)
    return mu, s, estimated, estimator


def ewma_chart(
    data: ArrayLike | Sequence[ArrayLike],
    *,
    lam: float = 0.2,
    nsigmas: float = 3.0,
    center: float | None = None,
    sigma: float | None = None,
    asymptotic: bool = False,
    rules: str = "we",
) -> ChartResult:
    """EWMA chart with exact (time-varying) or asymptotic limits.

    Parameters
    ----------
    data : (n,) array_like, or (k, m) array_like / sequence of subgroups
        Individual observations, or subgroups whose means are charted.
    lam : float
        Weight ``lambda`` of the newest point, in (0, 1]; 1 gives a Shewhart chart.
    nsigmas : float
        Limit width ``L`` in standard errors of the EWMA.
    center, sigma : float, optional
        Target ``mu0`` (also ``z_0``) and process sigma of one observation.
        Missing ones are estimated once from all points.
    asymptotic : bool
        Use the steady-state limits ``mu0 +/- L sigma sqrt(lam / ((2 - lam) n))``
        instead of the exact ones, which are narrower over the first points.
    rules : {"we", "nelson", "none"}
        Names the beyond-limits rule reported (``WE1``, ``N1``, ``limits``);
        no run rules are applied (see module docstring).

    Returns
    -------
    ChartResult
        One panel ``ewma``.

    Examples
    --------
    Montgomery's (2009) Example 9.2 starts ``z_1 = 0.1 * 9.45 + 0.9 * 10``:

    >>> r = ewma_chart([9.45, 7.99], lam=0.1, nsigmas=2.7, center=10, sigma=1)
    >>> round(float(r.statistic[0]), 4), round(float(r.ucl[0]), 2)
    (9.945, 10.27)
    """
    chart = "ewma"
    lam = check_positive(lam, chart, "lambda")
    if lam > 1:
        raise ValueError(f"{chart} chart: lambda must be in (0, 1], got {lam}")
    L = check_positive(nsigmas, chart, "nsigmas")
    means, sizes, groups = _means(data, chart)
    mu, s, estimated, estimator = _target_and_sigma(chart, means, sizes, groups, center, sigma)
    z = ewma_statistic(means, lam, mu)
    se = np.sqrt(ewma_variance(s**2 / sizes, lam, asymptotic=asymptotic))
    ones = np.ones_like(means)
    panel = Panel("ewma", z, mu * ones, mu - L * se, mu + L * se, se)
    return fit_chart(
        chart,
        lambda included: ((panel,), mu, s),
        sizes,
        estimated=estimated,
        rules=rules,
        nsigmas=L,
        design={
            "nsigmas": L,
            "lambda": lam,
            "limits": "asymptotic" if asymptotic else "exact",
            "sigma_estimator": estimator,
        },
        run_rules=(False,),
        exclusion_panels=(),
        exclude=(),
        max_iterations=1,
        min_points=1,
    )


def cusum_chart(
    data: ArrayLike | Sequence[ArrayLike],
    *,
    k: float = 0.5,
    h: float = 5.0,
    center: float | None = None,
    sigma: float | None = None,
    rules: str = "we",
) -> ChartResult:
    """Tabular (two-sided) CUSUM chart in standard-error units.

    Parameters
    ----------
    data : (n,) array_like, or (k, m) array_like / sequence of subgroups
        Individual observations, or subgroups whose means are charted.
    k : float
        Reference value in sigma (of the plotted mean), >= 0; ``k = 0.5``
        detects a one-sigma shift fastest.
    h : float
        Decision interval in sigma, > 0: a point signals when ``C+`` or ``C-``
        exceeds it.
    center, sigma : float, optional
        Target ``mu0`` and process sigma of one observation; missing ones are
        estimated once from all points.
    rules : {"we", "nelson", "none"}
        Names the beyond-limits rule reported; no run rules are applied.

    Returns
    -------
    ChartResult
        Panels ``cusum_upper`` (``C+``) and ``cusum_lower`` (``C-``), each with
        centre 0, UCL ``h`` and no LCL, in standard errors.
    """
    chart = "cusum"
    if (
        isinstance(k, bool)
        or not isinstance(k, (int, float, np.floating, np.integer))
        or not (0 <= k < np.inf)
    ):
        raise ValueError(f"{chart} chart: k must be a finite number >= 0, got {k!r}")
    h = check_positive(h, chart, "h")
    means, sizes, groups = _means(data, chart)
    mu, s, estimated, estimator = _target_and_sigma(chart, means, sizes, groups, center, sigma)
    y = (means - mu) / (s / np.sqrt(sizes))
    upper, lower = tabular_cusum(y, float(k))
    ones = np.ones_like(y)
    none = np.full_like(y, np.nan)
    panels = (
        Panel("cusum_upper", upper, 0 * ones, none, h * ones, ones),
        Panel("cusum_lower", lower, 0 * ones, none, h * ones, ones),
    )
    return fit_chart(
        chart,
        lambda included: (panels, mu, s),
        sizes,
        estimated=estimated,
        rules=rules,
        nsigmas=h,
        design={"k": float(k), "h": h, "sigma_estimator": estimator},
        run_rules=(False, False),
        exclusion_panels=(),
        exclude=(),
        max_iterations=1,
        min_points=1,
    )
