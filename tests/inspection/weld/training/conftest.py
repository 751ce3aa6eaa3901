"""Fixtures of the training-data tests: the scene of :mod:`scene`."""

from __future__ import annotations

import pytest

from inspection.weld.training import rectified_roi
from tests.inspection.weld.training.scene import SEAM, make_camera, scene_surface


@pytest.fixture(scope="session")
def surface():
    return scene_surface()


@pytest.fixture(scope="session")
def cameras():
    return {"top": make_camera("top", 15.0), "edge": make_camera("edge", 55.0)}


@pytest.fixture(scope="session")
def rois(cameras):
    return {n: rectified_roi(c, [SEAM], widths_mm=[2.5], margin_mm=8.0) for n, c in cameras.items()}
