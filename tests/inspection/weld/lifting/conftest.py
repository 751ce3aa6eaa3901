"""Fixtures of the lifting tests: the synthetic scene of :mod:`scene`."""

from __future__ import annotations

import numpy as np
import pytest

from inspection.weld.camera import Camera
from inspection.weld.lifting import CadSurface
from inspection.weld.lifting.raycast import CadSeam
from tests.inspection.weld.lifting.scene import BOX, box_surface, make_camera


@pytest.fixture(scope="session")
def surface() -> CadSurface:
    return box_surface()


@pytest.fixture(scope="session")
def cameras() -> dict[str, Camera]:
    return {"top": make_camera("top", 15.0), "edge": make_camera("edge", 75.0)}


@pytest.fixture(scope="session")
def seam_surface() -> CadSurface:
    seam = np.array([[54.0, 14.0 - s, BOX[2]] for s in np.arange(0.0, 14.0 + 1e-9, 0.5)])
    seam = np.vstack([seam, [[54.0, 0.0, BOX[2] - s] for s in np.arange(0.5, 10.0 + 1e-9, 0.5)]])
    return box_surface(seams=[CadSeam("S1", seam, 2.5)])
