"""linesight's Dagster definitions: assets, checks, jobs, schedule, sensor and resources.

The deployment is chosen by the environment variable ``LINESIGHT_DEPLOYMENT`` (read
through :class:`dagster.EnvVar`, like every setting; default ``local``):

``local``
    Everything under one data folder, ``LINESIGHT_DATA`` (default ``data``, relative to
    the working directory): ``archive/``, ``warehouse/``, ``dashboards/``,
    ``selection/``, ``objects/``. ``LINESIGHT_SEGMENTATION`` (``model`` / ``oracle``),
    ``LINESIGHT_SETTINGS`` and ``LINESIGHT_JOBS`` are optional. ``make demo`` uses it.
``prod``
    Each location from its own variable, resolved by Dagster when a run starts:
    ``LINESIGHT_ARCHIVE``, ``LINESIGHT_WAREHOUSE``, ``LINESIGHT_OUTPUTS``,
    ``LINESIGHT_SETTINGS`` (required), ``LINESIGHT_MODEL``, ``LINESIGHT_JOBS``
    (optional).

Browse with ``dagster dev -m pipelines.definitions`` (see ``docs/pipeline.md``).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import dagster as dg

from pipelines.assets import ALL_DAYS_ASSETS, DAILY_ASSETS
from pipelines.checks import ASSET_CHECKS
from pipelines.io_managers import SiteIOManager, WarehouseIOManager
from pipelines.jobs import all_days_job, daily_job, main_job
from pipelines.resources import (
    ArchiveResource,
    InspectionResource,
    OutputsResource,
    QualityFloors,
    WarehouseResource,
)
from pipelines.schedules import nightly_reinspection
from pipelines.sensors import new_captures_sensor

__all__ = ["DEPLOYMENTS", "build_definitions", "defs", "local_resources", "prod_resources"]


def _env_int(name: str) -> int:
    text = dg.EnvVar(name).get_value("0") or "0"
    try:
        return int(text)
    except ValueError:
        raise ValueError(f"{name}={text!r} is not a whole number") from None


def _with_io_managers(
    resources: dict[str, Any], warehouse: WarehouseResource, outputs: OutputsResource
) -> dict[str, Any]:
    return {
        **resources,
        "warehouse": warehouse,
        "outputs": outputs,
        "io_manager": WarehouseIOManager(warehouse=warehouse, outputs=outputs),
        "site_io_manager": SiteIOManager(outputs=outputs),
    }


def local_resources(
    data: str | Path = "data",
    *,
    settings_path: str | Path = "",
    model_path: str | Path = "",
    segmentation: str = "model",
    jobs: int = 0,
    min_recall: float = 0.5,
    min_precision: float = 0.5,
) -> dict[str, Any]:
    """Resources of a data folder: ``<data>/archive``, ``<data>/warehouse``, outputs in ``<data>``."""
    data = Path(data).absolute()
    return _with_io_managers(
        {
            "archive": ArchiveResource(root=str(data / "archive")),
            "inspection": InspectionResource(
                settings_path=str(settings_path),
                model_path=str(model_path),
                segmentation=segmentation,
                jobs=jobs,
            ),
            "quality_floors": QualityFloors(min_recall=min_recall, min_precision=min_precision),
        },
        WarehouseResource(root=str(data / "warehouse")),
        OutputsResource(root=str(data)),
    )


def _local_from_env() -> dict[str, Any]:
    env = dg.EnvVar
    return local_resources(
        env("LINESIGHT_DATA").get_value("data") or "data",
        settings_path=env("LINESIGHT_SETTINGS").get_value("") or "",
        segmentation=env("LINESIGHT_SEGMENTATION").get_value("model") or "model",
        jobs=_env_int("LINESIGHT_JOBS"),
    )


def prod_resources() -> dict[str, Any]:
    """Resources of a plant deployment; every location from an environment variable."""
    env = dg.EnvVar
    return _with_io_managers(
        {
            "archive": ArchiveResource(root=env("LINESIGHT_ARCHIVE")),
            "inspection": InspectionResource(
                settings_path=env("LINESIGHT_SETTINGS"),
                model_path=env("LINESIGHT_MODEL").get_value("") or "",
                jobs=_env_int("LINESIGHT_JOBS"),
            ),
            "quality_floors": QualityFloors(),
        },
        WarehouseResource(root=env("LINESIGHT_WAREHOUSE")),
        OutputsResource(root=env("LINESIGHT_OUTPUTS")),
    )


DEPLOYMENTS: Mapping[str, Callable[[], dict[str, Any]]] = {
    "local": _local_from_env,
    "prod": prod_resources,
}
"""Deployment name -> its resources."""


def build_definitions(resources: Mapping[str, Any]) -> dg.Definitions:
    """The definitions with the given resources (tests pass temporary folders)."""
    return dg.Definitions(
        assets=[*DAILY_ASSETS, *ALL_DAYS_ASSETS],
        asset_checks=ASSET_CHECKS,
        jobs=[main_job, daily_job, all_days_job],
        schedules=[nightly_reinspection],
        sensors=[new_captures_sensor],
        resources=dict(resources),
    )


def _deployment() -> str:
    name = dg.EnvVar("LINESIGHT_DEPLOYMENT").get_value("local") or "local"
    if name not in DEPLOYMENTS:
        raise ValueError(
            f"LINESIGHT_DEPLOYMENT={name!r} is not a deployment; valid: {sorted(DEPLOYMENTS)}"
        )
    return name


defs = build_definitions(DEPLOYMENTS[_deployment()]())
