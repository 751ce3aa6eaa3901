"""Weld calibration on simulated dots: recovered versus true parameters (issue 4).

For each image size and seed: write a station with circle-grid images
(:func:`linesight.simulation.weld.simulate_weld_archive` with ``dots=True``, what
``linesight simulate weld OUT --captures 0 --seed S --size WxH --dots`` runs), calibrate it
with ``linesight calibrate`` (:func:`linesight.commands.calibrate.calibrate_station`, to a
separate file) and compare every camera with the simulator's true calibration
(``truth/stations/<station>/calibration/<id>.json``):

- reprojection RMS (px) and the pooled ``pixel_sigma``;
- focal length and principal point errors (px), distortion coefficient errors and the
  largest image displacement the distortion error causes (px);
- rotation error (deg) and camera-centre error (mm);
- ``z = error / reported sigma`` for f, c, each rotation-vector and translation component
  and each camera-centre component: an honest uncertainty has ``|z|`` mostly below 2 and
  rarely above 3, and an RMS of ``z`` near 1 over many seeds.

Usage::

    .venv/bin/python benchmarks/weld_calibration.py                        # 1296x972 and 2592x1944
    .venv/bin/python benchmarks/weld_calibration.py --sizes 1296x972 --seeds 0 1 2 3
    .venv/bin/python benchmarks/weld_calibration.py --work /tmp/calbench   # keep / reuse archives
    .venv/bin/python benchmarks/weld_calibration.py --json                 # one JSON object

Simulating a full-size (2592x1944) station takes a few minutes (16 ray-traced frames).
"""

from __future__ import annotations

import argparse
import json
import platform
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from inspection.io.models import Calibration
from inspection.weld.camera import Camera, cameras_from_calibration, rvec_from_rotation
from linesight.commands.calibrate import calibrate_station
from linesight.simulation.weld import simulate_weld_archive

STATION = "weld-01"


def distortion_displacement_px(est: Camera, true: Camera, n: int = 41) -> float:
    """Largest image shift (px) between the estimated and true distortion, same rays.

    Normalised coordinates covering the true camera's image are distorted with each
    model and mapped with the true ``K``, so only the distortion difference counts.
    """
    w, h = true.image_size
    xs, ys = np.meshgrid(np.linspace(0, w - 1, n), np.linspace(0, h - 1, n))
    K = true.K
    x = (xs.ravel() - K[0, 2]) / K[0, 0]
    y = (ys.ravel() - K[1, 2]) / K[1, 1]

    def distort(d: np.ndarray) -> np.ndarray:
        k1, k2, p1, p2, k3 = d
        r2 = x * x + y * y
        radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
        xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
        yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
        return np.column_stack([K[0, 0] * xd, K[1, 1] * yd])

    return float(np.abs(distort(est.dist) - distort(true.dist)).max())


def compare(report_cam: dict[str, Any], est: Camera, true: Camera) -> dict[str, Any]:
    s = report_cam["sigma"]
    d_f = np.array([est.K[0, 0] - true.K[0, 0], est.K[1, 1] - true.K[1, 1]])
    d_c = np.array([est.K[0, 2] - true.K[0, 2], est.K[1, 2] - true.K[1, 2]])
    d_rvec = rvec_from_rotation(est.R @ true.R.T)  # small-angle error, module-to-camera
    d_rv_direct = est.rvec - true.rvec
    d_t = est.t - true.t
    d_centre = est.center - true.center
    z = {
        "f": (d_f / [s["fx"], s["fy"]]).tolist(),
        "c": (d_c / [s["cx"], s["cy"]]).tolist(),
        "rvec": (d_rv_direct / np.asarray(s["rvec"])).tolist(),
        "t": (d_t / np.asarray(s["t_mm"])).tolist(),
        "centre": (d_centre / np.asarray(s["center_mm"])).tolist(),
    }
    all_z = np.concatenate([np.asarray(v) for v in z.values()])
    return {
        "camera": est.name,
        "rms_px": report_cam["rms_px"],
        "views_used": sum(v["status"] == "used" for v in report_cam["views"]),
        "views": len(report_cam["views"]),
        "df_px": d_f.tolist(),
        "dc_px": d_c.tolist(),
        "sigma_f_px": [s["fx"], s["fy"]],
        "sigma_c_px": [s["cx"], s["cy"]],
        "ddist": (est.dist - true.dist).tolist(),
        "sigma_dist": s["dist"],
        "distortion_shift_px": distortion_displacement_px(est, true),
        "rotation_error_deg": float(np.rad2deg(np.linalg.norm(d_rvec))),
        "centre_error_mm": float(np.linalg.norm(d_centre)),
        "sigma_centre_mm": s["center_mm"],
        "z": z,
        "max_abs_z": float(np.abs(all_z).max()),
        "fixture_spread_mm": report_cam["fixture_spread_mm"],
    }


