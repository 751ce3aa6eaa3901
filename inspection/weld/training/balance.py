"""Class balance of the training set: how many synthetic defective captures to add.

The weld paper (Sec. 5, Table 4) injects synthetic defects into a subset of the clean
images until the non-defective / defective split is "a modest 70-30 %" (from 81/19), and
keeps every annotated real image. Here the unit is the capture (one view pair, since a
synthetic defect is drawn into both views at once): each synthetic capture is a copy of a
clean real capture with CAD-anchored defects painted in; the real one stays.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

__all__ = ["DEFAULT_DEFECTIVE_SHARE", "choose_hosts", "synthetic_capture_count"]

#: The paper's balance after augmentation: about 30 % defective.
DEFAULT_DEFECTIVE_SHARE = 0.30


def synthetic_capture_count(n_captures: int, n_defective: int, target_share: float) -> int:
    """Synthetic defective captures to add so that the defective share reaches the target.

    Adding ``n`` defective captures to ``N`` captures of which ``D`` are defective gives the
    share ``(D + n) / (N + n)``; the smallest ``n`` with share >= ``t`` is
    ``ceil((t N - D) / (1 - t))`` (0 when the share is already reached).

    Parameters
    ----------
    n_captures : int
        Real captures in the training set (``N >= 0``).
    n_defective : int
        Of which defective (``0 <= D <= N``).
    target_share : float in [0, 1)
        Wanted defective share after augmentation (0.30 in the paper).

    Returns
    -------
    int
        0 also when there is no clean capture to host a defect.
    """
    if not 0 <= n_defective <= n_captures:
        raise ValueError(f"need 0 <= n_defective <= n_captures, got {n_defective}, {n_captures}")
    if not 0.0 <= target_share < 1.0:
        raise ValueError(f"target_share must be in [0, 1), got {target_share}")
    if n_captures == n_defective:
        return 0
    need = (target_share * n_captures - n_defective) / (1.0 - target_share)
    return max(0, math.ceil(need - 1e-9))


def choose_hosts(clean: Sequence[int], count: int, rng: np.random.Generator) -> np.ndarray:
    """Which clean captures host the synthetic defects.

    Every clean capture is used once (in random order) before any is used again, so the
    synthetic set spreads over all clean backgrounds.

    Parameters
    ----------
    clean : sequence of int
        Indices of the clean (defect-free) captures.
    count : int
    rng : numpy.random.Generator

    Returns
    -------
    ndarray of shape (count,), int64
    """
    clean = np.asarray(clean, dtype=np.int64)
    if count < 0:
        raise ValueError(f"count must be >= 0, got {count}")
    if count and len(clean) == 0:
        raise ValueError("no clean capture to host synthetic defects")
    rounds = [rng.permutation(clean) for _ in range(-(-count // max(1, len(clean))))]
    return np.concatenate(rounds)[:count] if rounds else np.zeros(0, dtype=np.int64)
