"""Idempotent, isolated slice writes; versions kept; locks; recovery of crafted leftovers."""

from __future__ import annotations

import os
import shutil
import threading

import pytest

from warehouse import SliceLockedError, Warehouse
from warehouse.storage import MARKER


def _paint_slice(make, day_tag: str, n: int, *, model: str = "model-a"):
    records = [make.paint(f"BMP-{day_tag}{i}-1", (float(i), 1.0), model=model) for i in range(n)]
    decisions = [make.decision(f"BMP-{day_tag}{i}-1", "NOK", 1, model=model) for i in range(n)]
    decisions.append(make.decision(f"BMP-{day_tag}ok-1", "OK", 0, model=model))
    return records, decisions


def _files(path):
    return {
        p.relative_to(path): (p.stat().st_ino, p.stat().st_mtime_ns)
        for p in path.rglob("*")
        if p.is_file()
    }


def test_same_slice_twice_gives_the_same_rows_once(wh, make, v1):
    records, decisions = _paint_slice(make, "a", 3)
    first = wh.write_inspection_slice("2026-12-01", "paint-01", v1, make.run(), records, decisions)
    second = wh.write_inspection_slice("2026-12-01", "paint-01", v1, make.run(), records, decisions)
    assert not first.replaced and second.replaced and first.write_id != second.write_id
    assert wh.read_records() == records
    assert wh.query("row_counts").set_index("table_name").loc["records", "n_rows"] == 3
    assert len(wh.slices("inspection")) == 1
    assert not any((wh.root / "_staging").rglob("*.parquet"))


def test_rewrite_replaces_exactly_that_slice(wh, make, v1):
    r1, d1 = _paint_slice(make, "a", 3)
    r2, d2 = _paint_slice(make, "b", 2)
    wh.write_inspection_slice("2026-12-01", "paint-01", v1, make.run(), r1, d1)
    other = wh.write_inspection_slice("2026-12-02", "paint-01", v1, make.run(), r2, d2)
    before = _files(other.path)
    fewer = r1[:1]
    wh.write_inspection_slice("2026-12-01", "paint-01", v1, make.run(), fewer, d1)
    assert wh.read_records(day="2026-12-01") == fewer
    assert wh.read_records(day="2026-12-02") == r2
    assert _files(other.path) == before  # same inodes and mtimes: untouched


def test_a_second_version_is_kept_beside_the_first(wh, make, v1, v2):
    r1, d1 = _paint_slice(make, "a", 3)
    r2, d2 = _paint_slice(make, "a", 2, model=v2.model_version)
    wh.write_inspection_slice(
        "2026-12-01", "paint-01", v1, make.run("run-1", "2026-12-02T02:00:00Z"), r1, d1
    )
    wh.write_inspection_slice(
        "2026-12-01", "paint-01", v2, make.run("run-2", "2026-12-03T02:00:00Z"), r2, d2
    )
    assert wh.read_records(version=v1) == r1
    assert wh.read_records(version=v2.short_hash) == r2
    latest = wh.query("latest_versions")
    assert latest["version"].tolist() == [v2.short_hash] and latest["run_id"].tolist() == ["run-2"]
    versions = wh.versions().set_index("version")
    assert versions.loc[v1.short_hash, "model_version"] == "model-a"
    assert versions.loc[v2.short_hash, "config_hash"] == "cfg-1"
    # queries without a version read the latest; with one, that one
    assert wh.query("u_series")["defects"].tolist() == [2]
    assert wh.query("u_series", version=v1)["defects"].tolist() == [3]


def test_read_table_filters_by_keys_and_refuses_unknown_ones(wh, make, v1):
    r, d = _paint_slice(make, "a", 2)
    wh.write_inspection_slice("2026-12-01", "paint-01", v1, make.run(), r, d)
    t = wh.read_table("decisions", station="paint-01")
    assert t.num_rows == 3 and t.column("version").to_pylist() == [v1.short_hash] * 3
    assert wh.read_table("decisions", station="paint-02").num_rows == 0
    with pytest.raises(ValueError, match="not sliced by 'version'"):
        wh.read_table("captures", version=v1)
    with pytest.raises(KeyError, match="unknown table 'record'"):
        wh.read_table("record")


