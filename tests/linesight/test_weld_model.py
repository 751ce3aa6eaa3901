"""The network segmenter: raw views -> raw-size masks and confidence; the packaged model."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from inspection.io.archive import Archive, Capture
from inspection.metrics.weld2d import ImageConfusion
from inspection.weld.lifting import CadSurface
from inspection.weld.monocular import MonocularLifter
from inspection.weld.nn import create_model, deterministic, save_checkpoint
from linesight.cli import app
from linesight.training import decision_score, tune_decision
from linesight.weld_model import (
    ComponentFilter,
    ModelLoadError,
    WeldModel,
    class_decision,
    default_model_path,
    drop_weak_components,
    load_weld_model,
    segment_capture,
)


@pytest.fixture(scope="module")
def capture(tmp_path_factory) -> Capture:
    out = tmp_path_factory.mktemp("weld") / "archive"
    result = CliRunner().invoke(
        app, ["simulate", "weld", str(out), "--captures", "1", "--seed", "8", "--size", "216x162"]
    )
    assert result.exit_code == 0, result.output
    (cap,) = [c for c in Archive(out).scan() if isinstance(c, Capture)]
    return cap


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory) -> Path:
    with deterministic(0):
        model = create_model("resnet-tiny", depth_head=True, input_scale=0.5)
    card = {
        "version": "weld-net-test",
        "processing": {"reference_width": 432, "roi_margin_mm": 8.0},
    }
    path = tmp_path_factory.mktemp("ckpt") / "model.pt"
    torch.save(save_checkpoint(model, model_card=card), path)
    return path


def test_segmenter_returns_raw_size_masks_and_confidence(capture, checkpoint):
    seg = segment_capture(capture, checkpoint)
    assert set(seg.views) == set(capture.cameras)
    for name, view in seg.views.items():
        w, h = capture.calibration.cameras[name].image_size
        assert view.mask.shape == (h, w) and view.mask.dtype == np.uint8
        assert set(np.unique(view.mask)) <= {0, 1, 2}
        assert view.confidence.shape == (h, w)
        assert np.all((view.confidence >= 1.0 / 3 - 1e-6) & (view.confidence <= 1.0 + 1e-6))
        assert view.window_depth is not None and view.window_depth.shape == view.roi.shape
        np.testing.assert_allclose(view.window_proba.sum(axis=0), 1.0, atol=1e-5)


def test_processing_scale_follows_the_reference_width(checkpoint):
    model = load_weld_model(checkpoint)
    assert model.processing_scale(432) == pytest.approx(0.5)
    assert model.processing_scale(216) == pytest.approx(1.0)  # capped at 1
    assert model.processing_scale(864) == pytest.approx(0.25)
    assert load_weld_model(checkpoint) is model  # cached


def test_monocular_lifter_from_a_segmentation(capture, checkpoint):
    seg = segment_capture(capture, checkpoint)
    surface = CadSurface.from_cad_model(capture.cad)
    assert seg.single_view_lifter(surface, {}) is None  # ray_cast by default
    lifter = seg.single_view_lifter(
        surface, {"single_view": "monocular", "monocular": {"huber_mm": 1.0}}
    )
    assert isinstance(lifter, MonocularLifter) and set(lifter.views) == set(capture.cameras)
    with pytest.raises(ValueError, match="unknown weld.monocular settings"):
        seg.single_view_lifter(surface, {"single_view": "monocular", "monocular": {"bogus": 1}})
    with pytest.raises(ValueError, match="single_view"):
        seg.single_view_lifter(surface, {"single_view": "stereo"})


def test_bad_checkpoints_are_clear_errors(capture, tmp_path):
    with pytest.raises(ModelLoadError, match="no such model checkpoint"):
        load_weld_model(tmp_path / "none.pt")
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a checkpoint")
    with pytest.raises(ModelLoadError, match="junk.pt: not a readable torch checkpoint"):
        load_weld_model(junk)
    wrong = tmp_path / "wrong.pt"
    torch.save({"format": "something-else"}, wrong)
    with pytest.raises(ModelLoadError, match="wrong.pt: checkpoint format"):
        load_weld_model(wrong)


def test_packaged_default_model_loads():
    path = default_model_path()
    assert path.is_file(), f"the packaged weld model {path} is missing"
    model = load_weld_model()
    assert model.tag.startswith("weld-net-")
    assert model.network.depth_head is not None
    assert model.reference_width and model.card["data"]["captures"] >= 60


def test_class_decision_applies_the_multipliers():
    p = np.zeros((3, 1, 3), np.float32)
    p[:, 0, 0] = (0.5, 0.35, 0.15)  # a faint scratch
    p[:, 0, 1] = (0.3, 0.1, 0.6)
    p[:, 0, 2] = (0.9, 0.05, 0.05)
    mask, conf = class_decision(p)
    assert mask.tolist() == [[0, 2, 0]] and conf[0, 0] == pytest.approx(0.5)
    mask, conf = class_decision(p, (1.0, 2.0, 1.0))
    assert mask.tolist() == [[1, 2, 0]] and conf[0, 0] == pytest.approx(0.35)
    with pytest.raises(ValueError, match="positive"):
        class_decision(p, (1.0, 0.0, 1.0))


def test_class_decision_equals_argmax_of_the_scaled_probabilities_ties_included():
    rng = np.random.default_rng(3)
    p = rng.random((3, 40, 50)).astype(np.float32)
    m = np.array([1.0, 2.0, 1.25], np.float32)
    p[:, :5] = np.array([0.5, 0.25, 0.4], np.float32)[:, None, None]  # scaled: all 0.5
    p[0, 5:10], p[1, 5:10], p[2, 5:10] = 0.1, 0.3125, 0.5  # classes 1 and 2 tie at 0.625
    mask, conf = class_decision(p, m)
    want = (p * m[:, None, None]).argmax(axis=0)
    assert mask.dtype == np.uint8 and conf.dtype == np.float32
    assert np.array_equal(mask, want)
    assert np.array_equal(conf, np.take_along_axis(p, want[None], 0)[0])
    assert (mask[:5] == 0).all() and (mask[5:10] == 1).all()  # ties: the first class wins


def test_tuned_multipliers_recover_a_faint_class():
    truth = np.zeros((20, 40), np.uint8)
    truth[8:11, 5:35] = 1
    p = np.zeros((3, 20, 40), np.float32)
    p[0], p[1], p[2] = 0.8, 0.1, 0.1
    p[0][truth == 1], p[1][truth == 1] = 0.55, 0.35  # under-confident on the scratch
    (m0, m1, m2), rule, metrics = tune_decision([("c", "top", truth, p)])
    assert m0 == 1.0 and m1 > 0.55 / 0.35 and m1 < 0.8 / 0.1
    assert metrics["defect_recall"]["scratch"] == 1.0 and metrics["iou"]["scratch"] == 1.0
    assert not rule.active  # nothing to drop: the neutral filter is kept on ties


def test_tuned_filter_drops_weak_false_components_and_keeps_the_defect():
    truth = np.zeros((40, 60), np.uint8)
    truth[8:11, 5:45] = 1  # a scratch, found with a confident peak
    p = np.zeros((3, 40, 60), np.float32)
    p[0], p[1], p[2] = 0.9, 0.05, 0.05
    p[:, truth == 1] = np.array([0.2, 0.75, 0.05], np.float32)[:, None]
    clean = np.zeros_like(truth)
    q = p.copy()
    q[:, truth == 1] = np.array([0.9, 0.05, 0.05], np.float32)[:, None]
    q[:, 30:33, 5:55] = np.array([0.45, 0.5, 0.05], np.float32)[:, None, None]  # faint shadow
    views = [("a", "top", truth, p), ("b", "top", clean, q)]
    _, _, plain = tune_decision(views, multipliers=(1.0,), min_areas=(0.0,), min_peaks=(0.0,))
    assert plain["image"]["fp"] == 1
    _, rule, tuned = tune_decision(views, multipliers=(1.0,))
    assert rule.active and 0.5 < rule.min_peak[1] <= 0.75
    assert tuned["image"]["fp"] == 0 and tuned["defect_recall"]["scratch"] == 1.0
    assert tuned["objective"] > plain["objective"]


def test_drop_weak_components_by_area_and_peak_per_class():
    mask = np.zeros((20, 30), np.uint8)
    mask[2:4, 2:4] = 1  # 4 px scratch
    mask[10:13, 5:25] = 1  # 60 px scratch, peak 0.5
    mask[15:18, 5:10] = 2  # 15 px missing weld
    p = np.zeros((3, 20, 30), np.float32)
    p[0] = 1.0
    p[:, mask == 1] = np.array([0.4, 0.5, 0.1], np.float32)[:, None]
    p[1, 11, 12] = 0.58  # one confident pixel gives the long scratch its peak
    p[:, mask == 2] = np.array([0.3, 0.0, 0.7], np.float32)[:, None]
    conf = np.where(mask > 0, p.max(axis=0), p[0]).astype(np.float32)
    rule = ComponentFilter((0.0, 5.0, 0.0), (0.0, 0.55, 0.0))
    out, out_conf = drop_weak_components(mask, conf, p, rule)
    assert (out[2:4, 2:4] == 0).all() and out_conf[2, 2] == pytest.approx(0.4)  # too small
    assert (out[10:13, 5:25] == 1).all()  # kept: 60 px, peak 0.58
    assert (out[15:18, 5:10] == 2).all()  # missing welds unfiltered
    assert (mask[2:4, 2:4] == 1).all()  # inputs untouched
    strict = ComponentFilter((0.0, 0.0, 20.0), (0.0, 0.6, 0.0))
    out, _ = drop_weak_components(mask, conf, p, strict)
    assert not (out == 1).any() and not (out == 2).any()
    with pytest.raises(ValueError, match="share"):
        drop_weak_components(mask, conf, p[:, :10], rule)


def test_component_filter_scales_with_the_frame_and_reads_the_card():
    card = {
        "processing": {"reference_width": 1296},
        "decision": {
            "class_multipliers": [1.0, 1.4, 1.0],
            "min_component_px": [0.0, 20.0, 40.0],
            "min_component_peak": [0.0, 0.5, 0.6],
        },
    }
    model = WeldModel(create_model(), Path("x.pt"), card)
    assert model.class_multipliers == (1.0, 1.4, 1.0)
    assert model.component_filter == ComponentFilter((0.0, 20.0, 40.0), (0.0, 0.5, 0.6))
    assert model.component_filter_for(2592).min_area_px == (0.0, 80.0, 160.0)
    assert model.component_filter_for(2592).min_peak == (0.0, 0.5, 0.6)
    assert not WeldModel(create_model(), Path("x.pt"), {}).component_filter.active


def test_decision_score_counts_clean_views_as_the_precision_term():
    class R:
        miou, defect_recall = 0.8, {"overall": 0.9}
        image = ImageConfusion(tp=5, fp=5, fn=0, tn=5)

    assert decision_score(R) == pytest.approx((0.8 + 0.9 + 0.5) / 3)
    R.image = ImageConfusion(tp=5, fp=0, fn=0, tn=0)  # no clean view: term left out
    assert decision_score(R) == pytest.approx(0.85)
