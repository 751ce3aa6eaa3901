"""inspect_segment on small synthetic segments: known answers and properties."""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import pytest

from inspection.paint import PaintConfig, inspect_segment

SEVEN = [2 * np.pi * n / 7 for n in range(7)]
SHAPE = (192, 256)


def _nearest(defects, xy):
    d = [np.hypot(x.centroid_px[0] - xy[0], x.centroid_px[1] - xy[1]) for x in defects]
    return defects[int(np.argmin(d))], min(d)


@pytest.mark.parametrize("seed", range(4))
def test_clean_flat_segment_with_noise_has_no_detections(render_segment, seed):
    result = inspect_segment(render_segment(SHAPE, seed=seed), SEVEN, "x")
    assert result.defects == []
    assert result.fringe_fraction > 0.8


def test_defects_are_found_where_they_are(render_segment):
    truth = [(60, 50, 3.0, 0.6), (190, 60, 2.0, 0.5), (80, 140, 5.0, 0.35), (200, 150, 1.5, 0.9)]
    result = inspect_segment(render_segment(SHAPE, defects=truth), SEVEN, "x")
    assert len(result.defects) == len(truth)
    for x, y, _, _ in truth:
        det, dist = _nearest(result.defects, (x, y))
        assert dist < 2.0
        x0, y0, x1, y1 = det.bbox_px
        assert x0 <= x <= x1 and y0 <= y <= y1
        assert 0.5 <= det.confidence <= 1.0 and det.score >= PaintConfig().threshold_sigma
    # sorted by (y, x)
    keys = [(d.centroid_px[1], d.centroid_px[0]) for d in result.defects]
    assert keys == sorted(keys)


@pytest.mark.parametrize("axis", ["x", "y"])
def test_moving_a_defect_by_10_px_moves_its_centroid_by_10_px(render_segment, axis):
    a = inspect_segment(
        render_segment(SHAPE, axis=axis, defects=[(100, 90, 3.0, 0.6)]), SEVEN, axis
    )
    b = inspect_segment(
        render_segment(SHAPE, axis=axis, defects=[(110, 90, 3.0, 0.6)]), SEVEN, axis
    )
    c = inspect_segment(
        render_segment(SHAPE, axis=axis, defects=[(100, 100, 3.0, 0.6)]), SEVEN, axis
    )
    (da,), (db,), (dc,) = a.defects, b.defects, c.defects
    assert db.centroid_px[0] - da.centroid_px[0] == pytest.approx(10.0, abs=0.5)
    assert db.centroid_px[1] == pytest.approx(da.centroid_px[1], abs=0.5)
    assert dc.centroid_px[1] - da.centroid_px[1] == pytest.approx(10.0, abs=0.5)


def test_stronger_defect_has_higher_confidence(render_segment):
    weak = inspect_segment(
        render_segment(SHAPE, defects=[(128, 96, 3.0, 0.12)]), SEVEN, "x"
    ).defects
    strong = inspect_segment(
        render_segment(SHAPE, defects=[(128, 96, 3.0, 0.6)]), SEVEN, "x"
    ).defects
    assert len(weak) == len(strong) == 1
    assert strong[0].score > weak[0].score and strong[0].confidence > weak[0].confidence


@pytest.mark.parametrize(
    "shifts",
    [
        [2 * np.pi * n / 3 for n in range(3)],
        [np.pi / 2 * n for n in range(4)],
        [0.0, 0.7, 1.9, 3.1, 4.0, 5.5],
    ],
    ids=["3-step", "4-step", "non-uniform"],
)
def test_any_known_schedule_finds_the_defect(render_segment, shifts):
    result = inspect_segment(
        render_segment(SHAPE, shifts=shifts, defects=[(128, 96, 3.0, 0.6)]), shifts, "x"
    )
    assert len(result.defects) == 1
    assert _nearest(result.defects, (128, 96))[1] < 2.0


def test_sixteen_bit_images_give_the_same_detections(render_segment):
    truth = [(60, 50, 3.0, 0.6), (190, 140, 4.0, 0.4)]
    a = inspect_segment(render_segment(SHAPE, defects=truth), SEVEN, "x").defects
    b = inspect_segment(render_segment(SHAPE, defects=truth, dtype=np.uint16), SEVEN, "x").defects
    assert len(a) == len(b) == 2
    for da, db in zip(a, b, strict=True):
        assert np.hypot(*np.subtract(da.centroid_px, db.centroid_px)) < 1.0