def test_concurrent_writers_of_different_slices(tmp_path, make, v1):
    root = tmp_path / "wh"
    errors: list[BaseException] = []

    def work(day: str) -> None:
        try:
            w = Warehouse(root)
            r, d = _paint_slice(make, day[-2:], 5)
            for _ in range(3):
                w.write_inspection_slice(day, "paint-01", v1, make.run(), r, d)
        except BaseException as exc:  # pragma: no cover - reported below
            errors.append(exc)

    threads = [threading.Thread(target=work, args=(f"2026-12-{i:02d}",)) for i in range(1, 5)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors
    counts = Warehouse(root).query("row_counts").set_index("table_name")["n_rows"]
    assert counts["records"] == 4 * 5 and counts["decisions"] == 4 * 6


def test_a_held_slice_lock_times_out_with_a_clear_error(tmp_path, make, v1):
    w = Warehouse(tmp_path / "wh", lock_timeout_s=0.2)
    keys = {"day": "2026-12-01", "station": "paint-01", "version": v1.short_hash}
    r, d = _paint_slice(make, "a", 1)
    with w.store.lock("inspection", keys):
        with pytest.raises(SliceLockedError, match="locked by another writer"):
            w.write_inspection_slice("2026-12-01", "paint-01", v1, make.run(), r, d)
        # a different slice is not blocked
        w.write_inspection_slice("2026-12-02", "paint-01", v1, make.run(), r, d)


@pytest.mark.parametrize("exchange", [None, False])
def test_recovery_of_crafted_leftovers(tmp_path, make, v1, exchange):
    w = Warehouse(tmp_path / "wh", exchange=exchange)
    r1, d1 = _paint_slice(make, "a", 3)
    info = w.write_inspection_slice("2026-12-01", "paint-01", v1, make.run(), r1, d1)
    stage = w.store.staging_root / "inspection" / w.store.slice_name("inspection", info.keys)
    # 1. an unfinished staging folder (crash while staging): removed, live untouched
    (stage / "deadbeef").mkdir(parents=True)
    (stage / "deadbeef" / "records.parquet").write_bytes(b"PAR1 half a file")
    assert w.recover() == [f"removed {stage / 'deadbeef'}"]
    assert w.read_records() == r1 and not stage.exists()
    # 2. fallback crash between its two renames: live gone, old beside a complete new one
    shutil.copytree(info.path, stage / "newer")
    os.rename(info.path, stage / "older.old")
    assert w.read_records() == []  # what a reader sees in that instant
    actions = w.recover()
    assert actions[0].startswith(f"restored {info.path}") and len(actions) == 2
    assert w.read_records() == r1 and (info.path / MARKER).exists() and not stage.exists()


def test_queries_follow_rewrites_of_cached_tables(wh, make, v1, v2):
    """The query connection's in-memory copies of runs / eval_paint_counts follow writes."""
    r, d = _paint_slice(make, "a", 3)
    wh.write_inspection_slice(
        "2026-12-01", "paint-01", v1, make.run("run-1", "2026-12-02T02:00:00Z"), r, d
    )
    cap = {
        "capture_id": r[0]["capture_id"],
        "part_id": r[0]["part_id"],
        "kind": "deflectometry",
        "colour": "red",
        "segments": [3],
        "n_truth": 1,
        "truth_nok": True,
        "decision": "NOK",
        "traced": True,
    }
    tp = {
        "capture_id": cap["capture_id"],
        "segment": 3,
        "outcome": "TP",
        "defect_id": "t1",
        "record_id": r[0]["record_id"],
    }
    fn = {"capture_id": cap["capture_id"], "segment": 3, "outcome": "FN", "defect_id": "t2"}
    wh.write_evaluation("2026-12-01", "paint-01", v1, captures=[cap], paint_matches=[tp])
    assert wh.query("pr_segment_table")[["tp", "fn"]].values.tolist() == [[1, 0]]
    assert wh.query("latest_versions")["version"].tolist() == [v1.short_hash]
    wh.write_evaluation("2026-12-01", "paint-01", v1, captures=[cap], paint_matches=[tp, fn])
    assert wh.query("pr_segment_table")[["tp", "fn"]].values.tolist() == [[1, 1]]
    r2, d2 = _paint_slice(make, "a", 1, model=v2.model_version)
    wh.write_inspection_slice(
        "2026-12-01", "paint-01", v2, make.run("run-2", "2026-12-04T02:00:00Z"), r2, d2
    )
    assert wh.query("latest_versions")["version"].tolist() == [v2.short_hash]
    assert wh.query("pr_segment_table").empty  # the latest version has no evaluation yet
    assert wh.query("u_series")["defects"].tolist() == [1]


def test_empty_weld_truth_frame_is_accepted(tmp_path):
    """An empty DataFrame (no labelled weld truths that day) writes like no rows."""
    import pandas as pd

    from warehouse.warehouse import _split_record_ids

    assert _split_record_ids(pd.DataFrame({"record_ids": pd.Series([], dtype="float64")})) == []