def run_case(work: Path, size: tuple[int, int], seed: int, fix_k3: bool) -> dict[str, Any]:
    root = work / f"weld-{size[0]}x{size[1]}-seed{seed}"
    t0 = time.perf_counter()
    if not (root / "archive.json").is_file():
        simulate_weld_archive(root, captures=0, seed=seed, size=size, dots=True, station_id=STATION)
    t_sim = time.perf_counter() - t0
    truth_files = sorted((root / "truth" / "stations" / STATION / "calibration").glob("*.json"))
    true_cal = Calibration.model_validate_json(truth_files[0].read_text(encoding="utf-8"))
    out = root / "calibrated.json"
    t0 = time.perf_counter()
    report = calibrate_station(
        root, STATION, true_cal.calibration_id, out=out, force=True, fix_k3=fix_k3
    )
    t_cal = time.perf_counter() - t0
    est = cameras_from_calibration(Calibration.model_validate_json(out.read_text(encoding="utf-8")))
    true = cameras_from_calibration(true_cal)
    cams = [compare(c, est[c["camera"]], true[c["camera"]]) for c in report["cameras"]]
    return {
        "size": f"{size[0]}x{size[1]}",
        "seed": seed,
        "simulate_s": t_sim,
        "calibrate_s": t_cal,
        "pixel_sigma": report["pixel_sigma"],
        "warnings": report["warnings"],
        "cameras": cams,
    }


def print_case(case: dict[str, Any]) -> None:
    print(
        f"\n== {case['size']} seed {case['seed']}: calibrate {case['calibrate_s']:.1f} s "
        f"(simulate {case['simulate_s']:.1f} s), pixel_sigma {case['pixel_sigma']:.4f} px"
    )
    for c in case["cameras"]:
        print(
            f"  {c['camera']:>5}: RMS {c['rms_px']:.4f} px, views {c['views_used']}/{c['views']}; "
            f"|df| {np.abs(c['df_px']).max():.3f} px (sigma {max(c['sigma_f_px']):.3f}), "
            f"|dc| {np.abs(c['dc_px']).max():.3f} px (sigma {max(c['sigma_c_px']):.3f})"
        )
        dd = ", ".join(f"{v:+.2e}" for v in c["ddist"])
        sd = ", ".join(f"{v:.1e}" for v in c["sigma_dist"])
        print(
            f"         ddist [{dd}] (sigma [{sd}]); distortion error <= {c['distortion_shift_px']:.3f} px"
        )
        print(
            f"         rotation error {c['rotation_error_deg']:.4f} deg, camera-centre error "
            f"{c['centre_error_mm']:.3f} mm (sigma {np.round(c['sigma_centre_mm'], 3).tolist()} mm), "
            f"fixture spread {c['fixture_spread_mm']:.3f} mm"
        )
        zs = "  ".join(f"{k} {np.round(v, 1).tolist()}" for k, v in c["z"].items())
        print(f"         z = error/sigma: {zs}; max |z| {c['max_abs_z']:.2f}")
    for w in case["warnings"]:
        print(f"  warning: {w}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sizes", nargs="+", default=["1296x972", "2592x1944"], help="WxH image sizes")
    ap.add_argument("--seeds", nargs="+", type=int, default=[0], help="simulator seeds")
    ap.add_argument("--work", type=Path, default=None, help="keep (and reuse) archives here")
    ap.add_argument("--fix-k3", action="store_true", help="hold k3 at 0")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args()
    sizes = [tuple(int(v) for v in s.lower().split("x")) for s in args.sizes]
    with tempfile.TemporaryDirectory(prefix="weld-calibration-") as tmp:
        work = args.work if args.work is not None else Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        cases = []
        for size in sizes:
            for seed in args.seeds:
                case = run_case(work, size, seed, args.fix_k3)
                cases.append(case)
                if not args.json:
                    print_case(case)
    z_all = np.concatenate(
        [
            np.concatenate([np.asarray(v) for v in c["z"].values()])
            for case in cases
            for c in case["cameras"]
        ]
    )
    summary = {
        "machine": f"{platform.processor() or platform.machine()}, {platform.python_version()}",
        "fix_k3": args.fix_k3,
        "z_rms": float(np.sqrt(np.mean(z_all**2))),
        "z_max_abs": float(np.abs(z_all).max()),
        "z_fraction_within_2": float(np.mean(np.abs(z_all) <= 2)),
        "z_fraction_within_3": float(np.mean(np.abs(z_all) <= 3)),
        "cases": cases,
    }
    if args.json:
        print(json.dumps(summary, indent=1))
    else:
        print(
            f"\nover {len(z_all)} error/sigma ratios: RMS {summary['z_rms']:.2f}, max |z| "
            f"{summary['z_max_abs']:.2f}, {100 * summary['z_fraction_within_2']:.0f} % within 2, "
            f"{100 * summary['z_fraction_within_3']:.0f} % within 3 ({summary['machine']})"
        )


if __name__ == "__main__":
    main()
