"""``linesight inspect`` and ``linesight evaluate`` end to end (records-v1, metrics-v1)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from linesight.cli import app
from linesight.runner import inspect_archive
from tests.archive_builder import ArchiveBuilder

runner = CliRunner()


def _jsonl(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


@pytest.fixture(scope="module")
def simulated(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A tiny simulated paint archive with defects (4 segments, 320x240)."""
    from linesight.simulation.paint import simulate_paint_archive

    root = tmp_path_factory.mktemp("sim") / "archive"
    simulate_paint_archive(root, parts=3, seed=11, size=(320, 240), n_segments=4, days=2)
    return root


def test_every_capture_is_inspected_or_reported(paint_archive: ArchiveBuilder, tmp_path: Path):
    b = paint_archive
    incomplete = b.paint_capture(day="2026-12-02", time="10:00:00", complete=False)
    broken = b.paint_capture(day="2026-12-02", time="11:00:00")
    (broken / "seg01" / "p3.png").unlink()
    out = tmp_path / "out"
    result = runner.invoke(app, ["inspect", str(b.root), "--out", str(out), "--jobs", "1"])
    assert result.exit_code == 0, result.output
    decisions = _jsonl(out / "decisions.jsonl")
    errors = _jsonl(out / "errors.jsonl")
    assert len(decisions) == 3  # the three good captures of the fixture
    assert {e["capture_id"] for e in errors} == {incomplete.name, broken.name}
    by_id = {e["capture_id"]: e for e in errors}
    assert by_id[incomplete.name]["path"] == f"captures/2026-12-02/paint-01/{incomplete.name}"
    assert "capture.json" in by_id[incomplete.name]["error"]
    assert "p3.png" in by_id[broken.name]["error"] and "missing" in by_id[broken.name]["error"]
    for d in decisions:
        assert d["schema"] == "linesight.decision/1"
        assert d["decision"] in ("OK", "NOK")
        assert d["n_defects"] == sum(
            1 for r in _jsonl(out / "records.jsonl") if r["capture_id"] == d["capture_id"]
        )


def test_weld_capture_without_an_inspector_mode_is_reported_not_dropped(
    weld_archive: ArchiveBuilder, tmp_path: Path
):
    out = tmp_path / "out"
    summary = inspect_archive(weld_archive.root, out, jobs=1)
    assert summary.captures == 2
    errors = _jsonl(out / "errors.jsonl")
    decisions = _jsonl(out / "decisions.jsonl")
    assert len(errors) + len(decisions) == 2  # none lost


def test_no_archive_and_unwritable_out_exit_2(paint_archive: ArchiveBuilder, tmp_path: Path):
    r = runner.invoke(app, ["inspect", str(tmp_path / "nope"), "--out", str(tmp_path / "o")])
    assert r.exit_code == 2
    blocker = tmp_path / "file"
    blocker.write_text("x")
    r = runner.invoke(app, ["inspect", str(paint_archive.root), "--out", str(blocker / "sub")])
    assert r.exit_code == 2
    assert "not writable" in r.output


def test_records_are_identical_across_runs_and_worker_counts(simulated: Path, tmp_path: Path):
    a, b = tmp_path / "a", tmp_path / "b"
    inspect_archive(simulated, a, jobs=1)
    inspect_archive(simulated, b, jobs=2)
    ra, rb = (a / "records.jsonl").read_bytes(), (b / "records.jsonl").read_bytes()
    assert ra == rb
    records = _jsonl(a / "records.jsonl")
    assert records, "the simulated archive should give some detections"
    ids = [r["record_id"] for r in records]
    assert len(ids) == len(set(ids))
    for r in records:
        assert r["schema"] == "linesight.defect/1" and r["kind"] == "deflectometry"
        assert r["class"] == "surface_defect" and 0.0 <= r["confidence"] <= 1.0
        assert r["observations"], "every paint record keeps its observations"
    strip = lambda rows: [{k: v for k, v in d.items() if k != "processing_s"} for d in rows]  # noqa: E731
    assert strip(_jsonl(a / "decisions.jsonl")) == strip(_jsonl(b / "decisions.jsonl"))


def test_inspected_at_option(simulated: Path, tmp_path: Path):
    out = tmp_path / "o"
    r = runner.invoke(
        app,
        [
            "inspect",
            str(simulated),
            "--out",
            str(out),
            "--inspected-at",
            "2026-12-03T01:00:00Z",
            "-j",
            "1",
        ],
    )
    assert r.exit_code == 0, r.output
    assert {x["inspected_at"] for x in _jsonl(out / "records.jsonl")} <= {"2026-12-03T01:00:00Z"}
    r = runner.invoke(
        app, ["inspect", str(simulated), "--out", str(out), "--inspected-at", "yesterday"]
    )
    assert r.exit_code == 2


def test_evaluate_prints_and_writes_tables(simulated: Path, tmp_path: Path):
    out = tmp_path / "o"
    inspect_archive(simulated, out, jobs=1)
    r = runner.invoke(app, ["evaluate", str(simulated), str(out)])
    assert r.exit_code == 0, r.output
    assert "by segment" in r.output and "Average" in r.output
    ev = out / "evaluation"
    seg = (ev / "paint_by_segment.csv").read_text().splitlines()
    assert seg[0].lower().startswith("seg")
    assert len(seg) >= 1 + 4  # header + one row per declared segment (+ averages)
    summary = json.loads((ev / "evaluation.json").read_text())
    assert summary["labelled_captures"] == 3
    assert set(summary["paint"]) == {"by_segment", "by_colour"}


def test_evaluate_without_inspection_exit_2(simulated: Path, tmp_path: Path):
    r = runner.invoke(app, ["evaluate", str(simulated), str(tmp_path / "empty")])
    assert r.exit_code == 2
    assert "records.jsonl" in r.output


def test_captures_are_inspected_with_one_blas_thread(
    simulated: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
):
    """Small matrices: BLAS threads only spin beside other work (linesight.runner)."""
    from threadpoolctl import threadpool_info

    import linesight.runner as runner_module

    before = [p["num_threads"] for p in threadpool_info() if p["user_api"] == "blas"]
    seen: list[int] = []
    inner = runner_module.inspect_one

    def spy(*args, **kwargs):
        seen.extend(p["num_threads"] for p in threadpool_info() if p["user_api"] == "blas")
        return inner(*args, **kwargs)

    monkeypatch.setattr(runner_module, "inspect_one", spy)
    inspect_archive(simulated, tmp_path / "out", jobs=1)
    assert seen and set(seen) == {1}
    # the caller's threads are as they were
    assert [p["num_threads"] for p in threadpool_info() if p["user_api"] == "blas"] == before
