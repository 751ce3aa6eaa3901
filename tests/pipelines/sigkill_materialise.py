"""Child process of test_sigkill_materialise.py: materialises one partition, killed doing it.

    python sigkill_materialise.py DATA DAY SIGNAL_DIR [--pause-at N:STEP]

Materialises the whole daily graph of ``DAY`` over ``DATA`` (``local_resources``, one
worker). ``--pause-at N:STEP``: when the ``N``-th slice write of the run (counted from 1)
reaches the commit step ``STEP`` of :class:`warehouse.storage.SliceStore` (``staging``,
``staged:<table>``, ``staged``, ``swapped``...), touch ``SIGNAL_DIR/reached`` and sleep
until killed. Without it the run completes and ``SIGNAL_DIR/done`` is touched.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

import dagster as dg  # noqa: E402

from pipelines.assets import DAILY_ASSETS  # noqa: E402
from pipelines.definitions import local_resources  # noqa: E402
from warehouse.storage import SliceStore  # noqa: E402


def _pause_hook(n: int, step: str, signal_dir: Path):
    seen = {"writes": 0}
    original = SliceStore._step

    def hook(self: SliceStore, name: str) -> None:
        original(self, name)
        if name == "staging":
            seen["writes"] += 1
        if seen["writes"] == n and name == step:
            (signal_dir / "reached").write_text(f"{n}:{step}\n")
            while True:
                time.sleep(1.0)

    return hook


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("data", type=Path)
    ap.add_argument("day")
    ap.add_argument("signal_dir", type=Path)
    ap.add_argument("--pause-at")
    args = ap.parse_args()
    if args.pause_at:
        n, step = args.pause_at.split(":", 1)
        SliceStore._step = _pause_hook(int(n), step, args.signal_dir)
    result = dg.materialize(
        DAILY_ASSETS,
        partition_key=args.day,
        resources=local_resources(args.data, jobs=1),
        instance=dg.DagsterInstance.ephemeral(),
    )
    if not result.success:
        return 1
    (args.signal_dir / "done").write_text("ok\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
