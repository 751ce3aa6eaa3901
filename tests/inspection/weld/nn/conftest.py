"""One torch thread for the network tests.

The models here are tiny; on a shared CPU (or under pytest-xdist) OpenMP threads compete
with other processes and make steps up to 10x slower than a single thread.
"""

from __future__ import annotations

import pytest
import torch


@pytest.fixture(autouse=True, scope="package")
def _one_torch_thread():
    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(previous)
