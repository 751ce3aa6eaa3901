"""Weld 3-D localisation targets: hybrid lifting vs the paper's baseline, oracle masks.

Run from the repository root::

    .venv/bin/python benchmarks/weld_eval.py                       # 60 captures, seed 4242, 2592x1944
    .venv/bin/python benchmarks/weld_eval.py --archive data/bench/weld-4242 --jobs 2
    .venv/bin/python benchmarks/weld_eval.py --size 1296x972 --captures 30 --seed 4343

It simulates a fresh weld archive (``linesight simulate weld``; reused when ``--archive``
already holds one), inspects it twice with ``--segmentation oracle`` (the ground-truth
masks, so the numbers measure the 3-D lifting alone) -- once with the hybrid lifting, once
with the baseline (``[weld] lifting = "baseline"``) -- scores both with metrics-v1
(``linesight evaluate``) and prints the table next to the weld paper's figures.

Seeds: every tuning of the lifting used simulated archives with seeds below 1000 (101 and
202 at 1296 x 972, 303 and 505 at 2592 x 1944); the default seed 4242 was used by nothing
else (its first run revealed two bugs, fixed since: docs/lifting.md, "Results"). The station's calibration error
is one draw per seed, the same for every capture of the archive, so the localisation error
and the coverage vary from seed to seed more than from capture to capture: compare methods
on one archive, and judge coverage over several seeds.

Targets (hybrid): mean <= 0.5 mm, p95 <= 1.2 mm, length error <= 3 %, cross-face continuity
>= 95 %, uncertainty coverage 90-99 %.

``--calibration-draws N`` checks the uncertainty model itself: the archive's *true*
calibration (``truth/``, written by the simulator) is perturbed N times within its own
``uncertainty`` block, exactly as the simulator drew the station's estimate, and every
labelled capture is lifted again with each of these estimates (same masks). Coverage is a
property of the model only in this average over calibration draws; one archive is one
draw.
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from inspection.io.archive import Archive  # noqa: E402
from linesight.evaluation import collect_inputs, evaluate_inputs  # noqa: E402
from linesight.inspectors import InspectionContext  # noqa: E402
from linesight.runner import inspect_archive  # noqa: E402
from linesight.settings import InspectionSettings  # noqa: E402
from linesight.simulation.weld import simulate_weld_archive  # noqa: E402

#: The weld paper's Figure 12 / Sec. 5 figures: mean, p95 (mm), length error (%), continuity.
PAPER = {
    "paper hybrid": (1.1, 2.7, 4.8, 0.91),
    "paper baseline": (1.9, 4.4, 11.2, 0.68),
}
TARGETS = {"mean": 0.5, "p95": 1.2, "length": 3.0, "continuity": 0.95, "coverage": (0.90, 0.99)}


def _size(text: str) -> tuple[int, int]:
    w, h = (int(v) for v in text.lower().split("x"))
    return w, h


def _fmt(v: float | None, spec: str, scale: float = 1.0) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "NA"
    return format(v * scale, spec)


def _breakdown(out: Path, w3) -> dict[str, dict[str, float]]:
    """Mean error of matched records seen by two views vs by one view only."""
    records = {}
    for line in (out / "records.jsonl").read_text().splitlines():
        if line.strip():
            r = json.loads(line)
            records[r["record_id"]] = r
    groups: dict[str, list] = {"two views": [], "one view": []}
    for m in w3.matches:
        rec = records.get(m.record_id)
        if rec is None:
            continue
        key = "two views" if len(rec["views"]) >= 2 else "one view"
        groups[key].append(m)
    out_d = {}
    for k, ms in groups.items():
        n = sum(m.n_samples for m in ms)
        out_d[k] = {
            "records": len(ms),
            "samples": n,
            "mean_mm": sum(m.mean_error_mm * m.n_samples for m in ms) / n if n else math.nan,
            "coverage": sum(m.n_within_bound95 for m in ms) / n if n else math.nan,
        }
    return out_d


def calibration_draws(archive_root: Path, n: int, method: str = "hybrid") -> list[dict]:
    """Coverage and error of the lifting over ``n`` re-drawn calibration estimates."""
    import numpy as np

    from inspection.io.models import Calibration
    from inspection.metrics.weld3d import (
        WeldPrediction,
        evaluate_localisation,
        weld_truths_from_labels,
    )
    from inspection.simulate.weld import perturb_calibration
    from inspection.weld.camera import cameras_from_calibration
    from inspection.weld.lifting import CalibrationSigma, LiftingSettings, ViewInput, lift_defects
    from linesight.weld_inspector import cad_surface

    archive = Archive(archive_root)
    caps = []
    for ref in archive.capture_refs():
        cap = archive.open_capture(ref)
        labels = archive.labels(cap)
        if labels is None:
            continue
        masks = {c: archive.label_mask(cap, c) for c in cap.cameras}
        caps.append((cap, labels, masks))
    if not caps:
        return []
    cal = caps[0][0].calibration
    truth_file = (
        archive_root
        / "truth"
        / "stations"
        / caps[0][0].station_id
        / "calibration"
        / f"{cal.calibration_id}.json"
    )
    true_cams = cameras_from_calibration(Calibration.model_validate_json(truth_file.read_text()))
    block = {
        n: {"f": s.f, "c": s.c, "rvec": s.rvec, "t_mm": s.t_mm}
        for n, s in cal.uncertainty.camera_sigma.items()
    }
    sigma = CalibrationSigma.from_calibration(cal)
    settings = LiftingSettings(method=method)
    truths = [t for _, labels, _ in caps for t in weld_truths_from_labels(labels)]
    out = []
    for k in range(n):
        est = perturb_calibration(np.random.default_rng([20261201, k]), true_cams, block)
        preds = []
        for cap, _, masks in caps:
            views = {c: ViewInput(est[c], masks[c]) for c in cap.cameras}
            for j, d in enumerate(lift_defects(views, cad_surface(cap), sigma, settings)):
                preds.append(
                    WeldPrediction(
                        cap.capture_id,
                        f"{cap.capture_id}-{j}",
                        d.class_name,
                        d.polyline_mm,
                        d.length_mm,
                        d.bound95_mm,
                    )
                )
        m = evaluate_localisation(truths, preds, captures=[c.capture_id for c, _, _ in caps])
        out.append(
            {
                "draw": k,
                "coverage": m.uncertainty_coverage,
                "mean_mm": m.point_error_mean_mm,
                "p95_mm": m.point_error_p95_mm,
                "length_pct": m.length_error_mean_pct,
            }
        )
        print(
            f"  calibration draw {k}: coverage {100 * m.uncertainty_coverage:.1f} %, mean {m.point_error_mean_mm:.3f} mm, "
            f"p95 {m.point_error_p95_mm:.3f} mm",
            flush=True,
        )
    return out


def run(args: argparse.Namespace) -> dict:
    archive = Path(args.archive or f"data/bench/weld-{args.seed}-{args.size}")
    t0 = time.perf_counter()
    if not (archive / "archive.json").is_file():
        print(
            f"simulating {args.captures} captures, seed {args.seed}, {args.size} -> {archive}",
            flush=True,
        )
        simulate_weld_archive(
            archive,
            captures=args.captures,
            seed=args.seed,
            size=_size(args.size),
            jobs=args.jobs,
            progress=(lambda line: print("  " + line, flush=True)) if args.verbose else None,
        )
    sim_s = time.perf_counter() - t0
    n_caps = len(list(Archive(archive).capture_refs()))
    results = {}
    for method in ("hybrid", "baseline"):
        out = Path(args.out) / method
        ctx = InspectionContext(
            settings=InspectionSettings(weld={"lifting": method}), segmentation="oracle"
        )
        t1 = time.perf_counter()
        summary = inspect_archive(archive, out, ctx=ctx, jobs=args.jobs)
        inspect_s = time.perf_counter() - t1
        report = evaluate_inputs(collect_inputs(Archive(archive), out))
        w3 = report.weld_3d
        results[method] = {
            "summary": summary.to_json(),
            "inspect_s": inspect_s,
            "weld_3d": w3.to_json(),
            "by_views": _breakdown(out, w3),
            "traceability": report.traceability.coverage,
            "reinspection_rate": report.reinspection_rate,
        }
    draws = calibration_draws(archive, args.calibration_draws) if args.calibration_draws else []
    size = Archive(archive).open_capture(next(iter(Archive(archive).capture_refs()))).calibration
    size = "x".join(str(v) for v in next(iter(size.cameras.values())).image_size)
    return {
        "calibration_draws": draws,
        "archive": str(archive),
        "captures": n_caps,
        "seed": args.seed if sim_s > 1.0 else "(archive reused)",
        "size": size,
        "simulate_s": sim_s,
        "machine": f"{platform.node()} {platform.machine()} {platform.processor() or ''} python {platform.python_version()}",
        "results": results,
    }


def print_table(res: dict) -> None:
    print()
    print(
        f"archive {res['archive']}: {res['captures']} captures, seed {res['seed']}, {res['size']}, oracle masks"
    )
    head = f"{'method':<16}{'mean mm':>9}{'p95 mm':>9}{'length %':>10}{'continuity':>12}{'3D recall':>11}{'coverage':>10}{'records':>9}"
    print(head)
    print("-" * len(head))
    for method, r in res["results"].items():
        w = r["weld_3d"]
        cont = w["continuity_recall"]
        print(
            f"{method:<16}{_fmt(w['point_error_mean_mm'], '.3f'):>9}{_fmt(w['point_error_p95_mm'], '.3f'):>9}"
            f"{_fmt(w['length_error_mean_pct'], '.1f'):>10}{_fmt(cont, '.1f', 100) + ' %':>12}"
            f"{_fmt(w['recall'], '.1f', 100) + ' %':>11}{_fmt(w['uncertainty_coverage'], '.1f', 100) + ' %':>10}"
            f"{w['n_records']:>9}"
        )
    for name, (mean, p95, length, cont) in PAPER.items():
        print(
            f"{name:<16}{mean:>9.1f}{p95:>9.1f}{length:>10.1f}{cont * 100:>10.0f} %{'':>11}{'':>10}"
        )
    print(
        f"targets (hybrid): mean <= {TARGETS['mean']}, p95 <= {TARGETS['p95']}, length <= {TARGETS['length']} %, "
        f"continuity >= {TARGETS['continuity'] * 100:.0f} %, coverage {TARGETS['coverage'][0] * 100:.0f}-{TARGETS['coverage'][1] * 100:.0f} %"
    )
    for method, r in res["results"].items():
        w = r["weld_3d"]
        parts = ", ".join(
            f"{k}: {v['records']} records, mean {_fmt(v['mean_mm'], '.3f')} mm, coverage {_fmt(v['coverage'], '.1f', 100)} %"
            for k, v in r["by_views"].items()
        )
        print(
            f"{method}: cross-face truths {w['n_cross_face']}, continuous {w['n_continuous']}; {parts}; "
            f"traceability {_fmt(r['traceability'], '.1f', 100)} %; inspect {r['inspect_s']:.1f} s"
        )
    draws = res.get("calibration_draws") or []
    if draws:
        cov = [d["coverage"] for d in draws]
        mean = [d["mean_mm"] for d in draws]
        print(
            f"hybrid over {len(draws)} calibration draws: coverage mean {100 * sum(cov) / len(cov):.1f} % "
            f"(min {100 * min(cov):.1f}, max {100 * max(cov):.1f}), mean error {sum(mean) / len(mean):.3f} mm"
        )
    print(f"machine: {res['machine']}")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--archive", help="simulated archive to use (simulated there when missing)")
    p.add_argument("--captures", type=int, default=60)
    p.add_argument("--seed", type=int, default=4242)
    p.add_argument("--size", default="2592x1944", help="WxH; the full sensor is 2592x1944")
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument(
        "--out", default="data/bench/weld-eval", help="inspect output folders (hybrid/, baseline/)"
    )
    p.add_argument("--json", help="also write the results here")
    p.add_argument(
        "--calibration-draws",
        type=int,
        default=0,
        help="also lift with N re-drawn calibrations (coverage check)",
    )
    p.add_argument("--verbose", action="store_true")
    args = p.parse_args(argv)
    res = run(args)
    print_table(res)
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=2, default=str))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
