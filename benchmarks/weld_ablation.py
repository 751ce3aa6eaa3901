"""Ablations of the learned weld pipeline, end to end on a held-out simulated archive.

Rows (metrics-v1, weld 2D and 3D):

- ``full``            -- Eq. 3 + Eq. 4, synthetic CAD-anchored defects (the default model's recipe);
- ``no-cross-view``   -- Eq. 3 only (``linesight train --no-cross-view``; the paper's per-view
                         baseline network);
- ``no-synthetic``    -- no synthetic defects (``--no-synthetic``);
- ``full+monocular``  -- the full model with ``[weld] single_view = "monocular"``: the
                         monocular branch lifts the defect points triangulation cannot serve.

Each variant is trained with ``linesight train``'s code on the training archive (skipped
when its ``model.pt`` exists, or ``--full-model`` is given for the full row), then inspected
with ``linesight inspect``'s runner (``--segmentation model --model <ckpt>``, one process)
and scored with ``linesight evaluate``'s code; the tables are printed as Markdown and
written to ``OUT/ablation.json``.

Reproduce the tables of docs/training.md (reduced budget: 4 epochs, 100 GAN steps; train
the rows in parallel processes with ``--train-only``, then score; a variant whose
``OUT/<variant>/model/model.pt`` exists is not retrained)::

    linesight simulate weld data/weld-train --captures 100 --seed 11 --days 2
    linesight simulate weld data/weld-eval --captures 60 --seed 4343
    python benchmarks/weld_ablation.py --train-archive data/weld-train \
        --eval-archive data/weld-eval --out build/weld-ablation \
        --variants full no-cross-view no-synthetic --epochs 4 --gan-steps 100
    python benchmarks/weld_ablation.py ... --out build/weld-final \
        --full-model linesight/models/weld-default.pt --variants full full+monocular
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from inspection.io.archive import Archive  # noqa: E402
from linesight.evaluation import collect_inputs, evaluate_inputs, read_jsonl, write_report  # noqa: E402
from linesight.inspectors import InspectionContext  # noqa: E402
from linesight.runner import inspect_archive  # noqa: E402
from linesight.settings import InspectionSettings  # noqa: E402
from linesight.training import TrainingConfig, train_from_archive, write_model_dir  # noqa: E402

#: The default model's recipe (docs/training.md); the variants change one thing each and
#: train ``--epochs`` epochs (a shorter schedule than the default model's).
RECIPE = {
    "crop": (128, 256),
    "crops_per_capture": 4,
    "lambda_depth": 0.5,
    "defect_bias": 0.6,
    "val_fraction": 0.1,
}

VARIANTS = {
    "full": {},
    "no-cross-view": {"cross_view": False},
    "no-synthetic": {"synthetic": False},
}


def train_variant(name: str, args, out: Path) -> Path:
    model = out / name / "model" / "model.pt"
    if model.is_file():
        return model
    config = TrainingConfig(
        **{**RECIPE, **VARIANTS[name]},
        epochs=args.epochs,
        scale=args.scale,
        defective_share=args.defective_share,
        gan_steps=args.gan_steps,
        seed=args.seed,
        single_thread=True,
    )
    t0 = time.perf_counter()
    result = train_from_archive(
        Path(args.train_archive),
        config,
        tune_archive=Path(args.tune_archive) if args.tune_archive else None,
        progress=not args.quiet,
    )
    write_model_dir(model.parent, result, command=f"benchmarks/weld_ablation.py {name}")
    print(
        f"trained {name} in {time.perf_counter() - t0:.0f} s ({result.timings['cpu_s']:.0f} s CPU)"
    )
    return model


def inspect_and_score(
    model: Path, eval_archive: Path, out: Path, weld: dict[str, Any]
) -> dict[str, Any]:
    ctx = InspectionContext(
        settings=InspectionSettings(weld=weld), segmentation="model", model_path=model
    )
    t0 = time.perf_counter()
    summary = inspect_archive(eval_archive, out, ctx=ctx, jobs=1)
    seconds = time.perf_counter() - t0
    arch = Archive(eval_archive)
    report = evaluate_inputs(collect_inputs(arch, out))
    write_report(report, out / "evaluation")
    return {
        "summary": {
            "captures": summary.captures,
            "inspected": summary.inspected,
            "errors": summary.errors,
            "seconds_per_capture": seconds / max(1, summary.captures),
        },
        "weld_2d": report.weld_2d.to_json() if report.weld_2d else None,
        "weld_3d": report.weld_3d.to_json() if report.weld_3d else None,
        "one_view": one_view_errors(arch, out, report),
        "point_sources": point_sources(out),
    }


def one_view_errors(arch: Archive, out: Path, report) -> dict[str, Any]:
    """3D errors of the truths that only one camera sees (labels extra ``visible_in``)."""
    single: set[tuple[str, str]] = set()
    for ref in arch.capture_refs():
        path = arch.root / "labels" / ref.day / ref.station_id / ref.capture_id / "labels.json"
        if not path.is_file():
            continue
        data = json.loads(path.read_text())
        for d in data.get("defects", []):
            if len(d.get("visible_in", [])) == 1:
                single.add((data["capture_id"], d["defect_id"]))
    loc = report.weld_3d
    if loc is None:
        return {}
    matches = [m for m in loc.matches if (m.capture_id, m.defect_id) in single]
    truths = [t for t in loc.truths if (t.capture_id, t.defect_id) in single]
    n = sum(m.n_samples for m in matches)
    mean = sum(m.mean_error_mm * m.n_samples for m in matches) / n if n else math.nan
    return {
        "n_truths": len(truths),
        "recall": sum(bool(t.record_ids) for t in truths) / len(truths) if truths else None,
        "n_matched_samples": n,
        "point_error_mean_mm": None if math.isnan(mean) else mean,
    }


def point_sources(out: Path) -> dict[str, float]:
    counts: dict[str, int] = {}
    for rec in read_jsonl(out / "records.jsonl"):
        for s in rec.get("point_source", []):
            counts[s] = counts.get(s, 0) + 1
    total = sum(counts.values()) or 1
    return {k: v / total for k, v in sorted(counts.items())}


def _f(v: Any, digits: int = 3) -> str:
    return "NA" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.{digits}f}"


def tables(rows: dict[str, dict[str, Any]]) -> str:
    lines = [
        "2D segmentation (metrics-v1, raw pixels, all views of the held-out archive)",
        "",
        "| variant | pixel acc. | IoU bg | IoU scratch | IoU missing | mIoU | recall scratch | recall missing | recall overall | views TP/FP/FN/TN |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, r in rows.items():
        w = r["weld_2d"] or {}
        iou, rec, img = w.get("iou", {}), w.get("defect_recall", {}), w.get("image", {})
        lines.append(
            f"| {name} | {_f(w.get('pixel_accuracy'), 4)} | {_f(iou.get('background'))} | {_f(iou.get('scratch'))} | "
            f"{_f(iou.get('missing_weld'))} | {_f(w.get('miou'))} | {_f(rec.get('scratch'))} | "
            f"{_f(rec.get('missing_weld'))} | {_f(rec.get('overall'))} | "
            f"{img.get('tp')}/{img.get('fp')}/{img.get('fn')}/{img.get('tn')} |"
        )
    lines += [
        "",
        "3D localisation (metrics-v1, end to end)",
        "",
        "| variant | 3D recall | mean err mm | p95 mm | length err % | cross-face continuity | bound95 coverage | one-view truths: recall / mean err mm | point sources | s/capture |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, r in rows.items():
        d = r["weld_3d"] or {}
        ov = r["one_view"] or {}
        src = ", ".join(f"{k} {100 * v:.0f}%" for k, v in r["point_sources"].items())
        lines.append(
            f"| {name} | {_f(d.get('recall'))} | {_f(d.get('point_error_mean_mm'))} | {_f(d.get('point_error_p95_mm'))} | "
            f"{_f(d.get('length_error_mean_pct'), 1)} | {_f(d.get('continuity_recall'))} | {_f(d.get('uncertainty_coverage'))} | "
            f"{ov.get('n_truths')}: {_f(ov.get('recall'))} / {_f(ov.get('point_error_mean_mm'))} | {src} | "
            f"{_f(r['summary']['seconds_per_capture'], 2)} |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--train-archive", required=True)
    p.add_argument("--eval-archive", required=True)
    p.add_argument("--out", required=True)
    p.add_argument("--variants", nargs="+", default=[*VARIANTS, "full+monocular"])
    p.add_argument(
        "--full-model", help="Use this checkpoint for the full rows instead of training one."
    )
    p.add_argument(
        "--epochs", type=int, default=4, help="Training epochs of the ablation variants."
    )
    p.add_argument("--scale", type=float, default=1.0)
    p.add_argument("--defective-share", type=float, default=0.65)
    p.add_argument("--gan-steps", type=int, default=100)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--tune-archive",
        help="Labelled archive the variants' decisions are also tuned on (linesight train "
        "--tune-archive); never the eval archive.",
    )
    p.add_argument("--quiet", action="store_true")
    p.add_argument(
        "--train-only",
        action="store_true",
        help="Train the variants' models and stop (train in parallel processes, score later).",
    )
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    out = Path(args.out)
    rows: dict[str, dict[str, Any]] = {}
    for variant in args.variants:
        base = variant.split("+")[0]
        if base not in VARIANTS:
            p.error(f"unknown variant {variant!r}; valid: {[*VARIANTS, 'full+monocular']}")
        model = (
            Path(args.full_model)
            if (base == "full" and args.full_model)
            else train_variant(base, args, out)
        )
        if args.train_only:
            continue
        weld = {"single_view": "monocular"} if variant.endswith("+monocular") else {}
        rows[variant] = inspect_and_score(
            model, Path(args.eval_archive), out / variant / "inspect", weld
        )
        rows[variant]["model"] = str(model)
        print(f"{variant}: done", flush=True)
    if args.train_only:
        return 0
    (out / "ablation.json").write_text(json.dumps(rows, indent=2, default=float) + "\n")
    print(tables(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
