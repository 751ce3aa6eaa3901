"""EWMA and tabular CUSUM against Montgomery's worked examples and qcc.

Montgomery, D. C., *Introduction to Statistical Quality Control* (6th ed. 2009,
also 7th and 8th), Table 9.1 data (target 10, sigma 1):

- Example 9.1, tabular CUSUM with k = 0.5, h = 5 (Table 9.2): the C+ column,
  first signal at period 29 with C+ = 5.28 and N+ = 7, C+ = 5.30 at period 30
  (the sums are not reset), no lower signal. The column is as transcribed in
  the public repository ``process_improve`` (tests/test_cusum.py, periods
  1-29); periods 27-30 and the signal agree with a second, independent
  reproduction in another public repository.
- Example 9.2, EWMA with lambda = 0.10, L = 2.7: z_i to six significant digits
  as transcribed in ``jchester/spc-kit`` (spec/montgomery_spec.rb); z_29 =
  10.6468 against UCL_29 = 10.6187 and the first signal at period 29 agree
  with a second reproduction; the first limits 9.73 / 10.27 and the steady
  state 9.38 / 10.62 are the example's own arithmetic.

The book itself was not at hand to check against.
"""

from __future__ import annotations

import numpy as np
import pytest

from inspection.spc import cusum_chart, ewma_chart, imr_chart
from inspection.spc.constants import d2
from inspection.spc.timeweighted import ewma_statistic, ewma_variance, tabular_cusum

MONTGOMERY_EWMA_Z = [
    9.945, 9.7495, 9.70355, 9.8992, 10.1253, 10.1307, 9.92167, 10.0755, 9.98796, 10.0232,
    9.92384, 10.0785, 10.1216, 10.0495, 10.0525, 9.98426, 10.0478, 10.074, 9.91864, 10.0108,
    10.0997, 10.0227, 10.2495, 10.3745, 10.3971, 10.4654, 10.4568, 10.5731, 10.6468, 10.6341,
]  # fmt: skip

MONTGOMERY_CUSUM_UPPER = [
    0.0, 0.0, 0.0, 1.16, 2.82, 2.50, 0.04, 1.00, 0.0, 0.0, 0.0, 0.97, 0.98, 0.0, 0.0,
    0.0, 0.12, 0.0, 0.0, 0.34, 0.74, 0.0, 1.79, 2.79, 2.89, 3.47, 3.35, 4.47, 5.28, 5.30,
]  # fmt: skip


def signals(panel):
    return sorted(i + 1 for i in panel.violations)


# -- EWMA --------------------------------------------------------------------------------------


def test_ewma_montgomery_example_9_2(montgomery_9_1):
    r = ewma_chart(montgomery_9_1, lam=0.1, nsigmas=2.7, center=10.0, sigma=1.0)
    assert r.phase == 2 and r.panels[0].name == "ewma"
    assert r.statistic == pytest.approx(MONTGOMERY_EWMA_Z, abs=5.01e-5)  # 6 significant digits
    assert (round(r.lcl[0], 2), round(r.ucl[0], 2)) == (9.73, 10.27)
    assert (round(r.lcl[1], 2), round(r.ucl[1], 2)) == (9.64, 10.36)
    assert r.ucl[28] == pytest.approx(10.6187, abs=5e-5)
    assert signals(r.panels[0]) == [29, 30]
    assert r.violations[28] == ("WE1",)


def test_ewma_exact_limits_widen_to_the_asymptotic_ones(montgomery_9_1):
    exact = ewma_chart(montgomery_9_1, lam=0.1, nsigmas=2.7, center=10.0, sigma=1.0)
    steady = ewma_chart(
        montgomery_9_1, lam=0.1, nsigmas=2.7, center=10.0, sigma=1.0, asymptotic=True
    )
    assert np.all(np.diff(exact.ucl) > 0)
    assert steady.ucl == pytest.approx(np.full(30, 10 + 2.7 * np.sqrt(0.1 / 1.9)))
    assert (
        round(steady.ucl[0], 2) == 10.62 and round(steady.lcl[0], 2) == 9.38
    )  # Montgomery's steady state
    assert np.all(exact.ucl < steady.ucl) and exact.ucl[-1] == pytest.approx(
        steady.ucl[-1], abs=2e-3
    )
    assert steady.design["limits"] == "asymptotic" and exact.design["limits"] == "exact"


def test_ewma_pistonrings_subgroup_means_as_qcc(pistonrings):
    # qcc: ewma(diameter[1:25,], lambda = 0.2, nsigmas = 3), sigma from R_bar / d2 (qcc: d2 = 2.326)
    r = ewma_chart(pistonrings[:25], lam=0.2, nsigmas=3.0)
    assert r.phase == 1 and r.estimated == ("center", "sigma")
    assert r.center == pytest.approx(74.00118, abs=5e-6)
    assert r.lcl[[0, 1, 24]] == pytest.approx([73.99855, 73.99781, 73.99680], abs=5e-6)
    assert r.ucl[[0, 1, 24]] == pytest.approx([74.00380, 74.00454, 74.00555], abs=5e-6)


