"""The whole graph materialised on a tiny simulated archive, into a temporary warehouse.

What the pipeline stores must be exactly what ``linesight inspect`` writes for the same
day with the partition's ``inspected_at``; re-materialising changes nothing; a run with
another settings file (a new inspection version) adds slices beside the old ones.
"""

import json
import shutil
from pathlib import Path

import dagster as dg
import pandas as pd
import pytest

from inspection.selection import MANIFEST_COLUMNS
from linesight.evaluation import read_jsonl
from linesight.inspectors import InspectionContext
from linesight.runner import inspect_archive
from linesight.settings import load_settings
from pipelines.assets import ALL_DAYS_ASSETS, DAILY_ASSETS
from pipelines.checks import ASSET_CHECKS
from pipelines.definitions import local_resources
from pipelines.partitions import partition_inspected_at
from tests.pipelines.tiny import DAYS, UNLABELLED, make_data_dir
from warehouse import Warehouse

GRAPH = [*DAILY_ASSETS, *ALL_DAYS_ASSETS, *ASSET_CHECKS]
BLOCKING = {"no_capture_lost", "records_valid"}


def _materialize(data: Path, day: str, instance: dg.DagsterInstance, **resources):
    result = dg.materialize(
        GRAPH,
        partition_key=day,
        resources=local_resources(data, jobs=1, **resources),
        instance=instance,
    )
    assert result.success
    checks = {e.check_name: e.passed for e in result.get_asset_check_evaluations()}
    assert set(checks) == {"no_capture_lost", "records_valid", "scores_above_floors"}
    assert all(checks[c] for c in BLOCKING), checks
    return result


def _linesight_inspect(archive: Path, day: str, out: Path, settings: Path | None = None):
    ctx = InspectionContext(
        settings=load_settings(settings), inspected_at=partition_inspected_at(day)
    )
    inspect_archive(archive, out, days=[day], ctx=ctx, jobs=1)
    return read_jsonl(out / "records.jsonl"), read_jsonl(out / "decisions.jsonl")


def _by_id(rows, key):
    return sorted(rows, key=lambda r: r[key])


def _without_time(decisions):
    return [{k: v for k, v in d.items() if k != "processing_s"} for d in decisions]


def _materialise_both_days(data: Path):
    instance = dg.DagsterInstance.ephemeral()
    results = {day: _materialize(data, day, instance) for day in DAYS}
    return data, instance, results


@pytest.fixture(scope="module")
def two_days(tmp_path_factory: pytest.TempPathFactory, paint_sim: Path):
    """The tiny archive with both partitions materialised, shared by the tests that only
    read it (re-materialising leaves it identical)."""
    return _materialise_both_days(make_data_dir(tmp_path_factory.mktemp("two_days"), paint_sim))


def test_graph_stores_exactly_what_linesight_inspect_writes(two_days, tmp_path):
    data, _, _ = two_days
    wh = Warehouse(data / "warehouse")
    for day in DAYS:
        records, decisions = _linesight_inspect(data / "archive", day, tmp_path / day)
        assert _by_id(wh.read_records(day=day), "record_id") == _by_id(records, "record_id")
        stored = _by_id(wh.read_decisions(day=day), "capture_id")
        assert _without_time(stored) == _without_time(_by_id(decisions, "capture_id"))
        assert wh.read_errors(day=day) == []


def test_graph_tables_and_files(two_days):
    data, _, results = two_days
    wh = Warehouse(data / "warehouse")
    counts = dict(wh.query("row_counts").itertuples(index=False))
    n_captures = sum(1 for _ in (data / "archive" / "captures").glob("*/*/*"))
    assert n_captures == 4
    assert counts["captures"] == n_captures
    assert counts["decisions"] == n_captures and counts["errors"] == 0
    assert counts["runs"] == 2  # one slice per day and station
    assert counts["label_captures"] == n_captures - 1  # one capture's labels held out
    assert counts["eval_captures"] == n_captures - 1
    assert counts["spc_points"] == 2 * len(DAYS)  # p and u chart, one point per day
    # the warehouse's SPC slices hold the chart the asset made
    p = wh.query("spc_chart", station="paint-01", version=wh.versions()["version"][0], chart="p")
    assert p["point"].tolist() == [1, 2] and (p["series"] == "all").all()

    site = json.loads((data / "dashboards" / "site.json").read_text())
    slugs = [page["slug"] for page in site["pages"]]
    assert {"spc", "scores", "traceability", "processing", "versions"} <= set(slugs)
    assert site["date_range"] == list(DAYS)
    assert all((data / "dashboards" / f"{slug}.html").is_file() for slug in slugs)

    for day in DAYS:
        manifest = pd.read_parquet(data / "selection" / day / "labelling_manifest.parquet")
        csv = pd.read_csv(data / "selection" / day / "labelling_manifest.csv")
        assert list(manifest.columns) == [*MANIFEST_COLUMNS, "archive_root"]
        assert manifest["capture_id"].tolist() == csv["capture_id"].tolist()
        assert set(manifest["capture_id"]) <= {UNLABELLED}  # labelled captures never proposed
        stored = wh.read("retraining_selection", day=day)
        assert stored["capture_id"].tolist() == manifest["capture_id"].tolist()
    assert (data / "objects" / "inspection_results" / f"{DAYS[0]}.pickle").is_file()
    assert (data / "warehouse" / "linesight.duckdb").is_file()  # views for ad-hoc queries
    # the run's metadata records what the sensor compares
    mat = results[DAYS[0]].asset_materializations_for_node("capture_manifest")[0]
    assert mat.metadata["captures"].value == 2
    assert len(mat.metadata["complete_fingerprint"].value) == 16


