"""Weld 3-D localisation targets: hybrid lifting vs the paper's baseline, oracle masks.

Run from the repository root::

    .venv/bin/python benchmarks/weld_eval.py                       # 60 captures, seed 4242, 2592x1944
    .venv/bin/python benchmarks/weld_eval.py --archive data/bench/weld-4242 --jobs 2
    .venv/bin/python benchmarks/weld_eval.py --size 1296x972 --captures 30 --seed 4343

It simulates a fresh weld archive (``linesight simulate weld``; reused when ``--archive``
already holds one), lifts every labelled capture twice from its ground-truth masks (so the
numbers measure the 3-D lifting alone) -- once with the hybrid lifting, once with the
baseline -- scores both with metrics-v1 (:func:`inspection.metrics.weld3d.evaluate_localisation`,
what ``linesight evaluate`` computes) and prints the table next to the weld paper's figures,
with the hybrid's error breakdown (per point source, incidence band, class, views, face
crossing) and the geometry stage's time per capture.

By default the lifting API is called in-process with each view's decoded image, so the
hybrid aligns the CAD to the images (``LiftingSettings.align_cad``); ``--no-images`` lifts
from the masks alone (the nominal CAD). ``--via-inspector`` instead runs
``linesight inspect --segmentation oracle`` (records written, traceability scored), which
aligns only once the inspector passes the images to ``ViewInput``.

Seeds: every tuning of the lifting used simulated archives with seeds below 1000 (101 and
202 at 1296 x 972, 303 and 505 at 2592 x 1944); the default seed 4242 was used by nothing
else (its first run revealed two bugs, fixed since: docs/lifting.md, "Results"). The station's calibration error
is one draw per seed, the same for every capture of the archive, so the localisation error
and the coverage vary from seed to seed more than from capture to capture: compare methods
on one archive, and judge coverage over several seeds.

Targets (hybrid): mean <= 0.5 mm, p95 <= 1.2 mm, length error <= 3 %, cross-face continuity
>= 95 %, uncertainty coverage 90-99 %.

``--alignment-check N`` compares the per-view CAD alignment of N defective captures with
the simulator's as-built truth (RMS offset along the normal of the housing's top and front
faces, aligned against nominal).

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
import os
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


def _labelled_captures(
    archive_root: Path, images: bool, *, defective: int | None = None
) -> list[tuple]:
    """(capture, labels, masks, images or None) of every labelled capture (or of the first
    ``defective`` ones with defects)."""
    archive = Archive(archive_root)
    caps = []
    for ref in archive.capture_refs():
        if defective is not None and len(caps) >= defective:
            break
        cap = archive.open_capture(ref)
        labels = archive.labels(cap)
        if labels is None or (defective is not None and not labels.defects):
            continue
        masks = {c: archive.label_mask(cap, c) for c in cap.cameras}
        imgs = {c: cap.view_image(c) for c in cap.cameras} if images else None
        caps.append((cap, labels, masks, imgs))
    return caps


def lift_captures(caps: list[tuple], method: str, cameras: dict | None = None) -> dict:
    """Lift every capture in-process (the lifting API with masks and, when loaded, images).

    Returns the metrics-v1 localisation, the lifted defects by record id, the truths, and
    the geometry stage's seconds per capture (``lift_defects`` alone: masks and images in,
    curves out).
    """
    from inspection.metrics.weld3d import (
        WeldPrediction,
        evaluate_localisation,
        weld_truths_from_labels,
    )
    from inspection.weld.camera import cameras_from_calibration
    from inspection.weld.lifting import CalibrationSigma, LiftingSettings, ViewInput, lift_defects
    from linesight.weld_inspector import cad_surface

    settings = LiftingSettings(method=method)
    preds, truths, lifted, seconds = [], [], {}, []
    for cap, labels, masks, imgs in caps:
        cams = cameras if cameras is not None else cameras_from_calibration(cap.calibration)
        views = {
            c: ViewInput(cams[c], masks[c], image=None if imgs is None else imgs[c])
            for c in cap.cameras
        }
        surface = cad_surface(cap)
        sigma = CalibrationSigma.from_calibration(cap.calibration)
        t0 = time.perf_counter()
        defects = lift_defects(views, surface, sigma, settings)
        seconds.append(time.perf_counter() - t0)
        for j, d in enumerate(defects):
            rid = f"{cap.capture_id}-{j}"
            preds.append(
                WeldPrediction(
                    cap.capture_id, rid, d.class_name, d.polyline_mm, d.length_mm, d.bound95_mm
                )
            )
            lifted[rid] = (d, cap, cams)
        truths += weld_truths_from_labels(labels)
    metrics = evaluate_localisation(truths, preds, captures=[c.capture_id for c, *_ in caps])
    return {"metrics": metrics, "lifted": lifted, "truths": truths, "seconds": seconds}


def error_breakdown(metrics, lifted: dict, truths: list) -> dict[str, dict[str, dict]]:
    """Vertex errors of the matched records grouped by point source, incidence band (the
    most square-on contributing view at each vertex), class, views and whether the truth
    crosses CAD faces: per group the vertex count, mean, p95 and max (mm) and the share
    within the record's ``bound95_mm``."""
    import numpy as np

    from inspection.metrics.weld3d import point_to_polyline_distance
    from linesight.weld_inspector import cad_surface

    truth_of = {(t.capture_id, t.defect_id): t for t in truths}
    groups: dict[str, dict[str, list]] = {
        k: {} for k in ("point_source", "incidence", "class", "views", "truth_faces")
    }

    def add(kind: str, key: str, dist, inside) -> None:
        if len(dist):
            groups[kind].setdefault(key, []).append((dist, inside))

    for m in metrics.matches:
        d, cap, cams = lifted[m.record_id]
        t = truth_of[(m.capture_id, m.defect_id)]
        dist = point_to_polyline_distance(d.polyline_mm, t.polyline_mm)
        inside = dist <= d.bound95_mm
        src = np.asarray(d.point_source)
        for s in sorted(set(src)):
            add("point_source", s, dist[src == s], inside[src == s])
        surface = cad_surface(cap)
        _, _, tri = surface.nearest(d.polyline_mm)
        nrm = surface.face_normals[tri]
        inc = np.full(len(dist), 90.0)
        for v in d.views:
            ray = d.polyline_mm - cams[v].center
            ray /= np.linalg.norm(ray, axis=1, keepdims=True)
            cos = np.clip(np.abs(np.sum(ray * nrm, axis=1)), 0.0, 1.0)
            inc = np.minimum(inc, np.degrees(np.arccos(cos)))
        for lo, hi in ((0, 45), (45, 65), (65, 75), (75, 90)):
            sel = (inc >= lo) & (inc < hi + (hi == 90))
            add("incidence", f"{lo}-{hi} deg", dist[sel], inside[sel])
        add("class", d.class_name, dist, inside)
        add("views", "two" if len(d.views) >= 2 else f"one ({d.views[0]})", dist, inside)
        add("truth_faces", "cross-face" if len(set(t.cad_faces)) >= 2 else "one face", dist, inside)
    out: dict[str, dict[str, dict]] = {}
    for kind, by_key in groups.items():
        out[kind] = {}
        for key, parts in sorted(by_key.items()):
            dist = np.concatenate([p[0] for p in parts])
            inside = np.concatenate([p[1] for p in parts])
            out[kind][key] = {
                "vertices": int(dist.size),
                "mean_mm": float(dist.mean()),
                "p95_mm": float(np.percentile(dist, 95)),
                "max_mm": float(dist.max()),
                "coverage": float(inside.mean()),
            }
    # Length error per truth, and its sign (records longer than the truth: > 0): a
    # systematic bias (end extension, smoothing, overlapping views) shows in the signed mean.
    lengths: dict[str, list[tuple[float, float]]] = {}
    for o in metrics.truths:
        if o.record_ids:
            signed = 100.0 * (o.matched_length_mm - o.length_mm) / o.length_mm
            for key in (("cross-face " if o.cross_face else "one face ") + o.class_, "all"):
                lengths.setdefault(key, []).append((float(o.length_error_pct), signed))
    out["length_error_pct"] = {
        k: {
            "truths": len(v),
            "mean": float(np.mean([a for a, _ in v])),
            "median": float(np.median([a for a, _ in v])),
            "max": float(np.max([a for a, _ in v])),
            "signed_mean": float(np.mean([b for _, b in v])),
            "signed_median": float(np.median([b for _, b in v])),
        }
        for k, v in sorted(lengths.items())
    }
    return out


