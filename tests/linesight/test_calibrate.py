"""``linesight calibrate``: end to end on a tiny simulated archive with ``--dots``."""

from __future__ import annotations

import json
import shutil
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from inspection.io.archive import Archive
from inspection.io.models import Calibration
from inspection.weld.camera import cameras_from_calibration
from linesight.cli import app
from linesight.commands.calibrate import CalibrateInputError, calibrate_station

STATION = "weld-01"
CAL = "weld-01-2026-11-30"
SIZE = "216x162"


def run(*args: str):
    return CliRunner().invoke(app, ["calibrate", *map(str, args)])


@pytest.fixture(scope="module")
def simulated(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("calib") / "archive"
    result = CliRunner().invoke(
        app,
        ["simulate", "weld", str(out), "--captures", "0", "--seed", "3", "--size", SIZE, "--dots"],
    )
    assert result.exit_code == 0, result.output
    return out


@pytest.fixture
def archive(simulated, tmp_path) -> Path:
    root = tmp_path / "archive"
    shutil.copytree(simulated, root)
    return root


def cal_path(root: Path) -> Path:
    return root / "stations" / STATION / "calibration" / f"{CAL}.json"


def dots_dir(root: Path) -> Path:
    return root / "stations" / STATION / "calibration" / CAL / "dots"


def truth(root: Path) -> Calibration:
    path = root / "truth" / "stations" / STATION / "calibration" / f"{CAL}.json"
    return Calibration.model_validate_json(path.read_text())


# --------------------------------------------------------------------------- success
def test_writes_a_calibration_the_reader_loads_and_keeps_a_backup(archive):
    old = cal_path(archive).read_bytes()
    result = run(archive, STATION, CAL, "--force", "--valid-from", "2026-11-30T06:00:00Z", "--json")
    assert result.exit_code == 0, result.output
    report = json.loads(result.stdout)
    assert report["ok"] and report["valid_from"] == "2026-11-30T06:00:00Z"
    backups = sorted(cal_path(archive).parent.glob(f"{CAL}.json.*.bak"))
    assert [str(b) for b in backups] == [report["backup"]] and backups[0].read_bytes() == old

    cal = Archive(archive).calibration(STATION, CAL)  # the reader's own checks
    assert set(cal.cameras) == {"top", "edge"} and cal.cameras["top"].image_size == [216, 162]
    assert cal.uncertainty is not None and set(cal.uncertainty.camera_sigma) == {"top", "edge"}
    assert cal.uncertainty.pixel_sigma == 0.5  # the defect-pixel sigma, not the dot residual
    assert 0 < report["dot_rms_px"] < 0.2
    got, true = cameras_from_calibration(cal), cameras_from_calibration(truth(archive))
    for name in ("top", "edge"):
        assert abs(got[name].K[0, 0] - true[name].K[0, 0]) < 0.01 * true[name].K[0, 0]
        assert np.linalg.norm(got[name].center - true[name].center) < 1.0  # mm
        sig = cal.uncertainty.camera_sigma[name]
        assert sig.f > 0 and sig.c > 0 and sig.rvec > 0 and sig.t_mm > 0
    cams = {c["camera"]: c for c in report["cameras"]}
    assert all(v["status"] == "used" for v in cams["top"]["views"])
    assert sum(v["fixture"] for v in cams["top"]["views"]) == 2


def test_refuses_to_overwrite_without_force(archive):
    old = cal_path(archive).read_bytes()
    result = run(archive, STATION, CAL)
    assert result.exit_code == 2
    assert "already exists; pass --force" in result.stderr
    assert cal_path(archive).read_bytes() == old
    assert not list(cal_path(archive).parent.glob("*.bak"))


def test_two_forced_runs_keep_two_backups(archive):
    now = datetime(2026, 12, 1, 6, 0, tzinfo=UTC)
    first = calibrate_station(archive, STATION, CAL, force=True, now=now)
    second = calibrate_station(archive, STATION, CAL, force=True, now=now)
    assert first["backup"] != second["backup"]
    assert len(list(cal_path(archive).parent.glob("*.bak"))) == 2
    assert first["valid_from"] == "2026-12-01T06:00:00Z"  # no option, no time in target.json: now
    assert "time of this run" in first["valid_from_source"]


def test_out_writes_elsewhere_and_leaves_the_archive_alone(archive, tmp_path):
    old = cal_path(archive).read_bytes()
    out = tmp_path / "new.json"
    result = run(archive, STATION, CAL, "--out", out)
    assert result.exit_code == 0, result.output
    assert "reprojection RMS" in result.stdout and "fixture images agree" in result.stdout
    assert cal_path(archive).read_bytes() == old
    cal = Calibration.model_validate_json(out.read_text())
    assert cal.calibration_id == CAL and cal.station_id == STATION
    assert (
        run(archive, STATION, CAL, "--out", out).exit_code == 2
    )  # --out is not overwritten either


def test_valid_from_defaults_to_the_target_file_time(archive, tmp_path):
    target = dots_dir(archive) / "target.json"
    data = json.loads(target.read_text())
    data["captured_at"] = "2026-11-30T05:12:00+01:00"
    target.write_text(json.dumps(data))
    report = calibrate_station(archive, STATION, CAL, out=tmp_path / "c.json")
    assert report["valid_from"] == "2026-11-30T04:12:00Z"
    assert report["valid_from_source"] == "target.json captured_at"


# --------------------------------------------------------------------------- bad input
def test_missing_dots_folder(archive):
    result = run(archive, STATION, "weld-01-other")
    assert result.exit_code == 2
    assert "calibration/weld-01-other/dots: no such folder" in result.stderr


def test_missing_target_json(archive):
    (dots_dir(archive) / "target.json").unlink()
    result = run(archive, STATION, CAL, "--force")
    assert result.exit_code == 2 and "dots/target.json: is missing" in result.stderr


def test_grid_not_found_in_enough_images(archive):
    blank = np.full((162, 216, 3), 190, dtype=np.uint8)
    from inspection.io.writer import write_png

    for k in range(6):
        write_png(dots_dir(archive) / f"top_{k}.png", blank)
    result = run(archive, STATION, CAL, "--force", "--json")
    assert result.exit_code == 2
    assert "camera 'top': circle grid found in 2 of 8 images, need at least 3" in result.stderr
    assert "top_0: no symmetric 9 x 7 circle grid found" in result.stderr
    assert json.loads(result.stdout)["ok"] is False


def test_no_fixture_poses(archive):
    target = dots_dir(archive) / "target.json"
    data = json.loads(target.read_text())
    del data["fixture_poses"]
    target.write_text(json.dumps(data))
    result = run(archive, STATION, CAL, "--force")
    assert result.exit_code == 2 and "target.json: has no fixture_poses" in result.stderr


def test_fixture_pose_that_is_not_a_rotation(archive):
    target = dots_dir(archive) / "target.json"
    data = json.loads(target.read_text())
    data["fixture_poses"]["top_6"]["R"] = [[2, 0, 0], [0, 1, 0], [0, 0, 1]]
    target.write_text(json.dumps(data))
    result = run(archive, STATION, CAL, "--force")
    assert result.exit_code == 2 and "fixture_poses.top_6.R is not a rotation" in result.stderr


def test_camera_without_images(archive):
    for path in dots_dir(archive).glob("edge_*.png"):
        path.unlink()
    result = run(archive, STATION, CAL, "--force")
    assert result.exit_code == 2 and "no images of camera(s) edge" in result.stderr


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (("--valid-from", "yesterday"), "--valid-from: 'yesterday' is not an ISO 8601 time"),
        (("--valid-from", "2026-11-30T06:00:00"), "has no time zone"),
    ],
)
def test_bad_valid_from(archive, args, message):
    result = run(archive, STATION, CAL, "--force", *args)
    assert result.exit_code == 2 and message in result.stderr


def test_unknown_station_and_missing_archive(archive, tmp_path):
    result = run(archive, "weld-09", CAL)
    assert result.exit_code == 2 and "stations/weld-09/station.json: is missing" in result.stderr
    result = run(tmp_path / "nowhere", STATION, CAL)
    assert result.exit_code == 2 and "no such archive folder" in result.stderr


def test_paint_station_is_refused(paint_archive):
    with pytest.raises(CalibrateInputError, match="only dual_view_weld stations"):
        calibrate_station(paint_archive.root, "paint-01", "paint-01-cal")
