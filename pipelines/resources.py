"""Resources: the archive, the warehouse, the inspection in use, the quality floors and the
data folder the pipeline writes for people and tools.

Each is a small :class:`dagster.ConfigurableResource` whose fields are plain strings and
numbers, so a deployment sets them from :class:`dagster.EnvVar` (see
``pipelines/definitions.py`` and ``docs/pipeline.md``); nothing here reads the
environment itself. The archive and the warehouse are folders: the ``local`` and ``prod``
deployments differ only in where those folders are, so one implementation serves both.
"""

import hashlib
from datetime import datetime
from pathlib import Path
from typing import Literal

import dagster as dg

from inspection.io.archive import Archive
from linesight import __version__
from linesight.inspectors import InspectionContext
from linesight.runner import default_jobs
from linesight.settings import InspectionSettings, config_hash, load_settings
from warehouse import InspectionVersion, Warehouse

__all__ = [
    "ArchiveResource",
    "InspectionResource",
    "OutputsResource",
    "QualityFloors",
    "WarehouseResource",
]


class ArchiveResource(dg.ConfigurableResource):
    """The capture archive (archive-v1) the pipeline reads; never written."""

    root: str

    def open(self) -> Archive:
        """The archive; :class:`inspection.io.archive.ArchiveError` when it cannot be read."""
        return Archive(Path(self.root))

    def complete_captures(self, days: list[str] | None = None) -> dict[str, list[str]]:
        """Day -> sorted capture folders (relative paths) that hold ``capture.json``.

        archive-v1: a capture is complete once its ``capture.json`` exists (writers write
        it last); incomplete folders are left out. Only the existence of the file is
        checked, so this is cheap enough for a sensor.
        """
        out: dict[str, list[str]] = {}
        for ref in self.open().capture_refs(days=days):
            if (ref.folder / "capture.json").is_file():
                out.setdefault(ref.day, []).append(ref.path)
        return {d: sorted(v) for d, v in sorted(out.items())}


class WarehouseResource(dg.ConfigurableResource):
    """The linesight warehouse (Parquet dataset + DuckDB views), see ``docs/warehouse.md``."""

    root: str
    db_path: str = ""

    def open(self) -> Warehouse:
        """A new :class:`warehouse.Warehouse` (give each thread its own)."""
        return Warehouse(Path(self.root), db_path=Path(self.db_path) if self.db_path else None)


class InspectionResource(dg.ConfigurableResource):
    """The inspection in use: settings file, weld model, weld segmentation, workers.

    Together with the linesight code version these make the *inspection version* of every
    slice written (:meth:`version`). A backfill with another settings file or model writes
    new slices beside the old ones; the warehouse keeps both.
    """

    settings_path: str = ""
    """TOML/JSON settings (``linesight.settings``); empty: the documented defaults."""
    model_path: str = ""
    """Weld network checkpoint; empty: the packaged default."""
    segmentation: Literal["model", "oracle"] = "model"
    """Weld masks from the network, or from ``labels/`` (evaluating later stages only)."""
    jobs: int = 0
    """Worker processes for inspecting a partition; 0: all cores of the machine."""
    min_captures_per_worker: int = 4
    """A worker process costs seconds to start (it imports OpenCV, torch, trimesh): a
    partition gets one worker per this many captures, up to ``jobs``."""

    def settings(self) -> InspectionSettings:
        """The settings; :class:`linesight.settings.SettingsError` names a bad file."""
        return load_settings(Path(self.settings_path) if self.settings_path else None)

    def workers(self) -> int:
        """Most worker processes to use (all cores when ``jobs`` is 0)."""
        return self.jobs if self.jobs > 0 else default_jobs()

    def workers_for(self, n_captures: int) -> int:
        """Worker processes for a partition of ``n_captures``: all cores for a full day of
        production, one process for a handful of captures (start-up would dominate)."""
        per_worker = max(1, self.min_captures_per_worker)
        return max(1, min(self.workers(), n_captures // per_worker))

    def model_sha256(self) -> str | None:
        """SHA-256 of the weld model file, or None for the packaged default."""
        if not self.model_path:
            return None
        digest = hashlib.sha256()
        try:
            with open(self.model_path, "rb") as fh:
                for block in iter(lambda: fh.read(1 << 20), b""):
                    digest.update(block)
        except OSError as exc:
            raise FileNotFoundError(
                f"inspection.model_path {self.model_path}: cannot read the weld model "
                f"({exc.strerror or exc})"
            ) from None
        return digest.hexdigest()

    def config_hash(self, settings: InspectionSettings | None = None) -> str:
        """Hash of everything configurable: settings, segmentation mode, model file."""
        settings = settings or self.settings()
        return config_hash(
            {
                "settings": settings.to_dict(),
                "segmentation": self.segmentation,
                "model_sha256": self.model_sha256(),
            }
        )

    def context(
        self, inspected_at: datetime, settings: InspectionSettings | None = None
    ) -> InspectionContext:
        """The :class:`linesight.inspectors.InspectionContext` of a run."""
        return InspectionContext(
            settings=settings or self.settings(),
            inspected_at=inspected_at,
            segmentation=self.segmentation,
            model_path=Path(self.model_path) if self.model_path else None,
        )

    def expected_model_version(self, kind: str, settings: InspectionSettings) -> str:
        """The ``model_version`` the inspector of ``kind`` writes with these settings.

        Used to name the version of a slice that holds no decision (every capture of the
        station failed); otherwise the decisions' own ``model_version`` is used.
        """
        if kind == "deflectometry":
            return settings.paint_model_version()
        if kind == "dual_view_weld":
            tag = (
                "oracle"
                if self.segmentation == "oracle"
                else (Path(self.model_path).stem if self.model_path else "default")
            )
            return settings.weld_model_version(tag)
        return f"no-inspector-{__version__}"

    def version(self, model_version: str, settings: InspectionSettings) -> InspectionVersion:
        """The inspection version of results made with ``model_version`` and this resource."""
        return InspectionVersion(
            model_version=model_version,
            config_hash=self.config_hash(settings),
            code_version=__version__,
        )


class QualityFloors(dg.ConfigurableResource):
    """Lowest acceptable pooled recall and precision per station where labels exist."""

    min_recall: float = 0.5
    min_precision: float = 0.5


class OutputsResource(dg.ConfigurableResource):
    """The data folder the pipeline writes for people and tools.

    ``<root>/dashboards/`` the static site, ``<root>/selection/<day>/`` the labelling
    manifests, ``<root>/objects/`` the values handed from one asset to the next.
    """

    root: str

    @property
    def dashboards_dir(self) -> Path:
        return Path(self.root) / "dashboards"

    @property
    def selection_dir(self) -> Path:
        return Path(self.root) / "selection"

    @property
    def objects_dir(self) -> Path:
        return Path(self.root) / "objects"