def test_rematerialising_a_partition_gives_identical_records(two_days):
    data, instance, _ = two_days
    wh = Warehouse(data / "warehouse")
    before = _by_id(wh.read_records(day=DAYS[0]), "record_id")
    slices = wh.slices("inspection")
    _materialize(data, DAYS[0], instance)
    assert _by_id(wh.read_records(day=DAYS[0]), "record_id") == before
    again = wh.slices("inspection")
    assert sorted(again["version"]) == sorted(slices["version"])  # same version, replaced
    assert dict(wh.query("row_counts").itertuples(index=False))["runs"] == 2


@pytest.mark.slow
def test_a_new_inspection_version_is_written_beside_the_old_one(data_dir, tmp_path):
    """Backfill a day with settings that detect nothing: a new version beside the old."""
    data, instance, _ = _materialise_both_days(data_dir)
    wh = Warehouse(data / "warehouse")
    day = max(DAYS, key=lambda d: len(wh.read_records(day=d)))
    old = _by_id(wh.read_records(day=day), "record_id")
    old_nok = {d["capture_id"] for d in wh.read_decisions(day=day) if d["decision"] == "NOK"}
    assert old, "the tiny archive should give at least one record"
    (old_hash,) = wh.slices("inspection").query("day == @day")["version"]
    settings = tmp_path / "blind.toml"
    settings.write_text("[paint]\nthreshold_sigma = 1000.0\n")
    result = _materialize(data, day, instance, settings_path=settings)
    versions = set(wh.slices("inspection").query("day == @day")["version"])
    assert len(versions) == 2 and old_hash in versions  # history kept
    (new_hash,) = versions - {old_hash}
    assert _by_id(wh.read_records(day=day, version=old_hash), "record_id") == old
    expected, _ = _linesight_inspect(data / "archive", day, tmp_path / "new", settings)
    assert wh.read_records(day=day, version=new_hash) == expected == []
    changes = result.output_for_node("version_changes")
    pd.testing.assert_frame_equal(
        changes.drop(columns=["old_version", "new_version"]),
        wh.diff_versions(old_hash, new_hash, days=[day]),
    )
    assert set(changes["old_version"]) == {old_hash} and set(changes["new_version"]) == {new_hash}
    vanished = changes[changes["change"] == "vanished"]
    assert sorted(vanished["old_record_id"]) == [r["record_id"] for r in old]
    flips = changes[changes["change"] == "decision_flip"]
    assert set(flips["capture_id"]) == old_nok
    latest = wh.query("latest_versions")
    assert latest.loc[latest["day"].astype(str) == day, "version"].tolist() == [new_hash]


def test_weld_captures_flow_through_the_graph(weld_archive, tmp_path):
    """Weld station (oracle masks): every capture decided or reported, views evaluated."""
    data = tmp_path / "data"
    shutil.copytree(weld_archive.root, data / "archive")
    result = _materialize(data, "2026-12-01", dg.DagsterInstance.ephemeral(), segmentation="oracle")
    assert result.success
    wh = Warehouse(data / "warehouse")
    decided = {d["capture_id"] for d in wh.read_decisions()}
    errors = {e["capture_id"] for e in wh.read_errors()}
    assert decided | errors == {p.name for p in weld_archive.captures} and not decided & errors
    labelled = weld_archive.captures[0].name
    views = wh.read("eval_weld_views")
    assert set(views["capture_id"]) == {labelled}
    assert sorted(views["camera"]) == ["edge", "top"]
    assert views["has_prediction"].all() == (labelled in decided)
    (version,) = set(wh.read("runs")["model_version"])
    assert "oracle" in version  # the segmentation mode is part of the inspection version
