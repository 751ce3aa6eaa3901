"""The single-view hook: a lifter's per-point sources (``lift_with_sources``) are honoured."""

from __future__ import annotations

import numpy as np

from inspection.metrics.weld3d import polyline_length_mm
from inspection.weld.lifting import ViewInput, lift_defects
from inspection.weld.lifting.uncertainty import CalibrationSigma, ray_cast_covariance
from tests.inspection.weld.lifting.scene import BOX, draw_mask

SIGMA = CalibrationSigma(surface_sigma_mm=0.2)
#: A scratch on the top face, seen by the top camera only (single-view points throughout).
TRUTH = np.array([[40.0 + s, 10.0 + 0.5 * s, BOX[2]] for s in np.arange(0.0, 16.0, 0.1)])


class HalfMonocular:
    """A fake depth estimator: serves the pixels left of column ``split`` (0.1 mm above the
    CAD hit, so its points are recognisable), and names the rest ``ray_cast``."""

    source = "monocular"

    def __init__(self, split: float) -> None:
        self.split = split

    def lift_with_sources(self, view, camera, pixels, hits, sigma):
        return self._points(camera, pixels, hits, sigma)

    def _points(self, camera, pixels, hits, sigma):
        X = hits.points_mm + np.array([0.0, 0.0, 0.1])
        C = np.full((len(X), 3, 3), np.nan)
        ok = hits.hit.copy()
        C[ok] = ray_cast_covariance(hits.points_mm[ok], hits.normals[ok], camera, sigma)
        mono = ok & (pixels[:, 0] < self.split)
        X[ok & ~mono] = hits.points_mm[ok & ~mono]
        sources = np.where(mono, "monocular", np.where(ok, "ray_cast", "")).astype(object)
        return X, C, ok, sources

    def lift(self, view, camera, pixels, hits, sigma):
        X, C, ok, sources = self._points(camera, pixels, hits, sigma)
        mono = ok & (sources == "monocular")
        return X, C, mono


class OnlyLift(HalfMonocular):
    """The same estimator without ``lift_with_sources``: the protocol's ``lift`` only."""

    lift_with_sources = None


def _views(cameras, surface):
    top = draw_mask(cameras["top"], [(1, TRUTH)], surface=surface)
    return {"top": ViewInput(cameras["top"], top), "edge": ViewInput(cameras["edge"], 0 * top)}


def test_pixels_the_depth_cannot_serve_keep_a_ray_cast_point(surface, cameras):
    views = _views(cameras, surface)
    cols = np.nonzero(views["top"].mask)[1]
    split = float(np.median(cols))
    both = lift_defects(views, surface, SIGMA, single_view=HalfMonocular(split))
    only = lift_defects(views, surface, SIGMA, single_view=OnlyLift(split))
    assert len(both) == 1
    d = both[0]
    src = np.asarray(d.point_source)
    assert set(src) == {"monocular", "ray_cast"}
    # The monocular vertices carry the estimator's 0.1 mm lift, the ray-cast ones do not.
    z = d.polyline_mm[:, 2] - BOX[2]
    assert np.median(z[src == "monocular"]) > 0.09
    assert np.abs(np.median(z[src == "ray_cast"])) < 0.01
    # The whole scratch is there; the protocol's lift alone drops the ray-cast half.
    full = polyline_length_mm(TRUTH)
    assert abs(d.length_mm - full) < 0.08 * full
    assert sum(x.length_mm for x in only) < 0.7 * full
    assert all(set(x.point_source) == {"monocular"} for x in only)
