"""Fusion of the views' point sets into one curve: extent, registration of the views'
copies along the curve, and bridges over stretches no view lifted."""

from __future__ import annotations

import numpy as np
import pytest

from inspection.metrics.weld3d import polyline_length_mm
from inspection.weld.lifting import LiftingSettings, RayCastLifter, ViewInput, lift_defects
from inspection.weld.lifting.fusion import PointSet, fuse_curve, view_end_offsets
from inspection.weld.lifting.uncertainty import CalibrationSigma
from tests.inspection.weld.lifting.scene import BOX, draw_mask


def _line(x0: float, x1: float, step: float = 0.1) -> np.ndarray:
    x = np.arange(x0, x1 + 1e-9, step)
    return np.column_stack([x, np.full_like(x, 20.0), np.zeros_like(x)])


def _set(view: str, pts: np.ndarray, sigma: float = 0.2, **kw) -> PointSet:
    C = np.broadcast_to(np.eye(3) * sigma**2, (len(pts), 3, 3)).copy()
    return PointSet(view, "scratch", pts, C, ("ray_cast",) * len(pts), **kw)


# --------------------------------------------------------------------------- registration
def test_two_copies_shifted_along_the_curve_give_the_common_length_not_the_overlap():
    # Each view's copy has the true 10 mm length; the calibration moved one 0.4 mm along it.
    a = _set("edge", _line(0.0, 10.0))
    b = _set("top", _line(0.4, 10.4), sigma=0.3)
    (fused,) = fuse_curve([a, b])
    assert fused.length_mm == pytest.approx(10.0, abs=0.06)
    # The ends lie between the two copies' ends, nearer the more certain view's.
    x0, x1 = sorted(fused.polyline_mm[[0, -1], 0])
    assert 0.0 < x0 < 0.2 and 10.0 < x1 < 10.2


def test_a_view_that_sees_less_at_one_end_does_not_shorten_the_curve():
    # An occlusion, not a shift: the top view stops 2 mm early at one end only.
    a = _set("edge", _line(0.0, 10.0))
    b = _set("top", _line(0.0, 8.0))
    (fused,) = fuse_curve([a, b])
    assert fused.length_mm == pytest.approx(10.0, abs=0.06)


def test_view_end_offsets_known_answers():
    same = {
        "lo": [("a", 0.0, 0.04), ("b", 0.4, 0.04)],
        "hi": [("a", 10.0, 0.04), ("b", 10.4, 0.04)],
    }
    off = view_end_offsets(same)
    assert off["a"] == pytest.approx(-0.2) and off["b"] == pytest.approx(0.2)
    # Weighted by information: the view with 4x the variance moves 4x as far.
    unequal = {
        "lo": [("a", 0.0, 0.01), ("b", 0.5, 0.04)],
        "hi": [("a", 10.0, 0.01), ("b", 10.5, 0.04)],
    }
    off = view_end_offsets(unequal)
    assert off["b"] - off["a"] == pytest.approx(0.5) and off["b"] == pytest.approx(4 * -off["a"])
    # Shifted by 0.3 at one end and 1.3 at the other: the common 0.3 is the shift.
    mixed = {
        "lo": [("a", 0.0, 0.04), ("b", 0.3, 0.04)],
        "hi": [("a", 10.0, 0.04), ("b", 11.3, 0.04)],
    }
    assert view_end_offsets(mixed)["b"] == pytest.approx(0.15)
    # Longer at both ends (a view that sees more), far beyond the ends' sigmas, one end
    # seen by one view only: no shift.
    assert (
        view_end_offsets(
            {
                "lo": [("a", 0.0, 0.04), ("b", -1.0, 0.04)],
                "hi": [("a", 10.0, 0.04), ("b", 11.0, 0.04)],
            }
        )
        == {}
    )
    assert (
        view_end_offsets(
            {
                "lo": [("a", 0.0, 0.01), ("b", 2.0, 0.01)],
                "hi": [("a", 10.0, 0.01), ("b", 12.0, 0.01)],
            }
        )
        == {}
    )
    assert (
        view_end_offsets({"lo": [("a", 0.0, 0.04)], "hi": [("a", 9.0, 0.04), ("b", 9.2, 0.04)]})
        == {}
    )


