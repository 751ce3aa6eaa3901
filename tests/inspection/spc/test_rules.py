"""Western Electric and Nelson rules: each hand-made series breaks exactly one rule of its set."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from inspection.spc.rules import (
    RULE_SETS,
    evaluate_rules,
    limit_rule,
    rule_set,
    select_rules,
    standardise,
)


def flags(series, rules="we", *, se=None, nsigmas=3.0):
    """Rules broken per 1-based point on a chart with centre 0, standard error 1 (or ``se``), limits +/- L se."""
    z = np.asarray(series, dtype=float)
    se = np.ones_like(z) if se is None else np.asarray(se, dtype=float)
    return {
        i + 1: names
        for i, names in evaluate_rules(
            z, np.zeros_like(z), -nsigmas * se, nsigmas * se, se, rule_set(rules), nsigmas=nsigmas
        ).items()
    }


# Breaks no rule of either set: beyond-1-sigma points scattered, sides and directions mixed,
# no run of 8 on one side, no 6-point trend, no 14 alternations, no 15 within 1 sigma.
QUIET = [
    0.5,
    -0.3,
    1.2,
    0.8,
    -0.6,
    -1.1,
    0.2,
    0.4,
    -0.2,
    1.6,
    0.3,
    -0.9,
    -0.4,
    0.7,
    1.1,
    -1.3,
    0.1,
    0.6,
    -0.5,
    0.9,
]

CASES = {
    # rule: (series, 1-based points it flags)
    "WE1": ([0.5, -0.5, 3.5, -0.5, 0.5], {3}),
    "WE2": ([0.5, 2.5, -0.5, 2.5, 0.5], {4}),
    "WE3": ([1.5, 1.5, -0.5, 1.5, 1.5], {5}),
    "WE4": ([-0.5] + [0.5] * 9, {9, 10}),
    "N1": ([0.5, -0.5, -3.2, -0.5, 0.5], {3}),
    "N2": ([-0.5] + [0.5] * 9, {10}),
    "N3": ([0.3, -1.2, -0.8, -0.3, 0.2, 0.6, 0.9, 0.1], {7}),
    "N4": ([0.5, -0.5] * 7, {14}),
    "N5": ([-0.5, -2.5, 0.5, -2.5, -0.5], {4}),
    "N6": ([-1.5, -1.5, 0.5, -1.5, -1.5], {5}),
    "N7": (
        [0.2, 0.4, -0.3, -0.1, 0.5, 0.3, -0.4, -0.2, 0.1, 0.3, -0.5, -0.2, 0.4, 0.6, -0.1],
        {15},
    ),
    "N8": ([1.5, -1.5, 1.5, 1.5, -1.5, -1.5, 1.5, -1.5], {8}),
}


@pytest.mark.parametrize("rules", ["we", "nelson"])
def test_quiet_series_breaks_no_rule(rules):
    assert flags(QUIET, rules) == {}


@pytest.mark.parametrize("rule", list(CASES))
def test_each_series_breaks_exactly_its_rule(rule):
    series, points = CASES[rule]
    rules = "we" if rule.startswith("WE") else "nelson"
    assert flags(series, rules) == {p: (rule,) for p in points}


def test_run_flags_every_point_from_the_completing_one():
    # 11 points above the centre: WE4 from the 8th, Nelson 2 from the 9th.
    series = [-0.5] + [0.5] * 11
    assert {p for p, r in flags(series, "we").items() if "WE4" in r} == set(range(9, 13))
    assert {p for p, r in flags(series, "nelson").items() if "N2" in r} == set(range(10, 13))


def test_zone_rules_need_the_last_point_beyond_and_the_same_side():
    # 2 of 3 beyond 2 sigma, but on opposite sides: no WE2.
    assert flags([2.5, -2.5, 0.0], "we") == {}
    # the two points beyond 2 sigma are the first two of the window; the third is not beyond
    assert flags([0.0, 2.5, 2.5, 0.5], "we") == {3: ("WE2",)}


def test_a_point_on_the_centre_line_breaks_a_run():
    series = [0.5] * 4 + [0.0] + [0.5] * 4
    assert flags(series, "we") == {}


def test_ties_break_a_trend_and_an_alternation():
    assert flags([-1.0, -0.6, -0.2, -0.2, 0.2, 0.6, 0.9], "nelson") == {}
    alternating = [0.5, -0.5] * 7
    alternating[7] = alternating[6]
    assert flags(alternating, "nelson") == {}


def test_nelson_8_needs_both_sides():
    # 8 points beyond 1 sigma all above: rule 8 does not apply (rules 2, 6 and the run rules do).
    hits = flags([1.5] * 8, "nelson")
    assert all("N8" not in r for r in hits.values())


def test_rules_on_per_point_limits_use_the_standardised_statistic():
    # Same z values with standard errors that vary per point flag the same points.
    z = np.array(CASES["WE2"][0] + CASES["WE3"][0])
    se = np.linspace(0.5, 3.0, z.size)
    statistic = 10.0 + z * se
    center = np.full_like(z, 10.0)
    hits = evaluate_rules(statistic, center, center - 3 * se, center + 3 * se, se, rule_set("we"))
    assert {i + 1: r for i, r in hits.items()} == flags(z, "we")


def test_zone_edges_scale_with_the_limit_width():
    # With L = 2.7 the 2-sigma zone edge is at 1.8 standard errors.
    assert flags([0.0, 1.9, 0.0, 1.9], "we", nsigmas=2.7) == {4: ("WE2",)}
    assert flags([0.0, 1.9, 0.0, 1.9], "we", nsigmas=3.0) == {}


def test_limit_test_uses_the_limits_given():
    # A clipped LCL (0 for an attribute chart) and a missing one (NaN, CUSUM arms).
    stat = np.array([0.0, 0.2, 6.0])
    hits = evaluate_rules(
        stat,
        np.full(3, 1.0),
        np.array([0.0, np.nan, 0.0]),
        np.full(3, 5.0),
        np.ones(3),
        rule_set("none"),
    )
    assert hits == {2: ("limits",)}


def test_undefined_points_neither_count_nor_extend_runs():
    z = np.array([0.5] * 5 + [np.nan] + [0.5] * 5)
    assert flags(z, "we") == {}
    z = standardise(np.array([1.0, 2.0]), np.array([1.0, 1.0]), np.array([0.0, 1.0]))
    assert np.isnan(z[0]) and z[1] == 1.0


def test_registry_errors_name_the_valid_choices():
    with pytest.raises(KeyError, match="valid: we, nelson, none"):
        rule_set("minitab")
    with pytest.raises(ValueError, match="WE5.*valid: WE1, WE2, WE3, WE4"):
        select_rules("we", ["WE5"])
    assert limit_rule("nelson").name == "N1"
    assert [r.name for r in RULE_SETS["we"]] == ["WE1", "WE2", "WE3", "WE4"]


@settings(max_examples=50, deadline=None)
@given(
    z=st.lists(st.floats(-4, 4, allow_nan=False), min_size=1, max_size=40),
    scale=st.floats(0.01, 100),
    offset=st.floats(-1e3, 1e3),
)
def test_flags_do_not_depend_on_the_unit(z, scale, offset):
    z = np.round(np.array(z), 3)  # away from rounding ties at the zone edges
    z[np.isin(np.abs(z), [1.0, 2.0, 3.0])] += 0.01
    se = np.full(z.size, scale)
    center = np.full(z.size, offset)
    hits = evaluate_rules(
        offset + scale * z, center, center - 3 * se, center + 3 * se, se, rule_set("nelson")
    )
    assert {i + 1: r for i, r in hits.items()} == flags(z, "nelson")