def test_ewma_with_weight_one_is_the_individuals_chart(montgomery_9_1):
    e = ewma_chart(montgomery_9_1, lam=1.0, nsigmas=3.0)
    i = imr_chart(montgomery_9_1, max_iterations=1)
    assert e.statistic == pytest.approx(montgomery_9_1)
    assert e.ucl == pytest.approx(i.ucl) and e.lcl == pytest.approx(i.lcl)


def test_ewma_variance_recursion_equals_the_closed_form():
    lam, n = 0.25, 4.0
    v = ewma_variance(np.full(12, 1.0 / n), lam)
    i = np.arange(1, 13)
    assert v == pytest.approx(1.0 / n * lam / (2 - lam) * (1 - (1 - lam) ** (2 * i)))


def test_ewma_variance_follows_the_subgroup_sizes():
    # a large subgroup shrinks the EWMA variance at that point; later points remember it
    big = ewma_variance(np.array([1.0, 1.0 / 100, 1.0]), 0.5)
    same = ewma_variance(np.ones(3), 0.5)
    assert big[0] == same[0] and big[1] < same[1] and big[2] < same[2]


def test_ewma_statistic_is_affine():
    x = np.array([3.0, 5.0, 4.0, 8.0])
    z = ewma_statistic(x, 0.3, 4.0)
    assert ewma_statistic(2.5 * x - 7, 0.3, 2.5 * 4.0 - 7) == pytest.approx(2.5 * z - 7)


# -- CUSUM -------------------------------------------------------------------------------------


def test_cusum_montgomery_example_9_1(montgomery_9_1):
    r = cusum_chart(montgomery_9_1, k=0.5, h=5.0, center=10.0, sigma=1.0)
    upper, lower = r.panels
    assert (upper.name, lower.name) == ("cusum_upper", "cusum_lower")
    assert upper.statistic == pytest.approx(MONTGOMERY_CUSUM_UPPER, abs=1e-9)
    assert signals(upper) == [29, 30] and signals(lower) == []
    # C+ leaves zero after period 22 and stays above it: N+ = 7 at the signal, the shift began after 22
    assert upper.statistic[21] == 0 and np.all(upper.statistic[22:29] > 0)
    # C-_1 = 9.5 - 9.45, C-_2 = 0.05 + 9.5 - 7.99, C-_3 = 1.56 + 9.5 - 9.29
    assert lower.statistic[:3] == pytest.approx([0.05, 1.56, 1.77], abs=1e-9)
    assert np.all(np.isnan(upper.lcl)) and np.all(upper.ucl == 5.0)
    assert r.violations == {28: ("WE1",), 29: ("WE1",)}


def test_cusum_lower_arm_detects_a_downward_shift():
    x = np.r_[np.zeros(5), np.full(8, -1.5)]
    r = cusum_chart(x, k=0.5, h=4.0, center=0.0, sigma=1.0, rules="nelson")
    # C- grows by 1.0 a point from the 6th: exceeds 4 at the 10th
    assert signals(r.panels[1]) == [10, 11, 12, 13] and signals(r.panels[0]) == []
    assert r.violations[9] == ("cusum_lower:N1",)


def test_cusum_of_subgroup_means_is_in_standard_errors():
    groups = np.array([[1.0, 3.0], [2.0, 2.0], [5.0, 5.0]])
    r = cusum_chart(groups, k=0.5, h=5.0, center=2.0, sigma=1.0)
    y = (groups.mean(axis=1) - 2.0) / (1.0 / np.sqrt(2))
    up, lo = tabular_cusum(y, 0.5)
    assert r.panels[0].statistic == pytest.approx(up) and r.panels[1].statistic == pytest.approx(lo)
    assert r.sizes.tolist() == [2, 2, 2]


def test_cusum_does_not_depend_on_the_unit(montgomery_9_1):
    a = cusum_chart(montgomery_9_1, center=10.0, sigma=1.0)
    b = cusum_chart(25.4 * montgomery_9_1 + 3, center=25.4 * 10 + 3, sigma=25.4)
    assert b.panels[0].statistic == pytest.approx(a.panels[0].statistic)
    assert b.violations == a.violations


def test_estimated_parameters_use_moving_ranges_for_individuals(montgomery_9_1):
    r = cusum_chart(montgomery_9_1)
    assert r.phase == 1 and r.center == pytest.approx(montgomery_9_1.mean())
    assert r.sigma == pytest.approx(np.abs(np.diff(montgomery_9_1)).mean() / d2(2))
    assert r.design["sigma_estimator"] == "MR/d2" and r.excluded == ()


# -- bad input ---------------------------------------------------------------------------------


@pytest.mark.parametrize("lam", [0.0, -0.1, 1.5])
def test_ewma_weight_outside_the_unit_interval_is_refused(lam):
    with pytest.raises(ValueError, match="lambda"):
        ewma_chart([1.0, 2.0, 3.0], lam=lam)


@pytest.mark.parametrize(("k", "h", "message"), [(-0.5, 5.0, "k must be"), (0.5, 0.0, "h must be")])
def test_degenerate_cusum_designs_are_refused(k, h, message):
    with pytest.raises(ValueError, match=message):
        cusum_chart([1.0, 2.0, 3.0], k=k, h=h)


def test_sigma_cannot_be_estimated_from_one_point():
    with pytest.raises(ValueError, match="at least 2 points"):
        ewma_chart([1.0])
    assert ewma_chart([1.0], center=0.0, sigma=1.0).n_points == 1
