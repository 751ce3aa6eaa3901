"""inspect_segment on segments of the project's physical simulator (small sizes).

These complement the hand-made fringes of ``conftest.py``: reflection geometry, pixel
integration, orange peel, vibration and noise as the simulator renders them.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from inspection.paint import PaintConfig, inspect_segment

sim = pytest.importorskip("inspection.simulate.paint")

SEVEN = [2 * np.pi * n / 7 for n in range(7)]
ALL_FILTERS_OFF = PaintConfig(
    curvature_filter=False, edge_filter=False, max_area_px=10**9, max_extent_px=1e9
)


def _segment(seed, **kw):
    return sim.render_test_segment(np.random.default_rng(seed), size=(320, 240), **kw)


@pytest.mark.parametrize("colour", ["black", "white"])
def test_a_simulated_dirt_is_found_at_its_truth_centroid(colour):
    images, truth = _segment(
        1,
        colour=colour,
        defects=[{"x_px": 120, "y_px": 100, "diameter_mm": 1.5, "height_um": 8, "type": "dirt"}],
    )
    result = inspect_segment(images, SEVEN, "x")
    assert len(result.defects) == 1
    (d,) = result.defects
    tx, ty = truth[0]["centroid_px"]
    assert np.hypot(d.centroid_px[0] - tx, d.centroid_px[1] - ty) < 2.0


@pytest.mark.parametrize(
    "kw", [{}, {"colour": "white"}, {"edge": True}], ids=["flat", "white", "part edge"]
)
def test_clean_simulated_segments_give_no_detections(kw):
    for seed in (100, 101):
        images, _ = _segment(seed, **kw)
        assert inspect_segment(images, SEVEN, "x").defects == []


def test_filters_remove_the_false_defects_of_a_tight_feature_line():
    images, _ = _segment(100, curvature=0.05)  # a 20 mm radius feature line
    # search its dense fringes too (periods of 3-4 px; the default leaves them out)
    dense = {"min_fringe_period_px": 3.0}
    unfiltered = dataclasses.replace(ALL_FILTERS_OFF, **dense)
    assert len(inspect_segment(images, SEVEN, "x", unfiltered).defects) >= 1
    result = inspect_segment(images, SEVEN, "x", PaintConfig(**dense))
    assert result.defects == []
    assert result.rejected
    assert inspect_segment(images, SEVEN, "x").defects == []
