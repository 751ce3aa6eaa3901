"""SIGKILL a writer during a slice's materialisation, then re-run: no duplicate, no missing row.

A child process (``sigkill_writer.py``) replaces one inspection slice and is killed with
SIGKILL either at a named step of the commit protocol or after a random delay while it
rewrites the slice in a loop. After each kill the test checks what a reader sees (one whole
generation of the slice, never a mix), recovers, re-runs the write and checks exact row
counts, and that another slice was not touched.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from warehouse import InspectionVersion, Run, Warehouse

CHILD = Path(__file__).with_name("sigkill_writer.py")
DAY, STATION = "2026-12-01", "paint-01"
VERSION = InspectionVersion("model-a", "cfg-1", "0.1.0")


def _load_child():
    import importlib.util

    spec = importlib.util.spec_from_file_location("sigkill_writer", CHILD)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


child = _load_child()
SIZES = child.SIZES  # records of even / odd generations


def _start(root: Path, signals: Path, *args: str) -> subprocess.Popen:
    signals.mkdir(parents=True, exist_ok=True)
    for f in signals.iterdir():
        f.unlink()
    return subprocess.Popen([sys.executable, str(CHILD), str(root), str(signals), *args])


def _wait_for(path: Path, proc: subprocess.Popen, timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while not path.exists():
        if proc.poll() is not None:
            raise AssertionError(f"writer exited with {proc.returncode} before {path.name}")
        if time.monotonic() > deadline:
            proc.kill()
            raise AssertionError(f"writer did not reach {path.name} in {timeout} s")
        time.sleep(0.01)


def _kill(proc: subprocess.Popen) -> None:
    os.kill(proc.pid, signal.SIGKILL)
    assert proc.wait(timeout=30) == -signal.SIGKILL


def _generation(wh: Warehouse) -> int | None:
    """Which whole generation the slice holds as a reader sees it (None: no slice).

    Asserts that records, decisions and runs of the slice all belong to that generation
    and that no record appears twice.
    """
    recs = wh.read_table("records", day=DAY, station=STATION)
    if recs.num_rows == 0:
        assert wh.read_table("decisions", day=DAY, station=STATION).num_rows == 0
        return None
    ids = recs.column("record_id").to_pylist()
    gens = {i.split("-")[1] for i in ids}
    assert len(gens) == 1, f"records of several generations are live: {gens}"
    g = int(gens.pop()[1:])
    assert len(ids) == len(set(ids)) == SIZES[g % 2]
    runs = wh.read_table("runs", day=DAY, station=STATION).to_pylist()
    assert [(r["run_id"], r["n_records"]) for r in runs] == [(f"run-g{g}", SIZES[g % 2])]
    assert wh.read_table("decisions", day=DAY, station=STATION).num_rows == SIZES[g % 2] // 2
    return g


def _sql_counts(root: Path) -> tuple[int, int]:
    with Warehouse(root) as wh:
        counts = wh.query("row_counts").set_index("table_name")["n_rows"]
        distinct = wh.read_table("records").column("record_id").unique()
        return int(counts["records"]), len(distinct)


def _other_slice(wh: Warehouse) -> str:
    records, decisions = child.slice_data(7)
    run = Run("run-other", "2026-12-03T00:00:00Z", "2026-12-03T01:00:00Z")
    return wh.write_inspection_slice(
        "2026-12-02", STATION, VERSION, run, records, decisions
    ).write_id


def _no_leftovers(root: Path) -> None:
    staging = root / "_staging"
    assert not staging.exists() or not any(p.is_file() for p in staging.rglob("*"))


@pytest.mark.parametrize(
    ("mode", "step", "before_recovery", "after_recovery"),
    [
        ("exchange", "staged:records", 0, 0),  # killed while staging: old slice stays live
        ("exchange", "staged", 0, 0),  # staged completely, not swapped
        ("exchange", "swapped", 1, 1),  # swapped, old not yet deleted: new is live
        ("fallback", "live-moved", None, 0),  # between the two renames: briefly no slice
        ("fallback", "swapped", 1, 1),
        ("first", "staged", None, None),  # first write of the slice: nothing was live
    ],
)
def test_kill_at_a_commit_step_then_rerun(tmp_path, mode, step, before_recovery, after_recovery):
    root = tmp_path / "wh"
    wh = Warehouse(root)
    other = _other_slice(wh)
    if mode != "first":
        child.write(wh, 0)
    proc = _start(
        root,
        tmp_path / "sig",
        "--generation",
        "1",
        "--pause-at",
        step,
        *(["--fallback"] if mode == "fallback" else []),
    )
    _wait_for(tmp_path / "sig" / "reached", proc)
    _kill(proc)

    assert _generation(wh) == before_recovery
    wh.recover()
    _no_leftovers(root)
    assert _generation(wh) == after_recovery

    child.write(wh, 1)  # the re-run
    assert _generation(wh) == 1
    assert _sql_counts(root) == (SIZES[1] + SIZES[7 % 2],) * 2
    assert list(wh.slices("inspection")["write_id"]).count(other) == 1
    _no_leftovers(root)


def test_kill_after_random_delays_while_rewriting(tmp_path):
    root = tmp_path / "wh"
    wh = Warehouse(root)
    other = _other_slice(wh)
    child.write(wh, 0)
    rng = np.random.default_rng(20261201)
    seen = set()
    for i in range(3):
        proc = _start(root, tmp_path / "sig", "--generation", str(2 * i + 1), "--loop")
        _wait_for(tmp_path / "sig" / "ready", proc)
        time.sleep(float(rng.uniform(0.05, 0.8)))
        _kill(proc)
        g = _generation(wh)  # never absent, never mixed: the exchange leaves no gap
        assert g is not None
        seen.add(g)
        wh.recover()
        _no_leftovers(root)
        assert _generation(wh) == g
    child.write(wh, 2)
    assert _generation(wh) == 2
    assert _sql_counts(root) == (SIZES[0] + SIZES[1],) * 2
    assert list(wh.slices("inspection")["write_id"]).count(other) == 1
