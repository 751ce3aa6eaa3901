"""Pieces of one defect joined across a stretch no camera sees (:mod:`.hidden`), and
skeleton branches that are not a second defect (``fuse_curve(spur_max_mm=...)``)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from inspection.weld.lifting import CalibrationSigma, LiftingSettings, ViewInput, lift_defects
from inspection.weld.lifting.fusion import PointSet, fuse_curve
from inspection.weld.lifting.hidden import gap_seen_share, hidden_end_bridges
from tests.inspection.weld.lifting.scene import BOX, BUSBAR_HI, draw_mask, module_surface

#: A busbar 4 mm tall: its +x side (turned away from both cameras) hides 4 mm of a scratch.
TALL = BUSBAR_HI + [0.0, 0.0, 2.0]
X1, TOP = TALL[0], TALL[2]


@pytest.fixture(scope="module")
def module():
    return module_surface(TALL)


def _segment(a, b, step: float = 0.1) -> np.ndarray:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    n = max(2, int(round(np.linalg.norm(b - a) / step)) + 1)
    return a + np.linspace(0.0, 1.0, n)[:, None] * (b - a)


def _set(pts, view="top", cls="scratch", free=(True, True), key=0) -> PointSet:
    C = np.broadcast_to(np.eye(3) * 0.01, (len(pts), 3, 3)).copy()
    return PointSet(view, cls, pts, C, ("ray_cast",) * len(pts), free_ends=free, key=key)


def _over_the_side():
    """A scratch over the busbar's +x rim, down its hidden side and on over the box top."""
    on_bar = _segment([X1 - 6.0, 8.0, TOP], [X1, 8.0, TOP])
    side = _segment([X1, 8.0, TOP], [X1, 8.0, BOX[2]])[1:]
    beyond = _segment([X1, 8.0, BOX[2]], [X1 + 6.0, 8.0, BOX[2]])[1:]
    return on_bar, side, beyond


def test_gap_seen_share_known_answers(module, cameras):
    cams = list(cameras.values())
    # on the box top, in both frames, facing both cameras
    assert gap_seen_share(module, cams, [40.0, 20.0, 40.0], [44.0, 20.0, 40.0]) == 1.0
    # down the busbar's +x side: it faces away from both cameras (they sit at x = 50)
    assert gap_seen_share(module, cams, [X1, 8.0, TOP - 0.1], [X1, 8.0, BOX[2] + 0.1]) == 0.0
    # the box top near its far +x end: outside both frames
    assert gap_seen_share(module, cams, [95.0, 20.0, 40.0], [98.0, 20.0, 40.0]) == 0.0
    # one camera is enough; a chord shorter than the two margins has nothing to judge
    assert gap_seen_share(module, cams[:1], [40.0, 20.0, 40.0], [44.0, 20.0, 40.0]) == 1.0
    assert gap_seen_share(module, cams, [40.0, 20.0, 40.0], [40.5, 20.0, 40.0]) == 1.0


def test_hidden_end_bridges_joins_ends_facing_each_other_across_a_hidden_side(module, cameras):
    cams = list(cameras.values())
    on_bar, _, beyond = _over_the_side()
    a, b = _set(on_bar), _set(beyond[5:], view="edge")  # each view stops at the rim
    assert hidden_end_bridges([a, b], module, cams) == [(0, len(on_bar) - 1, 1, 0)]
    # the ends' order in each set does not matter
    rev = _set(beyond[5:][::-1], view="edge")
    assert hidden_end_bridges([a, rev], module, cams) == [(0, len(on_bar) - 1, 1, len(rev) - 1)]
    # not joined: other class, two defects, an end that is not free, a gap over the limit
    assert hidden_end_bridges([a, _set(beyond[5:], cls="missing_weld")], module, cams) == []
    assert hidden_end_bridges([a, b], module, cams, cannot_link=[(1, 0)]) == []
    assert hidden_end_bridges([a, _set(beyond[5:], free=(False, True))], module, cams) == []
    assert hidden_end_bridges([a, b], module, cams, max_gap_mm=1.0) == []


