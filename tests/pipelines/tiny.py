"""The tiny simulated archive the pipeline tests run on (shared by conftest and tests)."""

import shutil
from datetime import date
from pathlib import Path

from linesight.simulation.paint import simulate_paint_archive

#: 4 bumpers over 2 days, 4 segments of 240x180 px (about 2 s to write).
SIM = {"parts": 4, "seed": 1, "size": (240, 180), "n_segments": 4, "days": 2}
DAYS = ("2026-12-01", "2026-12-02")
STATION = "paint-01"
UNLABELLED = "BMP-000002-203858"
"""A capture of the first day whose labels the fixtures hold out, so that it can be selected."""


def simulate(root: Path) -> Path:
    simulate_paint_archive(root, start=date(2026, 12, 1), **SIM)
    return root


def make_data_dir(folder: Path, archive: Path) -> Path:
    """``folder/data`` holding a copy of ``archive``, the labels of :data:`UNLABELLED` held out."""
    data = folder / "data"
    shutil.copytree(archive, data / "archive")
    shutil.rmtree(data / "archive" / "labels" / DAYS[0] / STATION / UNLABELLED)
    return data
