"""Washouts of the fringe modulation inside a shape residual (sixth round): known answers
on tiny synthetic modulation maps, and on a small rendered segment."""

from __future__ import annotations

import numpy as np
import pytest

from inspection.paint import PaintConfig, inspect_segment
from inspection.paint.filters import modulation_washouts

CFG = PaintConfig()


#: The rule's parameters as the segment passes them with the default configuration.
PARAMS = {
    "sigma_px": CFG.residual_washout_sigma_px,
    "max_ratio": CFG.residual_washout_ratio,
    "extent_ratio": CFG.residual_washout_extent_ratio,
    "min_area_px": CFG.min_area_px,
    "max_area_px": min(CFG.max_area_px, CFG.residual_washout_max_area_px),
    "max_extent_px": CFG.max_extent_px,
    "fuse_px": CFG.fuse_px,
}


def _washouts(b: np.ndarray, inside: np.ndarray):
    return modulation_washouts(b, inside, **PARAMS)


def _band(shape=(60, 160), rows=slice(15, 45), seed=0):
    """A band (the inside of a shape residual) whose modulation varies smoothly across it,
    with a little noise."""
    rng = np.random.default_rng(seed)
    h, w = shape
    y = np.arange(h, dtype=np.float32)[:, None]
    b = 40.0 + 20.0 * np.sin(y / h * np.pi) + np.zeros((1, w), np.float32)
    b = (b + rng.normal(0.0, 1.0, shape)).astype(np.float32)
    inside = np.zeros(shape, bool)
    inside[rows, 4 : w - 4] = True
    return b, inside


def _dip(b: np.ndarray, yx=(30, 80), r=3, depth=0.1) -> np.ndarray:
    y, x = yx
    yy, xx = np.mgrid[: b.shape[0], : b.shape[1]]
    out = b.copy()
    disc = (yy - y) ** 2 + (xx - x) ** 2 <= r * r
    out[disc] *= depth
    return out


def test_a_band_with_a_dip_of_modulation_gives_one_washout_at_the_dip():
    b, inside = _band()
    labels, relative = _washouts(_dip(b, yx=(30, 80)), inside)
    assert labels.max() == 1
    ys, xs = np.nonzero(labels == 1)
    assert abs(xs.mean() - 80) < 1.0 and abs(ys.mean() - 30) < 1.0
    assert relative[30, 80] < 0.2  # the background is not lowered by the dip itself
    assert relative[inside & (labels == 0)].min() > CFG.residual_washout_extent_ratio


def test_a_band_without_a_dip_gives_none():
    b, inside = _band()
    labels, _ = _washouts(b, inside)
    assert labels.max() == 0


def test_a_long_drop_along_the_band_is_not_a_washout():
    # where a band's fringes alias, B falls along an iso-frequency line of the band,
    # not at a compact place: one long extent group, removed by the size filter
    b, inside = _band()
    b[28:31, 10:150] *= 0.1
    labels, _ = _washouts(b, inside)
    assert labels.max() == 0


def test_a_dip_outside_the_searched_region_is_not_found():
    b, inside = _band()
    labels, _ = _washouts(_dip(b, yx=(8, 80)), inside)  # above the band's rows 15-44
    assert labels.max() == 0


def test_a_drop_reaching_the_rim_of_the_region_is_not_a_washout():
    # the tip of a no-fringe area (a cut-out) reaching into the searched region: the drop
    # goes on outside it, so it is not known to be compact
    b, inside = _band()
    labels, _ = _washouts(_dip(b, yx=(16, 80)), inside)  # rows 13-19; the band starts at 15
    assert labels.max() == 0


def test_two_dips_are_two_washouts_and_the_shift_moves_the_centroid():
    b, inside = _band()
    labels, _ = _washouts(_dip(_dip(b, yx=(30, 40)), yx=(30, 110)), inside)
    assert labels.max() == 2
    centres = sorted(float(np.nonzero(labels == i)[1].mean()) for i in (1, 2))
    assert centres == pytest.approx([40.0, 110.0], abs=1.0)


def test_a_washout_larger_than_the_area_limit_is_not_one():
    # a compact drop of B of a part feature (a boss) is larger than the small sharp
    # defects the search is for
    b, inside = _band()
    labels, _ = _washouts(_dip(b, r=6), inside)  # 113 px > residual_washout_max_area_px
    assert labels.max() == 0
    labels, _ = _washouts(_dip(b, r=3), inside)  # 29 px
    assert labels.max() == 1


def test_a_shallow_dip_is_not_a_washout():
    b, inside = _band()
    labels, _ = _washouts(_dip(b, depth=0.8), inside)
    assert labels.max() == 0


def test_bad_ratios_are_refused():
    b, inside = _band()
    with pytest.raises(ValueError, match="max_ratio"):
        modulation_washouts(
            b,
            inside,
            sigma_px=6.0,
            max_ratio=0.8,
            extent_ratio=0.5,
            min_area_px=2,
            max_area_px=400,
            max_extent_px=60.0,
        )
    with pytest.raises(ValueError, match="residual_washout_ratio"):
        PaintConfig(residual_washout_ratio=0.9, residual_washout_extent_ratio=0.7)


def test_empty_region_gives_nothing():
    b, _ = _band()
    labels, relative = _washouts(b, np.zeros(b.shape, bool))
    assert labels.max() == 0 and np.all(relative == 1.0)


def _band_segment(dip: bool, seed: int = 0) -> tuple[list[np.ndarray], list[float]]:
    """A flat segment whose rows 70-110 are a band where the fringe frequency departs
    strongly from the rest (a part feature: one pool member far above the size filter),
    optionally with a washout (modulation down to a tenth in a 3 px disc) inside it."""
    rng = np.random.default_rng(seed)
    h, w = 192, 256
    y, x = np.mgrid[0:h, 0:w].astype(np.float64)
    band = 1.0 / (1.0 + np.exp(-(y - 70) / 2.0)) - 1.0 / (1.0 + np.exp(-(y - 110) / 2.0))
    phi = 2 * np.pi * x / 16.0 + 0.25 * x * band
    b = np.full((h, w), 70.0)
    if dip:
        b[(y - 90) ** 2 + (x - 128) ** 2 <= 9] *= 0.1
    shifts = [2 * np.pi * n / 7 for n in range(7)]
    return [
        np.clip(np.round(90.0 + b * np.cos(phi + d) + rng.normal(0, 1.5, (h, w))), 0, 255).astype(
            np.uint8
        )
        for d in shifts
    ], shifts


@pytest.mark.parametrize("dip", [True, False])
def test_segment_finds_the_washout_inside_a_too_large_member(dip):
    images, shifts = _band_segment(dip)
    # the washout search alone (the broad tier's matched filter also finds this dip, whose
    # modulation drop bends the residual of the band)
    cfg = PaintConfig(residual_washout=True, curvature_filter=False, broad_tier=False)
    res = inspect_segment(images, shifts, "x", cfg)
    # the band itself is the part's shape: removed by the size filter
    assert any(why == "size" and d.area_px > cfg.max_area_px for d, why in res.rejected)
    if dip:
        assert len(res.defects) == 1
        cx, cy = res.defects[0].centroid_px
        assert abs(cx - 128) <= 1.5 and abs(cy - 90) <= 1.5
    else:
        assert res.defects == []
    # without the search the band hides the washout
    off = inspect_segment(
        images,
        shifts,
        "x",
        PaintConfig(residual_washout=False, curvature_filter=False, broad_tier=False),
    )
    assert off.defects == []
