"""Tests of ``linesight simulate paint`` and the archive it writes (tiny sizes)."""

from __future__ import annotations

import hashlib
import json
from datetime import date
from pathlib import Path

import numpy as np
import pytest
import typer
from typer.testing import CliRunner

from inspection.io.images import png_header
from inspection.io.models import ArchiveInfo, PaintCapture, PaintLabels, Station
from linesight.commands import simulate_paint as command
from linesight.simulation.paint import parse_size, simulate_paint_archive

TINY = ["--size", "160x120", "--segments", "4"]


@pytest.fixture
def cli() -> typer.Typer:
    """The command registered on its own app (independent of the other commands)."""
    app = typer.Typer()
    simulate_app = typer.Typer()
    app.add_typer(simulate_app, name="simulate")
    command.register(app, simulate_app)
    return app


def _run(cli, *args) -> object:
    return CliRunner().invoke(cli, ["simulate", "paint", *map(str, args)])


def _tree(root: Path) -> dict[str, tuple[str, int]]:
    """Every file: sha256 and mtime (ns)."""
    return {
        str(p.relative_to(root)): (hashlib.sha256(p.read_bytes()).hexdigest(), p.stat().st_mtime_ns)
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


def _captures(root: Path) -> list[Path]:
    return sorted(root.glob("captures/*/*/*/capture.json"))


def test_command_writes_a_valid_archive_with_the_right_counts(cli, tmp_path):
    out = tmp_path / "arch"
    res = _run(cli, out, "--parts", 3, "--seed", 5, *TINY, "--days", 2, "--start", "2026-12-07")
    assert res.exit_code == 0, res.output
    ArchiveInfo.model_validate_json((out / "archive.json").read_bytes())
    station = Station.model_validate_json((out / "stations/paint-01/station.json").read_bytes())
    assert station.kind == "deflectometry"
    caps = _captures(out)
    part_ids = set()
    assert len(caps) >= 3
    for cj in caps:
        cap = PaintCapture.model_validate_json(cj.read_bytes())
        part_ids.add(cap.part_id)
        day, station_id, capture_id = cj.parent.parts[-3:]
        assert capture_id == cap.capture_id and station_id == "paint-01"
        assert day == f"{cap.captured_at:%Y-%m-%d}" and day in ("2026-12-07", "2026-12-08")
        assert cap.part.colour and cap.part.family == "bumper"
        assert [s.segment for s in cap.segments] == [1, 2, 3, 4]
        for seg in cap.segments:
            assert len(seg.images) == len(cap.pattern.phase_shifts_rad) >= 3
            for name in seg.images:
                head = png_header(cj.parent / name)
                assert (head.width, head.height, head.bit_depth, head.channels) == (160, 120, 8, 1)
        labels = out / "labels" / day / station_id / capture_id / "labels.json"
        lab = PaintLabels.model_validate_json(labels.read_bytes())
        assert lab.capture_id == cap.capture_id
        for d in lab.defects:
            assert d.type and d.size_mm and d.size_mm > 0
            for s in d.seen_in:
                m = np.array(
                    next(g.pixel_to_part_mm for g in cap.segments if g.segment == s.segment)
                )
                np.testing.assert_allclose(m @ [*s.centroid_px, 1.0], d.part_uv_mm, atol=0.01)
    assert len(part_ids) == 3 and all(p.startswith("BMP-") for p in part_ids)
    assert "wrote" in res.output


def test_sixteen_bit_and_schedule_options(cli, tmp_path):
    out = tmp_path / "a16"
    res = _run(
        cli,
        out,
        "--parts",
        1,
        "--seed",
        1,
        *TINY,
        "--bit-depth",
        16,
        "--schedule",
        "4xpi/2",
        "--station",
        "paint-07",
    )
    assert res.exit_code == 0, res.output
    (cj,) = _captures(out)
    cap = PaintCapture.model_validate_json(cj.read_bytes())
    assert cap.station_id == "paint-07" and len(cap.pattern.phase_shifts_rad) == 4
    assert png_header(cj.parent / cap.segments[0].images[0]).bit_depth == 16


def test_same_seed_same_bytes_whatever_the_jobs(tmp_path):
    kw = dict(parts=2, seed=9, size=(96, 72), n_segments=2)
    simulate_paint_archive(tmp_path / "a", jobs=1, **kw)
    simulate_paint_archive(tmp_path / "b", jobs=2, **kw)
    simulate_paint_archive(tmp_path / "c", jobs=1, **{**kw, "seed": 10})
    ta = {k: v[0] for k, v in _tree(tmp_path / "a").items()}
    tb = {k: v[0] for k, v in _tree(tmp_path / "b").items()}
    tc = {k: v[0] for k, v in _tree(tmp_path / "c").items()}
    assert ta == tb
    assert ta != tc


def test_append_adds_parts_without_touching_existing_files(cli, tmp_path):
    out = tmp_path / "arch"
    assert _run(cli, out, "--parts", 2, "--seed", 3, *TINY).exit_code == 0
    before = _tree(out)
    first_ids = {json.loads(p.read_text())["capture_id"] for p in _captures(out)}
    res = _run(cli, out, "--parts", 2, "--seed", 3, *TINY, "--append")
    assert res.exit_code == 0, res.output
    after = _tree(out)
    assert all(after[k] == v for k, v in before.items())  # same bytes, never rewritten
    caps = [json.loads(p.read_text()) for p in _captures(out)]
    ids = [c["capture_id"] for c in caps]
    assert len(ids) == len(set(ids)) and first_ids < set(ids)
    new_parts = {c["part_id"] for c in caps if c["capture_id"] not in first_ids}
    assert new_parts == {"BMP-000003", "BMP-000004"}
    for p in _captures(out):
        PaintCapture.model_validate_json(p.read_bytes())


def test_refuses_a_non_empty_folder_without_append(cli, tmp_path):
    out = tmp_path / "busy"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    res = _run(cli, out, "--parts", 1, "--seed", 1, *TINY)
    assert res.exit_code == 2 and "not empty" in res.output
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt"]


def test_append_needs_an_archive(cli, tmp_path):
    res = _run(cli, tmp_path / "none", "--parts", 1, "--seed", 1, *TINY, "--append")
    assert res.exit_code == 2 and "archive.json" in res.output


def test_append_refuses_a_station_of_another_kind(tmp_path):
    out = tmp_path / "arch"
    simulate_paint_archive(out, parts=1, seed=1, size=(64, 48), n_segments=1)
    (out / "stations/weld-01").mkdir(parents=True)
    (out / "stations/weld-01/station.json").write_text(
        '{"station_id": "weld-01", "kind": "dual_view_weld"}'
    )
    with pytest.raises(ValueError, match="not deflectometry"):
        simulate_paint_archive(
            out, parts=1, seed=1, size=(64, 48), n_segments=1, station_id="weld-01", append=True
        )


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--size", "160by120"], "WIDTHxHEIGHT"),
        (["--start", "2026-13-01"], "not a date"),
        (["--bit-depth", "12"], "8 or 16"),
        (["--schedule", "9xpi"], "unknown schedule"),
    ],
)
def test_bad_options_are_clear_errors(cli, tmp_path, args, message):
    res = _run(cli, tmp_path / "x", "--parts", 1, "--seed", 1, *args)
    assert res.exit_code == 2 and message in res.output
    assert not (tmp_path / "x" / "captures").exists()