# --------------------------------------------------------------------------- bridges
def _holed(gap: tuple[float, float], unseen: bool) -> PointSet:
    pts = _line(0.0, 20.0)
    keep = (pts[:, 0] < gap[0]) | (pts[:, 0] > gap[1])
    # Kept points before a hole whose pixels gave no point (the chain ran on in the image).
    after = np.r_[np.diff(np.flatnonzero(keep)) > 1, False] if unseen else None
    return _set("edge", pts[keep], unseen_after=after)


def test_an_unseen_stretch_of_one_chain_is_bridged_and_counted_in_the_length():
    holed = _holed((8.0, 13.0), unseen=True)
    (one,) = fuse_curve([holed], bridge_max_mm=8.0)
    assert one.length_mm == pytest.approx(20.0, abs=0.1)
    v = one.polyline_mm
    assert np.linalg.norm(np.diff(v, axis=0), axis=1).max() <= 0.5 + 1e-9
    # The bridge's vertices are less certain than the observed ones.
    mid = np.argmin(np.abs(v[:, 0] - 10.5))
    assert np.trace(one.covariances[mid]) > 2 * np.trace(one.covariances[2])


def test_a_gap_the_chain_does_not_run_through_splits_the_curve():
    # The same points as two pieces of mask (a visible gap): two curves.
    apart = fuse_curve([_holed((8.0, 13.0), unseen=False)], bridge_max_mm=8.0)
    assert sorted(round(c.length_mm) for c in apart) == [7, 8]
    # Bridging off, or a stretch longer than bridge_max_mm: split too.
    assert len(fuse_curve([_holed((8.0, 13.0), unseen=True)], bridge_max_mm=0.0)) == 2
    assert len(fuse_curve([_holed((6.0, 15.0), unseen=True)], bridge_max_mm=8.0)) == 2


class _BlindStrip:
    """A single-view lifter that gives no point on a strip of the surface (as a face seen
    edge-on gives none), otherwise the plain ray cast."""

    source = "ray_cast"

    def __init__(self, x0: float, x1: float) -> None:
        self.x0, self.x1 = x0, x1
        self.inner = RayCastLifter()

    def lift(self, view, camera, pixels, hits, sigma):
        X, C, ok = self.inner.lift(view, camera, pixels, hits, sigma)
        blind = (X[:, 0] > self.x0) & (X[:, 0] < self.x1)
        return X, C, ok & ~blind


def _scratch_on_top(x0: float, x1: float) -> np.ndarray:
    x = np.arange(x0, x1 + 1e-9, 0.1)
    return np.column_stack([x, np.full_like(x, 20.0), np.full_like(x, BOX[2])])


def test_pipeline_bridges_a_strip_no_view_lifts_but_not_a_gap_in_the_mask(surface, cameras):
    sigma = CalibrationSigma(surface_sigma_mm=0.2)
    cam = cameras["top"]
    truth = _scratch_on_top(40.0, 60.0)
    views = {"top": ViewInput(cam, draw_mask(cam, [(1, truth)]))}
    blind = _BlindStrip(48.0, 53.0)
    (d,) = lift_defects(views, surface, sigma, single_view=blind)
    assert d.length_mm == pytest.approx(20.0, rel=0.03)
    assert d.bound95_mm < 2.0
    off = LiftingSettings(bridge_max_mm=0.0)
    assert len(lift_defects(views, surface, sigma, off, single_view=blind)) == 2
    # Two pieces of mask with the same 5 mm between them stay two records.
    pieces = [(1, _scratch_on_top(40.0, 48.0)), (1, _scratch_on_top(53.0, 60.0))]
    apart = lift_defects({"top": ViewInput(cam, draw_mask(cam, pieces))}, surface, sigma)
    assert len(apart) == 2


