"""Small, realistic demo data for every dashboard view, and a demo site to preview them.

``python -m dashboards.demo OUT_DIR [--seed N]`` writes the site of :func:`demo_frames`
without running the pipeline; tests use the same frames.

The numbers are simulated, not measured: a paint line (station ``paint-01``, 24
segments per bumper half as in the paint paper, six colours) and a weld line
(``weld-01``, battery modules against a 6 s takt), over 20 days, with a rise in NOK
parts and a slow drift in weld processing time in the last week so that the SPC charts
have something to flag. The paint cycle of 45 s is a demo value.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import pandas as pd
import trimesh

from dashboards.html import build_site
from dashboards.pages import DashboardData, WeldScene, dashboard_pages, data_date_range
from dashboards.weld3d import weld_records_frame
from inspection.metrics.tables import score_table
from inspection.records import WeldRecord, assign_record_ids, record_id
from inspection.spc import cusum_chart, p_chart, xbar_r_chart

__all__ = ["DEMO_TAKT_S", "build_demo_site", "demo_frames", "demo_module_mesh", "main"]

DEMO_TAKT_S = {"deflectometry": 45.0, "dual_view_weld": 6.0}
"""Takt per station kind in the demo: paint cycle per part (demo value), weld 6 s."""

COLOURS = ("black", "dark blue", "dark silver", "purple", "white", "red")
N_SEGMENTS = 24
N_DAYS = 20
MODEL_VERSION = "demo-0.1"
_SEGMENT_SIZE_PX = (1024, 768)
_MM_PER_PX = 0.16


@dataclass(frozen=True)
class _Day:
    day: str
    shifted: bool  # in the last week: more NOK parts, slower weld processing


def _days(start: str = "2026-11-02") -> list[_Day]:
    dates = pd.date_range(start, periods=N_DAYS, freq="D")
    return [_Day(d.strftime("%Y-%m-%d"), k >= N_DAYS - 7) for k, d in enumerate(dates)]


def _processing(rng: np.random.Generator, days: list[_Day]) -> pd.DataFrame:
    rows = []
    for d in days:
        for k in range(12):
            rows.append(
                (
                    d.day,
                    f"BMP-{d.day[5:7]}{d.day[8:]}{k:02d}-P",
                    "paint-01",
                    "deflectometry",
                    max(5.0, rng.normal(38.0, 3.5)),
                )
            )
        for k in range(30):
            drift = 0.6 if d.shifted else 0.0
            rows.append(
                (
                    d.day,
                    f"MOD-{d.day[5:7]}{d.day[8:]}{k:02d}-W",
                    "weld-01",
                    "dual_view_weld",
                    max(1.0, rng.gamma(60.0, (4.3 + drift) / 60.0)),
                )
            )
    return pd.DataFrame(rows, columns=["day", "capture_id", "station_id", "kind", "processing_s"])


def _nok_counts(
    rng: np.random.Generator, days: list[_Day], station: str, n: int, p: float
) -> pd.DataFrame:
    nok = [rng.binomial(n, 2.5 * p if d.shifted else p) for d in days]
    return pd.DataFrame(
        {"day": [d.day for d in days], "station_id": station, "captures": n, "nok": nok}
    )


def _traceability(
    rng: np.random.Generator, days: list[_Day], decisions: pd.DataFrame
) -> pd.DataFrame:
    frame = decisions.copy()
    frame["reinspection_rate"] = frame["nok"] / frame["captures"]
    base = np.where(frame["station_id"] == "weld-01", 0.91, 0.88)
    frame["traceability_coverage"] = np.clip(rng.normal(base, 0.04), 0.0, 1.0)
    frame.loc[frame["nok"] == 0, "traceability_coverage"] = np.nan  # no defective part: NA
    frame["lineage_complete_share"] = np.clip(rng.normal(0.995, 0.006, len(frame)), 0.0, 1.0)
    return frame[
        [
            "day",
            "station_id",
            "traceability_coverage",
            "reinspection_rate",
            "lineage_complete_share",
        ]
    ]


def _segment_colour_counts(rng: np.random.Generator) -> pd.DataFrame:
    rows = []
    for segment in range(1, N_SEGMENTS + 1):
        curved = segment in (8, 9, 10)  # the paper's highly curved segments: more false positives
        for colour in COLOURS:
            if segment == N_SEGMENTS:  # a segment that saw nothing: every ratio NA
                rows.append((segment, colour, 0, 0, 0))
                continue
            truths = rng.poisson(3.0)
            recall = 0.72 if colour == "white" else 0.9
            tp = rng.binomial(truths, recall)
            fp = rng.poisson(1.4 if curved else 0.25)
            rows.append((segment, colour, tp, fp, truths - tp))
    return pd.DataFrame(rows, columns=["segment", "colour", "tp", "fp", "fn"])


def _segments(part_id: str, capture_id: str) -> list[dict]:
    rows = []
    w, h = _SEGMENT_SIZE_PX
    for k in range(N_SEGMENTS):
        r, c = divmod(k, 6)
        affine = [[_MM_PER_PX, 0.0, 140.0 * c], [0.0, _MM_PER_PX, 115.0 * r]]
        rows.append(
            {
                "part_id": part_id,
                "capture_id": capture_id,
                "segment": k + 1,
                "pixel_to_part_mm": affine,
                "width_px": w,
                "height_px": h,
            }
        )
    return rows


def _paint_parts(
    rng: np.random.Generator, days: list[_Day]
) -> tuple[pd.DataFrame, pd.DataFrame, pd.DataFrame]:
    records, segments, truth = [], [], []
    for k in range(6):
        part = f"BMP-{101 + k:06d}"
        day = days[3 * k].day
        captures = [f"{part}-{day[5:7]}{day[8:]}08"]
        if k == 0:  # re-inspected after rework: a second capture of the same part
            captures.append(f"{part}-{day[5:7]}{day[8:]}15")
        n_truth = int(rng.integers(2, 6))
        uv = np.column_stack([rng.uniform(20, 840, n_truth), rng.uniform(20, 440, n_truth)])
        size = rng.uniform(0.8, 4.0, n_truth)
        for j in range(n_truth):
            truth.append(
                {
                    "part_id": part,
                    "defect_id": f"d{j + 1}",
                    "type": rng.choice(["dirt", "fish eye", "crater"]),
                    "u_mm": uv[j, 0],
                    "v_mm": uv[j, 1],
                    "size_mm": size[j],
                }
            )
        for ci, capture in enumerate(captures):
            segments += _segments(part, capture)
            found = rng.random(n_truth) < (0.85 if ci == 0 else 0.5)  # rework removed some
            extra = rng.poisson(0.8)
            points = np.vstack(
                [
                    uv[found] + rng.normal(0, 0.8, (found.sum(), 2)),
                    np.column_stack([rng.uniform(20, 840, extra), rng.uniform(20, 440, extra)]),
                ]
            )
            areas = np.concatenate([np.pi * (size[found] / 2) ** 2, rng.uniform(0.3, 2.0, extra)])
            for (u, v), area in zip(points, areas, strict=True):
                records.append(
                    {
                        "part_id": part,
                        "capture_id": capture,
                        "u_mm": u,
                        "v_mm": v,
                        "area_mm2": area,
                        "confidence": float(np.clip(rng.normal(0.8, 0.12), 0.05, 1.0)),
                        "record_id": record_id(
                            capture, MODEL_VERSION, "surface_defect", f"uv={u:.1f},{v:.1f}"
                        ),
                    }
                )
    return pd.DataFrame(records), pd.DataFrame(segments), pd.DataFrame(truth)


def demo_module_mesh() -> tuple[np.ndarray, np.ndarray, tuple[str, ...], np.ndarray]:
    """A battery-module CAD stand-in: a 390 x 150 x 110 mm housing with three busbars on top.

    Returns
    -------
    vertices : (V, 3) float64
        mm, module frame (origin at a bottom corner, z up).
    faces : (F, 3) int64
    face_names : tuple of str
        ``left``, ``right``, ``front``, ``back``, ``bottom``, ``top``, ``busbar_1..3``.
    triangle_face : (F,) int64
        Face index per triangle: housing triangles by their outward normal, busbar
        triangles by busbar.
    """
    housing = trimesh.creation.box(extents=(390.0, 150.0, 110.0))
    housing.apply_translation((195.0, 75.0, 55.0))
    sides = ("left", "right", "front", "back", "bottom", "top")
    normals = np.array(
        [[-1, 0, 0], [1, 0, 0], [0, -1, 0], [0, 1, 0], [0, 0, -1], [0, 0, 1]], dtype=np.float64
    )
    housing_face = np.argmax(housing.face_normals @ normals.T, axis=1)
    meshes, labels = [housing], [housing_face]
    for b in range(3):
        bar = trimesh.creation.box(extents=(70.0, 24.0, 3.0))
        bar.apply_translation((70.0 + 125.0 * b, 30.0, 111.5))
        meshes.append(bar)
        labels.append(np.full(len(bar.faces), len(sides) + b))
    mesh = trimesh.util.concatenate(meshes)
    names = (*sides, "busbar_1", "busbar_2", "busbar_3")
    return (
        np.asarray(mesh.vertices, dtype=np.float64),
        np.asarray(mesh.faces, dtype=np.int64),
        names,
        np.concatenate(labels).astype(np.int64),
    )


def _weld_records(rng: np.random.Generator) -> pd.DataFrame:
    def curve(points: np.ndarray, n: int) -> np.ndarray:
        """``n`` vertices evenly spaced in arc length along ``points``, with 0.15 mm noise."""
        s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))])
        t = np.linspace(0.0, s[-1], n)
        line = np.column_stack([np.interp(t, s, points[:, j]) for j in range(3)])
        return line + rng.normal(0.0, 0.15, line.shape)

    specs = [
        (
            "scratch",
            np.array([[60.0, 40.0, 110.0], [60.0, 0.0, 110.0], [60.0, 0.0, 92.0]]),
            ("top", "front"),
            ("triangulated", "ray_cast"),
        ),
        (
            "scratch",
            np.array([[250.0, 120.0, 110.0], [300.0, 100.0, 110.0]]),
            ("top",),
            ("triangulated",),
        ),
        (
            "missing_weld",
            np.array([[185.0, 24.0, 113.0], [205.0, 36.0, 113.0]]),
            ("busbar_2",),
            ("monocular",),
        ),
    ]
    records = []
    for cls, points, faces, sources in specs:
        line = curve(points, 9)
        sigma = rng.uniform(0.2, 0.5, len(line))
        length = float(np.linalg.norm(np.diff(line, axis=0), axis=1).sum())
        records.append(
            WeldRecord(
                record_id="",
                capture_id="MOD-004711-101233",
                part_id="MOD-004711",
                station_id="weld-01",
                class_=cls,
                confidence=float(rng.uniform(0.6, 0.98)),
                model_version=MODEL_VERSION,
                inspected_at="2026-11-21T10:12:40Z",
                polyline_mm=tuple(map(tuple, line)),
                length_mm=length,
                cad_faces=faces,
                sigma_mm=tuple(sigma),
                bound95_mm=float(2.8 * sigma.max()),
                point_source=tuple(
                    sources[min(i * len(sources) // len(line), len(sources) - 1)]
                    for i in range(len(line))
                ),
                views=("top", "edge"),
            )
        )
    return weld_records_frame(assign_record_ids(records))


def demo_frames(rng: np.random.Generator) -> DashboardData:
    """Small simulated frames for every view (see the module docstring).

    Parameters
    ----------
    rng : numpy.random.Generator
        Source of randomness; the same seed gives the same frames.

    Returns
    -------
    DashboardData
        Every field filled: three SPC charts (p chart of paint NOK parts per day,
        X-bar/R and CUSUM of weld processing time with days as subgroups, each with the
        days as point labels), score tables per segment and colour, segment x colour
        counts, traceability per day and station, processing time per capture, paint
        records / segment footprints / truth for six parts (one captured twice), and one
        weld scene with three defect curves (one crossing from ``top`` onto ``front``).
    """
    days = _days()
    labels = [d.day for d in days]
    processing = _processing(rng, days)
    paint_nok = _nok_counts(rng, days, "paint-01", 12, 0.08)
    weld_nok = _nok_counts(rng, days, "weld-01", 30, 0.03)
    decisions = pd.concat([paint_nok, weld_nok], ignore_index=True)
    weld = processing[processing["kind"] == "dual_view_weld"]
    subgroups = [weld.loc[weld["day"] == d, "processing_s"].to_numpy() for d in labels]
    reference = xbar_r_chart(subgroups[:13])  # in-control reference period: Phase II limits
    spc = {
        "Paint: fraction of parts NOK per day (p chart)": p_chart(
            paint_nok["nok"], paint_nok["captures"]
        ),
        "Weld: processing time per day (X-bar / R)": xbar_r_chart(subgroups),
        "Weld: processing time, tabular CUSUM against the first 13 days": cusum_chart(
            subgroups, k=0.5, h=5.0, center=reference.center, sigma=reference.sigma
        ),
    }
    spc_results = {}
    for name, result in spc.items():
        payload = result.to_dict()
        payload["labels"] = labels
        spc_results[name] = payload

    counts = _segment_colour_counts(rng)
    segment_scores = score_table(
        counts.groupby("segment", as_index=False)[["tp", "fp", "fn"]].sum(), ["segment"]
    )
    by_colour = counts.groupby("colour", sort=False, as_index=False)[["tp", "fp", "fn"]].sum()
    colour_scores = score_table(by_colour, ["colour"])
    paint_records, paint_segments, paint_truth = _paint_parts(rng, days)
    vertices, faces, names, triangle_face = demo_module_mesh()
    scene = WeldScene(
        "Module MOD-004711, capture MOD-004711-101233",
        vertices,
        faces,
        names,
        triangle_face,
        _weld_records(rng),
    )
    return DashboardData(
        spc_results=spc_results,
        segment_scores=segment_scores.to_frame(),
        colour_scores=colour_scores.to_frame(),
        segment_colour_counts=counts,
        traceability=_traceability(rng, days, decisions),
        processing=processing,
        takt_s=DEMO_TAKT_S,
        paint_records=paint_records,
        paint_segments=paint_segments,
        paint_truth=paint_truth,
        weld_scenes=(scene,),
    )


def build_demo_site(
    out_dir: str | Path, *, seed: int = 0, generated_at: str | datetime
) -> list[Path]:
    """Write the demo site of :func:`demo_frames` (seeded) to ``out_dir``; returns the pages."""
    data = demo_frames(np.random.default_rng(seed))
    return build_site(
        out_dir,
        dashboard_pages(data),
        generated_at=generated_at,
        inspection_version=f"linesight demo ({MODEL_VERSION}, simulated data)",
        date_range=data_date_range(data),
        title="linesight dashboards (demo data)",
    )


def main(argv: list[str] | None = None) -> int:
    """Command line: ``python -m dashboards.demo OUT_DIR [--seed N]``."""
    parser = argparse.ArgumentParser(
        prog="python -m dashboards.demo", description=__doc__.splitlines()[0]
    )
    parser.add_argument("out_dir", type=Path)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    pages = build_demo_site(args.out_dir, seed=args.seed, generated_at=datetime.now(UTC))
    print(f"wrote {len(pages)} pages; open {pages[0]}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
