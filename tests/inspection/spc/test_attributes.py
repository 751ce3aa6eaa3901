"""p, np, c, u charts against qcc's published values, Phase I iteration, Phase II, variable n.

Expected values are those printed by qcc's vignette (``docs/articles/qcc.html``,
R prints 7 significant digits); tolerances are half a unit of the last printed digit.
"""

from __future__ import annotations

import numpy as np
import pytest

from inspection.spc import c_chart, np_chart, p_chart, u_chart


def flagged(result, rule="WE1"):
    """1-based points of the main panel that break ``rule``."""
    return sorted(i + 1 for i, names in result.panels[0].violations.items() if rule in names)


# -- p chart: qcc `orangejuice` ----------------------------------------------------------------


def test_p_chart_orangejuice_trial_limits(orangejuice):
    r = p_chart(orangejuice[:30], np.full(30, 50), max_iterations=1)
    assert r.center == pytest.approx(0.2313333, abs=5e-8)
    assert r.lcl == pytest.approx(np.full(30, 0.05242755), abs=5e-9)
    assert r.ucl == pytest.approx(np.full(30, 0.4102391), abs=5e-8)
    assert flagged(r) == [15, 23]
    assert r.phase == 1 and r.estimated == ("center",) and r.sigma is None
    assert r.excluded == () and not r.converged  # one pass allowed, two points still to remove


def test_p_chart_phase_one_reestimates_without_the_removed_samples(orangejuice):
    r = p_chart(orangejuice[:30], np.full(30, 50), max_iterations=2)
    assert [i + 1 for i in r.excluded] == [15, 23]
    assert r.center == pytest.approx(0.215, abs=5e-8)
    assert r.lcl[0] == pytest.approx(0.04070284, abs=5e-9)
    assert r.ucl[0] == pytest.approx(0.3892972, abs=5e-8)
    # Sample 21 (20/50 = 0.40) is above the revised UCL: Montgomery keeps it (no assignable
    # cause found); the automatic iteration removes it in the next pass.
    assert 21 in flagged(r) and not r.converged


def test_p_chart_phase_one_iterates_until_nothing_is_removed(orangejuice):
    r = p_chart(orangejuice[:30], np.full(30, 50))
    assert [i + 1 for i in r.excluded] == [15, 21, 23]
    assert r.center == pytest.approx((orangejuice[:30].sum() - 22 - 24 - 20) / (27 * 50))
    assert r.iterations == 3 and r.converged
    assert r.exclude_rules == ("WE1",)
    # the removed points are still plotted and flagged against the final limits
    assert set(flagged(r)) >= {15, 21, 23}


def test_p_chart_exclusion_can_use_other_rules(orangejuice):
    only_limits = p_chart(orangejuice[:30], np.full(30, 50))
    with_zone = p_chart(orangejuice[:30], np.full(30, 50), exclude=("WE1", "WE2"))
    assert set(with_zone.excluded) > set(only_limits.excluded)
    once = p_chart(orangejuice[:30], np.full(30, 50), exclude=())
    assert (
        once.excluded == ()
        and once.iterations == 1
        and once.center == pytest.approx(0.2313333, abs=5e-8)
    )


def test_p_chart_phase_two_applies_frozen_limits(orangejuice):
    r = p_chart(orangejuice, np.full(54, 50), center=0.215)
    assert r.phase == 2 and r.estimated == () and r.excluded == () and r.iterations == 0
    assert r.lcl == pytest.approx(np.full(54, 0.04070284), abs=5e-9)
    assert r.ucl == pytest.approx(np.full(54, 0.3892972), abs=5e-8)
    # beyond the frozen limits: 15, 21, 23 above; sample 41 (2/50 = 0.04) just below the LCL
    assert flagged(r) == [15, 21, 23, 41]
    # after the process change the new samples sit below the old centre: sample 33 (12/50) is
    # the last above it, so the first run of 8 below is 34-41
    assert flagged(r, "WE4")[0] == 41


def test_np_chart_orangejuice(orangejuice):
    r = np_chart(orangejuice[:30], np.full(30, 50), max_iterations=1)
    assert r.center * 50 == pytest.approx(11.56667, abs=5e-6)
    assert r.center_line[0] == pytest.approx(11.56667, abs=5e-6)
    assert r.lcl[0] == pytest.approx(2.621377, abs=5e-7)
    assert r.ucl[0] == pytest.approx(20.51196, abs=5e-6)
    assert flagged(r) == [15, 23]


def test_np_is_n_times_p_with_variable_sizes():
    counts, sizes = np.array([3, 9, 2, 14, 5]), np.array([40, 120, 25, 150, 60])
    p, n = p_chart(counts, sizes), np_chart(counts, sizes)
    assert n.center == pytest.approx(p.center)
    for attr in ("statistic", "center_line", "lcl", "ucl"):
        assert getattr(n, attr) == pytest.approx(getattr(p, attr) * sizes)
    assert n.violations == p.violations