def alignment_check(archive_root: Path, n: int) -> dict[str, dict[str, float]]:
    """How well the per-view CAD alignment finds the module as each view sees it.

    Evaluation only (uses the simulator's truth): for each of the first ``n`` labelled
    defective captures, the pose each view *should* find is ``H_k = E_k G`` -- the true
    as-built fixture pose ``G`` (``labels.json`` ``as_built``) seen through the camera's
    calibration error ``E_k`` (true camera from ``truth/``, estimate from the archive).
    Reported per view and housing face (``top``, ``front``): the RMS distance along the
    normal between the aligned and the true surface at the face's triangle centroids, and
    the same for the nominal CAD.
    """
    import numpy as np

    from inspection.io.models import Calibration
    from inspection.weld.camera import cameras_from_calibration
    from inspection.weld.lifting import CalibrationSigma, LiftingSettings, aligned_views
    from inspection.weld.lifting import ViewInput as _View
    from linesight.weld_inspector import cad_surface

    caps = _labelled_captures(archive_root, True, defective=n)
    errs: dict[tuple[str, str, str], list[np.ndarray]] = {}
    for cap, _, masks, imgs in caps:
        est = cameras_from_calibration(cap.calibration)
        truth_file = (
            archive_root
            / "truth"
            / "stations"
            / cap.station_id
            / "calibration"
            / f"{cap.calibration.calibration_id}.json"
        )
        true = cameras_from_calibration(Calibration.model_validate_json(truth_file.read_text()))
        raw = next((archive_root / "labels").glob(f"*/*/{cap.capture_id}/labels.json"))
        built = json.loads(raw.read_text())["as_built"]
        RG, tG = np.asarray(built["pose_R"], float), np.asarray(built["pose_t_mm"], float)
        surface = cad_surface(cap)
        sigma = CalibrationSigma.from_calibration(cap.calibration)
        views = {c: _View(est[c], masks[c], image=imgs[c]) for c in cap.cameras}
        out, _ = aligned_views(views, surface, sigma, LiftingSettings())
        tri_face = np.asarray(surface.face_names, dtype=object)[surface.triangle_face]
        for face in ("top", "front"):
            sel = tri_face == face
            if not sel.any():
                continue
            Y = surface.triangles[sel].mean(axis=1)
            nrm = surface.face_normals[sel]
            for c in cap.cameras:
                T, E = true[c], est[c]
                X = Y @ (E.R.T @ T.R @ RG).T + E.R.T @ (T.R @ tG + T.t - E.t)
                pose = out[c].cad_pose
                got = Y if pose is None else pose.apply(Y)
                errs.setdefault((c, face, "aligned"), []).append(np.sum((got - X) * nrm, axis=1))
                errs.setdefault((c, face, "nominal"), []).append(np.sum((Y - X) * nrm, axis=1))
    result: dict[str, dict[str, float]] = {}
    for (c, face, kind), parts in sorted(errs.items()):
        e = np.concatenate(parts)
        result.setdefault(f"{c} / {face}", {})[kind] = float(np.sqrt(np.mean(e * e)))
    return result


