"""Scan speed on a large archive (slow test; also a benchmark script).

Builds an archive of N paint captures whose images are hard links to one template
capture's images (so building is cheap and the reader still opens every file), then times
``Archive(root).scan()`` with header checks. Run as a script to measure other sizes::

    .venv/bin/python tests/inspection/io/test_archive_scale.py --captures 10000 --segments 2
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import pytest

if __package__ in (None, ""):  # run as a script: make ``tests`` importable
    sys.path.insert(0, str(Path(__file__).resolve().parents[3]))

from inspection.io.archive import Archive, Capture  # noqa: E402
from tests.archive_builder import ArchiveBuilder, read_json, write_json  # noqa: E402


def build_scale_archive(root: Path, captures: int, segments: int, n_shifts: int = 7) -> Path:
    """An archive of ``captures`` paint captures over 10 days (images hard-linked)."""
    b = ArchiveBuilder(root).paint_station("paint-01")
    template = b.paint_capture("T-0", day="2026-12-01", n_shifts=n_shifts, segments=segments)
    meta = read_json(template / "capture.json")
    images = [(seg["images"], template) for seg in meta["segments"]]
    for i in range(1, captures):
        day = f"2026-12-{1 + i % 10:02d}"
        cid = f"BMP-{i:06d}"
        folder = b.capture_dir(day, "paint-01", cid)
        for names, src in images:
            for name in names:
                (folder / name).parent.mkdir(parents=True, exist_ok=True)
                os.link(src / name, folder / name)
        write_json(
            folder / "capture.json",
            dict(meta, capture_id=cid, part_id=cid, captured_at=f"{day}T08:00:00Z"),
        )
    return b.root


def time_scan(root: Path, *, check_images: bool = True) -> tuple[float, int]:
    t0 = time.perf_counter()
    n = sum(isinstance(c, Capture) for c in Archive(root).scan(check_images=check_images))
    return time.perf_counter() - t0, n


@pytest.mark.slow
def test_scanning_10000_captures_is_quick(tmp_path):
    root = build_scale_archive(tmp_path / "big", captures=10_000, segments=2)
    seconds, n = time_scan(root)
    assert n == 10_000
    print(f"\nscan of 10,000 captures x 14 images (headers checked): {seconds:.1f} s")
    assert seconds < 120  # generous: a shared 2-core machine; typical figures in docs/archive.md


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--captures", type=int, default=10_000)
    parser.add_argument("--segments", type=int, default=2)
    parser.add_argument("--shifts", type=int, default=7)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        root = build_scale_archive(Path(tmp) / "big", args.captures, args.segments, args.shifts)
        print(f"built {args.captures} captures in {time.perf_counter() - t0:.1f} s")
        for check in (False, True):
            seconds, n = time_scan(root, check_images=check)
            per = 1e3 * seconds / max(n, 1)
            print(
                f"scan check_images={check}: {n} valid captures in {seconds:.2f} s ({per:.2f} ms each)"
            )


if __name__ == "__main__":
    main()
