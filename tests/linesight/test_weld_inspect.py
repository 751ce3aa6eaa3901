"""The weld inspector: ``linesight inspect`` (network and oracle masks) on simulated weld archives."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from inspection.io.archive import Archive
from inspection.io.images import read_png
from linesight.cli import app
from linesight.inspectors import InspectionContext, UnsupportedCapture
from linesight.runner import inspect_archive
from linesight.settings import InspectionSettings
from linesight.simulation.weld import simulate_weld_archive
from linesight.weld_inspector import cad_surface, inspect_weld_capture, station_offsets
from linesight.weld_model import load_weld_model

ORACLE = InspectionContext(segmentation="oracle")
RECORD_KEYS = [
    "schema",
    "record_id",
    "capture_id",
    "part_id",
    "station_id",
    "kind",
    "class",
    "confidence",
    "model_version",
    "inspected_at",
    "polyline_mm",
    "length_mm",
    "cad_faces",
    "uncertainty",
    "point_source",
    "views",
]


@pytest.fixture(scope="module")
def archive(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("weld") / "archive"
    simulate_weld_archive(root, captures=4, seed=31, size=(324, 243))
    return root


@pytest.fixture(scope="module")
def inspected(archive, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("out")
    summary = inspect_archive(archive, out, ctx=ORACLE, jobs=1)
    assert summary.captures == 4 and summary.errors == 0, summary.error_lines
    return out


def _jsonl(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def test_oracle_inspection_writes_records_v1_weld_records(archive, inspected):
    records = _jsonl(inspected / "records.jsonl")
    assert records, "the simulated captures hold defects"
    for r in records:
        assert list(r) == RECORD_KEYS
        assert r["schema"] == "linesight.defect/1" and r["kind"] == "dual_view_weld"
        assert r["class"] in ("scratch", "missing_weld") and r["confidence"] == 1.0
        assert "+oracle+" in r["model_version"]
        n = len(r["polyline_mm"])
        assert n >= 2 and len(r["uncertainty"]["sigma_mm"]) == n and len(r["point_source"]) == n
        assert set(r["point_source"]) <= {"triangulated", "ray_cast", "monocular"}
        assert r["uncertainty"]["bound95_mm"] > 0 and r["length_mm"] > 0
        assert set(r["views"]) <= {"top", "edge"} and r["cad_faces"]
        assert r["record_id"].startswith("d-")
    assert len({r["record_id"] for r in records}) == len(records)


def test_one_decision_per_capture_and_masks_in_raw_pixels(archive, inspected):
    decisions = _jsonl(inspected / "decisions.jsonl")
    a = Archive(archive)
    refs = list(a.capture_refs())
    assert sorted(d["capture_id"] for d in decisions) == sorted(r.capture_id for r in refs)
    records = _jsonl(inspected / "records.jsonl")
    for d in decisions:
        assert d["schema"] == "linesight.decision/1" and d["decision"] in ("OK", "NOK")
        assert d["n_defects"] == sum(r["capture_id"] == d["capture_id"] for r in records)
        if any(
            r["class"] == "missing_weld" and r["capture_id"] == d["capture_id"] for r in records
        ):
            assert d["decision"] == "NOK"
    for ref in refs:
        cap = a.open_capture(ref)
        for cam in cap.cameras:
            mask = read_png(
                inspected / "masks" / ref.capture_id / f"{cam}.png", channels=1, size=(324, 243)
            )
            assert np.array_equal(mask, a.label_mask(cap, cam))


def test_same_input_same_records(archive, inspected, tmp_path):
    inspect_archive(archive, tmp_path, ctx=ORACLE, jobs=1)
    assert (tmp_path / "records.jsonl").read_bytes() == (inspected / "records.jsonl").read_bytes()


def test_cli_inspect_then_evaluate(archive, tmp_path):
    out = tmp_path / "out"
    runner = CliRunner()
    res = runner.invoke(
        app, ["inspect", str(archive), "--out", str(out), "--segmentation", "oracle", "--jobs", "1"]
    )
    assert res.exit_code == 0, res.output
    res = runner.invoke(app, ["evaluate", str(archive), str(out)])
    assert res.exit_code == 0, res.output
    report = json.loads((out / "evaluation" / "evaluation.json").read_text())
    w3 = report["weld_3d"]
    assert w3["n_truths"] > 0 and w3["recall"] >= 0.5
    assert w3["point_error_mean_mm"] < 1.5


@pytest.fixture(scope="module")
def model_inspected(archive, tmp_path_factory) -> Path:
    """The archive inspected with the default: the packaged network (``--segmentation model``)."""
    out = tmp_path_factory.mktemp("model")
    summary = inspect_archive(archive, out, ctx=InspectionContext(), jobs=1)
    assert summary.captures == 4 and summary.errors == 0, summary.error_lines
    return out


def test_model_segmentation_is_the_default_and_tags_records_with_the_model(
    archive, model_inspected
):
    assert InspectionContext().segmentation == "model"
    tag = load_weld_model().tag  # the packaged model's card version
    records = _jsonl(model_inspected / "records.jsonl")
    decisions = _jsonl(model_inspected / "decisions.jsonl")
    assert records, "the packaged network finds the simulated defects"
    assert len(decisions) == 4
    for r in [*records, *decisions]:
        assert f"+{tag}+" in r["model_version"] and "oracle" not in r["model_version"]
    for r in records:
        assert list(r) == RECORD_KEYS and r["class"] in ("scratch", "missing_weld")
        assert 0.0 < r["confidence"] <= 1.0
        assert set(r["point_source"]) <= {"triangulated", "ray_cast"}
    a = Archive(archive)
    for ref in a.capture_refs():
        cap = a.open_capture(ref)
        for cam in cap.cameras:
            mask = read_png(
                model_inspected / "masks" / ref.capture_id / f"{cam}.png",
                channels=1,
                size=(324, 243),
            )
            assert set(np.unique(mask)) <= {0, 1, 2}


@pytest.mark.slow
def test_packaged_model_finds_the_defects_of_a_full_resolution_capture(tmp_path):
    # The packaged model works at the 1296-px width it was trained at (0.08 mm/px at the
    # weld); the tiny archives above are 4x coarser, where it only proves the wiring.
    root = tmp_path / "archive"
    simulate_weld_archive(root, captures=2, seed=5, size=(1296, 972))
    out = tmp_path / "out"
    summary = inspect_archive(root, out, ctx=InspectionContext(), jobs=1)
    assert summary.errors == 0, summary.error_lines
    res = CliRunner().invoke(app, ["evaluate", str(root), str(out)])
    assert res.exit_code == 0, res.output
    report = json.loads((out / "evaluation" / "evaluation.json").read_text())
    assert report["weld_2d"]["defect_recall"]["overall"] >= 0.5
    assert report["weld_3d"]["recall"] >= 0.5


def test_monocular_single_view_lifts_with_the_network_depth(archive, model_inspected):
    records = _jsonl(model_inspected / "records.jsonl")
    busiest = max({r["capture_id"] for r in records}, key=[r["capture_id"] for r in records].count)
    a = Archive(archive)
    (ref,) = [r for r in a.capture_refs() if r.capture_id == busiest]
    cap = a.open_capture(ref)
    mono = InspectionContext(settings=InspectionSettings(weld={"single_view": "monocular"}))
    out = inspect_weld_capture(cap, a, mono)
    assert out.records and out.error is None
    assert any("monocular" in r["point_source"] for r in out.records)
    ray_cast_version = next(r["model_version"] for r in records if r["capture_id"] == busiest)
    for r in out.records:
        assert r["model_version"] != ray_cast_version  # the config hash differs
        assert r["model_version"].split("+")[1] == ray_cast_version.split("+")[1]  # same model
        assert len(r["point_source"]) == len(r["polyline_mm"])


def test_model_and_single_view_errors_name_the_problem(archive, tmp_path):
    a = Archive(archive)
    cap = a.open_capture(next(iter(a.capture_refs())))
    missing = InspectionContext(model_path=tmp_path / "none.pt")
    with pytest.raises(UnsupportedCapture, match=r"none\.pt: no such model checkpoint"):
        inspect_weld_capture(cap, a, missing)
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a checkpoint")
    with pytest.raises(UnsupportedCapture, match=r"junk\.pt: not a readable torch checkpoint"):
        inspect_weld_capture(cap, a, InspectionContext(model_path=junk))
    oracle_mono = InspectionContext(
        settings=InspectionSettings(weld={"single_view": "monocular"}), segmentation="oracle"
    )
    with pytest.raises(UnsupportedCapture, match="needs the network's depth"):
        inspect_weld_capture(cap, a, oracle_mono)
    stereo = InspectionContext(settings=InspectionSettings(weld={"single_view": "stereo"}))
    with pytest.raises(UnsupportedCapture, match=r"unknown \[weld\] single_view 'stereo'"):
        inspect_weld_capture(cap, a, stereo)
    summary = inspect_archive(archive, tmp_path / "out", ctx=missing, jobs=1)
    assert summary.inspected == 0 and summary.errors == 4
    for e in _jsonl(tmp_path / "out" / "errors.jsonl"):
        assert "none.pt" in e["error"] and e["path"].startswith("captures/")


def test_baseline_from_the_settings(archive, tmp_path):
    ctx = InspectionContext(
        settings=InspectionSettings(weld={"lifting": "baseline"}), segmentation="oracle"
    )
    summary = inspect_archive(archive, tmp_path, ctx=ctx, jobs=1)
    assert summary.errors == 0
    for r in _jsonl(tmp_path / "records.jsonl"):
        assert set(r["point_source"]) == {"triangulated"} and len(r["cad_faces"]) == 1
    bad = InspectionContext(
        settings=InspectionSettings(weld={"lifting": "magic"}), segmentation="oracle"
    )
    summary = inspect_archive(archive, tmp_path / "bad", ctx=bad, jobs=1)
    assert (
        summary.errors == 4 and "unknown lifting method 'magic'" in summary.error_lines[0]["error"]
    )


def test_tiny_box_station_and_unlabelled_captures(weld_archive):
    a = Archive(weld_archive.root)
    labelled, unlabelled = (a.open_capture(r) for r in a.capture_refs())
    out = inspect_weld_capture(labelled, a, ORACLE)  # 32 x 24 px masks with 1-px lines
    assert out.decision is not None and out.error is None
    assert set(out.masks) == {"top", "edge"} and out.masks["top"].shape == (24, 32)
    with pytest.raises(UnsupportedCapture, match="no ground-truth mask for camera 'top'"):
        inspect_weld_capture(unlabelled, a, ORACLE)
    # The CAD's ray scene is built once per process.
    assert cad_surface(labelled) is cad_surface(unlabelled)


def test_empty_masks_give_an_ok_decision(weld_archive, tmp_path):
    a = Archive(weld_archive.root)
    cap = a.open_capture(next(iter(a.capture_refs())))
    folder = weld_archive.label_dir(weld_archive.captures[0])
    for cam in cap.cameras:
        from inspection.io.writer import write_png

        write_png(folder / f"{cam}_mask.png", np.zeros((24, 32), np.uint8))
    out = inspect_weld_capture(cap, a, ORACLE)
    assert out.records == [] and out.decision["decision"] == "OK" and out.decision["n_defects"] == 0


def test_station_check_corrects_the_calibration_once_enough_captures_exist(archive, tmp_path):
    from inspection.weld.lifting import LiftingSettings

    arch = Archive(archive)
    ref = next(iter(arch.capture_refs()))
    capture = arch.open_capture(ref)
    # the archive holds 4 captures of one station, calibration and CAD
    assert station_offsets(capture, arch, LiftingSettings(station_check_captures=5)) == {}
    assert station_offsets(capture, arch, LiftingSettings(station_check_captures=0)) == {}
    offs = station_offsets(capture, arch, LiftingSettings(station_check_captures=4))
    assert set(offs) == set(capture.cameras)
    for off in offs.values():
        assert off.n_captures + off.n_rejected == 4
        assert np.isfinite(off.covariance).all() and np.isfinite(off.twist).all()
    # the records move with the correction; the default (30) leaves this archive as it is
    settings = InspectionSettings(weld={"lifting_params": {"station_check_captures": 4}})
    out = tmp_path / "checked"
    inspect_archive(archive, out, ctx=InspectionContext(settings, segmentation="oracle"), jobs=1)
    plain = tmp_path / "plain"
    inspect_archive(archive, plain, ctx=ORACLE, jobs=1)
    a, b = _jsonl(out / "records.jsonl"), _jsonl(plain / "records.jsonl")
    assert len(a) > 0 and len(b) > 0
    assert [r["polyline_mm"] for r in a] != [r["polyline_mm"] for r in b]
    assert {r["model_version"] for r in a}.isdisjoint({r["model_version"] for r in b})


def test_station_check_warns_when_it_contradicts_the_calibration_file(archive, monkeypatch, caplog):
    import logging

    import inspection.weld.lifting.station as station
    import linesight.weld_inspector as wi
    from inspection.weld.lifting import LiftingSettings

    arch = Archive(archive)
    capture = arch.open_capture(next(iter(arch.capture_refs())))
    settings = LiftingSettings(station_check_captures=4)
    # the simulated station is within its file's stated uncertainty: silent
    monkeypatch.setattr(wi, "_STATIONS", {})
    with caplog.at_level(logging.WARNING, logger="linesight.weld"):
        assert station_offsets(capture, arch, settings)
    assert "re-calibrate" not in caplog.text
    # a threshold nothing passes stands for a station that moved: one line per camera
    monkeypatch.setattr(wi, "_STATIONS", {})
    monkeypatch.setattr(station, "RECALIBRATE_CHI2", -1.0)
    with caplog.at_level(logging.WARNING, logger="linesight.weld"):
        offs = station_offsets(capture, arch, settings)
        station_offsets(capture, arch, settings)  # kept: no second warning
    lines = [r.getMessage() for r in caplog.records if "re-calibrate" in r.getMessage()]
    assert len(lines) == len(offs) == len(capture.cameras)
    meta = capture.meta
    assert all(f"station {meta.station_id}, calibration {meta.calibration_id}" in m for m in lines)
