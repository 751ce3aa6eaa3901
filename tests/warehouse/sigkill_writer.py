"""Child process of test_sigkill.py: writes one inspection slice and gets killed doing it.

    python sigkill_writer.py ROOT SIGNAL_DIR --generation G [--pause-at STEP] [--loop]
                             [--fallback]

``--pause-at STEP``: at that commit step, touch ``SIGNAL_DIR/reached`` and sleep (the test
kills the process there). ``--loop``: write generations G, G+1, G+2, ... until killed
(the test kills it after a random delay). ``SIGNAL_DIR/ready`` is touched once imports and
data are ready.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import pyarrow as pa

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from warehouse import InspectionVersion, Run, Warehouse  # noqa: E402

DAY = "2026-12-01"
STATION = "paint-01"
VERSION = InspectionVersion("model-a", "cfg-1", "0.1.0")
SIZES = (1500, 1000)  # records per generation parity: tells the generations apart


def slice_data(generation: int) -> tuple[pa.Table, pa.Table]:
    """The records and decisions of one generation (record ids say which one)."""
    n = SIZES[generation % 2]
    n_caps = n // 2
    cap = [f"BMP-{i:06d}-1" for i in range(n_caps)]
    owner = [i % n_caps for i in range(n)]
    records = pa.table(
        {
            "record_id": [f"d-g{generation}-{i:06d}" for i in range(n)],
            "capture_id": [cap[o] for o in owner],
            "part_id": [cap[o][:10] for o in owner],
            "station_id": [STATION] * n,
            "kind": ["deflectometry"] * n,
            "class": ["surface_defect"] * n,
            "confidence": [0.5] * n,
            "model_version": [VERSION.model_version] * n,
            "inspected_at": pa.array(["2026-12-02T01:00:00Z"] * n).cast(
                pa.timestamp("us", tz="UTC")
            ),
            "part_uv_mm": [[float(i), 1.0] for i in range(n)],
            "area_mm2": [1.0] * n,
            "observations": [
                [{"segment": 1, "centroid_px": [1.0, 2.0], "bbox_px": [0, 0, 3, 3], "area_px": 9}]
            ]
            * n,
        }
    )
    decisions = pa.table(
        {
            "capture_id": cap,
            "part_id": [c[:10] for c in cap],
            "station_id": [STATION] * n_caps,
            "decision": ["NOK"] * n_caps,
            "n_defects": [2] * n_caps,
            "reasons": [["surface_defect"]] * n_caps,
            "model_version": [VERSION.model_version] * n_caps,
            "processing_s": [1.0] * n_caps,
        }
    )
    return records, decisions


def write(wh: Warehouse, generation: int) -> None:
    records, decisions = slice_data(generation)
    run = Run(f"run-g{generation}", "2026-12-02T00:00:00Z", "2026-12-02T02:00:00Z")
    wh.write_inspection_slice(DAY, STATION, VERSION, run, records, decisions)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("root", type=Path)
    ap.add_argument("signal_dir", type=Path)
    ap.add_argument("--generation", type=int, required=True)
    ap.add_argument("--pause-at", default=None)
    ap.add_argument("--loop", action="store_true")
    ap.add_argument("--fallback", action="store_true")
    args = ap.parse_args()

    def on_step(step: str) -> None:
        if step == args.pause_at:
            (args.signal_dir / "reached").touch()
            time.sleep(120)

    wh = Warehouse(args.root, exchange=False if args.fallback else None, on_step=on_step)
    slice_data(args.generation)  # warm up
    (args.signal_dir / "ready").touch()
    g = args.generation
    while True:
        write(wh, g)
        if not args.loop:
            break
        g += 1


if __name__ == "__main__":
    main()