def test_defect_outside_the_fringe_region_is_not_reported(render_segment):
    y, x = np.mgrid[0 : SHAPE[0], 0 : SHAPE[1]]
    region = x < 170
    result = inspect_segment(
        render_segment(SHAPE, region=region, defects=[(215, 96, 3.0, 0.8), (80, 96, 3.0, 0.6)]),
        SEVEN,
        "x",
    )
    assert len(result.defects) == 1 and result.defects[0].centroid_px[0] < 170
    assert 0.5 < result.fringe_fraction < 170 / 256


def test_per_segment_override_changes_only_that_segment(render_segment):
    images = render_segment(SHAPE, defects=[(128, 96, 3.0, 0.6)])
    cfg = PaintConfig(segment_overrides={9: {"threshold_sigma": 1e6}})
    assert len(inspect_segment(images, SEVEN, "x", cfg.for_segment(8)).defects) == 1
    assert inspect_segment(images, SEVEN, "x", cfg.for_segment(9)).defects == []


def _crease_segment(shape=(256, 320), seed=0, beta=1.0):
    """A clean segment crossing a sharp feature line (the surface slope kinks along it)."""
    h, w = shape
    y, x = np.mgrid[0:h, 0:w].astype(np.float64)
    period = 16.0
    kink = x * np.cos(np.pi / 4) + y * np.sin(np.pi / 4) - 200
    phi = 2 * np.pi * x / period + beta * np.logaddexp(0, kink / 3) * 3 * 2 * np.pi / period
    rng = np.random.default_rng(seed)
    return [
        np.clip(np.round(90 + 70 * np.cos(phi + d) + rng.normal(0, 1.5, shape)), 0, 255).astype(
            np.uint8
        )
        for d in SEVEN
    ]


def test_curvature_filter_removes_false_defects_on_a_strongly_curved_clean_segment():
    images = _crease_segment()
    # the size filter's upper bounds would catch these shape artefacts too: test the
    # curvature filter alone
    strict = PaintConfig(
        curved_threshold_factor=float("inf"), max_area_px=10**9, max_extent_px=float("inf")
    )
    without = inspect_segment(
        images, SEVEN, "x", dataclasses.replace(strict, curvature_filter=False)
    )
    with_filter = inspect_segment(images, SEVEN, "x", strict, keep_maps=True)
    assert len(without.defects) >= 1
    assert len(with_filter.defects) < len(without.defects)
    assert {why for _, why in with_filter.rejected} == {"curvature"}
    assert with_filter.maps.curved.any()


def test_curvature_filter_leaves_flat_segments_alone(render_segment):
    result = inspect_segment(
        render_segment(SHAPE, defects=[(128, 96, 3.0, 0.6)]), SEVEN, "x", keep_maps=True
    )
    assert result.maps.curved.mean() < 0.05
    assert len(result.defects) == 1


def _edge_artefact_segment(shape=(256, 320), seed=0):
    """An elliptical fringe region whose phase is biased in a band along its boundary
    (the edge artefacts of the paper), and one true defect in the middle."""
    h, w = shape
    y, x = np.mgrid[0:h, 0:w].astype(np.float64)
    region = ((x - w / 2) / (0.45 * w)) ** 2 + ((y - h / 2) / (0.45 * h)) ** 2 < 1
    dist = cv2.distanceTransform(region.astype(np.uint8), cv2.DIST_L2, 5)
    phi = 2 * np.pi * x / 16 + 0.3 * np.exp(-((dist - 10) ** 2) / (2 * 2.0**2))
    s = 3.0
    g = np.exp(-((x - 160) ** 2 + (y - 128) ** 2) / (2 * s * s))
    phi += 0.6 * s * (-(x - 160) / s**2) * g
    a, b = np.where(region, 90.0, 12.0), np.where(region, 70.0, 0.0)
    rng = np.random.default_rng(seed)
    return [
        np.clip(np.round(a + b * np.cos(phi + d) + rng.normal(0, 1.5, shape)), 0, 255).astype(
            np.uint8
        )
        for d in SEVEN
    ]


def test_edge_filter_removes_artefacts_hugging_the_fringe_region_boundary():
    images = _edge_artefact_segment()
    only_edge = PaintConfig(
        max_area_px=10**9, max_extent_px=float("inf")
    )  # test the edge filter alone
    without = inspect_segment(images, SEVEN, "x", dataclasses.replace(only_edge, edge_filter=False))
    with_filter = inspect_segment(images, SEVEN, "x", only_edge)
    assert len(without.defects) >= 2
    assert len(with_filter.defects) == 1
    assert _nearest(with_filter.defects, (160, 128))[1] < 2.0
    assert "edge" in {why for _, why in with_filter.rejected}


