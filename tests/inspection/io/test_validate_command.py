"""``linesight validate``: summary per day and station, exit status 0 / 1 / 2."""

from __future__ import annotations

import json

import numpy as np
import pytest
import typer
from typer.testing import CliRunner

from linesight.commands import validate as validate_command
from tests.archive_builder import write_png
from tests.inspection.io.test_images import corrupt_idat


@pytest.fixture(scope="module")
def app() -> typer.Typer:
    """Only the validate command, so that this test does not depend on the other commands."""
    app = typer.Typer()

    @app.callback()
    def _root() -> None:
        """test app"""

    validate_command.register(app, typer.Typer())
    return app


def run(app, *args):
    return CliRunner().invoke(app, ["validate", *map(str, args)])


def test_a_valid_archive_exits_0(app, paint_archive):
    result = run(app, paint_archive.root)
    assert result.exit_code == 0, result.output
    assert "2026-12-01" in result.output and "paint-01" in result.output
    assert "3 capture(s): 3 valid, 0 incomplete, 0 invalid" in result.output
    assert "archive valid" in result.output


def test_incomplete_and_invalid_captures_exit_1_with_reasons(app, paint_archive):
    b = paint_archive
    half = b.paint_capture(day="2026-12-02", time="12:00:00", complete=False)
    (b.captures[1] / "seg02" / "p7.png").unlink()
    result = run(app, b.root)
    assert result.exit_code == 1
    assert (
        f"captures/2026-12-02/paint-01/{half.name}: incomplete capture: no capture.json"
        in result.output
    )
    assert (
        f"captures/2026-12-01/paint-01/{b.captures[1].name}: seg02/p7.png: image file is missing"
        in result.output
    )
    assert "4 capture(s): 2 valid, 1 incomplete, 1 invalid" in result.output
    assert "NOT valid" in result.output


def test_json_summary(app, paint_archive, weld_archive):
    (paint_archive.captures[2] / "capture.json").write_text("[]")
    result = run(app, paint_archive.root, "--json")
    assert result.exit_code == 1
    summary = json.loads(result.output)
    assert summary["ok"] is False
    assert summary["totals"] == {
        "captures": 3,
        "valid": 2,
        "incomplete": 0,
        "invalid": 1,
        "label_problems": 0,
    }
    day1, day2 = summary["groups"]
    assert (day1["day"], day1["station"], day1["valid"], day1["invalid"]) == (
        "2026-12-01",
        "paint-01",
        2,
        0,
    )
    assert day2["problems"] == [
        {
            "capture_id": paint_archive.captures[2].name,
            "path": f"captures/2026-12-02/paint-01/{paint_archive.captures[2].name}",
            "error": "capture.json: the top level must be a JSON object, got an array",
        }
    ]
    weld = json.loads(run(app, weld_archive.root, "--json").output)
    assert weld["ok"] is True and weld["totals"]["valid"] == 2


def test_an_unreadable_archive_exits_2(app, tmp_path):
    result = run(app, tmp_path / "missing")
    assert result.exit_code == 2
    assert "no such archive folder" in result.output
    (tmp_path / "archive.json").write_text('{"format": "linesight-archive", "version": 3}')
    result = run(app, tmp_path, "--json")
    assert result.exit_code == 2
    assert "version 3 is not supported" in json.loads(result.output)["error"]


def test_decode_finds_corrupt_pixel_data(app, weld_archive):
    top = weld_archive.captures[1] / "top.png"
    top.write_bytes(corrupt_idat(top.read_bytes()))
    assert run(app, weld_archive.root).exit_code == 0  # headers alone look fine
    result = run(app, weld_archive.root, "--decode")
    assert result.exit_code == 1
    assert "top.png: PNG" in result.output


def test_date_and_station_filters(app, paint_archive):
    (paint_archive.captures[2] / "capture.json").unlink()  # the one capture on 2026-12-02
    assert run(app, paint_archive.root, "--date", "2026-12-01").exit_code == 0
    assert run(app, paint_archive.root, "--date", "2026-12-02").exit_code == 1
    result = run(app, paint_archive.root, "--station", "paint-77")
    assert result.exit_code == 0 and "no capture folders match" in result.output
    bad = run(app, paint_archive.root, "--date", "12/01/2026")
    assert bad.exit_code == 2 and "is not a day (YYYY-MM-DD)" in bad.output


def test_labels_are_checked_only_on_request(app, weld_archive):
    mask = weld_archive.label_dir(weld_archive.captures[0]) / "edge_mask.png"
    write_png(mask, np.full((24, 32), 9, np.uint8))
    assert run(app, weld_archive.root).exit_code == 0
    result = run(app, weld_archive.root, "--labels")
    assert result.exit_code == 1
    assert "edge_mask.png: holds values [9]" in result.output


def test_station_problems_are_listed(app, paint_archive):
    (paint_archive.station_dir("paint-01") / "station.json").write_text("{")
    result = run(app, paint_archive.root)
    assert result.exit_code == 1
    assert "station paint-01: stations/paint-01/station.json: is not valid JSON" in result.output


def test_validate_is_a_linesight_command(paint_archive):
    from linesight.cli import app as real_app

    result = CliRunner().invoke(real_app, ["validate", str(paint_archive.root)])
    assert result.exit_code == 0, result.output
