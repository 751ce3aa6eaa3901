"""Mask clean-up and centreline chains."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from inspection.weld.lifting.guided import SeamGuide, guided_chain
from inspection.weld.lifting.skeleton import (
    SkeletonSettings,
    clean_mask,
    mask_chains,
    resample_chain,
    skeleton_chains,
)


def _line_mask(p0, p1, width=3, shape=(80, 160), value=1):
    m = np.zeros(shape, np.uint8)
    cv2.line(m, p0, p1, value, width)
    return m


def test_a_drawn_line_is_one_ordered_chain_from_end_to_end():
    m = _line_mask((10, 20), (140, 60), width=3)
    (chain,) = mask_chains(m)
    assert chain.class_name == "scratch" and chain.free_ends == (True, True)
    p = chain.pixels
    # In order: arc length grows monotonically along the line's direction.
    u = np.array([130.0, 40.0]) / np.hypot(130.0, 40.0)
    assert np.all(np.diff(p @ u) > 0) or np.all(np.diff(p @ u) < 0)
    ends = sorted([tuple(p[0]), tuple(p[-1])])
    assert np.allclose(ends[0], (10, 20), atol=1.0) and np.allclose(ends[1], (140, 60), atol=1.0)
    # Every point on the drawn centre line.
    r = p - np.array([10.0, 20.0])
    d = np.abs(u[0] * r[:, 1] - u[1] * r[:, 0])
    assert d.max() < 0.8


def test_moving_the_line_moves_the_chain_by_the_same_amount():
    a = mask_chains(_line_mask((10, 20), (120, 50)))[0].pixels
    b = mask_chains(_line_mask((17, 29), (127, 59)))[0].pixels
    assert len(a) == len(b)
    assert np.allclose(b - a, [7.0, 9.0], atol=0.3)


def test_flat_ended_band_is_extended_to_its_ends():
    m = np.zeros((60, 120), np.uint8)
    cv2.rectangle(m, (20, 20), (100, 40), 2, -1)  # 81 x 21 px, flat ends
    (chain,) = mask_chains(m)
    xs = np.sort(chain.pixels[[0, -1], 0])
    assert xs[0] == pytest.approx(19.5, abs=0.6) and xs[1] == pytest.approx(100.5, abs=0.6)
    assert np.all(np.abs(chain.pixels[:, 1] - 30.0) < 1.0)
    # A round-capped stroke keeps its skeleton end: the cap's centre.
    m2 = _line_mask((20, 30), (100, 30), width=9)
    (c2,) = mask_chains(m2)
    assert np.sort(c2.pixels[[0, -1], 0]) == pytest.approx([20.0, 100.0], abs=1.5)


def test_two_crossing_lines_stay_two_whole_chains():
    m = _line_mask((5, 5), (75, 75), shape=(80, 80))
    cv2.line(m, (5, 75), (75, 5), 1, 3)
    chains = mask_chains(m)
    assert len(chains) == 2
    for c in chains:
        assert c.length_px > 90  # each runs through the crossing
        d = c.pixels[-1] - c.pixels[0]
        assert abs(abs(d[0]) - abs(d[1])) < 4


def test_spurs_are_pruned_and_a_t_junction_splits():
    m = _line_mask((10, 40), (150, 40), width=5)
    m[41:44, 60] = 1  # a 1-px bump: thinning leaves a tiny spur
    m[43:46, 61] = 1
    chains = mask_chains(m)
    assert len(chains) == 1 and chains[0].length_px > 135
    cv2.line(m, (80, 40), (80, 75), 1, 5)  # a long side branch: a T
    chains = mask_chains(m)
    assert len(chains) == 2
    assert sorted(round(c.length_px / 10) for c in chains) in ([3, 14], [4, 14])


def test_classes_are_separated_and_tiny_or_empty_masks_give_nothing():
    m = _line_mask((10, 20), (140, 20), value=1)
    cv2.line(m, (10, 60), (140, 60), 2, 9)
    assert sorted(c.class_name for c in mask_chains(m)) == ["missing_weld", "scratch"]
    assert mask_chains(np.zeros((40, 40), np.uint8)) == []
    speck = np.zeros((40, 40), np.uint8)
    speck[10, 10] = 1
    speck[20:22, 20] = 2
    assert mask_chains(speck) == []


def test_clean_mask_keeps_thin_defects_whole_and_drops_isolated_noise():
    m = _line_mask((10, 20), (140, 20), width=1) > 0  # a long one-pixel scratch
    noise = np.zeros_like(m)
    noise[50, 50] = noise[60, 100] = True
    noise[70, 20:26] = True  # a short thin streak: noise
    thick = np.zeros_like(m)
    cv2.circle(thick.view(np.uint8), (80, 60), 4, 1, -1)
    out = clean_mask(m | noise | thick, opening_radius_px=1, min_area_px=4, min_extent_px=12)
    assert not out[50, 50] and not out[60, 100] and not out[70].any()
    assert out[55:66, 75:86].sum() == thick[55:66, 75:86].sum()  # kept with its exact shape
    # Thinner than the disk but long: a grazing scratch, kept.
    assert out[20].sum() == m[20].sum()
    # Without the length rule the thin scratch would go like the noise.
    assert not clean_mask(m, opening_radius_px=1, min_area_px=4, min_extent_px=1e9)[20].any()
    assert clean_mask(noise, opening_radius_px=0, min_area_px=4)[70].sum() == 6


def test_skeleton_of_a_ring_is_one_closed_chain():
    m = np.zeros((80, 80), np.uint8)
    cv2.circle(m, (40, 40), 25, 1, 3)
    chains = skeleton_chains(m > 0)
    assert len(chains) == 1
    pts, _ = chains[0]
    assert np.linalg.norm(pts[0] - pts[-1]) <= 1.5 and len(pts) > 120


def test_resample_chain_spacing_and_ends():
    pts = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]])
    r = resample_chain(pts, 1.0)
    assert np.allclose(r[0], pts[0]) and np.allclose(r[-1], pts[-1])
    step = np.linalg.norm(np.diff(r, axis=0), axis=1)
    assert step.max() <= 1.0 + 1e-9 and np.allclose(step, step[0])


def test_settings_scale_with_the_image_size():
    s = SkeletonSettings()
    half = s.scaled(0.5)
    assert half.opening_radius_px == round(s.opening_radius_px * 0.5)
    assert half.spur_px == pytest.approx(s.spur_px / 2)
    with pytest.raises(ValueError, match="end_caps"):
        SkeletonSettings(end_caps={"scratch": "pointy"})


def test_guided_chain_follows_the_seam_through_a_short_wide_band():
    # A band 30 px wide and only 24 px long along a seam running down the image: thinning
    # would run across it, the guided chain runs along the seam, centred on the band.
    comp = np.zeros((60, 60), bool)
    comp[18:42, 22:52] = True  # columns 22..51: centre x = 36.5
    guide = SeamGuide(
        "S1",
        np.column_stack([np.full(121, 34.0), np.linspace(0.0, 60.0, 121)]),
        np.full(121, 15.0),
        np.full(121, 10.0),
    )
    chain = guided_chain(comp, (0, 0), [guide], search_mm=0.5)
    assert chain is not None
    assert np.allclose(chain[:, 0], 36.5, atol=0.3)
    assert np.all(np.diff(chain[:, 1]) > 0)  # in seam order
    assert chain[0, 1] <= 19.0 and chain[-1, 1] >= 40.5
    # No seam near the component: None.
    far = SeamGuide("S2", guide.pixels + [200.0, 0.0], guide.half_width_px, guide.px_per_mm)
    assert guided_chain(comp, (0, 0), [far], search_mm=0.5) is None


def _straightness(c) -> float:
    """Largest distance (px) of a chain's points from the chord between its ends."""
    p0, p1 = c.pixels[0], c.pixels[-1]
    u = (p1 - p0) / np.linalg.norm(p1 - p0)
    r = c.pixels - p0
    return float(np.abs(u[0] * r[:, 1] - u[1] * r[:, 0]).max())


