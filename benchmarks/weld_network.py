"""Weld segmentation network: size, CPU speed, and whether thin scratches survive the scale.

Run from the repository root::

    .venv/bin/python benchmarks/weld_network.py                 # sizes and speeds, 2 threads
    .venv/bin/python benchmarks/weld_network.py --thin-lines    # + thin-scratch experiment
    .venv/bin/python benchmarks/weld_network.py --threads 1 --json out.json

Sections:

1. Parameters and checkpoint size of every registered architecture and of width variants
   of ``resnet-tiny``.
2. Forward time (``torch.inference_mode``, median of ``--repeats``) of one view's ROI
   (the paper's ~400 x 2200 px) processed at scales 1, 0.5 and 0.25, and of both views in
   one batch at the default scale.
3. End to end ``predict`` of the two views' ROIs (resize, network, logit upsampling,
   softmax) at each architecture's default scale: the number the 2 s weld budget sees.
4. ``--thin-lines``: train ``resnet-tiny`` for a short while on synthetic ROI crops with
   2-10 px scratches, processing at scale 1.0 and 0.5, and report the full-resolution
   scratch IoU and recall by scratch width.

Timings depend on the machine and on what else runs on it; rerun on the target PC.
"""

from __future__ import annotations

import argparse
import io
import json
import statistics
import sys
import time
from functools import partial
from pathlib import Path

import cv2
import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from inspection.weld.nn import (  # noqa: E402
    SegmentationBatch,
    available_architectures,
    create_model,
    deterministic,
    downscale_labels,
    image_to_tensor,
    predict,
    resize_rgb,
    save_checkpoint,
    train_segmenter,
)

ROI = (400, 2200)  # rows, cols of a weld-centred ROI at full resolution (paper, Section 5)


def _median_seconds(fn, repeats: int) -> float:
    fn()  # warm-up (oneDNN primitive creation)
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def _variants() -> dict[str, dict]:
    variants: dict[str, dict] = {name: {} for name in available_architectures()}
    variants["resnet-tiny x0.5"] = {
        "stem_width": 4,
        "widths": (8, 16, 32, 48),
        "decoder_channels": (32, 16, 8, 4),
    }
    variants["resnet-tiny x2"] = {
        "stem_width": 16,
        "widths": (32, 64, 128, 192),
        "decoder_channels": (128, 64, 32, 16),
    }
    return variants


def _build(label: str, overrides: dict):
    name = label.split(" ")[0]
    return create_model(name, **overrides).eval()


def sizes_and_speeds(repeats: int) -> list[dict]:
    rows = []
    for label, overrides in _variants().items():
        model = _build(label, overrides)
        buffer = io.BytesIO()
        torch.save(save_checkpoint(model), buffer)
        row = {
            "model": label,
            "params": sum(p.numel() for p in model.parameters()),
            "checkpoint_mb": buffer.tell() / 2**20,
        }
        with torch.inference_mode():
            for scale in (1.0, 0.5, 0.25):
                shape = (1, 3, round(ROI[0] * scale), round(ROI[1] * scale))
                x = torch.rand(shape)
                row[f"fwd_1view_s{scale}_ms"] = 1e3 * _median_seconds(partial(model, x), repeats)
            x2 = torch.rand(
                2, 3, round(ROI[0] * model.input_scale), round(ROI[1] * model.input_scale)
            )
            row["fwd_2views_default_ms"] = 1e3 * _median_seconds(partial(model, x2), repeats)
        rng = np.random.default_rng(0)
        views = [rng.integers(0, 256, (*ROI, 3), dtype=np.uint8) for _ in range(2)]
        row["predict_2views_ms"] = 1e3 * _median_seconds(partial(predict, model, views), repeats)
        row["input_scale"] = model.input_scale
        rows.append(row)
        print(
            f"{label:18s} params {row['params']:>9,d}  ckpt {row['checkpoint_mb']:5.2f} MB  "
            f"fwd 1 view @1.0 {row['fwd_1view_s1.0_ms']:7.1f} ms  @0.5 {row['fwd_1view_s0.5_ms']:6.1f} ms  "
            f"@0.25 {row['fwd_1view_s0.25_ms']:6.1f} ms  | 2 views @{model.input_scale}: fwd "
            f"{row['fwd_2views_default_ms']:6.1f} ms, predict {row['predict_2views_ms']:6.1f} ms",
            flush=True,
        )
    return rows


