"""Tests of the paint deflectometry simulator (tiny images; each test well under a second or two)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from inspection.simulate import paint as sim

MM_PX = 0.22
SHIFTS_7 = sim.PHASE_SCHEDULES["7x2pi/7"]


def _flat_view(size=(96, 72), mm_px=MM_PX, phase_offset=0.4) -> sim.SegmentView:
    affine = np.array([[mm_px, 0.0, 0.0], [0.0, mm_px, 0.0]])
    return sim.SegmentView(1, affine, size, (0.0, 0.0, 0.0, 0.0, 0.0), 400.0, phase_offset)


def _lsq_fit(images, shifts):
    """Per-pixel least squares of I_n = A + C cos(d_n) - S sin(d_n) (independent of the simulator)."""
    stack = np.stack([im.astype(np.float64) for im in images])
    d = np.asarray(shifts)
    design = np.column_stack([np.ones_like(d), np.cos(d), -np.sin(d)])
    coef, *_ = np.linalg.lstsq(design, stack.reshape(len(d), -1), rcond=None)
    a, c, s = (x.reshape(stack.shape[1:]) for x in coef)
    resid = stack - np.tensordot(design, coef, 1).reshape(stack.shape)
    return a, np.hypot(c, s), np.arctan2(s, c), resid


def _wrap(x):
    return np.angle(np.exp(1j * x))


# --------------------------------------------------------------------------- optics


def test_reflection_flat_mirror_doubles_coordinates():
    a = np.array([[-50.0, 0.0, 30.0]], np.float32)
    b = np.array([[20.0, 0.0, -10.0]], np.float32)
    zero = np.zeros_like(a)
    sx, sy, valid = sim.reflected_screen_point(
        a, b, zero, zero, zero, standoff_mm=400.0, camera_offset_mm=60.0
    )
    np.testing.assert_allclose(sx, 2 * a, atol=1e-4)
    np.testing.assert_allclose(sy, 2 * b, atol=1e-4)
    assert valid.all()


def test_reflection_slope_moves_screen_point_by_d_tan_2alpha():
    alpha = 0.01
    one = np.zeros((1, 1), np.float32)
    sx, sy, _ = sim.reflected_screen_point(
        one, one, one, one + alpha, one, standoff_mm=400.0, camera_offset_mm=60.0
    )
    assert abs(abs(float(sx[0, 0])) - 400.0 * math.tan(2 * math.atan(alpha))) < 1e-3
    assert abs(float(sy[0, 0])) < 0.1  # a slope along a barely moves the point along b


# --------------------------------------------------------------------------- imaging model


@pytest.mark.parametrize("schedule", ["7x2pi/7", "4xpi/2", "3x2pi/3", "6xnonuniform"])
def test_images_follow_the_phase_shift_model(schedule):
    """A least-squares fit of A + B cos(phi + delta_n) recovers the rendered phase and levels."""
    shifts = sim.PHASE_SCHEDULES[schedule]
    surface = sim.PatchSurface(orange_peel=None)
    r = sim.render_view(
        np.random.default_rng(5),
        surface,
        [],
        _flat_view(),
        appearance=sim.PAINT_COLOURS["black"],
        shifts_rad=shifts,
        axis="x",
        keep_maps=True,
    )
    a, b, phi, resid = _lsq_fit(r.images, shifts)
    err = np.abs(_wrap(phi - r.phase_rad))
    assert np.median(err) < 0.04 and np.percentile(err, 99) < 0.15
    np.testing.assert_allclose(np.median(a / (255 * r.ambient)), 1.0, atol=0.02)
    np.testing.assert_allclose(np.median(b / (255 * r.modulation)), 1.0, atol=0.05)
    # what is left over is noise-sized (a few grey levels), not unmodelled structure
    assert np.sqrt(np.mean(resid**2)) < 4.0
    assert r.fringe_region.all()


@pytest.mark.parametrize("axis", ["x", "y"])
def test_flat_patch_fringe_period_known_answer(axis):
    """A flat mirror doubles coordinates: the phase advances 4 pi mm_px / P per pixel along the axis."""
    r = sim.render_view(
        np.random.default_rng(1),
        sim.PatchSurface(orange_peel=None),
        [],
        _flat_view(),
        appearance=sim.PAINT_COLOURS["dark blue"],
        shifts_rad=SHIFTS_7,
        axis=axis,
        keep_maps=True,
    )
    expected = 4 * math.pi * MM_PX / sim.DEFAULT_OPTICS.screen_period_mm
    along, across = (1, 0) if axis == "x" else (0, 1)
    step = _wrap(np.diff(r.phase_rad.astype(np.float64), axis=along))
    np.testing.assert_allclose(np.median(step), expected, rtol=1e-3)
    assert np.abs(_wrap(np.diff(r.phase_rad.astype(np.float64), axis=across))).max() < 1e-3
    # and the images agree with the maps
    _, _, phi, _ = _lsq_fit(r.images, SHIFTS_7)
    measured = np.median(_wrap(np.diff(phi, axis=along)))
    assert abs(measured - expected) < 0.01


def test_white_paint_is_bright_with_muted_fringes():
    maps = {}
    for colour in ("black", "white"):
        r = sim.render_view(
            np.random.default_rng(2),
            sim.PatchSurface(orange_peel=None),
            [],
            _flat_view(),
            appearance=sim.PAINT_COLOURS[colour],
            shifts_rad=SHIFTS_7,
            axis="x",
            keep_maps=True,
        )
        maps[colour] = (float(np.median(r.ambient)), float(np.median(r.modulation)))
    assert maps["white"][0] > maps["black"][0] * 1.3
    assert maps["white"][1] < maps["black"][1] * 0.6


def test_dense_fringes_lose_contrast_on_a_tight_radius():
    """Pixel integration: where a feature line compresses fringes, their modulation drops."""
    size = (160, 120)
    centre = ((size[0] - 1) / 2 * MM_PX, (size[1] - 1) / 2 * MM_PX)
    mods = []
    for curvature in (0.0, 0.05):
        surface = sim.PatchSurface(
            orange_peel=None, crease_curvature=curvature, crease_point_mm=centre
        )
        r = sim.render_view(
            np.random.default_rng(3),
            surface,
            [],
            _flat_view(size),
            appearance=sim.PAINT_COLOURS["black"],
            shifts_rad=SHIFTS_7,
            axis="y",
            keep_maps=True,
        )
        mods.append(r.modulation)
    assert np.percentile(mods[1], 1) < 0.5 * np.percentile(mods[0], 1)


def test_sixteen_bit_uses_the_full_range():
    imgs, _ = sim.render_test_segment(np.random.default_rng(0), size=(64, 48), bit_depth=16)
    assert imgs[0].dtype == np.uint16 and imgs[0].max() > 1000
    imgs8, _ = sim.render_test_segment(np.random.default_rng(0), size=(64, 48), bit_depth=8)
    assert imgs8[0].dtype == np.uint8
    np.testing.assert_allclose(imgs[0].mean() / 257.0, imgs8[0].mean(), rtol=0.01)


def test_edge_leaves_a_dark_region_without_fringes():
    imgs, _ = sim.render_test_segment(
        np.random.default_rng(4), size=(120, 80), edge=True, colour="black"
    )
    stack = np.stack(imgs).astype(np.float64)
    beyond = stack[:, :, int(0.8 * 120) :]
    on_part = stack[:, :, : int(0.6 * 120)]
    assert beyond.mean() < 10 and beyond.std(axis=0).mean() < 2  # background, no fringes
    assert on_part.std(axis=0).mean() > 20


# --------------------------------------------------------------------------- truth


def test_defect_moved_by_ten_pixels_moves_its_truth_by_ten_pixels():
    base = {"y_px": 40.0, "diameter_mm": 2.0, "height_um": 4.0, "type": "blister"}
    _, t1 = sim.render_test_segment(
        np.random.default_rng(7), size=(128, 96), defects=[{**base, "x_px": 50.0}]
    )
    _, t2 = sim.render_test_segment(
        np.random.default_rng(7), size=(128, 96), defects=[{**base, "x_px": 60.0}]
    )
    (x1, y1), (x2, y2) = t1[0]["centroid_px"], t2[0]["centroid_px"]
    assert x2 - x1 == pytest.approx(10.0) and y2 == pytest.approx(y1)
    b1, b2 = t1[0]["bbox_px"], t2[0]["bbox_px"]
    assert (b2[0] - b1[0], b2[2] - b1[2], b2[1] - b1[1], b2[3] - b1[3]) == (10, 10, 0, 0)
    # bbox width matches the diameter in pixels
    assert b1[2] - b1[0] == pytest.approx(2.0 / MM_PX, abs=1.5)


@pytest.mark.parametrize("kind", ["spits", "fish eye", "water spots", "popping", "cold slug"])
def test_truth_centroid_is_where_the_images_change(kind):
    """Same seed with and without the defect: the images differ only around its truth bbox."""
    defect = {"x_px": 61.0, "y_px": 37.0, "diameter_mm": 3.0, "height_um": 3.0, "type": kind}
    clean, _ = sim.render_test_segment(np.random.default_rng(11), size=(128, 80))
    dirty, truth = sim.render_test_segment(
        np.random.default_rng(11), size=(128, 80), defects=[defect]
    )
    diff = sum(np.abs(a.astype(np.float64) - b) for a, b in zip(dirty, clean, strict=True))
    assert diff.sum() > 0
    x0, y0, x1, y1 = truth[0]["bbox_px"]
    inside = diff[y0 - 2 : y1 + 3, x0 - 2 : x1 + 3].sum()
    assert inside / diff.sum() > 0.97
    ys, xs = np.nonzero(diff)
    w = diff[ys, xs]
    cx, cy = float((xs * w).sum() / w.sum()), float((ys * w).sum() / w.sum())
    tx, ty = truth[0]["centroid_px"]
    tol = 1.5 if kind != "popping" else 0.3 * (x1 - x0)  # popping: random craters in the footprint
    assert abs(cx - tx) < tol and abs(cy - ty) < tol
    assert truth[0]["in_fringe_region"] is True


def test_height_profiles_peak_at_the_centre_and_vanish_outside_the_footprint():
    rng = np.random.default_rng(0)
    for name in sim.DEFECT_TYPES:
        d = sim.make_defect(rng, name, (10.0, 20.0), size_mm=3.0, height_um=5.0, angle_rad=0.3)
        u, v = np.meshgrid(np.linspace(5, 15, 501), np.linspace(15, 25, 501))
        z, zu, zv = sim.defect_heights([d], u, v)
        assert np.abs(z).max() > 0.2 * 5e-3, name
        assert np.abs(z).max() <= 1.05 * 5e-3, name
        r = np.hypot(u - 10.0, v - 20.0)
        assert np.all(z[r > 1.5 + 1e-6] == 0), name  # compact: nothing outside the footprint
        if name not in ("popping", "water spots", "hot pre-paint"):  # single-peaked profiles
            k = np.unravel_index(np.argmax(np.abs(z)), z.shape)
            assert math.hypot(u[k] - 10.0, v[k] - 20.0) < 0.6, name
        # slopes are the derivatives of the heights
        dz_du = np.gradient(z, u[0], axis=1)
        dz_dv = np.gradient(z, v[:, 0], axis=0)
        err = np.hypot(dz_du - zu, dz_dv - zv)[5:-5, 5:-5]
        assert np.sqrt(np.mean(err**2)) < 0.05 * np.sqrt(np.mean(zu**2 + zv**2)), (
            name
        )  # O(h^2) finite differences


def test_labels_seen_in_overlapping_segments_are_consistent():
    """A defect in the overlap of four segments is labelled in each, at the same part point."""
    part = sim.draw_part(np.random.default_rng(1), part_id="BMP-1", colour="black")
    defect = sim.make_defect(
        np.random.default_rng(2), "blister", (160.0, 125.0), size_mm=3.0, height_um=5.0
    )
    part = sim.PaintPart(part.part_id, part.colour, part.surface, (defect,))
    plan = sim.plan_capture(np.random.default_rng(3), part, size=(128, 96), n_segments=24, axis="x")
    views = [v for v in plan.views if v.segment in (1, 2, 7, 8, 3)]
    segs = [sim.render_segment(np.random.default_rng(4), plan, v) for v in views]
    (truth,) = sim.label_defects(part.defects, views, {s.number: s.fringe_region for s in segs})
    seen = {s.segment: s for s in truth.seen_in}
    assert {1, 2, 7, 8} <= set(seen) and 3 not in seen  # segment 3 does not reach u = 160 mm
    for s in truth.seen_in:
        m = plan.views[s.segment - 1].pixel_to_part_mm
        uv = m @ np.array([*s.centroid_px, 1.0])
        np.testing.assert_allclose(uv, truth.part_uv_mm, atol=1e-6)
        x0, y0, x1, y1 = s.bbox_px
        assert x0 <= s.centroid_px[0] <= x1 and y0 <= s.centroid_px[1] <= y1


def test_defect_outside_every_fringe_region_keeps_an_empty_label():
    part = sim.draw_part(np.random.default_rng(1), part_id="BMP-1", colour="red")
    hidden = sim.make_defect(
        np.random.default_rng(2), "dirt", (400.0, 6.0), size_mm=1.0, height_um=9.0
    )
    part = sim.PaintPart(part.part_id, part.colour, part.surface, (hidden,))
    plan = sim.plan_capture(np.random.default_rng(3), part, size=(96, 72), n_segments=24)
    views = [v for v in plan.views if v.segment in (3, 4)]
    segs = {
        v.segment: sim.render_segment(np.random.default_rng(4), plan, v).fringe_region
        for v in views
    }
    (truth,) = sim.label_defects(part.defects, views, segs)
    assert truth.seen_in == []  # on the rolled top edge: the reflection misses the screen


def test_seen_in_matches_the_fringe_region_everywhere():
    """Every labelled view has its footprint in the fringe region; no clear view is left out."""
    out = sim.simulate_part(
        np.random.default_rng(21),
        part_id="BMP-9",
        colour="dark silver",
        size=(96, 72),
        n_segments=24,
    )
    by_seg = {s.number: s for s in out.segments}
    checked_listed = checked_unlisted = 0
    for d in out.defects:
        listed = {s.segment for s in d.seen_in}
        for s in d.seen_in:
            x, y = (int(math.floor(c + 0.5)) for c in s.centroid_px)
            assert by_seg[s.segment].fringe_region[y, x]
            checked_listed += 1
        for number, seg in by_seg.items():
            if number in listed:
                continue
            m = seg.pixel_to_part_mm
            x, y = np.linalg.solve(m[:, :2], np.asarray(d.part_uv_mm) - m[:, 2])
            r = (
                d.size_mm / 2 / math.sqrt(abs(np.linalg.det(m[:, :2]))) + 2
            )  # footprint radius + margin, px
            h, w = seg.fringe_region.shape
            if r <= x < w - 1 - r and r <= y < h - 1 - r:
                box = seg.fringe_region[int(y - r) : int(y + r) + 2, int(x - r) : int(x + r) + 2]
                assert not box.all(), (d.defect_id, number)  # a clear view must be listed
                checked_unlisted += 1
    assert checked_listed >= 3 and checked_unlisted >= 1, (checked_listed, checked_unlisted)


# --------------------------------------------------------------------------- whole parts


def test_simulate_part_is_deterministic_per_seed():
    kw = dict(part_id="BMP-1", colour="white", size=(64, 48), n_segments=4)
    a = sim.simulate_part(np.random.default_rng(42), **kw)
    b = sim.simulate_part(np.random.default_rng(42), **kw)
    c = sim.simulate_part(np.random.default_rng(43), **kw)
    assert a.shifts_rad == b.shifts_rad and a.axis == b.axis
    for sa, sb in zip(a.segments, b.segments, strict=True):
        for ia, ib in zip(sa.images, sb.images, strict=True):
            np.testing.assert_array_equal(ia, ib)
        np.testing.assert_array_equal(sa.pixel_to_part_mm, sb.pixel_to_part_mm)
    assert [d.part_uv_mm for d in a.defects] == [d.part_uv_mm for d in b.defects]
    assert any(
        not np.array_equal(x.images[0], y.images[0])
        for x, y in zip(a.segments, c.segments, strict=True)
    )


def test_simulate_part_shapes_and_segments():
    out = sim.simulate_part(
        np.random.default_rng(3),
        part_id="BMP-2",
        colour="black",
        size=(80, 60),
        n_segments=6,
        schedule="5x2pi/5",
        axis="y",
    )
    assert out.shifts_rad == sim.PHASE_SCHEDULES["5x2pi/5"] and out.axis == "y"
    assert [s.number for s in out.segments] == [1, 2, 3, 4, 5, 6]
    for s in out.segments:
        assert len(s.images) == 5 and all(
            im.shape == (60, 80) and im.dtype == np.uint8 for im in s.images
        )
        assert s.pixel_to_part_mm.shape == (2, 3) and s.fringe_region.shape == (60, 80)
        # the field of view is fixed: mm/px scales with the width
        scale = math.sqrt(abs(np.linalg.det(s.pixel_to_part_mm[:, :2])))
        assert scale == pytest.approx(sim.FIELD_OF_VIEW_MM / 80, rel=1e-3)


def test_segment_grid_is_the_papers_for_24():
    assert sim.segment_grid(24) == (6, 4)
    assert sim.segment_grid(4) == (2, 2)
    assert sim.segment_grid(1) == (1, 1)
    for n in (2, 6, 7, 12):
        c, r = sim.segment_grid(n)
        assert c * r == n


def test_schedules_are_valid_and_the_papers_are_there():
    for name, shifts in sim.PHASE_SCHEDULES.items():
        assert len(shifts) >= 3, name
        assert len(set(shifts)) == len(shifts), name
    np.testing.assert_allclose(
        sim.PHASE_SCHEDULES["7x2pi/7"], [2 * math.pi * n / 7 for n in range(7)], atol=1e-6
    )
    np.testing.assert_allclose(
        sim.PHASE_SCHEDULES["7xpi/2"], [math.pi / 2 * n for n in range(7)], atol=1e-6
    )
    part = sim.draw_part(np.random.default_rng(0), part_id="P", colour="red")
    drawn = {
        sim.plan_capture(np.random.default_rng(s), part, size=(32, 24), n_segments=1).schedule
        for s in range(40)
    }
    assert len(drawn) >= 5 and drawn <= set(sim.PHASE_SCHEDULES)


def test_parts_have_plausible_defects():
    counts, types = [], set()
    for seed in range(16):
        part = sim.draw_part(np.random.default_rng(seed), part_id=f"P{seed}", colour="black")
        counts.append(len(part.defects))
        for d in part.defects:
            types.add(d.type)
            kind = sim.DEFECT_TYPES[d.type]
            assert kind.size_mm[0] <= d.size_mm <= kind.size_mm[1]
            assert kind.height_um[0] <= d.height_um <= kind.height_um[1]
            assert (
                float(
                    part.surface.sdf(
                        np.float32([[d.part_uv_mm[0]]]), np.float32([[d.part_uv_mm[1]]])
                    ).d[0, 0]
                )
                > 0
            )
    assert 0 in counts and 1.5 < np.mean(counts) < 4.5
    assert len(types) >= 8


def test_rework_removes_defects_and_keeps_the_surface():
    part = sim.draw_part(
        np.random.default_rng(5),
        part_id="P",
        colour="black",
        defect_free_probability=0.0,
        mean_defects=6,
    )
    after = sim.rework_part(np.random.default_rng(6), part, repair_probability=1.0)
    assert after.surface is part.surface and after.part_id == part.part_id
    assert all(d.type == "over sanded" for d in after.defects)
    assert not {d.defect_id for d in after.defects} & {d.defect_id for d in part.defects}


# --------------------------------------------------------------------------- bad input


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"colour": "green"}, "unknown paint colour"),
        ({"schedule": "9xpi"}, "unknown phase-shift schedule"),
        ({"bit_depth": 12}, "bit_depth must be 8 or 16"),
        ({"axis": "z"}, "axis must be"),
        ({"size": (4, 4)}, "size must be"),
        ({"n_segments": 0}, "n_segments must be"),
    ],
)
def test_simulate_part_rejects_bad_input(kwargs, message):
    args = dict(part_id="P", colour="black", size=(32, 24), n_segments=1) | kwargs
    with pytest.raises(ValueError, match=message):
        sim.simulate_part(np.random.default_rng(0), **args)


@pytest.mark.parametrize(
    ("defect", "message"),
    [
        (
            {"x_px": 1, "y_px": 1, "diameter_mm": 1, "height_um": 1, "type": "rust"},
            "unknown defect type",
        ),
        ({"x_px": 1, "y_px": 1, "height_um": 1}, "lacks"),
        ({"x_px": 1, "y_px": 1, "diameter_mm": -1, "height_um": 1}, "size_mm must be"),
        ({"x_px": 1, "y_px": 1, "diameter_mm": 1, "height_um": 0}, "height_um must be"),
    ],
)
def test_render_test_segment_rejects_bad_defects(defect, message):
    with pytest.raises(ValueError, match=message):
        sim.render_test_segment(np.random.default_rng(0), size=(32, 24), defects=[defect])


def test_render_test_segment_rejects_too_few_shifts():
    with pytest.raises(ValueError, match="at least 3"):
        sim.render_test_segment(np.random.default_rng(0), size=(32, 24), shifts_rad=[0.0, 1.0])


def test_orange_peel_has_the_requested_slope_and_tiles_seamlessly():
    peel = sim.make_orange_peel(
        np.random.default_rng(0), (0.0, 0.0, 64.0, 48.0), slope_rms=2e-4, periodic=True
    )
    assert peel.height_mm.shape == (96, 128)
    rms = float(np.sqrt(np.mean(peel.slope_u**2 + peel.slope_v**2)))
    assert rms == pytest.approx(2e-4, rel=1e-3)
    u = np.float32([[3.3, 17.9]])
    v = np.float32([[5.1, 40.2]])
    near = peel.sample(u, v)
    far = peel.sample(u + 64.0 * 3, v - 48.0 * 2)
    for a, b in zip(near, far, strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-3, atol=1e-9)