# -- variable n --------------------------------------------------------------------------------


def test_p_chart_limits_per_sample_size_by_hand():
    r = p_chart([2, 10, 3], [20, 100, 30])
    # p_bar = 15 / 150 = 0.1; se = sqrt(0.09 / n) = 0.0670820, 0.03, 0.0547723
    assert r.center == pytest.approx(0.1)
    assert r.panels[0].se == pytest.approx([0.0670820, 0.03, 0.0547723], abs=5e-8)
    assert r.ucl == pytest.approx([0.3012461, 0.19, 0.2643168], abs=5e-8)
    assert r.lcl == pytest.approx([0.0, 0.01, 0.0], abs=1e-12)  # clipped at 0 where p - 3 se < 0


def test_larger_samples_get_narrower_limits():
    sizes = np.array([10, 50, 200, 1000])
    r = p_chart([1, 5, 20, 100], sizes)
    width = r.ucl - r.lcl
    assert np.all(np.diff(width) < 0)
    # the same fraction can be in control for a small sample and out of control for a large one
    r = p_chart([4, 40], [20, 200], center=0.1)
    assert flagged(r) == [2]


def test_u_chart_limits_per_sample_size():
    r = u_chart([3, 80, 1], [1.5, 40.0, 0.5], center=2.0)
    assert r.statistic == pytest.approx([2.0, 2.0, 2.0])
    assert r.ucl == pytest.approx(2.0 + 3 * np.sqrt(2.0 / np.array([1.5, 40.0, 0.5])))
    assert r.lcl == pytest.approx(
        [0.0, 2.0 - 3 * np.sqrt(2.0 / 40.0), 0.0]
    )  # clipped at 0 for small n


# -- c and u charts: qcc `circuit` and `pcmanufact` ---------------------------------------------


def test_c_chart_circuit(circuit):
    r = c_chart(circuit, max_iterations=1)
    assert r.center == pytest.approx(19.84615, abs=5e-6)
    assert r.lcl[0] == pytest.approx(6.481447, abs=5e-7)
    assert r.ucl[0] == pytest.approx(33.21086, abs=5e-6)
    assert flagged(r) == [6, 20]
    r = c_chart(circuit)
    assert [i + 1 for i in r.excluded] == [6, 20] and r.converged
    assert r.center == pytest.approx(19.66667, abs=5e-6)
    assert r.lcl[0] == pytest.approx(6.362532, abs=5e-7)
    assert r.ucl[0] == pytest.approx(32.9708, abs=5e-5)


def test_u_chart_circuit_per_board(circuit):
    r = u_chart(circuit, np.full(circuit.size, 100))
    assert r.center == pytest.approx(0.1966667, abs=5e-8)
    assert r.lcl[0] == pytest.approx(0.06362532, abs=5e-9)
    assert r.ucl[0] == pytest.approx(0.329708, abs=5e-7)


def test_u_chart_pcmanufact(pcmanufact):
    r = u_chart(pcmanufact, np.full(20, 5))
    assert r.center == pytest.approx(1.93, abs=5e-9)
    assert r.lcl[0] == pytest.approx(0.06613305, abs=5e-9)
    assert r.ucl[0] == pytest.approx(3.793867, abs=5e-7)
    assert r.violations == {}


def test_zero_defect_history_gives_zero_width_limits_without_error():
    r = c_chart([0, 0, 0, 0])
    assert r.center == 0 and np.all(r.ucl == 0) and r.violations == {}


# -- bad input ---------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("counts", "sizes", "message"),
    [
        ([1, 60], [50, 50], "point 2 has 60 nonconforming of only 50"),
        ([1, -1], [50, 50], "whole numbers >= 0; point 2 is -1"),
        ([1, 2.5], [50, 50], "point 2 is 2.5"),
        ([1, 2], [50, 0], "sizes must be whole numbers >= 1; point 2 is 0"),
        ([1, 2, 3], [50, 50], "differ in length"),
        ([1, np.nan], [50, 50], "finite; point 2 is nan"),
        ([], [], "empty"),
    ],
)
def test_p_chart_bad_input_names_the_point(counts, sizes, message):
    with pytest.raises(ValueError, match=message):
        p_chart(counts, sizes)


def test_known_centre_out_of_range_is_refused():
    with pytest.raises(ValueError, match="below 1"):
        p_chart([1, 2], [10, 10], center=1.0)
    with pytest.raises(ValueError, match="> 0"):
        c_chart([1, 2], center=0.0)


def test_phase_one_needs_two_points():
    with pytest.raises(ValueError, match="at least 2 points"):
        c_chart([3])
    assert c_chart([3], center=2.0).phase == 2


def test_unknown_rule_set_lists_the_valid_ones():
    with pytest.raises(KeyError, match="valid: we, nelson, none"):
        c_chart([1, 2, 3], rules="westinghouse")
