"""CAD hits of the windows, depth targets and the cross-view correspondence (Eq. 4)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from inspection.weld.camera import points_to_camera, project_points
from inspection.weld.nn import warp_to_view
from inspection.weld.training import (
    cad_depth_target,
    cast_window,
    scaled_shape,
    view_correspondence,
    window_pixel_centres,
)
from tests.inspection.weld.training.scene import WALL


def test_scaled_shape_and_pixel_centres(rois):
    roi = rois["top"]
    assert scaled_shape(roi.shape, 0.5) == (roi.height // 2, roi.width // 2)
    c = window_pixel_centres(roi, (roi.height // 2, roi.width // 2))
    # output pixel (0, 0) covers window pixels 0 and 1: its centre is at 0.5
    np.testing.assert_allclose(c[0, 0], [0.5, 0.5])
    np.testing.assert_allclose(c[1, 2] - c[0, 0], [4.0, 2.0])
    with pytest.raises(ValueError, match="scale"):
        scaled_shape(roi.shape, 0.0)


def test_window_hits_lie_on_the_rays_and_give_camera_depth(rois, surface):
    roi = rois["top"]
    hits = cast_window(roi, surface, shape=(13, 29))
    assert hits.hit.all()
    pts = hits.points_mm.reshape(-1, 3)
    # each hit projects back onto its pixel centre of the resized grid
    uv = project_points(pts, roi.roi_camera)
    np.testing.assert_allclose(uv, window_pixel_centres(roi, (13, 29)).reshape(-1, 2), atol=1e-6)
    np.testing.assert_allclose(
        hits.depth_mm.reshape(-1), points_to_camera(pts, roi.roi_camera)[:, 2], rtol=1e-6
    )
    # the footprint doubles when the grid is halved
    full = cast_window(roi, surface)
    half = cast_window(roi, surface, shape=scaled_shape(roi.shape, 0.5))
    ratio = np.nanmedian(half.footprint_mm) / np.nanmedian(full.footprint_mm)
    assert ratio == pytest.approx(2.0, rel=0.05)


def test_cad_depth_target_drops_oblique_hits(rois, surface):
    hits = cast_window(rois["edge"], surface)
    depth, reliable = cad_depth_target(hits, max_incidence_deg=89.0)
    assert reliable.mean() > 0.9 and np.all(np.isfinite(depth[reliable]))
    _, strict = cad_depth_target(hits, max_incidence_deg=50.0)  # the top face is seen at ~55 deg
    assert strict.mean() < reliable.mean()
    assert np.all(np.isnan(depth[~reliable]))


def test_grid_maps_a_point_of_view_b_to_its_projection_in_a(rois, surface):
    b, a = rois["top"], rois["edge"]
    hits = cast_window(b, surface)
    corr = view_correspondence(hits, a, surface)
    rows, cols = np.nonzero(corr.visible)
    assert len(rows) > 100
    pick = np.random.default_rng(1).choice(len(rows), 20, replace=False)
    for i, j in zip(rows[pick], cols[pick], strict=True):
        X = hits.points_mm[i, j]
        uv_a = project_points(X[None], a.roi_camera)[0]
        g = corr.grid[i, j]
        np.testing.assert_allclose(
            [((g[0] + 1) * a.width - 1) / 2, ((g[1] + 1) * a.height - 1) / 2], uv_a, atol=1e-3
        )
        uv_b = project_points(X[None], b.roi_camera)[0]  # the point is B's pixel (j, i)
        np.testing.assert_allclose(uv_b, [j, i], atol=1e-6)


def test_visibility_is_false_where_the_other_view_is_occluded(rois, surface):
    b, a = rois["top"], rois["edge"]
    hits = cast_window(b, surface)
    corr = view_correspondence(hits, a, surface)
    p = hits.points_mm
    on_top = np.abs(p[..., 2] - 40.0) < 1e-6
    span = (p[..., 0] > WALL[0][0] + 2) & (p[..., 0] < WALL[1][0] - 2)
    behind_wall = on_top & span & (p[..., 1] > 14.0)  # hidden from the edge camera by the wall
    in_front = on_top & span & (p[..., 1] < 9.0)
    assert behind_wall.sum() > 50 and in_front.sum() > 50
    assert not corr.visible[behind_wall].any()
    assert corr.visible[in_front].all()


def test_scale_free_grid_warps_labels_consistently(rois, surface):
    """A disc on the top face drawn in both views agrees after warping A into B."""
    b, a = rois["top"], rois["edge"]
    centre = np.array([50.0, 6.0, 40.0])

    def disc(roi, shape):
        h = cast_window(roi, surface, shape=shape)
        return (np.linalg.norm(h.points_mm - centre, axis=-1) < 2.0).astype(np.float32)

    for scale in (1.0, 0.5):
        sb, sa = scaled_shape(b.shape, scale), scaled_shape(a.shape, scale)
        corr = view_correspondence(cast_window(b, surface, shape=sb), a, surface)
        in_a = torch.from_numpy(disc(a, sa))[None, None]
        warped = warp_to_view(in_a, torch.from_numpy(corr.grid)[None])[0, 0].numpy()
        truth = disc(b, sb)
        vis = corr.visible
        agree = ((warped > 0.5) == (truth > 0.5))[vis].mean()
        assert agree > 0.99


def test_seam_proximity_known_answers(rois, surface):
    from inspection.weld.training import seam_proximity
    from tests.inspection.weld.training.scene import SEAM

    hits = cast_window(rois["top"], surface, shape=(26, 58))
    prior = seam_proximity(hits, [SEAM], sigma_mm=2.5)
    assert prior.shape == hits.shape and prior.dtype == np.float32
    assert prior.min() >= 0.0 and prior.max() <= 1.0
    # the known answer, pixel by pixel: distance of each hit to the seam segment
    pts = hits.points_mm[hits.hit]
    a, b = SEAM[0], SEAM[-1]
    t = np.clip((pts - a) @ (b - a) / np.dot(b - a, b - a), 0.0, 1.0)
    d = np.linalg.norm(pts - (a + t[:, None] * (b - a)), axis=1)
    expected = np.where(d < 12.5, np.exp(-0.5 * (d / 2.5) ** 2), 0.0)
    np.testing.assert_allclose(prior[hits.hit], expected, atol=2e-3)
    assert prior.max() > 0.95  # the seam itself is in the window (a pixel within 0.8 mm)
    # a pixel whose ray misses the CAD has no prior
    missed = type(hits)(
        hits.camera, hits.shape, hits.points_mm, hits.normals,
        np.full(hits.shape, np.nan, np.float32), hits.cos_incidence, hits.footprint_mm,
        hits.window_camera,
    )  # fmt: skip
    assert not seam_proximity(missed, [SEAM]).any()
    with pytest.raises(ValueError, match="sigma_mm"):
        seam_proximity(hits, [SEAM], sigma_mm=0.0)
    with pytest.raises(ValueError, match="seam point"):
        seam_proximity(hits, [])