# --------------------------------------------------------------------------- touching defects
def test_touching_defects_a_view_sees_apart_stay_two_records():
    # Two scratches from one start, diverging slowly (1.2 mm apart where the shorter ends):
    # the edge view sees two chains side by side, the top view one chain along the longer.
    x = np.arange(0.0, 19.0 + 1e-9, 0.1)
    longer = np.column_stack([x, 0.1 * x, np.zeros_like(x)])
    shorter = _line(0.0, 12.0) - [0.0, 20.0, 0.0]
    sets = [_set("edge", shorter), _set("edge", longer), _set("top", longer + [0.0, 0.05, 0.0])]
    curves = fuse_curve(sets)
    assert len(curves) == 2
    lengths = sorted(c.length_mm for c in curves)
    assert lengths[0] == pytest.approx(12.0, abs=0.3)
    assert lengths[1] == pytest.approx(polyline_length_mm(longer), abs=0.3)
    # Off, they are one record (the shorter one missed).
    assert len(fuse_curve(sets, max_chain_overlap_mm=0.0)) == 1


def test_one_defect_in_pieces_one_after_the_other_stays_one_record():
    # One view broke the defect at a junction: consecutive pieces, not side by side.
    pieces = [
        _set("edge", _line(0.0, 6.0)),
        _set("edge", _line(6.1, 15.0)),
        _set("top", _line(0.0, 15.0)),
    ]
    (one,) = fuse_curve(pieces)
    assert one.length_mm == pytest.approx(15.0, abs=0.1)


# --------------------------------------------------------------------------- round caps
def test_round_caps_of_an_obliquely_seen_scratch_end_where_the_scratch_ends(surface):
    from tests.inspection.weld.lifting.scene import capsule_mask, make_camera

    cam = make_camera("mid", 50.0)  # sees the top face at about 51 degrees incidence
    a, b = np.array([45.0, 15.0, BOX[2]]), np.array([55.0, 15.0, BOX[2]])
    mask = capsule_mask(cam, surface, a, b, 0.5)  # 1 mm wide, round caps on the part
    views = {"mid": ViewInput(cam, mask)}
    sigma = CalibrationSigma(surface_sigma_mm=0.2)
    (d,) = lift_defects(views, surface, sigma)
    assert d.length_mm == pytest.approx(10.0, abs=0.12)
    plain = LiftingSettings(foreshortened_caps=False)
    (p,) = lift_defects(views, surface, sigma, plain)
    assert p.length_mm > 10.25  # the cap's foreshortened width taken as its length


def _arm(angle_deg: float, length: float = 10.0) -> np.ndarray:
    """A straight scratch from the origin, in order from its far (free) end to the origin."""
    u = np.array([np.cos(np.deg2rad(angle_deg)), np.sin(np.deg2rad(angle_deg)), 0.0])
    r = np.arange(length, -1e-9, -0.1)
    return r[:, None] * u


def test_two_defects_fanning_out_from_one_spot_are_not_one_v_shaped_record():
    # Both views: each arm is a chain from its free far end to a junction at the origin.
    sets = [
        _set(view, arm + off, free_ends=(True, False))
        for view, off in (("edge", 0.0), ("top", 0.05))
        for arm in (_arm(20.0), _arm(-40.0))
    ]
    curves = [c for c in fuse_curve(sets) if c.length_mm >= 0.3]  # what becomes a record
    assert len(curves) == 2
    assert all(c.length_mm == pytest.approx(10.0, abs=0.5) for c in curves)
    ends = sorted(
        tuple(np.round(c.polyline_mm[np.argmax(np.linalg.norm(c.polyline_mm, axis=1))], 0))
        for c in curves
    )
    assert ends == sorted([(9.0, 3.0, 0.0), (8.0, -6.0, 0.0)])


def test_a_defect_one_view_breaks_at_a_junction_but_the_other_sees_whole_stays_one():
    line = _line(0.0, 16.0)
    first, second = line[:80], line[81:]
    sets = [
        _set("edge", first, free_ends=(True, False)),
        _set("edge", second, free_ends=(False, True)),
        _set("top", line + [0.0, 0.05, 0.0]),
    ]
    (one,) = fuse_curve(sets)
    assert one.length_mm == pytest.approx(16.0, abs=0.1)