def calibration_draws(
    archive_root: Path, n: int, method: str = "hybrid", *, images: bool = True
) -> list[dict]:
    """Coverage and error of the lifting over ``n`` re-drawn calibration estimates."""
    import numpy as np

    from inspection.io.models import Calibration
    from inspection.simulate.weld import perturb_calibration
    from inspection.weld.camera import cameras_from_calibration
    from inspection.weld.lifting import CalibrationSigma

    caps = _labelled_captures(archive_root, images and method == "hybrid")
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
    CalibrationSigma.from_calibration(cal)  # checks the block before the long loop
    out = []
    for k in range(n):
        est = perturb_calibration(np.random.default_rng([20261201, k]), true_cams, block)
        m = lift_captures(caps, method, cameras=est)["metrics"]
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
    if not args.via_inspector:
        import numpy as np

        caps = _labelled_captures(archive, images=not args.no_images)
        for method in ("hybrid", "baseline"):
            t1 = time.perf_counter()
            lifted = lift_captures(caps, method)
            w3 = lifted["metrics"]
            sec = np.asarray(lifted["seconds"])
            defective = sec[[bool(lab.defects) for _, lab, _, _ in caps]]
            results[method] = {
                "inspect_s": time.perf_counter() - t1,
                "weld_3d": w3.to_json(),
                "breakdown": error_breakdown(w3, lifted["lifted"], lifted["truths"]),
                "geometry_s": {
                    "median": float(np.median(sec)),
                    "p90": float(np.percentile(sec, 90)),
                    "max": float(sec.max()),
                    "median_defective": float(np.median(defective)) if defective.size else None,
                },
                "images": not args.no_images and method == "hybrid",
            }
        del caps
    for method in ("hybrid", "baseline") if args.via_inspector else ():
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
    draws = (
        calibration_draws(archive, args.calibration_draws, images=not args.no_images)
        if args.calibration_draws
        else []
    )
    check = alignment_check(archive, args.alignment_check) if args.alignment_check else {}
    size = Archive(archive).open_capture(next(iter(Archive(archive).capture_refs()))).calibration
    size = "x".join(str(v) for v in next(iter(size.cameras.values())).image_size)
    return {
        "alignment_check": check,
        "calibration_draws": draws,
        "archive": str(archive),
        "captures": n_caps,
        "seed": args.seed if sim_s > 1.0 else "(archive reused)",
        "size": size,
        "simulate_s": sim_s,
        "machine": f"{platform.node()} {platform.machine()} {platform.processor() or ''} python "
        f"{platform.python_version()}, {os.cpu_count()} cores, load average "
        f"{os.getloadavg()[0]:.1f} at the end",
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
        if "breakdown" not in r:
            continue
        g = r["geometry_s"]
        print(
            f"{method}: geometry stage per capture median {g['median']:.3f} s, p90 {g['p90']:.3f} s, "
            f"max {g['max']:.3f} s (defective captures: median {_fmt(g['median_defective'], '.3f')} s); "
            f"images {'yes' if r['images'] else 'no'}; cross-face truths {r['weld_3d']['n_cross_face']}, "
            f"continuous {r['weld_3d']['n_continuous']}"
        )
        if method != "hybrid":
            continue
        for kind, by_key in r["breakdown"].items():
            print(f"  by {kind}:")
            for key, v in by_key.items():
                if kind == "length_error_pct":
                    print(
                        f"    {key:<24} truths {v['truths']:4d} mean {v['mean']:6.1f} % median "
                        f"{v['median']:5.1f} % max {v['max']:6.1f} %; signed mean "
                        f"{v['signed_mean']:+5.1f} % median {v['signed_median']:+5.1f} %"
                    )
                else:
                    print(
                        f"    {key:<24} vertices {v['vertices']:6d} mean {v['mean_mm']:.3f} p95 {v['p95_mm']:.3f} "
                        f"max {v['max_mm']:.2f} mm, coverage {100 * v['coverage']:.1f} %"
                    )
    for method, r in res["results"].items():
        if "by_views" not in r:
            continue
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
    for key, v in (res.get("alignment_check") or {}).items():
        print(
            f"alignment check {key}: RMS along the normal {v['aligned']:.3f} mm aligned, "
            f"{v['nominal']:.3f} mm nominal CAD"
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
    p.add_argument(
        "--no-images", action="store_true", help="lift from the masks alone (nominal CAD)"
    )
    p.add_argument(
        "--alignment-check",
        type=int,
        default=0,
        metavar="N",
        help="also compare the CAD alignment of N defective captures with the simulator's truth",
    )
    p.add_argument(
        "--via-inspector",
        action="store_true",
        help="run linesight inspect --segmentation oracle instead of the lifting API",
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
