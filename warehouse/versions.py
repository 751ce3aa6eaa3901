"""Inspection versions, runs and the slice keys of the warehouse.

An *inspection version* is what makes two inspections of the same capture comparable or
not: the model version, the configuration (by hash) and the code version. Its short hash
names the ``version=`` folder of every version-level slice.
"""

from __future__ import annotations

import hashlib
import re
from dataclasses import dataclass
from datetime import UTC, date, datetime
from typing import Literal

__all__ = ["InspectionVersion", "Run", "parse_day", "check_station", "check_chart", "version_key"]

_STATION = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$")
_CHART = re.compile(r"^[a-z0-9][a-z0-9_-]{0,31}$")
_SHORT = re.compile(r"^[0-9a-f]{12}$")


@dataclass(frozen=True)
class InspectionVersion:
    """Model + configuration + code that produced a set of results.

    Parameters
    ----------
    model_version : str
        The ``model_version`` written in every record and decision.
    config_hash : str
        A hash of the inspection configuration (acceptance rules, thresholds, ...).
    code_version : str
        The linesight version (package version or git commit).
    """

    model_version: str
    config_hash: str
    code_version: str

    def __post_init__(self) -> None:
        for name in ("model_version", "config_hash", "code_version"):
            value = getattr(self, name)
            if not isinstance(value, str) or not value:
                raise ValueError(
                    f"InspectionVersion.{name} must be a non-empty string, got {value!r}"
                )

    @property
    def short_hash(self) -> str:
        """12 hex digits of SHA-256 over the three parts; the ``version=`` folder name."""
        text = f"{self.model_version}\x1f{self.config_hash}\x1f{self.code_version}"
        return hashlib.sha256(text.encode()).hexdigest()[:12]


def version_key(version: InspectionVersion | str) -> str:
    """The short hash of ``version`` (an :class:`InspectionVersion` or a short hash)."""
    if isinstance(version, InspectionVersion):
        return version.short_hash
    if isinstance(version, str) and _SHORT.match(version):
        return version
    raise ValueError(
        f"version must be an InspectionVersion or its 12-hex short hash, got {version!r}"
    )


@dataclass(frozen=True)
class Run:
    """One inspection run (one ``linesight inspect`` call may cover many slices).

    ``started_at`` / ``finished_at`` are zone-aware datetimes or ISO 8601 strings with a
    zone (``2026-12-02T01:00:00Z``).
    """

    run_id: str
    started_at: datetime | str
    finished_at: datetime | str | None = None
    status: Literal["succeeded", "partial", "failed"] = "succeeded"

    def __post_init__(self) -> None:
        if not isinstance(self.run_id, str) or not self.run_id:
            raise ValueError(f"Run.run_id must be a non-empty string, got {self.run_id!r}")


def parse_day(day: date | str) -> date:
    """A slice day from a :class:`datetime.date` or ``"YYYY-MM-DD"``."""
    if isinstance(day, datetime):
        raise ValueError(f"day must be a date, not a datetime ({day!r})")
    if isinstance(day, date):
        return day
    if isinstance(day, str) and re.fullmatch(r"\d{4}-\d{2}-\d{2}", day):
        try:
            return date.fromisoformat(day)
        except ValueError:
            pass
    raise ValueError(f"day must be a date or 'YYYY-MM-DD', got {day!r}")


def check_station(station: str) -> str:
    """Station ids name folders: letters, digits, '.', '_', '-' (not first), <= 64 chars."""
    if not isinstance(station, str) or not _STATION.match(station):
        raise ValueError(
            f"station id {station!r} cannot name a partition folder: use letters, digits, "
            "'.', '_' or '-' (starting with a letter or digit), at most 64 characters"
        )
    return station


def check_chart(chart: str) -> str:
    """SPC chart names name folders: lower-case letters, digits, '_' and '-'."""
    if not isinstance(chart, str) or not _CHART.match(chart):
        raise ValueError(
            f"chart name {chart!r} cannot name a partition folder: use lower-case letters, "
            "digits, '_' or '-', at most 32 characters (e.g. 'p', 'xbar-r')"
        )
    return chart


def utc_now() -> datetime:
    """The current time, UTC (the warehouse is an I/O edge; cores never read the clock)."""
    return datetime.now(UTC)
