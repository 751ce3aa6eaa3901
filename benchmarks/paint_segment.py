"""Speed of the per-segment paint core on one core (issue 2, section 6).

Times :func:`inspection.paint.inspect_segment` from the N decoded arrays to the defect
list, single-threaded, as the median of repeated runs, per stage (the same stage functions
``inspect_segment`` runs, timed one by one), and beside it, in the same run, a plain numpy
least-squares phase computation on the same images as the reference floor.

Usage::

    .venv/bin/python benchmarks/paint_segment.py                 # 2048x1536, 7 x 2pi/7
    .venv/bin/python benchmarks/paint_segment.py --size 1024x768 --repeat 30
    .venv/bin/python benchmarks/paint_segment.py --set whitened_tier=false   # A/B a setting

The images are synthetic fringes with a few defects (or, when the project's simulator
``inspection.simulate.paint`` is installed and ``--simulated`` is given, one simulated
segment). Target: <= 0.05 s per 2048x1536 segment on one core (the paper: 0.35 s).
"""

from __future__ import annotations

import os

# Single thread everywhere, before numpy / OpenCV / torch are imported.
for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "NUMEXPR_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from inspection.paint import PaintConfig, inspect_segment  # noqa: E402
from inspection.paint.segment import SEGMENT_STAGES, finish_segment, start_segment  # noqa: E402

cv2.setNumThreads(1)


def cpu_model() -> str:
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            for line in fh:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def synthetic_segment(
    width: int, height: int, shifts: np.ndarray, seed: int = 1
) -> list[np.ndarray]:
    """N uint8 fringe images: 24 px period (at 2048 px width), gentle curvature, 6 defects."""
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:height, 0:width].astype(np.float32)
    scale = width / 2048.0
    period = 24.0 * scale
    phi = (
        2 * np.pi * x / period
        + 0.8 * ((x / width - 0.5) ** 2 + (y / height - 0.5) ** 2) * 2 * np.pi
    )
    for _ in range(6):
        cx, cy = rng.uniform(0.1, 0.9) * width, rng.uniform(0.1, 0.9) * height
        s = rng.uniform(2.0, 10.0) * scale
        g = np.exp(-((x - cx) ** 2 + (y - cy) ** 2) / (2 * s * s))
        phi += rng.uniform(0.2, 0.8) * (-(x - cx) / s) * g
    region = ((x - width / 2) / (0.47 * width)) ** 2 + ((y - height / 2) / (0.47 * height)) ** 2 < 1
    a = np.where(region, 90.0, 10.0)
    b = np.where(region, 70.0, 0.0)
    out = []
    for d in shifts:
        i = a + b * np.cos(phi + d) + rng.normal(0, 1.5, phi.shape)
        out.append(np.clip(np.round(i), 0, 255).astype(np.uint8))
    return out


def numpy_reference_phase(images: list[np.ndarray], shifts: np.ndarray) -> np.ndarray:
    """Reference floor: plain numpy least squares (float32 stack, two dot products, atan2)."""
    stack = np.stack(images).astype(np.float32)
    design = np.stack([np.ones_like(shifts), np.cos(shifts), -np.sin(shifts)], axis=1)
    weights = np.linalg.pinv(design).astype(np.float32)
    c = np.tensordot(weights[1], stack, axes=1)
    s = np.tensordot(weights[2], stack, axes=1)
    return np.arctan2(s, c)


def median_time(fn, repeat: int) -> tuple[float, float]:
    """Median wall-clock and median process-CPU seconds of ``fn()`` over ``repeat`` runs.

    Everything runs on one thread, so the CPU time is the work itself; on a shared machine
    it is the steadier of the two (waiting for a core does not count).
    """
    wall, cpu = [], []
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return statistics.median(wall), statistics.median(cpu)


