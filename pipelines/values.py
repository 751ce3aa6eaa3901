"""The values the assets hand to each other (one partition = one UTC capture day).

Each is a frozen dataclass of plain Python, pandas and numpy values, so the IO manager can
pickle it for the next asset; the warehouse slices written from it are the durable record
(see :mod:`pipelines.io_managers`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from datetime import datetime
from typing import Any

import numpy as np
import pandas as pd

from dashboards import Page
from inspection.io.models import PaintLabels, WeldLabels
from linesight.inspectors import CaptureOutcome
from warehouse import InspectionVersion, Run

__all__ = [
    "DayEvaluation",
    "DayInspection",
    "DayLabels",
    "DayManifest",
    "DayRecords",
    "DaySelection",
    "PrecisionRecall",
    "Site",
    "SpcChart",
    "SpcCharts",
    "StationEvaluation",
    "StationLabels",
    "StationSlice",
]


@dataclass(frozen=True)
class DayManifest:
    """Every capture folder of one day, complete or not, with its files and validity.

    Attributes
    ----------
    day : str
        Partition key, ``YYYY-MM-DD``.
    archive_root : str
        Absolute archive folder.
    captures : DataFrame
        Rows of the warehouse ``captures`` table (:func:`warehouse.capture_row`), in archive
        order (station, folder name).
    """

    day: str
    archive_root: str
    captures: pd.DataFrame

    def stations(self) -> list[str]:
        """Station ids with at least one capture folder this day, sorted."""
        return sorted(set(self.captures["station_id"]))

    def complete(self, station: str | None = None) -> pd.DataFrame:
        """The complete captures (``capture.json`` exists), of one station or all."""
        rows = self.captures[self.captures["complete"].astype(bool)]
        return rows if station is None else rows[rows["station_id"] == station]


@dataclass(frozen=True)
class StationLabels:
    """Ground truth of one station and day: labels, and labels.json files that are invalid."""

    kind: str
    labels: tuple[PaintLabels | WeldLabels, ...] = ()
    problems: tuple[Mapping[str, str], ...] = ()


@dataclass(frozen=True)
class DayLabels:
    """Ground truth of one day, per station (only stations with a labels folder)."""

    day: str
    stations: Mapping[str, StationLabels] = field(default_factory=dict)

    def labelled_ids(self) -> set[str]:
        return {lab.capture_id for s in self.stations.values() for lab in s.labels}


@dataclass(frozen=True)
class DayInspection:
    """What inspecting every complete capture of a day produced, in archive order.

    Attributes
    ----------
    day, inspected_at : str
        Partition key; the ``inspected_at`` of every record (ISO 8601 UTC).
    run : Run
        The Dagster run that inspected it (run id, start and end, status).
    outcomes : tuple of CaptureOutcome
        One per capture folder of the day (incomplete ones are errors).
    stations : mapping of str to str
        Station id -> kind (``deflectometry``, ``dual_view_weld``; ``unknown`` when its
        station.json is unusable), for every station with a capture folder.
    model_versions : mapping of str to str
        Kind -> the ``model_version`` its inspector writes with these settings (names the
        version of a station whose captures all failed).
    config_hash : str
        The inspection resource's configuration hash (settings, segmentation, model file).
    workers : int
        Worker processes used.
    """

    day: str
    inspected_at: str
    run: Run
    outcomes: tuple[CaptureOutcome, ...]
    stations: Mapping[str, str]
    model_versions: Mapping[str, str]
    config_hash: str
    workers: int


@dataclass(frozen=True)
class StationSlice:
    """One inspection slice of the warehouse: what one version found at one station."""

    station_id: str
    kind: str
    version: InspectionVersion
    records: tuple[dict[str, Any], ...]
    decisions: tuple[dict[str, Any], ...]
    errors: tuple[dict[str, str], ...]


@dataclass(frozen=True)
class DayRecords:
    """Records-v1 records, decisions and errors of a day, one slice per station.

    ``masks`` holds the predicted weld masks, capture id -> camera -> (H, W) uint8 in raw
    pixels (0 background, 1 scratch, 2 missing weld), for the evaluation.
    """

    day: str
    run: Run
    slices: Mapping[str, StationSlice]
    masks: Mapping[str, Mapping[str, np.ndarray]] = field(default_factory=dict)

    def versions(self) -> dict[str, InspectionVersion]:
        return {st: s.version for st, s in self.slices.items()}


@dataclass(frozen=True)
class StationEvaluation:
    """How one station's slice scored against its labels (rows of the evaluation group)."""

    station_id: str
    version: InspectionVersion
    captures: pd.DataFrame
    paint_matches: pd.DataFrame
    weld_matches: pd.DataFrame
    weld_truths: pd.DataFrame
    weld_views: pd.DataFrame
    summary: Mapping[str, Any]


@dataclass(frozen=True)
class DayEvaluation:
    """Evaluation of a day, per station that has labels."""

    day: str
    stations: Mapping[str, StationEvaluation] = field(default_factory=dict)


@dataclass(frozen=True)
class DaySelection:
    """Captures of a day proposed for labelling, ranked (:func:`inspection.selection.select_captures`).

    ``manifest`` has :data:`inspection.selection.MANIFEST_COLUMNS` plus ``archive_root``;
    ``versions`` the inspection version the selection was made from, per station.
    """

    day: str
    budget: int
    manifest: pd.DataFrame
    versions: Mapping[str, InspectionVersion]


@dataclass(frozen=True)
class SpcChart:
    """One control chart of one station: the ``linesight.spc/1`` document and its points.

    ``points`` has the columns of the warehouse ``spc_points`` table.
    """

    station_id: str
    version: str
    chart: str
    title: str
    result: Mapping[str, Any]
    days: tuple[str, ...]
    points: pd.DataFrame


@dataclass(frozen=True)
class SpcCharts:
    """Every control chart the pipeline keeps, and the stations skipped with the reason."""

    charts: tuple[SpcChart, ...] = ()
    skipped: Mapping[str, str] = field(default_factory=dict)


@dataclass(frozen=True)
class PrecisionRecall:
    """Paint precision / recall over all days (latest version of each day and station).

    ``by_segment`` / ``by_colour``: ``ScoreTable.to_frame()`` per station (with the Average
    rows); ``segment_colour``: ``station``, ``segment``, ``colour``, ``tp``, ``fp``, ``fn``;
    ``pooled``: ``station``, ``tp``, ``fp``, ``fn``, ``recall``, ``precision`` (NaN = NA).
    """

    by_segment: Mapping[str, pd.DataFrame]
    by_colour: Mapping[str, pd.DataFrame]
    segment_colour: pd.DataFrame
    pooled: pd.DataFrame


@dataclass(frozen=True)
class Site:
    """The dashboard pages and what the site header shows; written by the site IO manager."""

    pages: Sequence[Page]
    generated_at: datetime
    inspection_version: str
    date_range: tuple[str, str] | None
