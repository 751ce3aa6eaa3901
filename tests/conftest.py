"""Shared fixtures: tiny archive-v1 archives written by :mod:`tests.archive_builder`.

- ``archive_builder``: an empty archive (``archive.json`` only) in a temporary folder.
- ``paint_archive``: one deflectometry station ``paint-01`` with three complete captures
  (two on 2026-12-01, one on 2026-12-02; 7 shifts, 2 segments, 32x24 px, 8 bit) and labels
  for the first.
- ``weld_archive``: one dual-view weld station ``weld-01`` (cameras ``top``, ``edge``,
  32x24 px, a calibration and a box CAD model) with two captures on 2026-12-01 and labels
  (with masks) for the first.

The three are separate archives (folders ``archive``, ``paint_archive``, ``weld_archive``
under ``tmp_path``), so one test can use several. Each fixture returns the :class:`~tests.archive_builder.ArchiveBuilder`; ``.root`` is the
archive folder and ``.captures`` the capture folders in build order.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.archive_builder import ArchiveBuilder


@pytest.fixture
def archive_builder(tmp_path: Path) -> ArchiveBuilder:
    return ArchiveBuilder(tmp_path / "archive")


@pytest.fixture
def paint_archive(tmp_path: Path) -> ArchiveBuilder:
    b = ArchiveBuilder(tmp_path / "paint_archive").paint_station("paint-01")
    first = b.paint_capture(day="2026-12-01", time="08:15:02")
    b.paint_capture(day="2026-12-01", time="09:30:00", colour="white", bit_depth=16)
    b.paint_capture(day="2026-12-02", time="07:00:00")
    b.paint_labels(first)
    return b


@pytest.fixture
def weld_archive(tmp_path: Path) -> ArchiveBuilder:
    b = ArchiveBuilder(tmp_path / "weld_archive").weld_station("weld-01")
    first = b.weld_capture(day="2026-12-01", time="10:12:33")
    b.weld_capture(day="2026-12-01", time="11:00:00")
    b.weld_labels(first)
    return b
