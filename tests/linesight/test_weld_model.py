"""The network segmenter: raw views -> raw-size masks and confidence; the packaged model."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from inspection.io.archive import Archive, Capture
from inspection.weld.lifting import CadSurface
from inspection.weld.monocular import MonocularLifter
from inspection.weld.nn import create_model, deterministic, save_checkpoint
from linesight.cli import app
from linesight.training import tune_class_multipliers
from linesight.weld_model import (
    ModelLoadError,
    class_decision,
    default_model_path,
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
    (m0, m1, m2), metrics = tune_class_multipliers([("c", "top", truth, p)])
    assert m0 == 1.0 and m1 > 0.55 / 0.35 and m1 < 0.8 / 0.1
    assert metrics["defect_recall"]["scratch"] == 1.0 and metrics["iou"]["scratch"] == 1.0
