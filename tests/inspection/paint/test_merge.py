"""Merging segment detections into part defects through pixel_to_part_mm."""

from __future__ import annotations

import numpy as np
import pytest

from inspection.paint import PaintConfig, SegmentDefect, merge_part_defects, pixel_to_part


def _det(x, y, area=40, conf=0.8, half=3):
    return SegmentDefect(
        centroid_px=(float(x), float(y)),
        bbox_px=(int(x) - half, int(y) - half, int(x) + half, int(y) + half),
        area_px=area,
        confidence=conf,
        score=10.0,
    )


# two overlapping segments: segment 2 starts 100 mm to the right of segment 1 at 0.2 mm/px,
# so segment-1 pixel x maps to segment-2 pixel x - 500
A1 = np.array([[0.2, 0.0, 0.0], [0.0, 0.2, 10.0]])
A2 = np.array([[0.2, 0.0, 100.0], [0.0, 0.2, 10.0]])


def test_pixel_to_part_applies_the_affine():
    uv = pixel_to_part(np.array([[10.0, 20.0], [0.0, 0.0]]), A2)
    np.testing.assert_allclose(uv, [[102.0, 14.0], [100.0, 10.0]])


def test_defect_seen_in_two_overlapping_segments_becomes_one_with_two_observations():
    d1 = _det(700, 300, area=50, conf=0.9)
    d2 = _det(200.5, 301, area=46, conf=0.7)  # the same place on the part, seen from segment 2
    out = merge_part_defects({1: [d1], 2: [d2]}, {1: A1, 2: A2})
    assert len(out) == 1
    p = out[0]
    assert [s for s, _ in p.observations] == [1, 2]
    assert p.observations[0][1] is d1 and p.observations[1][1] is d2
    np.testing.assert_allclose(
        p.part_uv_mm, (140.0 + 0.1 * 0.7 / 1.6, 70.0 + 0.2 * 0.7 / 1.6), atol=1e-9
    )
    assert p.area_mm2 == pytest.approx(0.04 * 48)
    assert p.confidence == pytest.approx(0.9)


def test_separate_defects_stay_separate_and_are_sorted_by_u_then_v():
    dets = {1: [_det(700, 300), _det(100, 50)], 2: [_det(300, 40)]}
    out = merge_part_defects(dets, {1: A1, 2: A2})
    assert [len(p.observations) for p in out] == [1, 1, 1]
    u = [p.part_uv_mm[0] for p in out]
    assert u == sorted(u)
    assert merge_part_defects(dets, {1: A1, 2: A2}) == out  # deterministic


def test_two_close_detections_of_one_segment_are_never_merged():
    out = merge_part_defects({1: [_det(100, 100), _det(103, 100)]}, {1: A1})
    assert len(out) == 2


def test_a_chain_does_not_merge_two_detections_of_one_segment():
    # seg-1 detections 2 mm apart, a seg-2 detection between them: it joins the nearer one
    out = merge_part_defects(
        {1: [_det(700, 300), _det(710, 300)], 2: [_det(203, 300)]},
        {1: A1, 2: A2},
        PaintConfig(merge_radius_mm=1.5),
    )
    sizes = sorted(len(p.observations) for p in out)
    assert sizes == [1, 2]
    for p in out:
        segs = [s for s, _ in p.observations]
        assert len(segs) == len(set(segs))


def test_merge_radius_controls_merging():
    dets = {1: [_det(700, 300, half=0)], 2: [_det(215, 300, half=0)]}  # 3 mm apart
    assert len(merge_part_defects(dets, {1: A1, 2: A2}, PaintConfig(merge_radius_mm=2.0))) == 2
    assert len(merge_part_defects(dets, {1: A1, 2: A2}, PaintConfig(merge_radius_mm=3.5))) == 1


def test_empty_and_bad_affines():
    assert merge_part_defects({1: [], 2: []}, {}) == []
    with pytest.raises(ValueError, match="no affine for segment 2"):
        merge_part_defects({2: [_det(1, 1)]}, {1: A1})
    with pytest.raises(ValueError, match=r"pixel_to_part_mm\[1\]: expected a 2x3 affine"):
        merge_part_defects({1: [_det(1, 1)]}, {1: np.eye(3)})
    with pytest.raises(ValueError, match="singular"):
        merge_part_defects({1: [_det(1, 1)]}, {1: np.zeros((2, 3))})
