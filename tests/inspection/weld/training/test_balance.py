"""How many synthetic captures reach the defective-share target."""

from __future__ import annotations

import numpy as np
import pytest

from inspection.weld.training import choose_hosts, synthetic_capture_count


def test_paper_imbalance_to_seventy_thirty():
    # 81 / 19 (the paper's raw split) -> 70 / 30
    n = synthetic_capture_count(100, 19, 0.30)
    assert (19 + n) / (100 + n) >= 0.30
    assert (19 + n - 1) / (100 + n - 1) < 0.30
    assert n == 16


def test_no_synthetic_when_the_share_is_reached_or_no_clean_capture():
    assert synthetic_capture_count(100, 55, 0.30) == 0
    assert synthetic_capture_count(10, 10, 0.9) == 0
    assert synthetic_capture_count(0, 0, 0.3) == 0
    with pytest.raises(ValueError, match="target_share"):
        synthetic_capture_count(10, 1, 1.0)
    with pytest.raises(ValueError, match="n_defective"):
        synthetic_capture_count(10, 11, 0.3)


def test_hosts_use_every_clean_capture_before_repeating():
    rng = np.random.default_rng(0)
    hosts = choose_hosts([3, 5, 7], 7, rng)
    assert len(hosts) == 7
    assert sorted(hosts[:3]) == [3, 5, 7] and sorted(hosts[3:6]) == [3, 5, 7]
    assert len(choose_hosts([1], 0, rng)) == 0
    with pytest.raises(ValueError, match="no clean capture"):
        choose_hosts([], 2, rng)
