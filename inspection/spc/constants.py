"""Control-chart constants computed from their definitions.

The constants of Shewhart charts for variables are properties of the normal
distribution and of the subgroup size ``n`` only. They are computed here from
their definitions rather than copied from a table, so that any subgroup size
works and no rounding of a printed table enters the limits:

- ``d2(n)``: mean of the relative range ``W = R / sigma`` of ``n`` independent
  normal observations (Tippett 1925), by numerical integration;
- ``d3(n)``: standard deviation of ``W``, by numerical double integration;
- ``c4(n)``: mean of ``S / sigma``, from the gamma function;
- the derived factors ``A2, A3, D3, D4, B3, B4`` (Montgomery, *Introduction to
  Statistical Quality Control*, Appendix Table VI, gives their definitions and
  the values to three decimals for ``n = 2 .. 25``; the tests check them).

Integration uses :mod:`scipy.integrate` (QUADPACK) with absolute tolerances of
1e-11; results are cached per ``n``.

References
----------
Tippett, L. H. C. (1925). On the extreme individuals and the range of samples
taken from a normal population. *Biometrika* 17, 364-387.
Montgomery, D. C. (2009). *Introduction to Statistical Quality Control*, 6th ed.,
Wiley: Sections 6.2-6.3 and Appendix Table VI.
"""

from __future__ import annotations

import math
from functools import cache

import numpy as np
from scipy import integrate, special

__all__ = ["A2", "A3", "B3", "B4", "D3", "D4", "c4", "d2", "d3"]

_TOL = 1e-11


def _check_size(n: int, name: str) -> int:
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)):
        raise TypeError(f"{name}: subgroup size must be an integer, got {n!r}")
    if n < 2:
        raise ValueError(f"{name}: subgroup size must be at least 2, got {n}")
    return int(n)


@cache
def _d2(n: int) -> float:
    def integrand(x: float) -> float:
        # P(W > w) integrated over w, written with ndtr(-x) = 1 - Phi(x) for accuracy in the tail.
        return 1.0 - special.ndtr(x) ** n - special.ndtr(-x) ** n

    value, _ = integrate.quad(integrand, -np.inf, np.inf, epsabs=_TOL, epsrel=_TOL)
    return float(value)


@cache
def _d3(n: int) -> float:
    phi = special.ndtr

    def integrand(t: float, y: float) -> float:
        # x = y - t with t >= 0 covers the half plane x < y of the defining integral.
        return 1.0 - phi(y) ** n - phi(t - y) ** n + (phi(y) - phi(y - t)) ** n

    second, _ = integrate.dblquad(integrand, -np.inf, np.inf, 0.0, np.inf, epsabs=_TOL, epsrel=_TOL)
    return float(math.sqrt(2.0 * second - _d2(n) ** 2))


def d2(n: int) -> float:
    """Mean relative range of ``n`` normal observations.

    ``d2(n) = E[R / sigma] = integral over x of 1 - Phi(x)**n - (1 - Phi(x))**n``
    (Tippett 1925), where ``R`` is the range of ``n`` independent normal
    observations with standard deviation ``sigma`` and ``Phi`` is the standard
    normal distribution function. Used as ``sigma_hat = R_bar / d2(n)``.

    Parameters
    ----------
    n : int
        Subgroup size, at least 2.

    Returns
    -------
    float
        ``d2(n)``, e.g. 1.128379 for ``n = 2`` and 2.325929 for ``n = 5``.
    """
    return _d2(_check_size(n, "d2"))


def d3(n: int) -> float:
    """Standard deviation of the relative range ``R / sigma`` of ``n`` normal observations.

    ``E[W**2] = 2 * double integral over x < y of
    1 - Phi(y)**n - (1 - Phi(x))**n + (Phi(y) - Phi(x))**n``, and
    ``d3(n) = sqrt(E[W**2] - d2(n)**2)``. The R chart's limits are
    ``(d2 +/- L * d3) * sigma``.

    Parameters
    ----------
    n : int
        Subgroup size, at least 2.

    Returns
    -------
    float
        ``d3(n)``, e.g. 0.852502 for ``n = 2`` and 0.864082 for ``n = 5``.
    """
    return _d3(_check_size(n, "d3"))


def c4(n: int) -> float:
    """Mean of ``S / sigma`` for ``n`` normal observations (``S`` with divisor ``n - 1``).

    ``c4(n) = sqrt(2 / (n - 1)) * Gamma(n / 2) / Gamma((n - 1) / 2)``, evaluated
    through ``log Gamma`` so that large ``n`` does not overflow. Used as
    ``sigma_hat = S_bar / c4(n)``.

    Parameters
    ----------
    n : int
        Subgroup size, at least 2.

    Returns
    -------
    float
        ``c4(n)``, e.g. 0.797885 for ``n = 2`` and 0.939986 for ``n = 5``.
    """
    n = _check_size(n, "c4")
    return float(
        math.sqrt(2.0 / (n - 1)) * math.exp(special.gammaln(n / 2) - special.gammaln((n - 1) / 2))
    )


def A2(n: int) -> float:  # noqa: N802 - the textbook's name
    """X-bar chart factor from the mean range: limits ``X_barbar +/- A2 * R_bar``; ``A2 = 3 / (d2 sqrt(n))``."""
    return 3.0 / (d2(n) * math.sqrt(n))


def A3(n: int) -> float:  # noqa: N802
    """X-bar chart factor from the mean standard deviation: ``X_barbar +/- A3 * S_bar``; ``A3 = 3 / (c4 sqrt(n))``."""
    return 3.0 / (c4(n) * math.sqrt(n))


def D3(n: int) -> float:  # noqa: N802
    """R chart lower factor: ``LCL = D3 * R_bar``; ``D3 = max(0, 1 - 3 d3 / d2)``."""
    return max(0.0, 1.0 - 3.0 * d3(n) / d2(n))


def D4(n: int) -> float:  # noqa: N802
    """R chart upper factor: ``UCL = D4 * R_bar``; ``D4 = 1 + 3 d3 / d2``."""
    return 1.0 + 3.0 * d3(n) / d2(n)


def B3(n: int) -> float:  # noqa: N802
    """S chart lower factor: ``LCL = B3 * S_bar``; ``B3 = max(0, 1 - 3 sqrt(1 - c4**2) / c4)``."""
    c = c4(n)
    return max(0.0, 1.0 - 3.0 * math.sqrt(1.0 - c * c) / c)


def B4(n: int) -> float:  # noqa: N802
    """S chart upper factor: ``UCL = B4 * S_bar``; ``B4 = 1 + 3 sqrt(1 - c4**2) / c4``."""
    c = c4(n)
    return 1.0 + 3.0 * math.sqrt(1.0 - c * c) / c
