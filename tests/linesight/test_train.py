"""``linesight train``: a tiny simulated archive, one epoch, a loadable checkpoint and card."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
import torch
from typer.testing import CliRunner

from inspection.weld.nn import load_model
from linesight.cli import app

FAST = [
    "--epochs", "1", "--crop", "32x64", "--scale", "1.0", "--batch-size", "4",
    "--crops-per-capture", "1", "--gan-steps", "2", "--defective-share", "0.6",
    "--val-fraction", "0.25", "--single-thread", "--quiet",
]  # fmt: skip


def run(*args: str):
    return CliRunner().invoke(app, list(args))


@pytest.fixture(scope="module")
def archive(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("weld") / "archive"
    result = run(
        "simulate", "weld", str(out), "--captures", "4", "--seed", "3", "--size", "216x162"
    )
    assert result.exit_code == 0, result.output
    return out


@pytest.fixture(scope="module")
def trained(archive, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("model") / "m1"
    result = run("train", str(archive), "--out", str(out), "--seed", "5", *FAST)
    assert result.exit_code == 0, result.output
    return out


def test_writes_a_weights_only_checkpoint_with_a_model_card(trained):
    state = torch.load(trained / "model.pt", weights_only=True)
    model = load_model(state)
    card = model.model_card
    assert card["version"].startswith("weld-net-")
    assert card["data"]["archive"] == "archive" and card["data"]["captures"] == 4
    assert card["data"]["train_captures"] + card["data"]["validation_captures"] == 4
    assert card["processing"]["reference_width"] == 216
    assert card["training"]["seed"] == 5 and card["training"]["cross_view"] is True
    assert set(card["data"]["depth_targets"]) == {"rendered"}  # the simulator's depth extra
    assert model.depth_head is not None
    on_disk = json.loads((trained / "model_card.json").read_text())
    assert on_disk == card
    log = json.loads((trained / "training_log.json").read_text())
    assert log["history"] and "total_s" in log["timings_s"] and "cpu_s" in log["timings_s"]
    assert "validation" in card["metrics"] or card["data"]["validation_captures"] == 0


def test_same_seed_gives_the_same_checkpoint_bytes(archive, trained, tmp_path):
    result = run("train", str(archive), "--out", str(tmp_path / "m2"), "--seed", "5", *FAST)
    assert result.exit_code == 0, result.output
    assert (tmp_path / "m2" / "model.pt").read_bytes() == (trained / "model.pt").read_bytes()


def test_ablation_flags_and_another_seed(archive, trained, tmp_path):
    out = tmp_path / "m3"
    result = run(
        "train", str(archive), "--out", str(out), "--seed", "6", *FAST,
        "--no-cross-view", "--no-synthetic", "--no-depth",
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    state = torch.load(out / "model.pt", weights_only=True)
    card = state["model_card"]
    assert card["training"]["cross_view"] is False and card["data"]["synthetic_captures"] == 0
    assert not any(k.startswith("depth_head") for k in state["state_dict"])
    first = torch.load(trained / "model.pt", weights_only=True)["state_dict"]
    key = "encoder.stem.0.0.weight"
    assert key in first and not torch.equal(first[key], state["state_dict"][key])


def test_archive_without_labels_is_a_clear_error(archive, tmp_path):
    bare = tmp_path / "bare"
    shutil.copytree(archive, bare)
    shutil.rmtree(bare / "labels")
    result = run("train", str(bare), "--out", str(tmp_path / "m"), *FAST)
    assert result.exit_code == 2
    assert "no labelled dual_view_weld capture" in result.output
    result = run("train", str(tmp_path / "nowhere"), "--out", str(tmp_path / "m"), *FAST)
    assert result.exit_code == 2 and "no such archive" in result.output
    result = run("train", str(archive), "--out", str(tmp_path / "m"), "--crop", "big")
    assert result.exit_code != 0 and "ROWSxCOLS" in result.output


def test_archives_without_rendered_depth_train_on_cad_depth(archive, tmp_path):
    """Customer archives have no depth extra: the CAD ray-cast depth is the target."""
    plain = tmp_path / "plain"
    shutil.copytree(archive, plain)
    for path in plain.glob("labels/*/*/*/labels.json"):
        data = json.loads(path.read_text())
        data.pop("depth", None)
        path.write_text(json.dumps(data))
    result = run(
        "train", str(plain), "--out", str(tmp_path / "m"), "--seed", "5", *FAST, "--no-synthetic"
    )
    assert result.exit_code == 0, result.output
    card = json.loads((tmp_path / "m" / "model_card.json").read_text())
    assert set(card["data"]["depth_targets"]) == {"cad"}


def test_card_records_the_decision_and_decision_only_retunes_the_same_weights(
    archive, trained, tmp_path
):
    card = json.loads((trained / "model_card.json").read_text())
    decision = card["decision"]
    assert len(decision["class_multipliers"]) == 3 and decision["class_multipliers"][0] == 1.0
    assert len(decision["min_component_px"]) == 3 and len(decision["min_component_peak"]) == 3
    assert "specificity" in decision["objective"]
    out = tmp_path / "retuned"
    result = run(
        "train", str(archive), "--out", str(out), "--decision-only", str(trained / "model.pt"),
        "--tune-archive", str(archive), "--quiet",
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    before = torch.load(trained / "model.pt", weights_only=True)
    after = torch.load(out / "model.pt", weights_only=True)
    assert after["model_card"]["version"] == before["model_card"]["version"]
    for key, tensor in before["state_dict"].items():
        assert torch.equal(tensor, after["state_dict"][key])
    tuned = after["model_card"]
    assert tuned["data"]["tuning_archive"] == "archive"
    assert "4 captures of tuning archive archive" in tuned["decision"]["tuned_on"]
    assert tuned["metrics"]["tuning"]["n_views"] >= 8
    result = run(
        "train", str(archive), "--out", str(out), "--decision-only", str(tmp_path / "none.pt")
    )
    assert result.exit_code == 2 and "none.pt" in result.output


def test_synthetic_options_reach_the_card_and_bad_values_are_refused(archive, tmp_path):
    out = tmp_path / "far"
    result = run(
        "train", str(archive), "--out", str(out), "--seed", "5", *FAST,
        "--far-scratch-share", "0.5", "--far-min-cos", "0.15", "--keep-bead",
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    card = torch.load(out / "model.pt", weights_only=True)["model_card"]
    synthetic = card["training"]["synthetic_settings"]
    assert synthetic["window_start_share"] == 0.5
    assert synthetic["window_min_cos_incidence"] == 0.15
    assert synthetic["remove_bead"] is False  # the default is True
    result = run("train", str(archive), "--out", str(tmp_path / "bad"), *FAST, "--far-min-cos", "0")
    assert result.exit_code == 2 and "window_min_cos_incidence" in result.output


def test_seam_prior_model_trains_records_it_and_inspects(archive, tmp_path):
    from inspection.io.archive import Archive, Capture
    from linesight.weld_model import capture_rois, load_weld_model, segment_capture, segment_views

    out = tmp_path / "prior"
    result = run(
        "train", str(archive), "--out", str(out), "--seed", "5", *FAST, "--seam-prior", "--no-depth",
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    state = torch.load(out / "model.pt", weights_only=True)
    assert state["kwargs"]["prior_channels"] == 1
    assert state["model_card"]["training"]["seam_prior"] is True
    assert state["state_dict"]["encoder.stem.0.0.weight"].shape[1] == 4
    # the inference path builds the prior from the capture's CAD
    cap = next(c for c in Archive(archive).scan() if isinstance(c, Capture))
    seg = segment_capture(cap, out / "model.pt")
    for name, view in seg.views.items():
        w, h = cap.calibration.cameras[name].image_size
        assert view.mask.shape == (h, w)
    model = load_weld_model(out / "model.pt")
    images = {n: cap.view_image(n) for n in cap.cameras}
    with pytest.raises(ValueError, match="seam prior"):
        segment_views(model, images, capture_rois(model, cap))
    # and the whole command runs on it
    result = run(
        "inspect", str(archive), "--out", str(tmp_path / "insp"), "--segmentation", "model",
        "--model", str(out / "model.pt"), "--jobs", "1",
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    assert (tmp_path / "insp" / "records.jsonl").exists()
