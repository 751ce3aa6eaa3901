"""PaintConfig: plain-data round trip, overrides, scaling, validation."""

from __future__ import annotations

import json
import math
import tomllib

import pytest

from inspection.paint import PaintConfig


def test_round_trip_through_json_and_dict():
    cfg = PaintConfig(
        threshold_sigma=6.5,
        detection_levels=(0, 2),
        curved_threshold_factor=math.inf,
        segment_overrides={9: {"threshold_sigma": 8.0, "detection_levels": [1, 2]}},
        colour_overrides={"White": {"rel_modulation": 0.15}},
    )
    d = cfg.to_dict()
    assert d["segment_overrides"] == {"9": {"threshold_sigma": 8.0, "detection_levels": [1, 2]}}
    assert PaintConfig.from_dict(d) == cfg
    assert PaintConfig.from_dict(json.loads(json.dumps(d))) == cfg


def test_reads_a_toml_table():
    text = """
threshold_sigma = 6.0
detection_levels = [0, 1]
[segment_overrides.8]
curved_threshold_factor = 3.0
[colour_overrides.white]
threshold_sigma = 7.0
"""
    cfg = PaintConfig.from_dict(tomllib.loads(text))
    assert cfg.threshold_sigma == 6.0 and cfg.detection_levels == (0, 1)
    assert cfg.for_segment(8).curved_threshold_factor == 3.0
    assert cfg.for_colour("White").threshold_sigma == 7.0


def test_unknown_keys_are_refused_with_the_valid_keys_listed():
    with pytest.raises(
        ValueError,
        match=r"unknown key\(s\) \['treshold_sigma'\]; valid keys are: .*threshold_sigma",
    ):
        PaintConfig.from_dict({"treshold_sigma": 5})
    with pytest.raises(ValueError, match=r"segment_overrides\[3\]: unknown key\(s\) \['nope'\]"):
        PaintConfig(segment_overrides={3: {"nope": 1}})
    with pytest.raises(ValueError, match="segment_overrides.*not a segment number"):
        PaintConfig(segment_overrides={"nine": {"threshold_sigma": 1}})


def test_segment_override_applies_only_to_that_segment():
    cfg = PaintConfig(segment_overrides={9: {"threshold_sigma": 9.0}})
    assert cfg.for_segment(9).threshold_sigma == 9.0
    assert cfg.for_segment(8).threshold_sigma == PaintConfig().threshold_sigma
    assert cfg.for_segment(9).segment_overrides == {}
    # colour and segment overrides compose, in either order
    both = PaintConfig(
        segment_overrides={9: {"threshold_sigma": 9.0}},
        colour_overrides={"white": {"threshold_sigma": 7.0, "min_area_px": 12}},
    )
    a = both.for_colour("white").for_segment(9)
    assert (a.threshold_sigma, a.min_area_px) == (9.0, 12)
    b = both.for_segment(9).for_colour("white")
    assert (b.threshold_sigma, b.min_area_px) == (7.0, 12)  # the later call wins
    black = both.for_colour("black")
    assert black.threshold_sigma == PaintConfig().threshold_sigma and black.colour_overrides == {}


def test_scaled_doubles_pixel_lengths_and_shifts_levels():
    cfg = PaintConfig(segment_overrides={3: {"min_area_px": 10, "fuse_px": 3}})
    s = cfg.scaled(2.0)
    assert s.background_sigma_px == 2 * cfg.background_sigma_px
    assert s.fuse_px == 2 * cfg.fuse_px and isinstance(s.fuse_px, int)
    assert s.min_area_px == 4 * cfg.min_area_px
    assert s.coarse_step_px == 2 * cfg.coarse_step_px
    assert s.detection_levels == tuple(v + 1 for v in cfg.detection_levels)
    assert s.threshold_sigma == cfg.threshold_sigma  # not a pixel quantity
    assert s.for_segment(3).min_area_px == 40 and s.for_segment(3).fuse_px == 6
    with pytest.raises(ValueError, match="factor"):
        cfg.scaled(0)


@pytest.mark.parametrize(
    "field, value, message",
    [
        ("threshold_sigma", 0.0, "must be > 0"),
        ("rel_modulation", 1.5, r"must lie in \[0, 1\]"),
        ("hysteresis_ratio", 0.0, r"must lie in \(0, 1\]"),
        ("curved_threshold_factor", 0.5, "must be >= 1"),
        ("detection_levels", (), "must be a non-empty"),
        ("coarse_step_px", 0, "must be an integer >= 1"),
    ],
)
def test_invalid_values(field, value, message):
    with pytest.raises(ValueError, match=f"{field}: {message}"):
        PaintConfig(**{field: value})


def test_from_dict_needs_a_mapping():
    with pytest.raises(ValueError, match="expected a mapping"):
        PaintConfig.from_dict([("threshold_sigma", 5)])


def test_for_pixel_size_bins_fine_images_only():
    from inspection.paint import PaintConfig

    cfg = PaintConfig()
    assert cfg.for_pixel_size(0.11).binning == 2  # the paper's 2048x1536 camera
    assert cfg.for_pixel_size(0.22).binning == 1
    assert cfg.for_pixel_size(0.44) == cfg  # coarser images are analysed as they are
    assert cfg.for_pixel_size(0.055).binning == 4
    assert PaintConfig(auto_binning=False).for_pixel_size(0.11).binning == 1
    assert PaintConfig(binning=3).for_pixel_size(0.11).binning == 3  # an explicit choice wins
    assert cfg.for_pixel_size(0.11, (2048, 1536)).binning == 2
    assert cfg.for_pixel_size(0.11, (200, 150)).binning == 1  # too small to bin
    import pytest

    with pytest.raises(ValueError, match="mm_per_px"):
        cfg.for_pixel_size(0.0)


def test_defaults_carry_the_tuned_segment_overrides():
    cfg = PaintConfig()
    assert cfg.segment_overrides == {11: {"threshold_sigma": 9.0}, 23: {"threshold_sigma": 9.0}}
    assert cfg.colour_overrides == {"white": {"threshold_sigma": 8.0}}
    assert cfg.for_segment(23).threshold_sigma == 9.0
    assert cfg.for_segment(11).threshold_sigma == 9.0
    assert cfg.for_segment(22).threshold_sigma == 7.0  # the neighbours keep the default
    # the runner's order: colour first, then the segment (the segment override wins there)
    assert cfg.for_colour("white").for_segment(23).threshold_sigma == 9.0
    assert cfg.for_colour("white").for_segment(22).threshold_sigma == 8.0
    # giving a table replaces the defaults
    assert PaintConfig(segment_overrides={}).for_segment(23).threshold_sigma == 7.0
