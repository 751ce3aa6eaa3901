"""Western Electric and Nelson run rules on a control chart's plotted statistic.

Every rule except the limit test works on the *standardised* statistic
``z_i = (statistic_i - center_i) / se_i``, where ``se_i`` is the standard error
of point ``i``. This makes the zones the same on a chart with per-point limits
(variable-n p and u charts, X-bar charts with unequal subgroups) as on one with
constant limits, where ``z`` is an affine map of the statistic and the rules
flag the same points. The zone edges are thirds of the limit width ``L``
(``nsigmas``): with the usual ``L = 3`` they are at 1 and 2 sigma. The limit
test compares the statistic with the chart's own limits (which may be clipped,
e.g. an attribute chart's LCL at 0, or absent, a CUSUM's lower limit).

A point is flagged where a pattern is complete: for "k of m" rules the last
point of the window, which must itself lie beyond the zone edge; for runs,
every point from the one that completes the run to the end of the run (as qcc
does). Points whose ``z`` is undefined (NaN, e.g. a zero standard
error) never count as beyond a zone edge and break every run. A point exactly
on the centre line is on neither side.

The definitions are written out, with references, in ``docs/spc.md``.

References
----------
Western Electric Co. (1956). *Statistical Quality Control Handbook*.
Nelson, L. S. (1984). The Shewhart control chart - tests for special causes.
*Journal of Quality Technology* 16(4), 237-239.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

__all__ = [
    "RULE_SETS",
    "Rule",
    "beyond_limits",
    "evaluate_rules",
    "k_of_m_beyond",
    "limit_rule",
    "rule_set",
    "run_alternating",
    "run_beyond_both_sides",
    "run_same_side",
    "run_trend",
    "run_within",
    "select_rules",
    "standardise",
]


# -- pattern detectors -------------------------------------------------------------------------


def _run_flags(condition: np.ndarray, length: int) -> np.ndarray:
    """Flag every element from the ``length``-th of a run of True values to the end of that run."""
    count = np.zeros(condition.shape, dtype=np.int64)
    running = 0
    for i, c in enumerate(condition):
        running = running + 1 if c else 0
        count[i] = running
    return count >= length


def standardise(statistic: np.ndarray, center: np.ndarray, se: np.ndarray) -> np.ndarray:
    """Standardised statistic ``(statistic - center) / se``; NaN where ``se`` is 0 or not finite.

    Parameters
    ----------
    statistic, center, se : (n,) float64
        Plotted statistic, centre line and standard error of each point.

    Returns
    -------
    z : (n,) float64
        Distance from the centre line in standard errors.
    """
    statistic, center, se = (np.asarray(a, dtype=np.float64) for a in (statistic, center, se))
    z = np.full(statistic.shape, np.nan)
    ok = np.isfinite(se) & (se > 0) & np.isfinite(statistic) & np.isfinite(center)
    z[ok] = (statistic[ok] - center[ok]) / se[ok]
    return z


def beyond_limits(statistic: np.ndarray, lcl: np.ndarray, ucl: np.ndarray) -> np.ndarray:
    """Points strictly above the UCL or strictly below the LCL (NaN limit = no limit on that side).

    Parameters
    ----------
    statistic, lcl, ucl : (n,) float64

    Returns
    -------
    (n,) bool
    """
    with np.errstate(invalid="ignore"):
        above = np.isfinite(ucl) & (statistic > ucl)
        below = np.isfinite(lcl) & (statistic < lcl)
    return np.asarray(above | below, dtype=bool)


def k_of_m_beyond(z: np.ndarray, k: int, m: int, edge: float) -> np.ndarray:
    """``k`` of ``m`` consecutive points beyond ``edge`` standard errors, all on one side.

    The last point of the window is flagged, and only if it is itself beyond the
    edge on that side (Western Electric rules 2 and 3, Nelson rules 5 and 6).

    Parameters
    ----------
    z : (n,) float64
        Standardised statistic (see :func:`standardise`).
    k, m : int
        Points required beyond the edge, and window length.
    edge : float
        Zone edge in standard errors (2 L / 3 or L / 3).

    Returns
    -------
    (n,) bool
    """
    flags = np.zeros(z.shape, dtype=bool)
    if z.size < m:
        return flags
    with np.errstate(invalid="ignore"):
        for side in (z > edge, z < -edge):
            counts = sliding_window_view(side, m).sum(axis=1)
            flags[m - 1 :] |= (counts >= k) & side[m - 1 :]
    return flags


def run_same_side(z: np.ndarray, length: int) -> np.ndarray:
    """``length`` or more points in a row on the same side of the centre line (WE rule 4, Nelson rule 2)."""
    with np.errstate(invalid="ignore"):
        return _run_flags(z > 0, length) | _run_flags(z < 0, length)


def run_trend(z: np.ndarray, length: int) -> np.ndarray:
    """``length`` points in a row steadily increasing or steadily decreasing (Nelson rule 3).

    ``length`` points make ``length - 1`` successive differences of one sign; a
    tie (or an undefined point) ends the trend.
    """
    flags = np.zeros(z.shape, dtype=bool)
    if z.size < length:
        return flags
    diffs = np.diff(z)
    with np.errstate(invalid="ignore"):
        flags[1:] = _run_flags(diffs > 0, length - 1) | _run_flags(diffs < 0, length - 1)
    return flags


def run_alternating(z: np.ndarray, length: int) -> np.ndarray:
    """``length`` points in a row alternating up and down (Nelson rule 4).

    ``length`` points make ``length - 1`` differences and ``length - 2``
    consecutive changes of direction.
    """
    flags = np.zeros(z.shape, dtype=bool)
    if z.size < length:
        return flags
    diffs = np.diff(z)
    with np.errstate(invalid="ignore"):
        turns = diffs[1:] * diffs[:-1] < 0  # turns[j]: direction changes at point j + 1
    flags[2:] = _run_flags(turns, length - 2)
    return flags


def run_within(z: np.ndarray, length: int, edge: float) -> np.ndarray:
    """``length`` points in a row within ``edge`` standard errors of the centre line, either side (Nelson rule 7)."""
    with np.errstate(invalid="ignore"):
        return _run_flags(np.abs(z) <= edge, length)


def run_beyond_both_sides(z: np.ndarray, length: int, edge: float) -> np.ndarray:
    """``length`` points in a row beyond ``edge`` standard errors, with points on both sides (Nelson rule 8).

    None of the points lies within the edge, and the window holds at least one
    point above and one below the centre line (Nelson's "on both sides"; a
    one-sided run is caught by the run and zone rules). The last point of each
    such window is flagged.
    """
    flags = np.zeros(z.shape, dtype=bool)
    if z.size < length:
        return flags
    with np.errstate(invalid="ignore"):
        above, below = z > edge, z < -edge
    wa = sliding_window_view(above, length)
    wb = sliding_window_view(below, length)
    flags[length - 1 :] = (wa | wb).all(axis=1) & wa.any(axis=1) & wb.any(axis=1)
    return flags


# -- rule registry -----------------------------------------------------------------------------

RuleTest = Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float], np.ndarray]


@dataclass(frozen=True)
class Rule:
    """One run rule: its name as reported on flagged points, a description, and its test.

    ``test(statistic, lcl, ucl, z, nsigmas)`` returns the ``(n,)`` bool mask of
    the points the rule flags.
    """

    name: str
    description: str
    test: RuleTest

    @property
    def is_limit_test(self) -> bool:
        """True for the rule that flags points beyond the control limits."""
        return self.test is _limit_test


def _limit_test(statistic, lcl, ucl, z, nsigmas):
    return beyond_limits(statistic, lcl, ucl)


def _zone_test(k: int, m: int, third: int) -> RuleTest:
    return lambda statistic, lcl, ucl, z, nsigmas: k_of_m_beyond(z, k, m, third * nsigmas / 3.0)


def _side_test(length: int) -> RuleTest:
    return lambda statistic, lcl, ucl, z, nsigmas: run_same_side(z, length)


_BEYOND = "1 point beyond the control limits"
_TWO_OF_THREE = "2 of 3 points in a row beyond 2 sigma, same side"
_FOUR_OF_FIVE = "4 of 5 points in a row beyond 1 sigma, same side"

WESTERN_ELECTRIC: tuple[Rule, ...] = (
    Rule("WE1", _BEYOND, _limit_test),
    Rule("WE2", _TWO_OF_THREE, _zone_test(2, 3, 2)),
    Rule("WE3", _FOUR_OF_FIVE, _zone_test(4, 5, 1)),
    Rule("WE4", "8 points in a row on one side of the centre line", _side_test(8)),
)

NELSON: tuple[Rule, ...] = (
    Rule("N1", _BEYOND, _limit_test),
    Rule("N2", "9 points in a row on one side of the centre line", _side_test(9)),
    Rule(
        "N3",
        "6 points in a row steadily increasing or decreasing",
        lambda s, lo, hi, z, L: run_trend(z, 6),
    ),
    Rule(
        "N4",
        "14 points in a row alternating up and down",
        lambda s, lo, hi, z, L: run_alternating(z, 14),
    ),
    Rule("N5", _TWO_OF_THREE, _zone_test(2, 3, 2)),
    Rule("N6", _FOUR_OF_FIVE, _zone_test(4, 5, 1)),
    Rule(
        "N7",
        "15 points in a row within 1 sigma, either side",
        lambda s, lo, hi, z, L: run_within(z, 15, L / 3.0),
    ),
    Rule(
        "N8",
        "8 points in a row beyond 1 sigma, on both sides",
        lambda s, lo, hi, z, L: run_beyond_both_sides(z, 8, L / 3.0),
    ),
)

LIMITS_ONLY: tuple[Rule, ...] = (Rule("limits", _BEYOND, _limit_test),)

RULE_SETS: Mapping[str, tuple[Rule, ...]] = {
    "we": WESTERN_ELECTRIC,
    "nelson": NELSON,
    "none": LIMITS_ONLY,
}
"""Rule sets by name: ``we`` (Western Electric 1-4), ``nelson`` (Nelson 1-8), ``none`` (limits only)."""


def rule_set(name: str) -> tuple[Rule, ...]:
    """The rules of a named set; ``KeyError`` lists the valid names."""
    try:
        return RULE_SETS[name]
    except KeyError:
        raise KeyError(f"unknown rule set {name!r}; valid: {', '.join(RULE_SETS)}") from None


def limit_rule(name: str) -> Rule:
    """The beyond-limits rule of a named set (``WE1``, ``N1`` or ``limits``)."""
    return next(r for r in rule_set(name) if r.is_limit_test)


def select_rules(set_name: str, names: Sequence[str]) -> tuple[Rule, ...]:
    """Rules of set ``set_name`` with the given names; ``ValueError`` names any that are not in the set."""
    rules = {r.name: r for r in rule_set(set_name)}
    unknown = [n for n in names if n not in rules]
    if unknown:
        raise ValueError(
            f"rule(s) {', '.join(unknown)} not in rule set {set_name!r}; valid: {', '.join(rules)}"
        )
    return tuple(rules[n] for n in names)


def evaluate_rules(
    statistic: np.ndarray,
    center: np.ndarray,
    lcl: np.ndarray,
    ucl: np.ndarray,
    se: np.ndarray,
    rules: Sequence[Rule],
    *,
    nsigmas: float = 3.0,
) -> dict[int, tuple[str, ...]]:
    """The rules each point breaks.

    Parameters
    ----------
    statistic, center, lcl, ucl, se : (n,) float64
        The plotted statistic, its centre line, limits (NaN = no limit) and
        standard error, per point.
    rules : sequence of Rule
        Rules to test, e.g. ``rule_set("we")``.
    nsigmas : float
        Limit width ``L`` in standard errors; the zone edges are ``L/3`` and ``2L/3``.

    Returns
    -------
    dict of int to tuple of str
        0-based point index -> names of the rules it breaks, in rule order;
        only points that break at least one rule appear.
    """
    statistic, center, lcl, ucl, se = (
        np.asarray(a, dtype=np.float64) for a in (statistic, center, lcl, ucl, se)
    )
    z = standardise(statistic, center, se)
    broken: dict[int, list[str]] = {}
    for rule in rules:
        for i in np.flatnonzero(rule.test(statistic, lcl, ucl, z, nsigmas)):
            broken.setdefault(int(i), []).append(rule.name)
    return {i: tuple(names) for i, names in sorted(broken.items())}