def test_hidden_end_bridges_keeps_apart_what_the_cameras_see_or_what_does_not_run_on(
    module, cameras
):
    cams = list(cameras.values())
    # the same 2.5 mm gap on the box top, which both cameras see: two defects
    a = _set(_segment([40.0, 20.0, 40.0], [46.0, 20.0, 40.0]))
    b = _set(_segment([48.5, 20.0, 40.0], [54.0, 20.0, 40.0]))
    assert gap_seen_share(module, cams, a.points_mm[-1], b.points_mm[0]) > 0.9
    assert hidden_end_bridges([a, b], module, cams) == []
    assert hidden_end_bridges([a, b], module, cams, max_seen_share=1.0) == [(0, len(a) - 1, 1, 0)]
    # beside the hidden side but running along it, not towards the other piece
    on_bar, _, _ = _over_the_side()
    along = _set(_segment([X1 + 0.3, 8.0, BOX[2]], [X1 + 0.3, 13.0, BOX[2]]))
    assert hidden_end_bridges([_set(on_bar), along], module, cams) == []


def test_pipeline_joins_a_scratch_over_a_side_no_camera_sees(module, cameras):
    on_bar, side, beyond = _over_the_side()
    truth = np.vstack([on_bar, side, beyond])
    length = float(np.linalg.norm(np.diff(truth, axis=0), axis=1).sum())  # 14 mm
    views = {
        n: ViewInput(c, draw_mask(c, [(1, truth)], surface=module)) for n, c in cameras.items()
    }
    sigma = CalibrationSigma(surface_sigma_mm=0.1)
    settings = LiftingSettings(align_cad=False, rim_reach_mm=0.0)
    (one,) = lift_defects(views, module, sigma, settings)
    # the masks' round caps end each piece about half a millimetre early
    assert one.length_mm == pytest.approx(length, abs=1.2)
    assert "busbar" in one.cad_faces and "top" in one.cad_faces
    # over the side, on the surface: the vertices stay on the CAD, over both edges
    assert module.nearest(one.polyline_mm)[1].max() < 0.3
    # the stretch no camera saw is less certain than the pieces either side of it
    mid = np.argmin(np.linalg.norm(one.polyline_mm - [X1, 8.0, BOX[2] + 2.0], axis=1))
    assert one.sigma_mm[mid] > 1.5 * one.sigma_mm[2]
    # on the chord instead: the same record cuts the two edges, about 0.6 mm shorter
    (chord,) = lift_defects(views, module, sigma, replace(settings, bridge_on_surface=False))
    assert chord.length_mm < one.length_mm - 0.4
    # without the rule: the two seen pieces are two records, the side's length missing
    apart = lift_defects(views, module, sigma, replace(settings, hidden_bridge_max_mm=0.0))
    assert len(apart) == 2
    assert sum(d.length_mm for d in apart) < length - 5.0


def test_a_skeleton_branch_off_a_curve_is_not_a_second_defect():
    main = _segment([0.0, 20.0, 0.0], [12.0, 20.0, 0.0])
    # a branch of the skeleton of the same view: from a junction near the curve's end (not
    # a free end) back along it, 1.2 mm aside (a wide blob where the defect folds over an
    # edge); running beside the curve, it is deferred to a curve of its own
    branch = _segment([11.5, 20.0, 0.0], [9.5, 18.8, 0.0])
    sets = [_set(main), _set(branch, free=(False, True), key=1)]
    (one,) = fuse_curve(sets, spur_max_mm=3.0)
    assert one.length_mm == pytest.approx(12.0, abs=0.1)
    assert len(fuse_curve(sets, spur_max_mm=0.0)) == 2  # the rule off
    # a short defect with two free ends beside the curve is kept
    alone = [_set(main), _set(branch, key=1)]
    assert len(fuse_curve(alone, spur_max_mm=3.0)) == 2
    # as is a branch longer than the limit
    long_branch = _segment([11.5, 20.0, 0.0], [6.5, 18.8, 0.0])
    sets = [_set(main), _set(long_branch, free=(False, True), key=1)]
    assert len(fuse_curve(sets, spur_max_mm=3.0)) == 2


@pytest.mark.parametrize(
    "field, value",
    [("hidden_bridge_max_mm", -1.0), ("spur_max_mm", -0.5), ("hidden_max_seen_share", 1.5)],
)
def test_bad_hidden_bridge_settings_are_refused_with_the_value(field, value):
    with pytest.raises(ValueError, match=f"{field}.*{value}"):
        LiftingSettings(**{field: value})