def test_parts_spread_over_days_in_shift_hours(tmp_path):
    out = tmp_path / "arch"
    summary = simulate_paint_archive(
        out, parts=6, seed=2, size=(32, 24), n_segments=1, days=3, start=date(2026, 12, 1)
    )
    assert summary.captures >= 6
    days, hours = set(), []
    for p in _captures(out):
        cap = PaintCapture.model_validate_json(p.read_bytes())
        days.add(cap.captured_at.date())
        label = out / "labels" / p.relative_to(out / "captures").parent / "labels.json"
        if not json.loads(label.read_text())["simulation"]["reinspection"]:
            hours.append(cap.captured_at.hour + cap.captured_at.minute / 60)
    assert days >= {date(2026, 12, 1), date(2026, 12, 2), date(2026, 12, 3)}
    assert len(hours) == 6 and all(6.0 <= h < 22.0 for h in hours)


def test_colour_mix_uses_simulated_colours():
    from inspection.simulate.paint import PAINT_COLOURS
    from linesight.simulation.paint import COLOUR_MIX

    assert set(COLOUR_MIX) == set(PAINT_COLOURS)
    assert sum(COLOUR_MIX.values()) == pytest.approx(1.0)


def test_parse_size():
    assert parse_size("1024x768") == (1024, 768)
    assert parse_size("2048X1536") == (2048, 1536)
    with pytest.raises(ValueError, match="at least 8x8"):
        parse_size("4x4")


def test_registered_in_the_cli():
    from linesight.cli import app

    res = CliRunner().invoke(app, ["simulate", "paint", "--help"])
    assert res.exit_code == 0 and "--parts" in res.output and "--append" in res.output


def test_the_archive_reader_opens_every_simulated_capture(tmp_path):
    """Integration with ``inspection.io.archive``: no problems, images as promised."""
    reader = pytest.importorskip("inspection.io.archive")
    out = tmp_path / "arch"
    summary = simulate_paint_archive(
        out, parts=2, seed=4, size=(64, 48), n_segments=2, bit_depth=16
    )
    found = list(reader.Archive(out).scan())
    assert [type(c).__name__ for c in found] == ["Capture"] * summary.captures
    for cap in found:
        assert cap.segments == [1, 2]
        images = cap.segment_images(1)
        assert images[0].shape == (48, 64) and images[0].dtype == np.uint16
