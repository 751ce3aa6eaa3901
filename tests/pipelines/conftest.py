"""Fixtures of the pipeline tests: a tiny simulated paint archive and data folders."""

from pathlib import Path

import pytest

from tests.pipelines.tiny import make_data_dir, simulate


@pytest.fixture(scope="session")
def paint_sim(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return simulate(tmp_path_factory.mktemp("paint_sim") / "archive")


@pytest.fixture
def data_dir(tmp_path: Path, paint_sim: Path) -> Path:
    """A data folder holding a copy of the tiny archive, one capture's labels held out."""
    return make_data_dir(tmp_path, paint_sim)