def staged_times(images, shifts, axis, config, repeat: int) -> dict[str, tuple[float, float]]:
    names = [name for name, _ in SEGMENT_STAGES] + ["checks + finish"]
    wall: dict[str, list[float]] = {n: [] for n in names}
    cpu: dict[str, list[float]] = {n: [] for n in names}

    def clock() -> tuple[float, float]:
        return time.perf_counter(), time.process_time()

    for _ in range(repeat):
        t0 = clock()
        wk = start_segment(images, shifts, axis, config)
        t1 = clock()
        extra = (t1[0] - t0[0], t1[1] - t0[1])
        for name, stage in SEGMENT_STAGES:
            t0 = clock()
            stage(wk)
            t1 = clock()
            wall[name].append(t1[0] - t0[0])
            cpu[name].append(t1[1] - t0[1])
        t0 = clock()
        finish_segment(wk)
        t1 = clock()
        wall["checks + finish"].append(extra[0] + t1[0] - t0[0])
        cpu["checks + finish"].append(extra[1] + t1[1] - t0[1])
    return {n: (statistics.median(wall[n]), statistics.median(cpu[n])) for n in names}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--size", default="2048x1536", help="WxH of the segment images")
    ap.add_argument("--repeat", type=int, default=15)
    ap.add_argument("--steps", type=int, default=7, help="number of phase steps (2 pi / N each)")
    ap.add_argument("--simulated", action="store_true", help="use one simulated segment")
    ap.add_argument(
        "--set",
        action="append",
        default=[],
        help="override a PaintConfig field in every configuration timed: key=value (JSON)",
    )
    args = ap.parse_args()
    overrides = {}
    for item in args.set:
        key, value = item.split("=", 1)
        overrides[key.strip()] = json.loads(value)
    width, height = (int(v) for v in args.size.lower().split("x"))
    shifts = 2 * np.pi * np.arange(args.steps) / args.steps
    axis = "x"
    if args.simulated:
        from inspection.simulate.paint import simulate_part

        part = simulate_part(
            np.random.default_rng(7),
            part_id="BENCH",
            colour="black",
            size=(width, height),
            n_segments=1,
            schedule="7x2pi/7",
        )
        images, shifts, axis = part.segments[0].images, np.asarray(part.shifts_rad), part.axis
    else:
        images = synthetic_segment(width, height, shifts)

    print(
        f"machine: {cpu_model()}; {os.cpu_count()} logical cores; OpenCV {cv2.__version__} "
        f"({cv2.getNumThreads()} thread), numpy {np.__version__}"
    )
    print(
        f"input: {len(images)} images {width}x{height} {images[0].dtype}; median of {args.repeat} runs"
    )
    try:
        load = os.getloadavg()[0]
        print(
            f"load average (1 min): {load:.2f} on {os.cpu_count()} cores"
            + ("  -- shared machine: trust the CPU-time column" if load > 1.5 else "")
        )
    except OSError:
        pass
    floor_wall, floor_cpu = median_time(
        lambda: numpy_reference_phase(images, shifts), max(3, args.repeat // 3)
    )
    print(
        f"reference floor (plain numpy least-squares phase only): wall {floor_wall * 1e3:7.1f} ms, "
        f"cpu {floor_cpu * 1e3:7.1f} ms"
    )
    base = PaintConfig(**overrides)
    if overrides:
        print(f"overrides: {overrides}")
    configs = {"default config": base}
    scale = width / 1024.0
    if abs(scale - 1.0) > 1e-9:
        configs[f"PaintConfig().scaled({scale:g}) (same physical scales)"] = base.scaled(scale)
    if abs(scale - round(scale)) < 1e-9 and round(scale) > 1:
        configs[f"PaintConfig(binning={round(scale)}) (same physical scales, binned)"] = (
            dataclasses.replace(base, binning=round(scale))
        )
    for label, cfg in configs.items():
        inspect_segment(images, shifts, axis, cfg)  # warm-up (allocations, OpenCV dispatch)
        wall, cpu = median_time(
            lambda cfg=cfg: inspect_segment(images, shifts, axis, cfg), args.repeat
        )
        n = len(inspect_segment(images, shifts, axis, cfg).defects)
        print(
            f"\ninspect_segment, {label}: wall {wall * 1e3:7.1f} ms, cpu {cpu * 1e3:7.1f} ms "
            f"({n} defects; numpy phase floor / cpu = {floor_cpu / cpu:.2f})"
        )
        print(f"  {'stage':<24s} {'wall ms':>8s} {'cpu ms':>8s}")
        for name, (tw, tc) in staged_times(images, shifts, axis, cfg, args.repeat).items():
            print(f"  {name:<24s} {tw * 1e3:8.1f} {tc * 1e3:8.1f}")


if __name__ == "__main__":
    main()
