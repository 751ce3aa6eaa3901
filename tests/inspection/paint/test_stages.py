"""The stage functions on their own: fringe region, background, noise, curvature, attributes."""

from __future__ import annotations

import numpy as np
import pytest

from inspection.paint.attributes import (
    confidence_over_threshold,
    fused_candidates,
    weighted_centroid,
)
from inspection.paint.filters import curved_regions, fringe_line_angle_spread, is_edge_artefact
from inspection.paint.fringe import fringe_region, saturated_pixels
from inspection.paint.pool import departure_score, derivative_background, noise_scale


def test_fringe_region_thresholds_erodes_and_drops_small_blobs():
    b = np.zeros((60, 80), np.float32)
    b[10:50, 10:70] = 40.0  # the fringe region
    b[2:5, 74:77] = 40.0  # a small bright blob
    m = fringe_region(b, full_scale=255, smooth_sigma_px=0, erode_px=2, min_area_fraction=0.05)
    assert m[30, 40] and not m[11, 11] and not m[3, 75]
    assert m.sum() == pytest.approx(36 * 56, rel=0.1)


def test_fringe_region_excludes_saturated_cells_and_the_absolute_floor():
    b = np.full((40, 40), 40.0, np.float32)
    sat = np.zeros_like(b)
    sat[:, :10] = 0.5
    m = fringe_region(b, full_scale=255, saturated_fraction=sat, smooth_sigma_px=0, erode_px=0)
    assert not m[:, :10].any() and m[:, 12:].all()
    dim = fringe_region(
        np.full((40, 40), 3.0, np.float32), full_scale=255, smooth_sigma_px=0, erode_px=0
    )
    assert not dim.any()  # below 2 % of full scale: no fringes, however uniform


def test_saturated_pixels_any_frame():
    a = np.zeros((4, 4), np.uint8)
    b = a.copy()
    b[1, 2] = 255
    m = saturated_pixels([a, b, a], 0.995)
    assert m.dtype == np.uint8 and m[1, 2] == 255 and m.sum() == 255


def test_background_follows_a_linear_trend_up_to_the_region_boundary():
    y, x = np.mgrid[0:60, 0:80].astype(np.float32)
    d = 0.3 + 0.01 * x - 0.02 * y
    mask = np.zeros(d.shape, bool)
    mask[10:50, 5:70] = True
    bg = derivative_background(d, mask, 4.0)
    assert np.abs(bg - d)[mask].max() < 1e-4


def test_background_is_robust_to_a_defect():
    rng = np.random.default_rng(0)
    d = (0.4 + 0.01 * rng.normal(size=(60, 80))).astype(np.float32)
    d[28:33, 38:43] += 1.0  # a strong local departure
    bg = derivative_background(d, np.ones(d.shape, bool), 4.0)
    assert abs(bg[30, 40] - 0.4) < 0.02
    assert departure_score(d, bg, np.ones_like(d), 0.01)[30, 40] > 50


def test_noise_scale_is_the_sigma_of_residual_times_modulation():
    rng = np.random.default_rng(1)
    b = np.full((200, 200), 50.0, np.float32)
    resid = rng.normal(0.0, 0.02, b.shape).astype(np.float32)
    c = noise_scale(resid, np.zeros_like(resid), b, np.ones(b.shape, bool))
    assert c == pytest.approx(0.02 * 50.0, rel=0.05)
    assert noise_scale(resid, resid, b, np.zeros(b.shape, bool)) == float("inf")


def _wrapped(phi):
    return np.mod(phi, 2 * np.pi).astype(np.float32)


def test_straight_fringes_have_no_angle_spread_and_bent_fringes_do():
    y, x = np.mgrid[0:200, 0:240].astype(np.float64)
    straight = _wrapped(2 * np.pi * x / 12)
    mask = np.ones(straight.shape, bool)
    spread, support = fringe_line_angle_spread(straight, mask, window_px=40)
    assert spread[20:-20, 20:-20].max() < 0.05 and support[100, 120] > 0.03
    assert not curved_regions(straight, mask, window_px=40).any()
    # the fringes turn by about 30 degrees across the line x = 120
    bent = _wrapped(2 * np.pi * (x + np.where(x > 120, 0.58 * (y - 100), 0.0)) / 12)
    curved = curved_regions(bent, mask, window_px=40)
    assert curved[100, 115:125].all() and not curved[100, :40].any()


def test_fused_candidates_hysteresis_fusing_and_footprint():
    score = np.zeros((40, 60), np.float32)
    score[10, 10] = 9.0  # a seed
    score[10, 11:14] = 4.0  # its extent (above 0.5 * 7)
    score[10, 17] = 4.0  # fused by the dilation, not a seed itself
    score[30, 40] = 4.0  # extent without a seed: not a member
    cands = fused_candidates(
        score, np.ones(score.shape, bool), threshold=7.0, extent_ratio=0.5, fuse_px=2
    )
    assert len(cands) == 1
    c = cands[0]
    assert c.peak == 9.0 and c.peak_yx == (10, 10) and c.area_px == 5
    assert c.bbox_px == (10, 10, 17, 10)
    core = fused_candidates(
        score,
        np.ones(score.shape, bool),
        threshold=7.0,
        extent_ratio=0.5,
        fuse_px=2,
        footprint_fraction=0.5,
    )[0]
    assert core.area_px == 1 and core.centroid_px == (10.0, 10.0)


def test_weighted_centroid_and_confidence():
    pixels = np.zeros((5, 5), bool)
    pixels[2, 1:4] = True
    w = np.zeros((5, 5))
    w[2, 1], w[2, 3] = 1.0, 3.0
    assert weighted_centroid(pixels, w) == (2.5, 2.0)
    assert confidence_over_threshold(7.0, 7.0) == pytest.approx(0.5)
    assert confidence_over_threshold(14.0, 7.0) == pytest.approx(0.8)
    assert confidence_over_threshold(1e9, 7.0) == pytest.approx(1.0)


def test_edge_artefact_is_a_member_in_the_boundary_band():
    dist = np.tile(np.arange(40, dtype=np.float32), (20, 1))  # boundary on the left
    hugging = np.zeros((20, 40), bool)
    hugging[2:18, 1:4] = True
    inside = np.zeros((20, 40), bool)
    inside[8:12, 20:24] = True
    kw = dict(margin_px=6.0, max_fraction=0.5)
    assert is_edge_artefact(hugging, dist, **kw)
    assert not is_edge_artefact(inside, dist, **kw)
    assert not is_edge_artefact(np.zeros((20, 40), bool), dist, **kw)
