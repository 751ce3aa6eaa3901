"""``linesight simulate weld``: the files it writes, validated against the archive-v1 models."""

from __future__ import annotations

import hashlib
import io
import json
from pathlib import Path

import cv2
import numpy as np
import pytest
import trimesh
from typer.testing import CliRunner

from inspection.io.images import png_header, read_png
from inspection.io.models import (
    ArchiveInfo,
    CadInfo,
    Calibration,
    DotTarget,
    Station,
    WeldCapture,
    WeldLabels,
)
from linesight.cli import app

SIZE = "216x162"


def run(*args: str) -> object:
    return CliRunner().invoke(app, ["simulate", "weld", *args])


def tree_digest(root: Path) -> dict[str, str]:
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


@pytest.fixture(scope="module")
def archive(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("weld") / "archive"
    result = run(
        str(out), "--captures", "3", "--seed", "4", "--size", SIZE, "--dots", "--days", "2"
    )
    assert result.exit_code == 0, result.output
    return out


def test_station_files_validate(archive):
    ArchiveInfo.model_validate_json((archive / "archive.json").read_text())
    sdir = archive / "stations" / "weld-01"
    station = Station.model_validate_json((sdir / "station.json").read_text())
    assert station.kind == "dual_view_weld" and station.cameras == ["top", "edge"]
    (cal_path,) = sorted((sdir / "calibration").glob("*.json"))
    cal = Calibration.model_validate_json(cal_path.read_text())
    assert cal.calibration_id == "weld-01-2026-11-30" and set(cal.cameras) == {"top", "edge"}
    assert cal.cameras["top"].image_size == [216, 162] and cal.uncertainty is not None
    truth = Calibration.model_validate_json(
        (archive / "truth" / "stations" / "weld-01" / "calibration" / cal_path.name).read_text()
    )
    assert truth.cameras["top"].K != cal.cameras["top"].K  # the written calibration is an estimate
    cad = CadInfo.model_validate_json((sdir / "cad" / "module-m12-v1.json").read_text())
    mesh = trimesh.load(
        io.BytesIO((sdir / "cad" / "module-m12-v1.ply").read_bytes()),
        file_type="ply",
        process=False,
    )
    assert len(mesh.faces) == len(cad.triangle_face)
    assert any(len(s.polyline_mm) > 2 for s in cad.weld_seams)


def test_captures_labels_masks_and_depth(archive):
    captures = sorted(archive.glob("captures/*/weld-01/*/capture.json"))
    assert len(captures) == 3
    assert len({p.parent.parent.parent.name for p in captures}) == 2  # spread over two days
    for path in captures:
        cap = WeldCapture.model_validate_json(path.read_text())
        assert path.parent.name == cap.capture_id
        assert path.parent.parent.parent.name == cap.captured_at.date().isoformat()
        assert cap.calibration_id == "weld-01-2026-11-30" and cap.part.cad_id == "module-m12-v1"
        for view in cap.views:
            img = read_png(path.parent / view.image, channels=3, size=(216, 162), bit_depths=(8,))
            assert img.std() > 5
        lab_dir = archive / "labels" / path.parent.parent.parent.name / "weld-01" / cap.capture_id
        labels = WeldLabels.model_validate_json((lab_dir / "labels.json").read_text())
        extra = json.loads((lab_dir / "labels.json").read_text())
        assert labels.capture_id == cap.capture_id and set(labels.masks) == {"top", "edge"}
        for cam, name in labels.masks.items():
            mask = read_png(lab_dir / name, channels=1, size=(216, 162), bit_depths=(8,))
            assert set(np.unique(mask)) <= {0, 1, 2}
            depth_name = extra["depth"]["files"][cam]
            assert png_header(lab_dir / depth_name).bit_depth == 16
            depth = (
                cv2.imread(str(lab_dir / depth_name), cv2.IMREAD_UNCHANGED)
                * extra["depth"]["unit_mm"]
            )
            assert depth[depth > 0].min() > 200 and depth.max() < 500
        for d in extra["defects"]:
            assert set(d["visible_in"]) <= {"top", "edge"}


def test_dots_are_written_and_found(archive):
    ddir = archive / "stations" / "weld-01" / "calibration" / "weld-01-2026-11-30" / "dots"
    raw = json.loads((ddir / "target.json").read_text())
    target = DotTarget.model_validate(raw)
    assert (target.rows, target.cols, target.spacing_mm, target.symmetric) == (7, 9, 10.0, True)
    assert set(raw["fixture_poses"]) == {"top_6", "top_7", "edge_6", "edge_7"}
    images = sorted(ddir.glob("*.png"))
    assert len(images) == 16
    for path in images[::3]:
        gray = cv2.cvtColor(read_png(path, channels=3), cv2.COLOR_RGB2GRAY)
        ok, _ = cv2.findCirclesGrid(gray, (9, 7), flags=cv2.CALIB_CB_SYMMETRIC_GRID)
        assert ok, path.name


def test_same_seed_gives_the_same_archive_whatever_jobs(tmp_path, archive):
    one = tmp_path / "one"
    two = tmp_path / "two"
    assert (
        run(str(one), "--captures", "3", "--seed", "4", "--size", SIZE, "--days", "2").exit_code
        == 0
    )
    assert (
        run(
            str(two), "--captures", "3", "--seed", "4", "--size", SIZE, "--days", "2", "--jobs", "2"
        ).exit_code
        == 0
    )
    a, b = tree_digest(one), tree_digest(two)
    assert a == b
    reference = {
        k: v for k, v in tree_digest(archive).items() if "/dots/" not in k and "dots_poses" not in k
    }
    assert a == reference  # --dots does not change the captures


def test_append_adds_captures_without_touching_the_archive(tmp_path):
    out = tmp_path / "a"
    assert run(str(out), "--captures", "2", "--seed", "1", "--size", SIZE).exit_code == 0
    before = tree_digest(out)
    result = run(str(out), "--captures", "2", "--seed", "1", "--append")
    assert result.exit_code == 0, result.output
    after = tree_digest(out)
    assert all(after[k] == v for k, v in before.items())
    ids = [p.parent.name for p in out.glob("captures/*/weld-01/*/capture.json")]
    assert len(ids) == 4 == len(set(ids))


def test_refusals_exit_2_with_a_reason(tmp_path):
    out = tmp_path / "b"
    assert run(str(out), "--captures", "1", "--seed", "1", "--size", SIZE).exit_code == 0
    again = run(str(out), "--captures", "1", "--seed", "1", "--size", SIZE)
    assert again.exit_code == 2 and "--append" in again.output
    other = run(str(out), "--captures", "1", "--append", "--size", "324x243")
    assert other.exit_code == 2 and "216x162" in other.output
    bad = run(str(tmp_path / "c"), "--size", "300x300")
    assert bad.exit_code == 2 and "aspect" in bad.output
