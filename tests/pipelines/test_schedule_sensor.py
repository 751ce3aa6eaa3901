"""The nightly schedule takes yesterday's partition; the sensor notices new complete captures."""

import json
from datetime import UTC, datetime

import dagster as dg
import pytest

from pipelines.definitions import build_definitions, local_resources
from pipelines.resources import ArchiveResource
from pipelines.sensors import new_captures_sensor
from pipelines.stages import complete_fingerprint
from tests.archive_builder import ArchiveBuilder


@pytest.mark.parametrize(
    "tick, partition",
    [
        (datetime(2026, 12, 3, 1, 0, tzinfo=UTC), "2026-12-02"),
        (datetime(2027, 1, 1, 1, 0, tzinfo=UTC), "2026-12-31"),
    ],
)
def test_nightly_schedule_requests_yesterdays_partition(tmp_path, tick, partition):
    defs = build_definitions(local_resources(tmp_path))
    schedule = defs.resolve_schedule_def("nightly_reinspection")
    with dg.DagsterInstance.ephemeral() as instance:
        ctx = dg.build_schedule_context(instance=instance, scheduled_execution_time=tick)
        data = schedule.evaluate_tick(ctx)
    (request,) = data.run_requests
    assert request.partition_key == partition
    assert request.job_name in (None, "linesight_main")


def _tick(archive_root, instance, cursor=None):
    ctx = dg.build_sensor_context(
        instance=instance,
        cursor=cursor,
        resources={"archive": ArchiveResource(root=str(archive_root))},
    )
    result = new_captures_sensor(ctx)
    return result.run_requests, result.cursor


@pytest.fixture
def archive(tmp_path):
    b = ArchiveBuilder(tmp_path / "archive").paint_station("paint-01")
    b.paint_capture(day="2026-12-01", time="08:00:00")
    b.paint_capture(day="2026-12-02", time="08:00:00")
    return b


def test_sensor_requests_each_day_with_complete_captures_once(archive):
    with dg.DagsterInstance.ephemeral() as instance:
        requests, cursor = _tick(archive.root, instance)
        assert sorted(r.partition_key for r in requests) == ["2026-12-01", "2026-12-02"]
        assert len({r.run_key for r in requests}) == 2
        again, cursor2 = _tick(archive.root, instance, cursor)
        assert again == [] and cursor2 == cursor


def test_sensor_waits_for_capture_json_then_requests_the_day(archive):
    with dg.DagsterInstance.ephemeral() as instance:
        _, cursor = _tick(archive.root, instance)
        pending = archive.paint_capture(day="2026-12-01", time="09:00:00", complete=False)
        requests, cursor = _tick(archive.root, instance, cursor)
        assert requests == []  # an incomplete folder is not a capture yet
        archive.complete(pending)  # capture.json written last, as archive-v1 asks
        requests, cursor = _tick(archive.root, instance, cursor)
        assert [r.partition_key for r in requests] == ["2026-12-01"]
        folders = sorted(
            p.relative_to(archive.root).as_posix()
            for p in archive.captures
            if p.parent.parent.name == "2026-12-01"
        )
        assert json.loads(cursor)["2026-12-01"] == complete_fingerprint(folders)


def test_sensor_skips_days_already_materialised_with_the_same_captures(archive):
    with dg.DagsterInstance.ephemeral() as instance:
        folder = archive.captures[1].relative_to(archive.root).as_posix()
        instance.report_runless_asset_event(
            dg.AssetMaterialization(
                "capture_manifest",
                partition="2026-12-02",
                metadata={"complete_fingerprint": complete_fingerprint([folder])},
            )
        )
        requests, cursor = _tick(archive.root, instance)
        assert [r.partition_key for r in requests] == ["2026-12-01"]
        assert "2026-12-02" in json.loads(cursor)


def test_sensor_ignores_days_that_are_not_partitions_yet(tmp_path):
    b = ArchiveBuilder(tmp_path / "archive").paint_station("paint-01")
    b.paint_capture(day="2099-01-01", time="08:00:00")  # the future: no partition yet
    b.paint_capture(day="2026-11-30", time="08:00:00")  # before the first partition
    with dg.DagsterInstance.ephemeral() as instance:
        requests, cursor = _tick(b.root, instance)
        assert requests == [] and json.loads(cursor) == {}
