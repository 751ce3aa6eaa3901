"""Speed of one weld module end to end: two 2592 x 1944 views, decode to record.

Stages (median over ``--repeats`` runs after one warm-up, which builds the per-process
caches: weld windows and their maps, the Embree scene, the loaded model):

    open      capture.json, calibration, CAD (archive reader)
    decode    both PNGs (RGB)
    rectify   undistortion + ROI crop of both views (one cv2.remap each)
    network   both windows through the network at the model's processing scale
    to_raw    probabilities back to raw pixels, mask and confidence
    lift      CAD alignment to the images, skeleton, ray casting, correspondence, fusion (lift_defects)
    records   records-v1 records and the decision (the weld inspector)
    total     linesight's weld inspector on the capture (everything above, end to end)

Target: total <= 2 s median on 2 CPU cores (the paper: within a 6 s takt on a GPU).

Usage::

    python benchmarks/weld_module.py                       # simulates one full-size capture
    python benchmarks/weld_module.py --archive A --repeats 7 --threads 2 [--model M]
        [--single-view monocular]

Without ``--archive`` a 3-capture 2592 x 1944 archive is simulated into a temporary folder
(about a minute) and its first defective capture is used.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from inspection.io.archive import Archive, Capture  # noqa: E402
from inspection.weld.camera import Camera  # noqa: E402
from inspection.weld.lifting import CalibrationSigma, LiftingSettings, ViewInput, lift_defects  # noqa: E402
from inspection.weld.nn import predict  # noqa: E402
from linesight import weld_inspector, weld_model  # noqa: E402
from linesight.inspectors import InspectionContext  # noqa: E402
from linesight.settings import InspectionSettings  # noqa: E402


def simulate(folder: Path) -> Path:
    from typer.testing import CliRunner

    from linesight.cli import app

    out = folder / "weld-full"
    res = CliRunner().invoke(
        app, ["simulate", "weld", str(out), "--captures", "3", "--seed", "1", "--size", "2592x1944"]
    )
    if res.exit_code != 0:
        raise SystemExit(res.output)
    return out


def pick_capture(archive: Archive) -> Capture:
    caps = [c for c in archive.scan() if isinstance(c, Capture) and c.kind == "dual_view_weld"]
    if not caps:
        raise SystemExit(f"{archive.root}: no dual_view_weld capture")
    for c in caps:
        labels = archive.labels(c)
        if labels is not None and labels.defects:
            return c
    return caps[0]


class _Clock:
    """Wall and process CPU seconds of consecutive stages (``t[name]``, ``t[name + "_cpu"]``)."""

    def __init__(self, t: dict[str, float]):
        self.t = t
        self.wall, self.cpu = time.perf_counter(), time.process_time()

    def lap(self, name: str) -> None:
        wall, cpu = time.perf_counter(), time.process_time()
        self.t[name], self.t[name + "_cpu"] = wall - self.wall, cpu - self.cpu
        self.wall, self.cpu = wall, cpu


def stages(
    archive: Archive, capture: Capture, model: weld_model.WeldModel, weld: dict
) -> dict[str, float]:
    t: dict[str, float] = {}
    clock = _Clock(t)
    cap = archive.open_capture(capture.ref)
    clock.lap("open")
    images = weld_model.decode_views(cap)
    clock.lap("decode")
    cams = {n: Camera.from_calibration(n, cap.calibration.cameras[n]) for n in cap.cameras}
    seams = cap.cad.info.weld_seams
    rois = weld_model.station_rois(
        cams,
        [s.polyline_mm for s in seams],
        [s.width_mm for s in seams],
        margin_mm=model.roi_margin_mm,
    )
    clock = _Clock(t)
    windows = {n: rois[n].rectify(images[n]) for n in cap.cameras}
    clock.lap("rectify")
    names = list(windows)
    scale = model.processing_scale(cams[names[0]].width)
    priors = None
    if model.network.prior_channels:  # the CAD seam prior (cached per station)
        surface = weld_inspector.cad_surface(cap)
        priors = [weld_model.window_seam_prior(rois[n], surface, scale) for n in names]
    preds = predict(model.network, [windows[n] for n in names], scale=scale, priors=priors)
    clock.lap("network")
    views = {}
    for n, pr in zip(names, preds, strict=True):
        mask, confidence = weld_model.raw_class_decision(
            rois[n],
            pr.proba,
            model.class_multipliers,
            components=model.component_filter_for(cams[n].width),
        )
        views[n] = ViewInput(cams[n], mask, confidence, image=images[n])  # as the inspector
    clock.lap("to_raw")
    lift_defects(
        views,
        weld_inspector.cad_surface(cap),
        CalibrationSigma.from_calibration(cap.calibration),
        LiftingSettings.from_weld_settings(weld),
    )
    clock.lap("lift")
    return t


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description="Weld module end-to-end speed (two full-size views).")
    p.add_argument(
        "--archive", help="Archive with 2592x1944 weld captures (default: simulate one)."
    )
    p.add_argument("--model", help="Checkpoint (default: the packaged model).")
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument(
        "--threads", type=int, default=2, help="torch and OpenCV threads (default 2: two cores)."
    )
    p.add_argument("--single-view", choices=weld_model.SINGLE_VIEW_MODES, default="ray_cast")
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    import cv2

    cv2.setNumThreads(args.threads)
    tmp = None
    if args.archive is None:
        tmp = tempfile.TemporaryDirectory()
        print("simulating a 2592x1944 archive ...", flush=True)
        archive = Archive(simulate(Path(tmp.name)))
    else:
        archive = Archive(Path(args.archive))
    capture = pick_capture(archive)
    model = weld_model.load_weld_model(args.model)
    weld = {"single_view": args.single_view}

    # The weld inspector's end-to-end path (``linesight inspect --segmentation model``).
    ctx = InspectionContext(
        settings=InspectionSettings(weld=weld),
        segmentation="model",
        model_path=None if args.model is None else Path(args.model),
    )
    print(
        f"capture {capture.capture_id}, {capture.calibration.cameras[capture.cameras[0]].image_size}, "
        f"model {model.tag} (scale {model.processing_scale(capture.calibration.cameras[capture.cameras[0]].image_size[0]):.2f}), "
        f"{args.threads} threads, load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs",
        flush=True,
    )
    runs: list[dict[str, float]] = []
    for k in range(args.repeats + 1):
        t = stages(archive, capture, model, weld)
        t0 = time.perf_counter()
        c0 = time.process_time()
        cap = archive.open_capture(capture.ref)
        outcome = weld_inspector.inspect_weld_capture(cap, archive, ctx)
        t["total"] = time.perf_counter() - t0
        t["total_cpu"] = time.process_time() - c0
        t["records"] = max(
            0.0,
            t["total"]
            - sum(t[s] for s in ("open", "decode", "rectify", "network", "to_raw", "lift")),
        )
        if k:  # the first run warms the caches
            runs.append(t)
    keys = [
        "open",
        "decode",
        "rectify",
        "network",
        "to_raw",
        "lift",
        "records",
        "total",
        "total_cpu",
    ]
    print("stage      median s   (min .. max)      median CPU s")
    for key in keys:
        vals = [r[key] for r in runs]
        cpu = [r[key + "_cpu"] for r in runs if key + "_cpu" in r]
        cpu_text = f"{statistics.median(cpu):8.3f}" if cpu else ""
        print(
            f"{key:10s} {statistics.median(vals):8.3f}   ({min(vals):.3f} .. {max(vals):.3f})"
            f"   {cpu_text}"
        )
    print(f"records: {len(outcome.records)}, decision {outcome.decision['decision']}")
    print(f"load average at the end: {os.getloadavg()[0]:.1f}")
    if tmp is not None:
        tmp.cleanup()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
