"""CAD-anchored synthetic defects: curves on the mesh, masks consistent between views."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from inspection.weld.camera import project_points
from inspection.weld.nn import PatchGenerator
from inspection.weld.surface_curves import polyline_length
from inspection.weld.training import (
    SyntheticDefect,
    SyntheticSettings,
    cast_window,
    defect_direction_px,
    defect_footprint,
    paint_synthetic_defects,
    sample_missing_weld,
    sample_scratch,
    sample_synthetic_defects,
    seam_start_triangles,
    window_start_triangles,
)
from tests.inspection.weld.training.scene import SEAM


@pytest.fixture(scope="module")
def hits(rois, surface):
    return {n: cast_window(r, surface) for n, r in rois.items()}


def test_scratch_is_a_curve_on_the_mesh_near_a_seam(surface):
    settings = SyntheticSettings(scratch_length_mm=(4.0, 6.0))
    tris = seam_start_triangles(surface, 3.0)
    centroids = surface.triangles[tris].mean(axis=1)
    assert np.all(np.min(np.linalg.norm(centroids[:, None] - SEAM[None], axis=2), axis=1) <= 3.0)
    for seed in range(3):
        d = sample_scratch(surface, np.random.default_rng(seed), settings, tris)
        assert d.class_name == "scratch"
        assert 0.12 <= d.width_mm <= 0.4
        assert polyline_length(d.polyline_mm) <= 6.0 + 1e-6
        _, dist, _ = surface.nearest(d.polyline_mm)
        assert dist.max() < 1e-6
    with pytest.raises(ValueError, match="empty"):
        sample_scratch(surface, np.random.default_rng(0), settings, np.zeros(0, dtype=int))


def test_missing_weld_is_a_stretch_of_a_seam(surface):
    settings = SyntheticSettings(missing_length_mm=(3.0, 4.0))
    d = sample_missing_weld(surface, np.random.default_rng(2), settings)
    assert d.class_name == "missing_weld" and d.seam_id == "S1" and d.width_mm == 2.5
    assert 3.0 - 0.1 <= polyline_length(d.polyline_mm) <= 4.0 + 1e-6
    np.testing.assert_allclose(
        d.polyline_mm[:, 1:], np.broadcast_to([8.0, 40.0], (len(d.polyline_mm), 2))
    )
    assert SEAM[0, 0] <= d.polyline_mm[:, 0].min() and d.polyline_mm[:, 0].max() <= SEAM[-1, 0]


def test_masks_are_consistent_between_views(surface, rois, hits):
    """A 3-D curve point visible in both views lands on class pixels in both."""
    curve = np.array([[44.0 + s, 4.0 + 0.1 * s, 40.0] for s in np.arange(0.0, 12.0, 0.05)])
    d = SyntheticDefect("scratch", curve, 0.3)
    masks = {n: defect_footprint(hits[n], d) for n in rois}
    seen = np.ones(len(curve), dtype=bool)
    for roi in rois.values():
        seen &= surface.visible_from(curve, roi.camera.center)
    assert seen.sum() > 100
    for n, roi in rois.items():
        uv = np.round(project_points(curve[seen], roi.roi_camera)).astype(int)
        assert masks[n][uv[:, 1], uv[:, 0]].all(), n


def test_hidden_part_of_a_curve_is_not_labelled(surface, rois, hits):
    behind = np.array(
        [[45.0 + s, 15.5, 40.0] for s in np.arange(0.0, 10.0, 0.05)]
    )  # behind the wall
    d = SyntheticDefect("scratch", behind, 0.3)
    assert defect_footprint(hits["top"], d).sum() > 10  # the top camera sees it
    assert not defect_footprint(hits["edge"], d).any()  # the wall hides it from the edge camera


def test_width_sets_the_footprint_and_missing_welds_end_flat(hits):
    line = np.array([[46.0 + s, 8.0, 40.0] for s in np.arange(0.0, 8.0 + 1e-9, 0.05)])
    thin = defect_footprint(hits["top"], SyntheticDefect("scratch", line, 0.5)).sum()
    wide = defect_footprint(hits["top"], SyntheticDefect("scratch", line, 2.5)).sum()
    flat = defect_footprint(hits["top"], SyntheticDefect("missing_weld", line, 2.5)).sum()
    assert wide > 3 * thin
    assert flat < wide  # no round caps beyond the stretch's ends
    pts = hits["top"].points_mm[
        defect_footprint(hits["top"], SyntheticDefect("missing_weld", line, 2.5))
    ]
    assert pts[:, 0].min() >= 46.0 - 0.2 and pts[:, 0].max() <= 54.0 + 0.2


def test_paint_sets_labels_and_changes_only_near_the_defect(rois, hits):
    rng = np.random.default_rng(0)
    images = {n: np.full((*r.shape, 3), 120, np.uint8) for n, r in rois.items()}
    labels = {n: np.zeros(r.shape, np.uint8) for n, r in rois.items()}
    line = np.array([[46.0 + s, 6.0, 40.0] for s in np.arange(0.0, 8.0, 0.05)])
    defects = [
        SyntheticDefect("missing_weld", SEAM[10:20], 2.5),
        SyntheticDefect("scratch", line, 0.3),
    ]
    out_i, out_l, summary = paint_synthetic_defects(
        images, labels, hits, defects, rng, SyntheticSettings()
    )
    assert summary["painted"] == {"top": 2, "edge": 2}
    for n in rois:
        assert set(np.unique(out_l[n])) == {0, 1, 2}
        assert labels[n].max() == 0 and images[n].max() == 120  # inputs untouched
        changed = np.any(out_i[n] != 120, axis=-1)
        assert changed.any()
        far = ~np.zeros_like(changed)
        rows, cols = np.nonzero(out_l[n])
        far[
            max(0, rows.min() - 15) : rows.max() + 16, max(0, cols.min() - 15) : cols.max() + 16
        ] = False
        assert not changed[far].any()
        # the scratch is painted over the missing weld where they cross
        scratch = defect_footprint(hits[n], defects[1])
        assert np.all(out_l[n][scratch] == 1)


def test_sample_synthetic_defects_follows_the_settings(surface):
    tris = seam_start_triangles(surface, 3.0)
    only_missing = SyntheticSettings(scratch_share=0.0, defects_per_capture=(2, 2))
    ds = sample_synthetic_defects(surface, np.random.default_rng(0), only_missing, tris)
    assert [d.class_name for d in ds] == ["missing_weld", "missing_weld"]
    with pytest.raises(ValueError, match="defects_per_capture"):
        SyntheticSettings(defects_per_capture=(0, 1))


def test_window_start_pool_is_what_the_windows_see(surface, hits):
    pool = window_start_triangles(surface, list(hits.values()))
    assert pool.dtype == np.int64 and len(pool) > 0
    assert np.all(np.diff(pool) > 0) and pool.max() < len(surface.triangles)
    # every pooled triangle is hit by some window pixel: its centroid projects near a hit
    seen = np.vstack([h.points_mm[np.isfinite(h.points_mm).all(-1)] for h in hits.values()])
    centroids = surface.triangles[pool].mean(axis=1)
    _, d, _ = surface.closest_index.closest(seen)
    assert d.max() < 1e-6
    near_seam = seam_start_triangles(surface, 3.0)
    assert len(np.setdiff1d(pool, near_seam)) > 0  # it reaches beyond the seams
    assert np.isfinite(centroids).all()
    # a stricter incidence bound keeps a subset, a looser one a superset
    strict = window_start_triangles(surface, list(hits.values()), min_cos_incidence=0.5)
    loose = window_start_triangles(surface, list(hits.values()), min_cos_incidence=0.1)
    assert np.isin(strict, pool).all() and np.isin(pool, loose).all()
    assert SyntheticSettings().window_min_cos_incidence == pytest.approx(0.25)
    with pytest.raises(ValueError, match="window_min_cos_incidence"):
        SyntheticSettings(window_min_cos_incidence=0.0)
    # an edge-on-only requirement leaves nothing; a bad step is refused
    assert len(window_start_triangles(surface, list(hits.values()), min_cos_incidence=1.01)) == 0
    with pytest.raises(ValueError, match="step_px"):
        window_start_triangles(surface, list(hits.values()), step_px=0)


def test_window_share_moves_scratch_starts_off_the_seams(surface, hits):
    near = seam_start_triangles(surface, 3.0)
    pool = np.setdiff1d(window_start_triangles(surface, list(hits.values())), near)
    settings = SyntheticSettings(
        scratch_share=1.0, defects_per_capture=(1, 1), scratch_length_mm=(1.0, 1.5)
    )

    def start_distance(share: float, seed: int) -> float:
        s = SyntheticSettings(**{**settings.__dict__, "window_start_share": share})
        (d,) = sample_synthetic_defects(surface, np.random.default_rng(seed), s, near, pool)
        return float(np.min(np.linalg.norm(d.polyline_mm[0] - SEAM, axis=1)))

    surf = surface.closest_index
    reach = float(surf.radii[near].max())  # a start lies within a triangle radius of its centroid
    near_d = [start_distance(0.0, k) for k in range(8)]
    far_d = [start_distance(1.0, k) for k in range(8)]
    assert max(near_d) <= 3.0 + reach + 0.25  # SEAM is sampled every 0.5 mm
    assert np.mean(far_d) > np.mean(near_d) + 2.0
    with pytest.raises(ValueError, match="window_start_share"):
        SyntheticSettings(window_start_share=1.5)


@pytest.mark.parametrize("remove_bead", [True, False])
def test_painted_missing_weld_takes_the_bead_out(rois, hits, remove_bead):
    """A bright bead along the seam on a darker plate: under a synthetic missing weld the
    pixels show the plate (as the simulator leaves the bead out), unless ``remove_bead``
    is off (the old behaviour: the bead stays). The untrained generator is the identity,
    so what it paints is the blend base: the bead-free surface, or the bead."""
    plate, bead = 100, 230
    bead_mask = {
        n: defect_footprint(hits[n], SyntheticDefect("missing_weld", SEAM, 2.5)) for n in rois
    }
    images = {n: np.full((*r.shape, 3), plate, np.uint8) for n, r in rois.items()}
    for n in rois:
        images[n][bead_mask[n]] = bead
    labels = {n: np.zeros(r.shape, np.uint8) for n, r in rois.items()}
    gap = SyntheticDefect("missing_weld", SEAM[10:20], 2.5)
    settings = SyntheticSettings(remove_bead=remove_bead)
    torch.manual_seed(0)
    generators = {"missing_weld": PatchGenerator(8)}
    out_i, out_l, _ = paint_synthetic_defects(
        images, labels, hits, [gap], np.random.default_rng(0), settings, generators=generators
    )
    for n in rois:
        under = out_l[n] == 2
        assert under.any() and np.all(bead_mask[n][under])
        shown = np.median(out_i[n][under].astype(float))
        if remove_bead:
            assert abs(shown - plate) < 0.15 * (bead - plate), n
        else:
            assert abs(shown - bead) < 0.15 * (bead - plate), n
        along = defect_direction_px(hits[n], gap)
        seam_px = hits[n].grid_pixels(SEAM[[10, 19]])
        d = seam_px[1] - seam_px[0]
        cos = abs(np.dot(along, d)) / (np.linalg.norm(along) * np.linalg.norm(d))
        assert cos > 0.999
