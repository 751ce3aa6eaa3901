"""Control-chart constants against the published table (Montgomery, Appendix Table VI; ASTM STP 15D).

The table prints three decimals (four for c4). ``d2``, ``d3`` and ``c4`` must
round to the printed value (within half a unit of the last digit). The table's
derived factors were computed from the *rounded* ``d2`` and ``d3``, so their last
digit may be one off: ``D4(3)`` is printed 2.574 = 1 + 3(0.888)/1.693 rounded,
while from the exact constants it is 2.5746. They must lie within one unit.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from inspection.spc.constants import A2, A3, B3, B4, D3, D4, c4, d2, d3

SIZES = range(2, 11)
TABLE = {
    d2: [1.128, 1.693, 2.059, 2.326, 2.534, 2.704, 2.847, 2.970, 3.078],
    d3: [0.853, 0.888, 0.880, 0.864, 0.848, 0.833, 0.820, 0.808, 0.797],
    c4: [0.7979, 0.8862, 0.9213, 0.9400, 0.9515, 0.9594, 0.9650, 0.9693, 0.9727],
    A2: [1.880, 1.023, 0.729, 0.577, 0.483, 0.419, 0.373, 0.337, 0.308],
    A3: [2.659, 1.954, 1.628, 1.427, 1.287, 1.182, 1.099, 1.032, 0.975],
    D3: [0.0, 0.0, 0.0, 0.0, 0.0, 0.076, 0.136, 0.184, 0.223],
    D4: [3.267, 2.574, 2.282, 2.114, 2.004, 1.924, 1.864, 1.816, 1.777],
    B3: [0.0, 0.0, 0.0, 0.0, 0.030, 0.118, 0.185, 0.239, 0.284],
    B4: [3.267, 2.568, 2.266, 2.089, 1.970, 1.882, 1.815, 1.761, 1.716],
}


@pytest.mark.parametrize("constant", list(TABLE), ids=lambda f: f.__name__)
def test_constants_match_the_published_table(constant):
    decimals = 4 if constant is c4 else 3
    units = 0.5 if constant in (d2, d3, c4) else 1.0
    for n, printed in zip(SIZES, TABLE[constant], strict=True):
        assert abs(constant(n) - printed) <= units * 10**-decimals + 1e-12, (
            constant.__name__,
            n,
            constant(n),
        )


def test_d2_and_d3_to_more_digits():
    # From a second, independent integration (of the distribution function of the
    # range, E[W] and E[W^2] as integrals of P(W > w)) done when writing the module;
    # qcc's table se.R.unscaled gives d3(5) = 0.8640855.
    assert d2(5) == pytest.approx(2.3259289, abs=5e-8)
    assert d3(5) == pytest.approx(0.8640819, abs=5e-8)
    assert d2(10) == pytest.approx(3.0775055, abs=5e-8)
    assert d3(10) == pytest.approx(0.7970507, abs=5e-8)


def test_closed_forms_for_two_observations():
    # The range of two normals is |X1 - X2| ~ half-normal with scale sqrt(2).
    assert d2(2) == pytest.approx(2 / math.sqrt(math.pi), abs=1e-10)
    assert d3(2) == pytest.approx(math.sqrt(2 * (1 - 2 / math.pi)), abs=1e-9)
    assert c4(2) == pytest.approx(math.sqrt(2 / math.pi), abs=1e-14)


def test_d2_and_d3_agree_with_simulation_for_a_large_subgroup():
    rng = np.random.default_rng(7)
    ranges = np.ptp(rng.standard_normal((200_000, 25)), axis=1)
    assert d2(25) == pytest.approx(ranges.mean(), abs=4 * ranges.std() / math.sqrt(ranges.size))
    assert d3(25) == pytest.approx(ranges.std(), rel=0.01)


def test_c4_tends_to_one_and_is_increasing():
    values = [c4(n) for n in (2, 5, 10, 50, 1000)]
    assert all(a < b for a, b in zip(values, values[1:], strict=False))
    assert values[-1] == pytest.approx(1 - 1 / (4 * 999), abs=1e-6)


@pytest.mark.parametrize("n", [1, 0, -3])
def test_subgroup_size_below_two_is_refused(n):
    with pytest.raises(ValueError, match="at least 2"):
        d2(n)


def test_non_integer_subgroup_size_is_refused():
    with pytest.raises(TypeError, match="integer"):
        c4(2.5)
