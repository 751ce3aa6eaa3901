"""I-MR, X-bar/R, X-bar/S against qcc's published values (pistonrings, viscosity), Phase I and II.

qcc's vignette prints 7 significant digits. qcc takes ``d2`` from a table
rounded to three decimals (``d2(2) = 1.128``, ``d2(5) = 2.326``) where this
module integrates it exactly (1.128379, 2.325929); sigma estimated from ranges
therefore differs from qcc's in the 4th to 5th digit, and the tests compare the
quantity both compute identically (the mean range, ``sigma * d2``) at qcc's
printed precision, and limits at the matching tolerance.
"""

from __future__ import annotations

import numpy as np
import pytest

from inspection.spc import group_by_label, imr_chart, xbar_r_chart, xbar_s_chart
from inspection.spc.constants import A2, B4, D4, c4, d2


def flagged(panel, rule="WE1"):
    return sorted(i + 1 for i, names in panel.violations.items() if rule in names)


# -- X-bar / R: qcc `pistonrings` -------------------------------------------------------------


def test_xbar_r_pistonrings_phase_one(pistonrings):
    r = xbar_r_chart(pistonrings[:25])
    xbar, rng = r.panels
    assert (xbar.name, rng.name) == ("xbar", "r")
    assert r.center == pytest.approx(74.00118, abs=5e-6)
    assert r.sigma * d2(5) == pytest.approx(0.009785039 * 2.326, rel=5e-7)  # R_bar = 0.02276
    assert xbar.lcl == pytest.approx(np.full(25, 73.98805), abs=5e-6)
    assert xbar.ucl == pytest.approx(np.full(25, 74.0143), abs=5e-6)
    assert rng.center == pytest.approx(np.full(25, 0.02276), abs=5e-9)
    assert np.all(rng.lcl == 0)
    # qcc: 0.04812533 = R_bar + 3 d3 R_bar / 2.326; exactly, D4 R_bar = 0.0481260
    assert rng.ucl[0] == pytest.approx(0.04812533, rel=2e-5)
    assert rng.ucl[0] == pytest.approx(D4(5) * 0.02276, rel=1e-9)
    assert r.violations == {} and r.excluded == () and r.converged and r.iterations == 1


def test_xbar_limits_are_the_textbook_a2_r_bar(pistonrings):
    r = xbar_r_chart(pistonrings[:25])
    assert r.ucl[0] - r.center == pytest.approx(A2(5) * 0.02276, rel=1e-9)


def test_xbar_r_phase_two_flags_the_shifted_subgroups(pistonrings):
    phase1 = xbar_r_chart(pistonrings[:25])
    r = xbar_r_chart(pistonrings, center=phase1.center, sigma=phase1.sigma)
    assert r.phase == 2 and r.estimated == () and r.excluded == ()
    assert r.ucl == pytest.approx(phase1.ucl[0])
    # subgroup means 37: 74.0166, 38: 74.0196, 39: 74.0234 exceed the UCL 74.0143 (40: 74.0128 does not)
    assert flagged(r.panels[0]) == [37, 38, 39]
    assert flagged(r.panels[1]) == []


def test_xbar_s_pistonrings(pistonrings):
    r = xbar_s_chart(pistonrings[:25])
    xbar, s = r.panels
    assert s.name == "s"
    assert r.sigma == pytest.approx(0.009829977, abs=5e-10)
    assert s.center[0] == pytest.approx(0.009240037, abs=5e-10)
    assert s.lcl[0] == 0
    assert s.ucl[0] == pytest.approx(0.01930242, abs=5e-9)
    assert s.ucl[0] == pytest.approx(B4(5) * s.center[0], rel=1e-12)
    assert xbar.ucl[0] == pytest.approx(r.center + 3 * 0.009829977 / np.sqrt(5), abs=5e-9)
    assert r.violations == {}


def test_phase_one_removes_a_subgroup_out_of_control_on_either_panel():
    rng = np.random.default_rng(3)
    groups = 10 + rng.normal(0, 1, (20, 4))
    groups[7] = [
        10.0,
        16.0,
        4.0,
        10.0,
    ]  # mean 10: in control on X-bar, range 12 far above the R chart's UCL
    r = xbar_r_chart(groups)
    assert 7 in r.excluded
    assert r.sigma == pytest.approx(
        np.mean([np.ptp(g) / d2(4) for i, g in enumerate(groups) if i not in r.excluded])
    )
    assert "r:WE1" in r.violations[7]


