"""Warehouse at scale: load N synthetic defect records, then time the named queries.

Usage::

    .venv/bin/python benchmarks/warehouse_scale.py                     # 10 M records
    .venv/bin/python benchmarks/warehouse_scale.py --records 1000000 --days 20
    .venv/bin/python benchmarks/warehouse_scale.py --root /tmp/wh --keep   # reuse: --skip-load

The records are generated vectorised (numpy + Arrow, no Python loop per record) as
``days x stations`` inspection slices (3 paint and 2 weld stations by default: 300 slices
for 60 days), each with its decisions and an evaluation slice (every capture labelled:
paint match rows for every observation plus missed truths; weld matches), and written
through the public :class:`warehouse.Warehouse` API, so the load time includes the
schema validation and the atomic swap of every slice. Then each query runs once to warm
up and ``--repeat`` times; the median is reported. Targets (issue 3): ``p_series``,
``u_series`` and ``pr_segment_table`` under 1 s each.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import statistics
import sys
import tempfile
import time
from datetime import UTC, date, datetime, timedelta
from pathlib import Path

import numpy as np
import pyarrow as pa

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import duckdb  # noqa: E402

from warehouse import InspectionVersion, Run, Warehouse  # noqa: E402

TARGET_QUERIES = ("p_series", "u_series", "pr_segment_table")
OTHER_QUERIES = (
    "c_np_inputs",
    "pr_segment",
    "pr_colour_table",
    "traceability",
    "processing_time",
    "decision_confusion",
    "latest_versions",
)
COLOURS = np.array(["black", "dark blue", "dark silver", "purple", "white", "red"])
HEX = np.frombuffer(b"0123456789abcdef", dtype=np.uint8)


def machine() -> dict[str, object]:
    """CPU model, cores, RAM and library versions of this machine."""
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    ram = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2**30
    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "ram_gib": round(ram, 1),
        "python": platform.python_version(),
        "duckdb": duckdb.__version__,
        "pyarrow": pa.__version__,
    }


# --------------------------------------------------------------------------- generators


def ids(prefix: bytes, numbers: np.ndarray, width: int) -> pa.Array:
    """Strings ``prefix + zero-padded number`` for an int array, without a Python loop."""
    n = len(numbers)
    digits = np.zeros((n, width), dtype=np.uint8)
    v = numbers.astype(np.int64).copy()
    for k in range(width - 1, -1, -1):
        digits[:, k] = ord("0") + v % 10
        v //= 10
    raw = np.concatenate([np.tile(np.frombuffer(prefix, np.uint8), (n, 1)), digits], axis=1)
    size = raw.shape[1]
    offsets = np.arange(0, (n + 1) * size, size, dtype=np.int32)
    return pa.StringArray.from_buffers(n, pa.py_buffer(offsets), pa.py_buffer(raw.tobytes()))


def record_ids(rng: np.random.Generator, n: int) -> pa.Array:
    """``d-`` + 20 random hex digits, like records-v1 ids."""
    b = rng.integers(0, 256, size=(n, 10), dtype=np.uint8)
    hexed = np.empty((n, 22), dtype=np.uint8)
    hexed[:, 0], hexed[:, 1] = ord("d"), ord("-")
    hexed[:, 2::2] = HEX[b >> 4]
    hexed[:, 3::2] = HEX[b & 15]
    offsets = np.arange(0, (n + 1) * 22, 22, dtype=np.int32)
    return pa.StringArray.from_buffers(n, pa.py_buffer(offsets), pa.py_buffer(hexed.tobytes()))


def lists(values: pa.Array, lengths: np.ndarray) -> pa.Array:
    offsets = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int32)
    return pa.ListArray.from_arrays(pa.array(offsets), values)


def fixed(values: np.ndarray, k: int) -> pa.Array:
    """(n, k) numbers -> a list array of n lists of k values."""
    n = values.shape[0]
    return lists(pa.array(values.reshape(-1)), np.full(n, k))


def synthetic_slice(
    rng: np.random.Generator,
    *,
    serial: int,
    day: date,
    station: str,
    kind: str,
    n_records: int,
    model_version: str,
    n_segments: int = 24,
) -> dict[str, pa.Table | list[dict]]:
    """One day x station of synthetic results: records, decisions, evaluation rows."""
    n_caps = max(1, n_records // 3)
    cap_no = serial * 10_000_000 + np.arange(n_caps)
    prefix = b"BMP-" if kind == "deflectometry" else b"MOD-"
    capture_id = ids(prefix, cap_no, 9)
    part_id = ids(prefix[:-1] + b"P", cap_no, 9)
    # defects per capture: about 40 % of the captures hold none, the others ~5
    owner = np.sort(rng.integers(0, max(1, int(0.6 * n_caps)), size=n_records))
    n_def = np.bincount(owner, minlength=n_caps)
    t0 = datetime(day.year, day.month, day.day, tzinfo=UTC)
    cap_time = t0 + (rng.random(n_caps) * 86_000.0) * timedelta(seconds=1)
    rec_time = pa.array(cap_time[owner] + timedelta(seconds=60), pa.timestamp("us", tz="UTC"))
    n = n_records
    rid = record_ids(rng, n)
    common = {
        "record_id": rid,
        "capture_id": capture_id.take(pa.array(owner)),
        "part_id": part_id.take(pa.array(owner)),
        "station_id": pa.array(np.full(n, station)),
        "kind": pa.array(np.full(n, kind)),
        "confidence": pa.array(np.round(rng.uniform(0.3, 1.0, n), 4)),
        "model_version": pa.array(np.full(n, model_version)),
        "inspected_at": rec_time,
    }
    eval_rows: dict[str, pa.Table] = {}
    if kind == "deflectometry":
        n_obs = 1 + (rng.random(n) < 0.25)
        m = int(n_obs.sum())
        seg = rng.integers(1, n_segments + 1, size=m)
        cx, cy = rng.uniform(0, 1024, m), rng.uniform(0, 768, m)
        half = rng.integers(3, 20, size=m)
        obs = pa.StructArray.from_arrays(
            [
                pa.array(seg),
                fixed(np.round(np.stack([cx, cy], 1), 2), 2),
                fixed(
                    np.stack([cx - half, cy - half, cx + half, cy + half], 1).astype(np.int64), 4
                ),
                pa.array((4 * half * half).astype(np.int64)),
            ],
            names=["segment", "centroid_px", "bbox_px", "area_px"],
        )
        records = pa.table(
            {
                **common,
                "class": pa.array(np.full(n, "surface_defect")),
                "part_uv_mm": fixed(np.round(rng.uniform(0, 840, (n, 2)), 2), 2),
                "area_mm2": pa.array(np.round(rng.gamma(2.0, 1.5, n), 3)),
                "observations": lists(obs, n_obs),
            }
        )
        # evaluation: each observation TP (85 %) or FP; ~10 % extra missed truths (FN)
        obs_owner = np.repeat(owner, n_obs)
        obs_record = np.repeat(np.arange(n), n_obs)
        obs_index = np.concatenate([np.zeros(1, np.int64), np.cumsum(n_obs)[:-1]])
        obs_no = np.arange(m) - np.repeat(obs_index, n_obs)
        tp = rng.random(m) < 0.85
        n_fn = m // 10
        fn_owner = rng.integers(0, n_caps, n_fn)
        outcome = np.concatenate([np.where(tp, "TP", "FP"), np.full(n_fn, "FN")])
        mcap = np.concatenate([obs_owner, fn_owner])
        defect_no = np.arange(m + n_fn)
        defect_id = ids(b"t", defect_no, 7)
        has_truth = np.concatenate([tp, np.ones(n_fn, bool)])
        has_pred = np.concatenate([np.ones(m, bool), np.zeros(n_fn, bool)])
        rec_for = np.concatenate([obs_record, np.zeros(n_fn, np.int64)])
        matches = pa.table(
            {
                "capture_id": capture_id.take(pa.array(mcap)),
                "segment": pa.array(np.concatenate([seg, rng.integers(1, n_segments + 1, n_fn)])),
                "outcome": pa.array(outcome),
                "defect_id": pa.array(defect_id.to_numpy(zero_copy_only=False), mask=~has_truth),
                "record_id": pa.array(
                    rid.take(pa.array(rec_for)).to_numpy(zero_copy_only=False), mask=~has_pred
                ),
                "observation": pa.array(
                    np.concatenate([obs_no, np.zeros(n_fn, np.int64)]), mask=~has_pred
                ),
                "distance_px": pa.array(rng.uniform(0, 10, m + n_fn), mask=~(has_truth & has_pred)),
                "radius_px": pa.array(rng.uniform(12, 30, m + n_fn), mask=~has_truth),
            }
        )
        truth_caps = np.zeros(n_caps, bool)
        truth_caps[mcap[has_truth]] = True
        traced = np.zeros(n_caps, bool)
        traced[obs_owner[tp]] = True
        eval_caps = pa.table(
            {
                "capture_id": capture_id,
                "part_id": part_id,
                "kind": pa.array(np.full(n_caps, kind)),
                "colour": pa.array(COLOURS[cap_no % len(COLOURS)]),
                "segments": lists(
                    pa.array(np.tile(np.arange(1, n_segments + 1), n_caps)),
                    np.full(n_caps, n_segments),
                ),
                "n_truth": pa.array(np.bincount(mcap[has_truth], minlength=n_caps)),
                "truth_nok": pa.array(truth_caps),
                "decision": pa.array(np.where(n_def > 0, "NOK", "OK")),
                "traced": pa.array(traced),
            }
        )
        eval_rows = {"captures": eval_caps, "paint_matches": matches}
    else:
        k = rng.integers(4, 11, size=n)
        total = int(k.sum())
        base = rng.uniform(0, 200, (n, 3))
        steps = rng.normal(0, 1.0, (total, 3))
        pts = np.repeat(base, k, axis=0) + steps
        vertices = fixed(np.round(pts, 3), 3)
        faces = np.array(["top", "front", "busbar_1", "busbar_2"])
        n_faces = 1 + (rng.random(n) < 0.4)
        face_vals = faces[rng.integers(0, 4, int(n_faces.sum()))]
        n_views = 1 + (rng.random(n) < 0.6)
        first_view = np.where(n_views == 2, "top", np.array(["top", "edge"])[rng.integers(0, 2, n)])
        starts = np.concatenate([[0], np.cumsum(n_views)[:-1]])
        within = np.arange(int(n_views.sum())) - np.repeat(starts, n_views)
        view_vals = np.where(within == 0, np.repeat(first_view, n_views), "edge")
        sources = np.array(["triangulated", "ray_cast", "monocular"])[rng.integers(0, 3, total)]
        records = pa.table(
            {
                **common,
                "class": pa.array(np.where(rng.random(n) < 0.8, "scratch", "missing_weld")),
                "polyline_mm": lists(vertices, k),
                "length_mm": pa.array(np.round(rng.gamma(3.0, 3.0, n), 3)),
                "cad_faces": lists(pa.array(face_vals), n_faces),
                "sigma_mm": lists(pa.array(np.round(rng.uniform(0.1, 0.6, total), 4)), k),
                "bound95_mm": pa.array(np.round(rng.uniform(0.5, 2.0, n), 4)),
                "point_source": lists(pa.array(sources), k),
                "views": lists(pa.array(view_vals), n_views),
            }
        )
        matched = rng.random(n) < 0.8
        mi = np.flatnonzero(matched)
        n_s = rng.integers(5, 40, len(mi))
        wm = pa.table(
            {
                "capture_id": capture_id.take(pa.array(owner[mi])),
                "record_id": rid.take(pa.array(mi)),
                "defect_id": ids(b"t", mi, 7),
                "class": records.column("class").take(pa.array(mi)),
                "n_samples": pa.array(n_s),
                "n_within": pa.array(n_s - rng.integers(0, 3, len(mi)).clip(0, n_s)),
                "mean_error_mm": pa.array(rng.gamma(2.0, 0.3, len(mi))),
                "max_error_mm": pa.array(rng.gamma(4.0, 0.4, len(mi))),
                "n_within_bound95": pa.array((n_s * 0.9).astype(np.int64)),
            }
        )
        truth_nok = n_def > 0
        traced = np.zeros(n_caps, bool)
        traced[owner[mi]] = True
        eval_caps = pa.table(
            {
                "capture_id": capture_id,
                "part_id": part_id,
                "kind": pa.array(np.full(n_caps, kind)),
                "n_truth": pa.array(n_def),
                "truth_nok": pa.array(truth_nok),
                "decision": pa.array(np.where(n_def > 0, "NOK", "OK")),
                "traced": pa.array(traced),
            }
        )
        eval_rows = {"captures": eval_caps, "weld_matches": wm}
    decisions = pa.table(
        {
            "capture_id": capture_id,
            "part_id": part_id,
            "station_id": pa.array(np.full(n_caps, station)),
            "decision": pa.array(np.where(n_def > 0, "NOK", "OK")),
            "n_defects": pa.array(n_def),
            "reasons": lists(
                pa.array(np.full(int((n_def > 0).sum()), "defect")), (n_def > 0).astype(np.int64)
            ),
            "model_version": pa.array(np.full(n_caps, model_version)),
            "processing_s": pa.array(np.round(rng.gamma(9.0, 0.2, n_caps), 3)),
        }
    )
    return {"records": records, "decisions": decisions, "eval": eval_rows}


# --------------------------------------------------------------------------- main


def load(wh: Warehouse, args: argparse.Namespace) -> dict[str, float]:
    rng = np.random.default_rng(args.seed)
    version = InspectionVersion("bench-model-1", "cfg-0001", "bench")
    paint = [f"paint-{i + 1:02d}" for i in range(args.paint_stations)]
    weld = [f"weld-{i + 1:02d}" for i in range(args.weld_stations)]
    stations = [(s, "deflectometry") for s in paint] + [(s, "dual_view_weld") for s in weld]
    n_slices = args.days * len(stations)
    per = np.full(n_slices, args.records // n_slices)
    per[: args.records - per.sum()] += 1
    gen_s = write_s = 0.0
    start = date(2026, 12, 1)
    serial = 0
    for di in range(args.days):
        day = start + timedelta(days=di)
        for station, kind in stations:
            t = time.perf_counter()
            data = synthetic_slice(
                rng,
                serial=serial,
                day=day,
                station=station,
                kind=kind,
                n_records=int(per[serial]),
                model_version=version.model_version,
            )
            t1 = time.perf_counter()
            run = Run(
                f"run-{day}",
                datetime(day.year, day.month, day.day, 23, tzinfo=UTC),
                datetime(day.year, day.month, day.day, 23, 30, tzinfo=UTC),
            )
            wh.write_inspection_slice(
                day, station, version, run, data["records"], data["decisions"]
            )
            wh.write_evaluation(day, station, version, **data["eval"])
            t2 = time.perf_counter()
            gen_s += t1 - t
            write_s += t2 - t1
            serial += 1
            if not args.quiet and serial % 25 == 0:
                print(f"  {serial}/{n_slices} slices, write {write_s:.1f} s", flush=True)
    return {"generate_s": gen_s, "load_s": write_s, "slices": n_slices}


def time_queries(wh: Warehouse, names: tuple[str, ...], repeat: int) -> dict[str, dict[str, float]]:
    out = {}
    for name in names:
        t = time.perf_counter()
        frame = wh.query(name)
        first = time.perf_counter() - t
        runs = []
        for _ in range(repeat):
            t = time.perf_counter()
            wh.query(name)
            runs.append(time.perf_counter() - t)
        out[name] = {"first_s": first, "median_s": statistics.median(runs), "rows": len(frame)}
    return out


def main(argv: list[str] | None = None) -> dict[str, object]:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--records", type=int, default=10_000_000)
    ap.add_argument("--days", type=int, default=60)
    ap.add_argument("--paint-stations", type=int, default=3)
    ap.add_argument("--weld-stations", type=int, default=2)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument(
        "--root", type=Path, default=None, help="warehouse folder (default: a temp dir)"
    )
    ap.add_argument("--keep", action="store_true", help="keep the warehouse folder")
    ap.add_argument("--skip-load", action="store_true", help="query an existing --root")
    ap.add_argument("--json", type=Path, default=None, help="also write the results here")
    ap.add_argument("--quiet", action="store_true")
    args = ap.parse_args(argv)

    root = args.root or Path(tempfile.mkdtemp(prefix="linesight-wh-"))
    result: dict[str, object] = {"machine": machine(), "root": str(root)}
    if not args.quiet:
        print(json.dumps(result["machine"]))
    try:
        wh = Warehouse(root)
        if not args.skip_load:
            result["load"] = load(wh, args)
        counts = wh.query("row_counts")
        result["rows"] = {r.table_name: int(r.n_rows) for r in counts.itertuples() if r.n_rows}
        result["disk_mib"] = round(
            sum(p.stat().st_size for p in (root / "parquet").rglob("*") if p.is_file()) / 2**20, 1
        )
        result["queries"] = time_queries(wh, TARGET_QUERIES + OTHER_QUERIES, args.repeat)
        result["targets_met"] = all(result["queries"][q]["median_s"] < 1.0 for q in TARGET_QUERIES)
        wh.close()
    finally:
        if args.root is None and not args.keep:
            shutil.rmtree(root, ignore_errors=True)
    if not args.quiet:
        print(json.dumps({k: v for k, v in result.items() if k != "machine"}, indent=1))
    if args.json:
        args.json.write_text(json.dumps(result, indent=1) + "\n")
    return result


if __name__ == "__main__":
    main()