def test_keep_maps_returns_every_map(render_segment):
    result = inspect_segment(
        render_segment(SHAPE, defects=[(128, 96, 3.0, 0.6)]), SEVEN, "x", keep_maps=True
    )
    m = result.maps
    for name in ("wrapped_phase", "phase", "modulation", "ambient", "derivative", "score"):
        arr = getattr(m, name)
        assert arr.shape == SHAPE and arr.dtype == np.float32, name
    for name in ("fringe_mask", "pool", "curved"):
        arr = getattr(m, name)
        assert arr.shape == SHAPE and arr.dtype == bool, name
    assert (m.derivative >= 0).all()  # Eq. 4 is an absolute value
    assert m.pool[96, 128]
    assert np.nanmax(m.phase) - np.nanmin(m.phase) > 2 * np.pi  # unwrapped
    assert inspect_segment(render_segment(SHAPE), SEVEN, "x").maps is None


@pytest.mark.parametrize(
    "images, shifts, axis, message",
    [
        ([np.zeros(SHAPE, np.uint8)] * 2, [0, 1], "x", "at least 3"),
        ([np.zeros(SHAPE, np.uint8)] * 4, SEVEN, "x", "7 shifts but 4 images"),
        ([np.zeros(SHAPE, np.uint8)] * 3, [1.0, 1.0, 1.0], "x", "degenerate"),
        (
            [np.zeros(SHAPE, np.uint8)] * 2 + [np.zeros((10, 10), np.uint8)],
            [0, 2, 4],
            "x",
            r"images\[2\]: shape",
        ),
        ([np.zeros(SHAPE, np.float64)] * 3, [0, 2, 4], "x", "dtype"),
        ([np.zeros(SHAPE + (3,), np.uint8)] * 3, [0, 2, 4], "x", "one-channel"),
        ([np.zeros(SHAPE, np.uint8)] * 3, [0, 2, 4], "xy", "axis"),
        ([np.zeros((6, 6), np.uint8)] * 3, [0, 2, 4], "x", "smaller than one coarse cell"),
    ],
)
def test_bad_input_is_a_clear_error(images, shifts, axis, message):
    with pytest.raises(ValueError, match=message):
        inspect_segment(images, shifts, axis)


def test_size_filter_rejects_the_part_shape_and_tiny_noise():
    images = _crease_segment()
    result = inspect_segment(images, SEVEN, "x")  # default: max_area_px, max_extent_px
    assert result.defects == []
    assert "size" in {why for _, why in result.rejected}
    big = [d for d, why in result.rejected if why == "size"]
    assert (
        max(np.hypot(d.bbox_px[2] - d.bbox_px[0] + 1, d.bbox_px[3] - d.bbox_px[1] + 1) for d in big)
        > 60
    )


def test_min_area_removes_single_pixel_departures(render_segment):
    images = render_segment(SHAPE, defects=[(128, 96, 0.6, 1.2)])  # a sub-pixel sharp spot
    loose = inspect_segment(images, SEVEN, "x", PaintConfig(min_area_px=1))
    strict = inspect_segment(images, SEVEN, "x", PaintConfig(min_area_px=50))
    assert len(loose.defects) == 1
    assert strict.defects == [] and [why for _, why in strict.rejected] == ["size"]


def test_binning_2_finds_on_double_size_images_what_binning_1_finds_on_the_originals(
    render_segment,
):
    small = inspect_segment(
        render_segment(SHAPE, defects=[(100, 90, 3.0, 0.6)]), SEVEN, "x"
    ).defects
    big_images = render_segment(
        (2 * SHAPE[0], 2 * SHAPE[1]), period_px=32.0, defects=[(200.5, 180.5, 6.0, 0.6)], noise=3.0
    )
    big = inspect_segment(big_images, SEVEN, "x", PaintConfig(binning=2), keep_maps=True)
    assert len(small) == len(big.defects) == 1
    (d,) = big.defects
    assert np.hypot(d.centroid_px[0] - 200.5, d.centroid_px[1] - 180.5) < 2.0
    assert d.bbox_px[0] <= 200 <= d.bbox_px[2] and d.bbox_px[1] <= 180 <= d.bbox_px[3]
    assert big.maps.derivative.shape == big_images[0].shape == big.maps.fringe_mask.shape
