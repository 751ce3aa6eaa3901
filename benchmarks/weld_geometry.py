"""Speed of the weld geometry stage: masks in, records out, per module, at 2592 x 1944.

Run from the repository root::

    .venv/bin/python benchmarks/weld_geometry.py --archive data/bench/weld-4242-2592x1944
    .venv/bin/python benchmarks/weld_geometry.py --captures 6          # simulates 6 full-size captures
    .venv/bin/python benchmarks/weld_geometry.py --archive A --method baseline --repeats 7

What is timed, per capture (both views): the CAD's alignment to each view's image (grey
conversion, edge search, pose solve; hybrid with images), mask clean-up, skeletons and
chains, seam guides, rays onto the CAD (Embree), cross-view correspondence, triangulation
(Eq. 5), first-order uncertainty (Eq. 6), re-anchoring, fusion, CAD faces and the
records-v1 ``WeldRecord`` objects with their ids -- everything between the decoded masks
and images and the records. Not timed: reading the PNGs, and what happens once per CAD
and camera per process -- the Embree scene and the CAD's predicted contrast edges in each
camera (their costs are printed separately). The target is 0.5 s per module on 2 cores.
``--no-images`` times the stage from the masks alone (nominal CAD, no alignment).
Like ``linesight inspect`` (``linesight.runner``), it runs with one BLAS thread.

The figure is the median over ``--repeats`` runs of each capture; the table gives the
median and the 90th percentile over captures. Timings depend on the machine and on what
else runs on it: rerun on the target PC (the machine is printed).
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from inspection.io.archive import Archive  # noqa: E402
from inspection.weld.camera import Camera  # noqa: E402
from inspection.weld.lifting import (  # noqa: E402
    CadSurface,
    CalibrationSigma,
    LiftingSettings,
    ViewInput,
    lift_defects,
)
from inspection.weld.lifting.edges import cad_edges  # noqa: E402
from inspection.weld.lifting.pipeline import aligned_views  # noqa: E402
from linesight.simulation.weld import simulate_weld_archive  # noqa: E402
from linesight.weld_inspector import _records  # noqa: E402

FULL = (2592, 1944)


def machine() -> str:
    cpu = platform.processor() or ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover
        usable = os.cpu_count()
    load = os.getloadavg() if hasattr(os, "getloadavg") else ("?",)
    return (
        f"{platform.node()} ({platform.system()} {platform.machine()}), {cpu}, {usable} usable of "
        f"{os.cpu_count()} cores, load average {load[0]:.1f}, python {platform.python_version()}, numpy {np.__version__}"
    )


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--archive", help="a simulated full-size weld archive (default: simulate one)")
    p.add_argument(
        "--captures", type=int, default=6, help="captures to simulate when there is no archive"
    )
    p.add_argument("--seed", type=int, default=77)
    p.add_argument(
        "--max-captures", type=int, default=20, help="time at most this many defective captures"
    )
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--method", default="hybrid", choices=["hybrid", "baseline"])
    p.add_argument("--no-images", action="store_true", help="masks only: no CAD alignment")
    p.add_argument(
        "--rim-reach-mm",
        type=float,
        default=LiftingSettings.rim_reach_mm,
        help="rays past an occluding rim (docs/lifting.md); 0 times the stage without it",
    )
    args = p.parse_args(argv)
    images = args.method == "hybrid" and not args.no_images

    root = Path(args.archive or f"data/bench/weld-geometry-{args.seed}")
    if not (root / "archive.json").is_file():
        print(f"simulating {args.captures} full-size captures into {root} ...", flush=True)
        simulate_weld_archive(root, captures=args.captures, seed=args.seed, size=FULL, jobs=2)
    archive = Archive(root)
    settings = LiftingSettings(method=args.method, rim_reach_mm=args.rim_reach_mm)
    rows = []
    surfaces: dict[str, CadSurface] = {}
    for ref in archive.capture_refs():
        if len(rows) >= args.max_captures:
            break
        cap = archive.open_capture(ref)
        masks = {n: archive.label_mask(cap, n) for n in cap.cameras}
        if any(m is None for m in masks.values()):
            continue
        size = tuple(cap.calibration.cameras[cap.cameras[0]].image_size)
        if not any(m.any() for m in masks.values()):
            continue  # a clean module: nothing to lift (a few ms)
        key = cap.cad.cad_id
        if key not in surfaces:
            t0 = time.perf_counter()
            s = CadSurface.from_cad_model(cap.cad)
            _ = s.intersector
            _ = s.closest_index
            surfaces[key] = s
            print(
                f"CAD {key}: {len(s.faces)} triangles, Embree scene + closest-point index built in "
                f"{time.perf_counter() - t0:.3f} s (once per process)"
            )
        surface = surfaces[key]
        cams = {n: Camera.from_calibration(n, cap.calibration.cameras[n]) for n in cap.cameras}
        if images and len(rows) == 0:
            t0 = time.perf_counter()
            for cam in cams.values():
                cad_edges(surface, cam)
            print(
                f"CAD {key}: predicted contrast edges in {len(cams)} cameras in "
                f"{time.perf_counter() - t0:.3f} s (once per process and camera)"
            )
        views = {
            n: ViewInput(cams[n], masks[n], image=cap.view_image(n) if images else None)
            for n in cap.cameras
        }
        sigma = CalibrationSigma.from_calibration(cap.calibration)
        times, align_times, cpu_times = [], [], []
        n_rec = 0
        for _ in range(args.repeats + 1):  # the first run warms caches
            limits = threadpool_limits(limits=1, user_api="blas")  # as linesight.runner does
            t0, c0 = time.perf_counter(), time.process_time()
            defects = lift_defects(views, surface, sigma, settings)
            recs = _records(defects, cap, "bench", "2026-12-01T00:00:00Z")
            times.append(time.perf_counter() - t0)
            cpu_times.append(time.process_time() - c0)
            n_rec = len(recs)
            if images:
                t0 = time.perf_counter()
                aligned_views(views, surface, sigma, settings)
                align_times.append(time.perf_counter() - t0)
            limits.restore_original_limits()
        med = statistics.median(times[1:])
        med_align = statistics.median(align_times[1:]) if images else 0.0
        med_cpu = statistics.median(cpu_times[1:])
        px = sum(int((m > 0).sum()) for m in masks.values())
        rows.append((ref.capture_id, size, px, n_rec, med, med_align, med_cpu))
        print(
            f"{ref.capture_id}: {size[0]}x{size[1]}, {px} defect pixels, {n_rec} records, median {med:.3f} s"
            f" (CPU {med_cpu:.3f} s" + (f", alignment {med_align:.3f} s)" if images else ")"),
            flush=True,
        )
    if not rows:
        print("no labelled defective captures found")
        return 1
    t = np.array([r[4] for r in rows])
    sizes = sorted({f"{r[1][0]}x{r[1][1]}" for r in rows})
    print()
    print(
        f"geometry stage ({args.method}{', CAD aligned to the images' if images else ''}, "
        f"rim_reach_mm {settings.rim_reach_mm:g}), "
        f"{len(rows)} defective captures at {', '.join(sizes)}, median of {args.repeats} runs each:"
    )
    print(
        f"  per module: median {np.median(t):.3f} s, p90 {np.percentile(t, 90):.3f} s, max {t.max():.3f} s "
        f"(target 0.5 s on 2 cores)"
    )
    c = np.array([r[6] for r in rows])
    print(
        f"  process CPU time per module: median {np.median(c):.3f} s, "
        f"p90 {np.percentile(c, 90):.3f} s (less sensitive to other load on a shared machine)"
    )
    if images:
        a = np.array([r[5] for r in rows])
        print(
            f"  of which the alignment: median {np.median(a):.3f} s, p90 {np.percentile(a, 90):.3f} s"
        )
    print(f"machine: {machine()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