@pytest.mark.parametrize("half_angle_deg", [8.0, 12.0])
def test_two_lines_crossing_at_a_shallow_angle_stay_two_whole_straight_chains(half_angle_deg):
    # At a shallow angle the skeleton of the X is two junctions joined by a short inner
    # branch; each line must still come out whole (not one line in on the first and out
    # on the second, nor two halves ending at the junctions).
    t = np.tan(np.deg2rad(half_angle_deg))
    m = np.zeros((100, 200), np.uint8)
    for sign in (1, -1):
        p0 = (10, int(round(50 - sign * 90 * t)))
        p1 = (190, int(round(50 + sign * 90 * t)))
        cv2.line(m, p0, p1, 1, 3)
    chains = mask_chains(m)
    assert len(chains) == 2
    for c in chains:
        assert c.free_ends == (True, True)
        assert c.length_px > 170
        assert _straightness(c) < 3.0  # one line: a chain that swaps lines is 10+ px off


def test_a_chain_that_runs_out_of_the_image_has_no_free_end_there():
    m = _line_mask((0, 30), (100, 50), width=3)
    (c,) = mask_chains(m)
    at_border = 0 if c.pixels[0, 0] < c.pixels[-1, 0] else 1
    assert c.free_ends[at_border] is False and c.free_ends[1 - at_border] is True
    # The end inside the image keeps its cap; the border end is where the view stops.
    assert min(c.pixels[0, 0], c.pixels[-1, 0]) < 3.0
    (c0,) = mask_chains(m, settings=SkeletonSettings(border_margin_px=0.0))
    assert c0.free_ends == (True, True)


def test_a_scratch_across_a_missing_weld_does_not_cut_it_in_two():
    m = np.zeros((60, 140), np.uint8)
    cv2.rectangle(m, (20, 20), (120, 40), 2, -1)  # the missing weld: a flat-ended band
    cv2.line(m, (70, 5), (66, 55), 1, 3)  # a scratch across it, labelled scratch there
    chains = mask_chains(m)
    missing = [c for c in chains if c.class_name == "missing_weld"]
    scratch = [c for c in chains if c.class_name == "scratch"]
    assert len(missing) == 1 and len(scratch) == 1
    assert np.sort(missing[0].pixels[[0, -1], 0]) == pytest.approx([19.5, 120.5], abs=1.0)
    assert scratch[0].length_px > 45  # the scratch keeps its own pixels
    # Without taking the scratch's pixels in, the band is two pieces side by side.
    off = SkeletonSettings(absorb_px=0.0)
    assert len([c for c in mask_chains(m, settings=off) if c.class_name == "missing_weld"]) == 2


def test_side_branches_at_two_places_of_one_line_are_not_taken_for_a_crossing():
    m = _line_mask((10, 50), (190, 50), width=3, shape=(100, 200))
    cv2.line(m, (80, 50), (80, 10), 1, 3)  # a branch up ...
    cv2.line(m, (110, 50), (110, 90), 1, 3)  # ... and one down, 30 px further on
    chains = sorted(mask_chains(m), key=lambda c: -c.length_px)
    assert len(chains) == 3
    assert chains[0].length_px > 175 and _straightness(chains[0]) < 1.5
    assert all(not all(c.free_ends) for c in chains[1:])  # each ends on the line
