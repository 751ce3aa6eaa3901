"""The candidate rules of the segment stage: the shape-residual veto and the curved-region
rule for small members: strong or washing the fringes out (known answers on tiny maps)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from inspection.paint import PaintConfig
from inspection.paint.attributes import fused_candidates
from inspection.paint.filters import modulation_drop
from inspection.paint.segment import _inside_shape_residual, _judge, _too_large

SHARE = PaintConfig().shape_veto_share


def _members(score: np.ndarray, threshold: float = 7.0):
    return fused_candidates(
        score, np.ones(score.shape, bool), threshold=threshold, extent_ratio=0.5, fuse_px=1
    )


def _band(shape=(40, 40), peak=30.0, rows=slice(18, 22), cols=slice(2, 38)) -> np.ndarray:
    """A residual band across a level grid (the part's shape)."""
    s = np.zeros(shape, np.float32)
    s[rows, cols] = peak
    return s


def _spot(shape=(80, 80), yx=(40, 40), peak=12.0, r=2) -> np.ndarray:
    s = np.zeros(shape, np.float32)
    y, x = yx
    s[y - r : y + r + 1, x - r : x + r + 1] = peak
    return s


def test_member_inside_a_stronger_too_large_member_is_its_residual():
    # level grid of 2 px blocks: 44 x 8 px (diagonal 45 px)
    score = _band(peak=30.0, cols=slice(2, 24))
    (band,) = _members(score)
    (spot,) = _members(_spot(yx=(40, 40), peak=12.0, r=4))  # 9 x 9 px: 28 % of the extent
    assert _inside_shape_residual(spot, [(band, 2, score)], SHARE)


def test_a_small_defect_riding_on_a_long_band_survives():
    score = _band(peak=30.0)
    (band,) = _members(score)
    (spot,) = _members(_spot(yx=(40, 40), peak=12.0, r=0))  # 2 % of the 72 px band
    assert not _inside_shape_residual(spot, [(band, 2, score)], SHARE)


@pytest.mark.parametrize("share, vetoed", [(0.2, False), (0.05, True)])
def test_the_share_decides_how_small_a_core_may_be(share, vetoed):
    score = _band(peak=30.0)
    (band,) = _members(score)
    (spot,) = _members(_spot(yx=(40, 40), peak=12.0, r=2))  # 10 % of the 72 px band
    assert _inside_shape_residual(spot, [(band, 2, score)], share) is vetoed


def test_a_defect_stronger_than_the_band_survives():
    score = _band(peak=30.0, cols=slice(2, 24))
    (band,) = _members(score)
    (spot,) = _members(_spot(yx=(40, 40), peak=45.0, r=4))
    assert not _inside_shape_residual(spot, [(band, 2, score)], SHARE)


def test_the_band_score_at_the_member_decides_not_the_band_peak():
    score = _band(peak=30.0, cols=slice(2, 24))
    score[18:22, 15:25] = 10.0  # the band is weak where the member sits (x 30-49 px)
    (band,) = _members(score)
    (spot,) = _members(_spot(yx=(40, 40), peak=12.0, r=4))
    assert band.peak == pytest.approx(30.0)
    assert not _inside_shape_residual(spot, [(band, 2, score)], SHARE)


def test_a_member_beside_the_band_is_not_vetoed():
    score = _band(peak=30.0, cols=slice(2, 24))
    (band,) = _members(score)
    # 20 px (10 blocks) below the band: outside its fused region (fuse radius 1 block)
    (spot,) = _members(_spot(yx=(62, 40), peak=12.0, r=4))
    assert not _inside_shape_residual(spot, [(band, 2, score)], SHARE)
    assert not _inside_shape_residual(spot, [], SHARE)


def test_only_too_large_members_count_as_the_part_shape():
    cfg = PaintConfig()
    (speck,) = _members(_spot(yx=(40, 40), peak=40.0, r=0))  # 1 px: noise, not shape
    (band,) = _members(_band(peak=30.0))  # 36 x 4 blocks
    assert not _too_large(speck, 1, cfg)
    assert not _too_large(band, 1, cfg)  # 144 px, 36 px long: a defect's size
    assert _too_large(band, 2, cfg)  # 576 px, 72 px long on 2 px blocks


def _one_member(area: int, peak: float):
    s = np.zeros((20, 20), np.float32)
    ys, xs = np.unravel_index(np.arange(area), (4, 5))
    s[8 + ys, 8 + xs] = peak
    (c,) = _members(s)
    assert c.area_px == area
    return c


def _verdict(cand, cfg: PaintConfig, curved_share: float = 1.0):
    far = lambda: np.full(cand.pixels.shape, 100.0, np.float32)  # noqa: E731
    return _judge(cand, lambda: curved_share, far, cfg)


def test_small_member_in_a_curved_region_needs_the_curved_area_by_default():
    cfg = PaintConfig()
    assert math.isinf(cfg.curved_small_threshold_factor)
    assert _verdict(_one_member(3, 60.0), cfg)[0] == "curvature"
    assert _verdict(_one_member(8, 60.0), cfg)[0] is None
    assert _verdict(_one_member(3, 60.0), cfg, curved_share=0.0)[0] is None


@pytest.mark.parametrize(("peak", "verdict"), [(60.0, None), (27.0, "curvature")])
def test_strong_small_member_in_a_curved_region_passes_above_its_factor(peak, verdict):
    cfg = PaintConfig(curved_small_threshold_factor=4.0)  # 28 sigmas at threshold 7
    v, t_loc = _verdict(_one_member(3, peak), cfg)
    assert v == verdict
    assert t_loc == pytest.approx(7.0 * cfg.curved_threshold_factor)


def test_curved_small_threshold_factor_below_one_is_refused():
    with pytest.raises(ValueError, match="curved_small_threshold_factor"):
        PaintConfig(curved_small_threshold_factor=0.5)


def test_shape_veto_can_be_switched_off_and_round_trips():
    cfg = PaintConfig(shape_veto=False, curved_small_threshold_factor=4.0)
    assert PaintConfig.from_dict(cfg.to_dict()) == cfg


def _verdict_with_drop(cand, cfg: PaintConfig, drop: float, curved: float = 1.0, **kw):
    far = lambda: np.full(cand.pixels.shape, 100.0, np.float32)  # noqa: E731
    return _judge(cand, lambda: curved, far, cfg, lambda: drop, **kw)


@pytest.mark.parametrize(
    ("drop", "peak", "verdict"),
    [
        (0.05, 20.0, None),  # fringes washed out: sharp dirt, kept at the curved threshold
        (0.8, 20.0, "curvature"),  # modulation as around it: a distorted fringe
        (0.05, 10.0, "curvature"),  # a drop does not lower the curved threshold (11.2)
    ],
)
def test_small_member_in_a_curved_region_passes_when_its_modulation_drops(drop, peak, verdict):
    cfg = PaintConfig()
    assert _verdict_with_drop(_one_member(3, peak), cfg, drop)[0] == verdict
    off = PaintConfig(washout_ratio=0.0)
    assert _verdict_with_drop(_one_member(3, peak), off, drop)[0] == "curvature"


def test_modulation_drop_is_the_footprint_minimum_over_the_surroundings():
    b = np.full((21, 21), 60.0, np.float32)
    b[10, 10] = 15.0
    b[10, 11] = 30.0
    fp = np.zeros(b.shape, bool)
    fp[10, 10:12] = True
    region = np.ones(b.shape, bool)
    assert modulation_drop(fp, b, region) == pytest.approx(0.25)
    region[:, 14:] = False  # surroundings only inside the fringe region
    b[:, 14:] = 0.0
    assert modulation_drop(fp, b, region) == pytest.approx(0.25)
    assert modulation_drop(np.zeros_like(fp), b, region) == 1.0  # no footprint, no evidence
    assert modulation_drop(fp, np.zeros_like(b), region) == 1.0  # no modulation around


@pytest.mark.parametrize(
    ("drop", "curved", "verdict"),
    [(0.05, 0.0, None), (0.6, 0.0, "modulation"), (0.05, 1.0, None), (0.6, 1.0, "modulation")],
)
def test_a_whitened_tier_member_must_wash_the_fringes_out(drop, curved, verdict):
    cand = _one_member(8, 30.0)  # passes the curved minimum area and threshold
    assert _verdict_with_drop(cand, PaintConfig(), drop, curved, needs_washout=True)[0] == verdict
    assert _verdict_with_drop(cand, PaintConfig(), drop, curved)[0] is None  # pyramid member


def test_washout_ratio_outside_zero_one_is_refused():
    with pytest.raises(ValueError, match="washout_ratio"):
        PaintConfig(washout_ratio=1.5)
