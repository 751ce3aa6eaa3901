"""Hybrid and baseline lifting on a small capture of the weld simulator (oracle masks)."""

from __future__ import annotations

import numpy as np
import pytest

from inspection.metrics.weld3d import WeldPrediction, WeldTruth, evaluate_localisation
from inspection.simulate.weld import make_station, simulate_capture
from inspection.weld.lifting import (
    CadSurface,
    CalibrationSigma,
    CameraSigma,
    LiftingSettings,
    ViewInput,
    lift_defects,
)
from inspection.weld.lifting.raycast import CadSeam

SIZE = (648, 486)  # the sensor binned 4x


@pytest.fixture(scope="module")
def scene():
    station = make_station(np.random.default_rng(21), size=SIZE)
    cap = simulate_capture(
        np.random.default_rng(8),
        station,
        capture_id="MOD-000001-080000",
        kind="both",
        n_scratches=3,
        n_missing=2,
    )
    cad = station.cad
    surface = CadSurface(
        cad.vertices,
        cad.faces,
        cad.triangle_face,
        cad.face_names,
        cad_id=cad.cad_id,
        seams=[CadSeam(s.seam_id, s.polyline_mm, s.width_mm) for s in cad.seams],
    )
    unc = station.uncertainty
    sigma = CalibrationSigma(
        unc["pixel_sigma"], {n: CameraSigma(**v) for n, v in unc["camera_sigma"].items()}
    )
    views = {n: ViewInput(station.calibration[n], cap.views[n].mask) for n in station.camera_names}
    images = {n: cap.views[n].image for n in station.camera_names}
    truths = [
        WeldTruth(cap.capture_id, d.defect_id, d.defect_class, d.polyline_mm, d.cad_faces)
        for d in cap.defects
        if cap.visible_in.get(d.defect_id)
    ]
    return surface, sigma, views, truths, images


def _score(defects, truths):
    preds = [
        WeldPrediction(
            truths[0].capture_id, f"r{k}", d.class_name, d.polyline_mm, d.length_mm, d.bound95_mm
        )
        for k, d in enumerate(defects)
    ]
    return evaluate_localisation(truths, preds, captures=[truths[0].capture_id])


def test_hybrid_finds_every_visible_defect_and_beats_the_baseline(scene):
    surface, sigma, views, truths, _ = scene
    hybrid = _score(lift_defects(views, surface, sigma), truths)
    baseline = _score(
        lift_defects(views, surface, sigma, LiftingSettings(method="baseline")), truths
    )
    assert hybrid.recall == 1.0
    assert hybrid.recall >= baseline.recall
    assert (
        hybrid.point_error_mean_mm < 1.0
    )  # calibration and fixture errors of a few tenths of a mm
    if hybrid.n_cross_face:
        assert hybrid.continuity_recall >= baseline.continuity_recall
    assert abs(hybrid.length_error_mean_pct) < 20.0
    if not np.isnan(baseline.length_error_mean_pct):
        assert hybrid.length_error_mean_pct < baseline.length_error_mean_pct


def test_records_are_deterministic(scene):
    surface, sigma, views, _, _ = scene
    a = lift_defects(views, surface, sigma)
    b = lift_defects(views, surface, sigma)
    assert [d.polyline_mm.tolist() for d in a] == [d.polyline_mm.tolist() for d in b]
    assert [d.bound95_mm for d in a] == [d.bound95_mm for d in b]


def test_aligning_the_cad_to_the_rendered_images(scene):
    """The simulator renders the module as built (fixture pose, busbar placement): the
    alignment registers both views and the aligned hybrid finds the same defects."""
    from dataclasses import replace

    from inspection.weld.lifting import aligned_views

    surface, sigma, views, truths, images = scene
    with_images = {n: replace(v, image=images[n]) for n, v in views.items()}
    out, tried = aligned_views(with_images, surface, sigma, LiftingSettings())
    assert set(tried) == set(views)
    assert all(r.pose is not None and r.n_inliers > 0.5 * r.n_edges for r in tried.values())
    plain = _score(lift_defects(views, surface, sigma), truths)
    aligned = _score(lift_defects(with_images, surface, sigma), truths)
    assert aligned.recall == plain.recall == 1.0
    assert aligned.point_error_mean_mm < 1.0
    assert aligned.n_continuous >= plain.n_continuous - 1