def test_a_defect_folding_over_an_edge_at_a_junction_of_one_view_stays_one():
    # One view's skeleton has a junction at the sharp bend where the defect turns over a
    # right-angled edge; the other view stops short of the bend (it does not run through).
    on_top = _arm(180.0, 6.0)[::-1][:-1] + [6.0, 0.0, 0.0]  # (0, 0, 0) -> (6, 0, 0)
    down = np.column_stack([np.full(41, 6.0), np.zeros(41), -np.arange(0.0, 4.01, 0.1)])[1:]
    sets = [
        _set("edge", on_top, free_ends=(True, False)),
        _set("edge", down, free_ends=(False, True)),
        _set("top", on_top[:-5] + [0.0, 0.05, 0.0]),
    ]
    (one,) = fuse_curve(sets)
    assert one.length_mm == pytest.approx(10.0, abs=0.8)  # the bins round the corner


# --------------------------------------------------------------------------- two defects or one
def _piece(p0, p1, step: float = 0.1) -> np.ndarray:
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    n = int(np.ceil(np.linalg.norm(p1 - p0) / step)) + 1
    return p0 + np.linspace(0.0, 1.0, n)[:, None] * (p1 - p0)


@pytest.mark.parametrize(
    ("a", "b", "apart"),
    [
        # pieces one after the other: one defect broken by the mask
        (((0, 0, 0), (8, 0, 0)), ((9, 0, 0), (16, 0, 0)), False),
        # folding over a right-angled CAD edge: still one defect
        (((0, 0, 0), (8, 0, 0)), ((8.5, 0, -0.5), (8.5, 0, -8)), False),
        # a V: two defects touching at an end
        (((0, 0, 0), (10, 0, 0)), ((0.3, 0, 0), (9, 5, 0)), True),
        # a U: two scratches 1 mm apart at one end, turning back together
        (((0, 0, 0), (12, -3, 0)), ((0, 1, 0), (14, 2, 0)), True),
        # side by side
        (((0, 0, 0), (10, 0, 0)), ((1, 1, 0), (9, 1.2, 0)), True),
        # across each other
        (((0, 0, 0), (10, 0, 0)), ((5, -4, 0), (5, 4, 0)), True),
        # a T: one ends on the other's side, left to the fusion's rounds
        (((0, 0, 0), (10, 0, 0)), ((5, 0.3, 0), (5, 8, 0)), False),
        # far apart
        (((0, 0, 0), (10, 0, 0)), ((0, 6, 0), (10, 6, 0)), False),
    ],
)
def test_separate_point_sets_known_answers(a, b, apart):
    from inspection.weld.lifting.pipeline import separate_point_sets

    sets = [_set("edge", _piece(*a)), _set("edge", _piece(*b))]
    assert separate_point_sets(sets) == ([(0, 1)] if apart else [])
    # Chains of two views are never judged this way (the views' links decide).
    assert separate_point_sets([sets[0], _set("top", sets[1].points_mm)]) == []


def test_cannot_link_keeps_the_stronger_links_and_two_crossing_defects_apart():
    from inspection.weld.lifting.fusion import cluster_point_sets

    a_e, b_e = (
        _set("edge", _piece((0, 0, 0), (10, 0, 0))),
        _set("edge", _piece((5, -4, 0), (5, 4, 0))),
    )
    a_t, b_t = _set("top", a_e.points_mm + 0.05), _set("top", b_e.points_mm + 0.05)
    sets = [a_e, b_e, a_t, b_t]
    links = [(0, 2), (1, 3), (0, 3)]  # strongest first; the last one is a crossing's mix-up
    assert cluster_point_sets(sets, links) == [[0, 1, 2, 3]]
    assert cluster_point_sets(sets, links, cannot_link=[(0, 1), (2, 3)]) == [[0, 2], [1, 3]]


