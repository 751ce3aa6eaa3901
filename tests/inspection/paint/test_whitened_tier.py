"""The whitened tier: departures of sharp small defects against the high-frequency noise."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from inspection.paint import PaintConfig, inspect_segment
from inspection.paint.pool import (
    departure_score,
    noise_scale,
    whitened_departure_score,
)


def _red_texture(shape: tuple[int, int], rng: np.random.Generator, amplitude: float) -> np.ndarray:
    """Smooth random field (sigma 8 px) of standard deviation ``amplitude``: a red spectrum,
    like the orange peel's curvature in the derivative residual."""
    t = cv2.GaussianBlur(rng.standard_normal(shape).astype(np.float32), (0, 0), 8.0)
    return (t * (amplitude / t.std())).astype(np.float32)


def _score(d: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
    mask = np.ones(d.shape, bool) if mask is None else mask
    return whitened_departure_score(
        d,
        np.zeros_like(d),
        np.ones_like(d),
        mask,
        highpass_sigma_px=1.5,
        energy_sigma_px=1.0,
    )


def test_a_single_pixel_departure_scores_its_amplitude_in_white_noise_sigmas():
    rng = np.random.default_rng(1)
    d = rng.standard_normal((128, 128)).astype(np.float32)
    d[64, 64] += 12.0
    s = _score(d)
    assert s[64, 64] == pytest.approx(12.0, rel=0.1)
    assert int(np.argmax(s)) == 64 * 128 + 64
    # plain noise sits at the floor: half the pixels score 0, few reach the hysteresis
    noise = s.copy()
    noise[60:69, 60:69] = 0.0  # the spike's energy window
    assert np.median(noise) < 0.5
    assert np.mean(noise >= 0.5 * PaintConfig().threshold_sigma) < 1e-3


def test_flat_texture_gives_no_seed_at_the_configured_threshold():
    rng = np.random.default_rng(2)
    shape = (256, 256)
    for amplitude in (0.0, 5.0, 20.0):  # white noise alone, and under a strong texture
        d = rng.standard_normal(shape).astype(np.float32) + _red_texture(shape, rng, amplitude)
        assert _score(d).max() < 0.85 * PaintConfig().threshold_sigma


def test_a_sharp_defect_hidden_in_the_texture_stands_out_of_the_whitened_noise():
    rng = np.random.default_rng(3)
    shape = (256, 256)
    d = rng.standard_normal(shape).astype(np.float32) + _red_texture(shape, rng, 10.0)
    # the scrambled signature of a sharp bump: a few pixels of either sign, about 10 sigmas
    # of the measurement noise, about one standard deviation of the texture
    for dy, dx, a in ((0, 0, -10.0), (1, 1, 8.0), (3, 1, 8.0), (4, 0, -7.0)):
        d[120 + dy, 130 + dx] += a
    ones = np.ones(shape, bool)
    plain = departure_score(
        d,
        np.zeros_like(d),
        np.ones_like(d),
        noise_scale(d, np.zeros_like(d), np.ones_like(d), ones),
    )
    threshold = PaintConfig().threshold_sigma
    assert plain[118:126, 128:134].max() < threshold  # below the per-pixel threshold
    s = _score(d)
    assert s[118:126, 128:134].max() > 1.3 * threshold
    away = s.copy()
    away[110:136, 120:144] = 0.0
    assert away.max() < threshold


def test_the_score_ignores_scale_and_smooth_trends_and_is_zero_away_from_the_mask():
    rng = np.random.default_rng(4)
    d = rng.standard_normal((96, 96)).astype(np.float32)
    d[40, 50] += 9.0
    y, x = np.mgrid[0:96, 0:96].astype(np.float32)
    base = _score(d)
    assert np.allclose(_score(5.0 * d), base, rtol=1e-3, atol=1e-3)
    trended = _score(d + 0.05 * x - 0.03 * y)
    assert np.abs(trended - base)[8:-8, 8:-8].max() < 0.05 * base.max()
    mask = np.zeros(d.shape, bool)
    mask[10:80, 10:80] = True
    s = _score(d, mask)
    far = np.ones(d.shape, bool)
    far[7:83, 7:83] = False  # beyond the energy window's reach (3 sigma) of the mask
    assert not s[far].any() and s[40, 50] > 7.0


def test_an_empty_mask_or_a_zero_residual_scores_nothing():
    d = np.ones((32, 32), np.float32)
    assert not _score(d).any()
    assert not _score(
        np.random.default_rng(0).standard_normal((32, 32)).astype(np.float32),
        np.zeros((32, 32), bool),
    ).any()
    with pytest.raises(ValueError, match="highpass_sigma_px"):
        whitened_departure_score(d, d, d, d > 0, highpass_sigma_px=0.0, energy_sigma_px=1.0)


def test_the_tier_finds_a_faint_sharp_dirt_the_pyramid_levels_miss():
    """A 0.6 mm, 2 um dirt on the simulator's orange peel: a few sigmas of the texture-
    dominated plain residual, clearly out of the whitened noise, at its truth centroid."""
    sim = pytest.importorskip("inspection.simulate.paint")
    seven = [2 * np.pi * n / 7 for n in range(7)]
    spec = {"x_px": 120, "y_px": 100, "diameter_mm": 0.6, "height_um": 2.0, "type": "dirt"}
    for seed in (1, 2):
        images, truth = sim.render_test_segment(
            np.random.default_rng(seed), size=(320, 240), defects=[spec]
        )
        tx, ty = truth[0]["centroid_px"]
        assert inspect_segment(images, seven, "x").defects == []  # the default: off
        found = inspect_segment(images, seven, "x", PaintConfig(whitened_tier=True)).defects
        assert len(found) == 1
        assert np.hypot(found[0].centroid_px[0] - tx, found[0].centroid_px[1] - ty) < 1.5


@pytest.mark.parametrize(
    ("key", "value"),
    [
        ("whitened_highpass_px", 0.0),
        ("whitened_energy_px", -1.0),
        ("tier_min_period_px", 0.0),
        ("tier_max_area_px", -1),
    ],
)
def test_tier_settings_are_checked(key, value):
    with pytest.raises(ValueError, match=key):
        PaintConfig(**{key: value})


def test_tier_settings_scale_and_round_trip():
    cfg = PaintConfig()
    s = cfg.scaled(2.0)
    assert s.whitened_highpass_px == 2 * cfg.whitened_highpass_px
    assert s.whitened_energy_px == 2 * cfg.whitened_energy_px
    assert s.tier_max_area_px == 4 * cfg.tier_max_area_px
    assert s.tier_min_period_px == cfg.tier_min_period_px  # a limit of the pixel grid
    assert PaintConfig.from_dict(cfg.to_dict()) == cfg
