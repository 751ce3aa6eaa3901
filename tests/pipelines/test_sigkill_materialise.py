"""SIGKILL the Dagster run of a partition while it writes the warehouse, re-run: exact tables.

A child process (``sigkill_materialise.py``) materialises a day's graph and is stopped with
SIGKILL at a chosen commit step of a chosen slice write: once while the day's inspection
slice (runs, records, decisions, errors) is first being staged, once while the evaluation
slice of an already materialised day is being replaced. After each kill the partition is
materialised again; the warehouse must then hold exactly what ``linesight inspect`` writes
for that day: no duplicate, no missing row, nothing left in staging, the other day
untouched.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import dagster as dg
import pytest

from linesight.evaluation import read_jsonl
from linesight.inspectors import InspectionContext
from linesight.runner import inspect_archive
from linesight.settings import load_settings
from pipelines.assets import DAILY_ASSETS
from pipelines.definitions import local_resources
from pipelines.partitions import partition_inspected_at
from tests.pipelines.tiny import DAYS
from warehouse import Warehouse

CHILD = Path(__file__).with_name("sigkill_materialise.py")
ROOT = Path(__file__).resolve().parents[2]
# Slice writes of a day's run, in order: 1 captures, 2 labels, 3 inspection, 4 evaluation,
# 5 retraining selection.
INSPECTION, EVALUATION = 3, 4


def _kill_at(data: Path, day: str, point: str, tmp: Path) -> None:
    signal_dir = tmp / f"signal-{point.replace(':', '_')}"
    signal_dir.mkdir()
    proc = subprocess.Popen(
        [sys.executable, str(CHILD), str(data), day, str(signal_dir), "--pause-at", point],
        cwd=ROOT,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    deadline = time.monotonic() + 240.0
    while not (signal_dir / "reached").exists():
        if proc.poll() is not None:
            raise AssertionError(
                f"child ended (rc {proc.returncode}) before {point}: {proc.stderr.read()[-2000:]!r}"
            )
        if time.monotonic() > deadline:
            proc.kill()
            raise AssertionError(f"child never reached {point}")
        time.sleep(0.02)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)
    proc.stderr.close()
    assert proc.returncode == -signal.SIGKILL


def _materialise(data: Path, day: str) -> None:
    result = dg.materialize(
        DAILY_ASSETS,
        partition_key=day,
        resources=local_resources(data, jobs=1),
        instance=dg.DagsterInstance.ephemeral(),
    )
    assert result.success


def _expected(archive: Path, day: str, out: Path) -> tuple[list[dict], list[dict]]:
    ctx = InspectionContext(settings=load_settings(None), inspected_at=partition_inspected_at(day))
    inspect_archive(archive, out, days=[day], ctx=ctx, jobs=1)
    return read_jsonl(out / "records.jsonl"), read_jsonl(out / "decisions.jsonl")


def _stored(wh: Warehouse, day: str) -> tuple[list[dict], list[dict], int]:
    records = sorted(wh.read_records(day=day), key=lambda r: r["record_id"])
    decisions = sorted(
        ({k: v for k, v in d.items() if k != "processing_s"} for d in wh.read_decisions(day=day)),
        key=lambda d: d["capture_id"],
    )
    return records, decisions, len(wh.read("eval_captures", day=day))


def _check_exact(data: Path, day: str, expected: tuple[list[dict], list[dict]]) -> int:
    wh = Warehouse(data / "warehouse")
    records, decisions, n_eval = _stored(wh, day)
    want_records = sorted(expected[0], key=lambda r: r["record_id"])
    want_decisions = sorted(
        ({k: v for k, v in d.items() if k != "processing_s"} for d in expected[1]),
        key=lambda d: d["capture_id"],
    )
    assert records == want_records
    assert decisions == want_decisions
    assert len({r["record_id"] for r in records}) == len(records)
    assert wh.read_errors(day=day) == []
    staging = data / "warehouse" / "_staging"
    assert not staging.exists() or not any(p.is_file() for p in staging.rglob("*"))
    return n_eval


@pytest.mark.timeout(600)
def test_sigkill_during_a_partitions_materialisation_then_rerun(data_dir: Path, tmp_path: Path):
    day, other = DAYS
    expected = _expected(data_dir / "archive", day, tmp_path / "inspect")

    # 1. killed while the day's first inspection slice is being staged
    _kill_at(data_dir, day, f"{INSPECTION}:staged:records", tmp_path)
    wh = Warehouse(data_dir / "warehouse")
    assert wh.read_records(day=day) == []  # nothing half-written is visible
    _materialise(data_dir, day)
    n_eval = _check_exact(data_dir, day, expected)
    assert n_eval == len(expected[1]) - 1  # one capture's labels are held out

    # 2. the other day materialised; then killed while replacing the first day's evaluation
    _materialise(data_dir, other)
    other_before = _stored(Warehouse(data_dir / "warehouse"), other)
    _kill_at(data_dir, day, f"{EVALUATION}:staged:eval_paint_matches", tmp_path)
    _materialise(data_dir, day)
    assert _check_exact(data_dir, day, expected) == n_eval
    assert _stored(Warehouse(data_dir / "warehouse"), other) == other_before
    counts = dict(Warehouse(data_dir / "warehouse").query("row_counts").itertuples(index=False))
    assert counts["runs"] == 2  # one inspection slice per day and station, never two
    assert counts["decisions"] == len(expected[1]) + len(other_before[1])