def test_unequal_subgroups_get_per_point_limits_and_pooled_sigma():
    groups = [[1.0, 2.0], [1.5, 2.5, 2.0, 1.0], [2.0, 1.0, 3.0]]
    r = xbar_r_chart(groups)
    sigma = np.mean([1.0 / d2(2), 1.5 / d2(4), 2.0 / d2(3)])  # mean of R_i / d2(n_i)
    mean = (3.0 + 7.0 + 6.0) / 9  # grand mean of all observations
    assert r.sigma == pytest.approx(sigma)
    assert r.center == pytest.approx(mean)
    assert r.ucl == pytest.approx(mean + 3 * sigma / np.sqrt([2, 4, 3]))
    assert r.panels[1].center == pytest.approx(sigma * np.array([d2(2), d2(4), d2(3)]))
    s = xbar_s_chart(groups)
    assert s.sigma == pytest.approx(np.mean([np.std(g, ddof=1) / c4(len(g)) for g in groups]))
    assert s.sizes.tolist() == [2, 4, 3]


def test_nan_marks_missing_observations_in_a_matrix():
    full = xbar_r_chart([[1.0, 2.0], [1.5, 2.5, 2.0], [2.0, 1.0]])
    padded = xbar_r_chart(np.array([[1.0, 2.0, np.nan], [1.5, 2.5, 2.0], [2.0, 1.0, np.nan]]))
    assert padded.ucl == pytest.approx(full.ucl)
    assert padded.sizes.tolist() == [2, 3, 2]


def test_group_by_label_keeps_order_of_first_appearance():
    groups, labels = group_by_label([1, 2, 3, 4, 5], ["b", "a", "b", "c", "a"])
    assert labels == ["b", "a", "c"]
    assert [g.tolist() for g in groups] == [[1, 3], [2, 5], [4]]


# -- I-MR: qcc `viscosity` ---------------------------------------------------------------------


def test_imr_viscosity_trial_limits(viscosity):
    r = imr_chart(viscosity, max_iterations=1)
    i, mr = r.panels
    assert (i.name, mr.name) == ("i", "mr")
    assert r.center == pytest.approx(34.088, abs=5e-6)
    assert r.sigma * d2(2) == pytest.approx(0.5076521 * 1.128, rel=5e-7)  # MR_bar
    assert i.ucl[0] - i.lcl[0] == pytest.approx(6 * r.sigma)
    assert np.isnan(mr.statistic[0]) and mr.statistic[1] == pytest.approx(0.35)
    assert mr.ucl[0] == pytest.approx(D4(2) * r.sigma * d2(2))
    assert flagged(i) == [4] and flagged(mr) == [4]  # batch 4: temperature controller failure


def test_imr_phase_one_removes_batch_4_as_qcc_does(viscosity):
    r = imr_chart(viscosity)
    assert [k + 1 for k in r.excluded] == [4] and r.converged and r.iterations == 2
    # qcc, viscosity[-4]: centre 33.98947, sigma 0.4117415 (with d2 = 1.128), limits 32.75425 35.2247
    assert r.center == pytest.approx(33.98947, abs=5e-6)
    assert r.sigma * d2(2) == pytest.approx(0.4117415 * 1.128, rel=5e-7)
    assert r.lcl[0] == pytest.approx(33.98947368 - 3 * 0.4117415 * 1.128 / d2(2), abs=5e-6)
    # an MR beyond its limit is flagged but is not what removes a point
    assert "mr:WE1" in r.violations[3]


def test_imr_phase_two_with_known_parameters():
    r = imr_chart([10.0, 10.5, 13.5, 9.5], center=10.0, sigma=1.0)
    assert r.phase == 2 and r.lcl == pytest.approx([7.0] * 4) and r.ucl == pytest.approx([13.0] * 4)
    assert flagged(r.panels[0]) == [3]
    assert r.panels[1].ucl[0] == pytest.approx(D4(2) * d2(2))  # (d2 + 3 d3) sigma = 3.686
    assert flagged(r.panels[1]) == [4]  # moving ranges 0.5, 3.0, 4.0


def test_known_centre_with_estimated_sigma_is_still_phase_one():
    r = imr_chart([1.0, 2.0, 1.0, 2.0], center=1.5)
    assert r.phase == 1 and r.estimated == ("sigma",) and r.center == 1.5
    assert r.sigma == pytest.approx(1.0 / d2(2))


# -- bad input ---------------------------------------------------------------------------------


def test_subgroups_of_one_are_refused_with_a_hint():
    with pytest.raises(ValueError, match="subgroup.*2, 3.*imr"):
        xbar_r_chart([[1.0, 2.0], [3.0], [4.0]])


def test_constant_data_cannot_give_a_sigma():
    with pytest.raises(ValueError, match="sigma estimate .* is 0"):
        imr_chart([5.0, 5.0, 5.0])


def test_non_finite_values_are_refused():
    with pytest.raises(ValueError, match="point 2 is inf"):
        imr_chart([1.0, np.inf, 2.0])
    with pytest.raises(ValueError, match="subgroup 2 holds an infinite"):
        xbar_s_chart([[1.0, 2.0], [1.0, np.inf]])


def test_sigma_must_be_positive():
    with pytest.raises(ValueError, match="sigma must be a finite number > 0"):
        xbar_r_chart([[1.0, 2.0], [3.0, 4.0]], sigma=0.0)
