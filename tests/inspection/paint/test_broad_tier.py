"""The broad tier: a matched filter for the curvature of broad shallow bumps and dents."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from inspection.paint import PaintConfig
from inspection.paint.pool import bump_curvature_score


def _score(r: np.ndarray, axis: str = "x", sigmas=(3.0,), mask: np.ndarray | None = None):
    mask = np.ones(r.shape, bool) if mask is None else mask
    return bump_curvature_score(
        r, np.zeros_like(r), np.ones_like(r), mask, axis=axis, sigmas_px=tuple(sigmas)
    )


def _bump_curvature(shape, centre, sigma, axis="x") -> np.ndarray:
    """``d^2 z / d axis^2`` of a unit Gaussian bump ``z`` (what the derivative residual of a
    broad bump looks like)."""
    y, x = np.mgrid[0 : shape[0], 0 : shape[1]].astype(np.float64)
    u = (x - centre[0]) if axis == "x" else (y - centre[1])
    z = np.exp(-((x - centre[0]) ** 2 + (y - centre[1]) ** 2) / (2 * sigma * sigma))
    return ((u * u / sigma**4 - 1.0 / sigma**2) * z).astype(np.float32)


def test_white_noise_scores_in_its_own_robust_sigmas():
    """Known answer: one scale, white noise -> |q| / (1.4826 MAD): median exactly 1/1.4826."""
    rng = np.random.default_rng(0)
    s = _score(rng.standard_normal((256, 256)).astype(np.float32))
    assert np.median(s) == pytest.approx(1 / 1.4826, rel=0.02)
    assert np.mean(s > 4.0) < 1e-3  # Gaussian tail: about 6e-5


def test_a_faint_bump_peaks_at_its_centre_above_the_per_pixel_noise():
    rng = np.random.default_rng(1)
    shape, centre, sigma = (160, 200), (120, 70), 4.0
    sig = _bump_curvature(shape, centre, sigma)
    r = rng.standard_normal(shape).astype(np.float32)
    r += 2.0 * sig / np.abs(sig).max()  # peak 2 sigmas of the per-pixel noise
    s = _score(r, sigmas=(2.0, 4.0, 6.0))
    yy, xx = np.unravel_index(int(np.argmax(s)), s.shape)
    assert abs(xx - centre[0]) <= 1 and abs(yy - centre[1]) <= 1
    assert s.max() > 7.0  # the matched filter integrates the whole footprint
    away = s.copy()
    away[40:100, 90:150] = 0.0
    assert away.max() < 5.0


def test_planes_give_no_response_and_the_axis_matters():
    n = 256
    y, x = np.mgrid[0:n, 0:n].astype(np.float32)
    plane = 3.0 + 0.02 * x - 0.01 * y
    noise = np.random.default_rng(2).standard_normal((n, n)).astype(np.float32)
    inside = (slice(24, -24), slice(24, -24))  # away from the zero padding
    # the template has zero sum and zero first moment along the axis: a plane adds nothing
    # inside (only the cut at the border moves the robust scale a little)
    assert np.allclose(_score(noise + plane)[inside], _score(noise)[inside], rtol=0.05, atol=0.02)
    # a ridge along y (varies along x only): the x template responds, the y one cannot
    ridge = np.exp(-((x - n / 2) ** 2) / 18.0).astype(np.float32)
    ridge = ridge + 1e-3 * noise  # a noise floor for the normalisation
    assert _score(ridge, "y")[inside].max() < 0.02 * _score(ridge, "x")[inside].max()


def test_an_empty_mask_scores_nothing_and_arguments_are_checked():
    r = np.random.default_rng(3).standard_normal((32, 32)).astype(np.float32)
    assert not _score(r, mask=np.zeros(r.shape, bool)).any()
    with pytest.raises(ValueError, match="axis"):
        _score(r, axis="z")
    with pytest.raises(ValueError, match="sigmas_px"):
        _score(r, sigmas=())
    with pytest.raises(ValueError, match="sigmas_px"):
        _score(r, sigmas=(0.0,))


@pytest.mark.parametrize(
    ("key", "value"),
    [
        ("broad_sigmas_px", ()),
        ("broad_sigmas_px", (2.0, -1.0)),
        ("broad_level", 7),
        ("broad_level", -1),
        ("broad_threshold_factor", 0.0),
        ("broad_margin_px", -1.0),
    ],
)
def test_broad_settings_are_checked(key, value):
    with pytest.raises(ValueError, match=key):
        PaintConfig(**{key: value})


def test_broad_settings_scale_and_round_trip():
    cfg = PaintConfig(broad_tier=True)
    s = cfg.scaled(2.0)
    assert s.broad_sigmas_px == tuple(2 * v for v in cfg.broad_sigmas_px)
    assert s.broad_margin_px == 2 * cfg.broad_margin_px
    assert s.broad_level == cfg.broad_level + 1
    assert s.broad_threshold_factor == cfg.broad_threshold_factor
    assert PaintConfig.from_dict(cfg.to_dict()) == cfg
    assert isinstance(PaintConfig.from_dict(cfg.to_dict()).broad_sigmas_px, tuple)


_SEVEN = [2 * np.pi * n / 7 for n in range(7)]
_ON = {"broad_tier": True, "broad_threshold_factor": 0.85, "broad_margin_px": 16.0}


@pytest.mark.parametrize(
    ("diameter_mm", "height_um", "seed", "axis"),
    [(4.0, 1.0, 1, "x"), (3.0, 0.6, 3, "x"), (3.0, 0.6, 3, "y")],
)
def test_the_tier_finds_a_faint_cold_slug_the_pyramid_levels_miss(
    diameter_mm, height_um, seed, axis
):
    """A 3-4 mm cold slug of 0.6-1 um on the simulator's orange peel: below the plain
    threshold, found by the matched filter at its truth centroid."""
    from inspection.paint import inspect_segment

    sim = pytest.importorskip("inspection.simulate.paint")
    spec = {
        "x_px": 160,
        "y_px": 120,
        "diameter_mm": diameter_mm,
        "height_um": height_um,
        "type": "cold slug",
    }
    images, truth = sim.render_test_segment(
        np.random.default_rng(seed), size=(320, 240), axis=axis, defects=[spec]
    )
    tx, ty = truth[0]["centroid_px"]
    cfg = PaintConfig(**_ON)
    assert (
        inspect_segment(images, _SEVEN, axis, dataclasses.replace(cfg, broad_tier=False)).defects
        == []
    )
    found = inspect_segment(images, _SEVEN, axis, cfg).defects
    assert len(found) == 1
    assert np.hypot(found[0].centroid_px[0] - tx, found[0].centroid_px[1] - ty) < 1.5


@pytest.mark.parametrize(
    "patch", [{}, {"curvature": 0.02}, {"edge": True}, {"colour": "white"}, {"axis": "y"}]
)
def test_the_tier_finds_nothing_on_defect_free_patches(patch):
    """Orange peel alone, a tight feature line, a rolled part edge, white paint, the other
    fringe axis: no broad member survives the filters."""
    from inspection.paint import inspect_segment

    sim = pytest.importorskip("inspection.simulate.paint")
    for seed in (1, 2):
        images, _ = sim.render_test_segment(np.random.default_rng(seed), size=(320, 240), **patch)
        axis = patch.get("axis", "x")
        assert inspect_segment(images, _SEVEN, axis, PaintConfig(**_ON)).defects == []


def test_a_broad_level_above_the_pyramid_uses_its_top_level():
    """Configurations that search fewer levels stay valid: the tier uses the top level."""
    from inspection.paint import inspect_segment

    sim = pytest.importorskip("inspection.simulate.paint")
    spec = {"x_px": 160, "y_px": 120, "diameter_mm": 4.0, "height_um": 3.0, "type": "cold slug"}
    images, truth = sim.render_test_segment(
        np.random.default_rng(1), size=(320, 240), defects=[spec]
    )
    cfg = PaintConfig(detection_levels=(0,), **_ON)
    found = inspect_segment(images, _SEVEN, "x", cfg).defects
    assert len(found) == 1
    tx, ty = truth[0]["centroid_px"]
    assert np.hypot(found[0].centroid_px[0] - tx, found[0].centroid_px[1] - ty) < 1.5


def test_the_defaults_carry_the_tuned_broad_tier_switched_off():
    cfg = PaintConfig()
    assert not cfg.broad_tier  # off for speed (docs/paint.md, seventh round)
    assert cfg.broad_threshold_factor == 0.85 and cfg.broad_margin_px == 16.0
    assert dataclasses.replace(cfg, broad_tier=True) == PaintConfig(**_ON)