def _scratch_crop(rng: np.random.Generator, shape=(128, 256)):
    """A weld-like crop (bright bead, shading, texture) with one scratch of random width."""
    rows, cols = shape
    yy, xx = np.mgrid[:rows, :cols]
    bead = np.exp(-(((yy - rows / 2) / (rows / 4)) ** 2))
    grey = 70 + 120 * bead + 15 * np.sin(xx / rng.uniform(8, 20)) * bead + rng.normal(0, 6, shape)
    width = int(rng.integers(2, 11))
    label = np.zeros(shape, np.uint8)
    p0 = (int(rng.integers(0, cols // 3)), int(rng.integers(rows // 4, 3 * rows // 4)))
    p1 = (int(rng.integers(2 * cols // 3, cols)), int(rng.integers(rows // 4, 3 * rows // 4)))
    cv2.line(label, p0, p1, 1, width)
    contrast = rng.uniform(25, 50) * rng.choice([-1, 1])
    grey = grey + contrast * cv2.GaussianBlur(label.astype(np.float32), (5, 5), 0.8)
    image = np.clip(np.repeat(grey[..., None], 3, axis=2) * [1.0, 0.97, 0.93], 0, 255).astype(
        np.uint8
    )
    return image, label, width


def thin_lines(steps: int) -> list[dict]:
    rng = np.random.default_rng(0)
    train = [_scratch_crop(rng) for _ in range(48)]
    test = [_scratch_crop(rng) for _ in range(60)]
    results = []
    for scale in (1.0, 0.5):
        batches = []
        for start in range(0, len(train), 4):
            chunk = train[start : start + 4]
            x = torch.stack([image_to_tensor(resize_rgb(img, scale)) for img, _, _ in chunk])
            y = torch.stack(
                [torch.from_numpy(downscale_labels(lab, scale)).long() for _, lab, _ in chunk]
            )
            batches.append(SegmentationBatch(x, y))
        with deterministic(0):
            model = create_model(
                "resnet-tiny", input_scale=scale, mean=(0.45,) * 3, std=(0.25,) * 3
            )
        epochs = max(1, steps // len(batches))
        start = time.perf_counter()
        train_segmenter(
            batches,
            model,
            epochs=epochs,
            lr=3e-3,
            class_weights=torch.tensor([1.0, 5.0, 1.0]),
            progress=False,
        )
        seconds = time.perf_counter() - start
        preds = predict(model, [img for img, _, _ in test])
        by_width: dict[int, list[tuple[int, int, int]]] = {}
        for (_, label, width), pred in zip(test, preds, strict=True):
            mask = pred.proba.argmax(axis=0) == 1
            truth = label == 1
            by_width.setdefault(width, []).append(
                (int((mask & truth).sum()), int((mask | truth).sum()), int(truth.sum()))
            )
        for width in sorted(by_width):
            inter, union, total = (sum(v[i] for v in by_width[width]) for i in range(3))
            row = {
                "scale": scale,
                "width_px": width,
                "iou": inter / union,
                "recall": inter / total,
                "n": len(by_width[width]),
            }
            results.append(row)
            print(
                f"scale {scale:4.2f}  width {width:2d} px  IoU {row['iou']:.3f}  recall {row['recall']:.3f}  (n={row['n']})"
            )
        print(
            f"scale {scale:4.2f}: trained {epochs * len(batches)} steps in {seconds:.1f} s",
            flush=True,
        )
    return results


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--threads", type=int, default=2, help="torch intra-op threads (default 2)")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument(
        "--thin-lines", action="store_true", help="also run the thin-scratch experiment"
    )
    parser.add_argument(
        "--steps", type=int, default=300, help="training steps per scale for --thin-lines"
    )
    parser.add_argument("--json", type=Path, help="write all results to this JSON file")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    print(
        f"torch {torch.__version__}, {args.threads} thread(s), ROI {ROI[0]}x{ROI[1]} px", flush=True
    )
    report = {
        "threads": args.threads,
        "torch": torch.__version__,
        "speeds": sizes_and_speeds(args.repeats),
    }
    if args.thin_lines:
        report["thin_lines"] = thin_lines(args.steps)
    if args.json:
        args.json.write_text(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
