"""The Dagster definitions load, for both deployments, with every asset, check and trigger."""

import dagster as dg
import pytest

from pipelines import definitions
from pipelines.definitions import DEPLOYMENTS, build_definitions, local_resources, prod_resources
from pipelines.partitions import FIRST_DAY, daily_partitions, partition_inspected_at

ASSETS = {
    "capture_manifest",
    "ground_truth",
    "inspection_results",
    "records_and_decisions",
    "evaluation",
    "version_changes",
    "retraining_selection",
    "spc_charts",
    "precision_recall",
    "traceability",
    "dashboards",
}
DAILY = ASSETS - {"spc_charts", "precision_recall", "traceability", "dashboards"}


def test_module_definitions_load():
    dg.Definitions.validate_loadable(definitions.defs)
    graph = definitions.defs.resolve_asset_graph()
    assert {k.to_user_string() for k in graph.get_all_asset_keys()} == ASSETS
    assert {(k.asset_key.to_user_string(), k.name) for k in graph.asset_check_keys} == {
        ("records_and_decisions", "no_capture_lost"),
        ("records_and_decisions", "records_valid"),
        ("precision_recall", "scores_above_floors"),
    }
    for key in ASSETS:
        spec = graph.get(dg.AssetKey(key))
        assert spec.description, f"{key} has no catalog description"
        assert (spec.partitions_def == daily_partitions) == (key in DAILY), key


def test_jobs_schedule_and_sensor_are_bound():
    defs = definitions.defs
    assert {j.name for j in defs.resolve_all_job_defs()} >= {
        "linesight_main",
        "linesight_daily",
        "linesight_all_days",
    }
    assert defs.resolve_schedule_def("nightly_reinspection").cron_schedule == "0 1 * * *"
    assert defs.resolve_sensor_def("new_captures_sensor").job_name == "linesight_main"
    daily = defs.resolve_job_def("linesight_daily")
    assert {k.to_user_string() for k in daily.asset_layer.selected_asset_keys} == DAILY


def test_both_deployments_build_and_validate(tmp_path):
    dg.Definitions.validate_loadable(build_definitions(local_resources(tmp_path)))
    prod = prod_resources()  # EnvVar fields resolve when a run starts, not here
    assert isinstance(prod["archive"].root, dg.EnvVar)
    assert prod["archive"].root.env_var_name == "LINESIGHT_ARCHIVE"
    dg.Definitions.validate_loadable(build_definitions(prod))
    assert set(DEPLOYMENTS) == {"local", "prod"}


def test_local_resources_live_under_one_data_folder(tmp_path):
    res = local_resources(tmp_path, segmentation="oracle", jobs=3)
    assert res["archive"].root == str(tmp_path / "archive")
    assert res["warehouse"].root == str(tmp_path / "warehouse")
    assert res["outputs"].dashboards_dir == tmp_path / "dashboards"
    assert res["inspection"].segmentation == "oracle" and res["inspection"].workers() == 3


def test_unknown_deployment_is_a_clear_error(monkeypatch):
    monkeypatch.setenv("LINESIGHT_DEPLOYMENT", "staging")
    with pytest.raises(ValueError, match=r"LINESIGHT_DEPLOYMENT='staging'.*\['local', 'prod'\]"):
        definitions._deployment()


def test_bad_jobs_variable_names_it(monkeypatch):
    monkeypatch.setenv("LINESIGHT_JOBS", "all")
    with pytest.raises(ValueError, match="LINESIGHT_JOBS='all' is not a whole number"):
        definitions._local_from_env()


def test_partitions_start_on_the_first_day_and_inspected_at_is_the_nightly_tick():
    assert daily_partitions.get_first_partition_key() == FIRST_DAY
    assert partition_inspected_at("2026-12-01").isoformat() == "2026-12-02T01:00:00+00:00"
    with pytest.raises(ValueError, match="partition key must be a day"):
        partition_inspected_at("yesterday")


@pytest.mark.parametrize("captures, workers", [(0, 1), (3, 1), (8, 2), (40, 4), (1000, 4)])
def test_a_partition_gets_one_worker_per_four_captures_up_to_jobs(tmp_path, captures, workers):
    inspection = local_resources(tmp_path, jobs=4)["inspection"]
    assert inspection.workers_for(captures) == workers