def test_points_of_a_chain_off_its_own_curve_are_not_a_second_defect():
    line = _line(0.0, 12.0)
    stray = line[40:60] + [0.0, 0.0, 3.0]  # rays that grazed past an edge onto another face
    pts = np.vstack([line[:40], stray, line[60:]])
    sets = [_set("edge", pts), _set("top", line + [0.0, 0.05, 0.0])]
    (one,) = fuse_curve(sets, stub_max_mm=4.0)
    assert one.length_mm == pytest.approx(12.0, abs=0.2)
    assert len(fuse_curve(sets, stub_max_mm=0.0)) == 2  # without the rule: a 2 mm record


def test_an_end_at_the_image_border_bounds_the_curve_but_proposes_no_end():
    # The edge view runs out of its image at x = 10 (no free end there); the top view
    # sees the defect up to x = 7 only (occluded), with a free end: the curve is at
    # least as long as the edge view's chain.
    a = _set("edge", _line(0.0, 10.0), free_ends=(True, False))
    b = _set("top", _line(0.0, 7.0), sigma=0.1)
    (fused,) = fuse_curve([a, b])
    assert fused.length_mm == pytest.approx(10.0, abs=0.1)


def _scratch(p0, p1) -> np.ndarray:
    return _piece((p0[0], p0[1], BOX[2]), (p1[0], p1[1], BOX[2]))


@pytest.mark.parametrize(
    "second",
    [
        ((49.0, 8.0), (45.0, 30.0)),  # across the first at a shallow angle
        ((46.0, 8.0), (52.0, 28.0)),  # 1 mm from the first at one end, then apart: a U
    ],
)
def test_two_scratches_crossing_or_touching_at_an_end_are_two_records_of_their_lengths(
    surface, cameras, second
):
    first = _scratch((45.0, 8.0), (48.0, 30.0))
    other = _scratch(*second)
    sigma = CalibrationSigma(surface_sigma_mm=0.2)
    views = {
        n: ViewInput(cam, draw_mask(cam, [(1, first), (1, other)])) for n, cam in cameras.items()
    }
    records = lift_defects(views, surface, sigma)
    assert len(records) == 2
    got = sorted(d.length_mm for d in records)
    want = sorted([polyline_length_mm(first), polyline_length_mm(other)])
    assert got == pytest.approx(want, rel=0.03)


def test_two_missing_welds_a_millimetre_apart_on_one_seam_stay_two():
    from inspection.weld.lifting.fusion import cluster_point_sets

    def gap(x0, x1, view):
        s = _set(view, _line(x0, x1))
        return PointSet(view, "missing_weld", s.points_mm, s.covariances, s.sources)

    sets = [
        gap(0.0, 4.0, "edge"),
        gap(5.0, 9.0, "edge"),
        gap(0.0, 4.0, "top"),
        gap(5.0, 9.0, "top"),
    ]
    links = [(0, 2), (1, 3)]
    assert cluster_point_sets(sets, links, join_gap_by_class={"missing_weld": 0.5}) == [
        [0, 2],
        [1, 3],
    ]
    # With the general 1.5 mm (a scratch broken by its mask) they would be one defect.
    assert cluster_point_sets(sets, links) == [[0, 1, 2, 3]]
    assert LiftingSettings().missing_weld_join_gap_mm == 0.5


def test_crossing_chains_finds_chains_of_one_view_that_cross_not_a_t():
    from inspection.weld.lifting.pipeline import crossing_chains
    from inspection.weld.lifting.skeleton import PixelChain

    def chain(p0, p1, component=0):
        p = _piece((*p0, 0.0), (*p1, 0.0), step=1.5)[:, :2]
        return PixelChain("scratch", p, np.full(len(p), 1.0), (True, True), None, component)

    a = chain((0, 50), (100, 50))
    across = chain((50, 0), (50, 100))
    t = chain((30, 51), (30, 100))  # ends on a's side
    assert crossing_chains([a, across], ["edge", "edge"]) == [(0, 1)]
    assert crossing_chains([a, t], ["edge", "edge"]) == []
    assert crossing_chains([a, across], ["edge", "top"]) == []  # two views: the links decide
    other = chain((50, 0), (50, 100), component=1)
    assert crossing_chains([a, other], ["edge", "edge"]) == []  # two mask components never touch
