"""Write simulated paint deflectometry archives (archive-v1, with labels).

The physics lives in :mod:`inspection.simulate.paint`; this module plans the production
(part ids, colours, capture times over the days, re-inspections), renders every capture,
and writes it through :mod:`inspection.io.writer`: segment PNGs first, then
``labels.json``, and ``capture.json`` last, so a capture is complete only when everything
it names exists.

Determinism: every random draw comes from ``numpy.random.SeedSequence(seed, spawn_key=...)``
keyed by what it is for (the plan of one run, part number, capture of a part), so one seed
gives byte-identical archives whatever ``jobs`` is, and ``append`` with the same seed still
gives new parts (their part numbers differ).
"""

from __future__ import annotations

import json
import multiprocessing
import re
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from datetime import UTC, date, datetime, timedelta
from pathlib import Path

import numpy as np

from inspection.io.models import ArchiveInfo, Station
from inspection.io.writer import write_archive_info, write_json, write_png
from inspection.simulate.paint import (
    PHASE_SCHEDULES,
    draw_part,
    label_defects,
    plan_capture,
    render_segment,
    rework_part,
)

__all__ = ["COLOUR_MIX", "PaintArchiveSummary", "parse_size", "simulate_paint_archive"]

#: Share of each paint colour in the simulated production.
COLOUR_MIX: dict[str, float] = {
    "black": 0.25,
    "dark blue": 0.18,
    "dark silver": 0.18,
    "white": 0.17,
    "red": 0.12,
    "purple": 0.10,
}
#: Share of parts captured a second time (re-inspection; half of them after rework).
RECAPTURE_PROBABILITY = 0.05
#: Production shifts (UTC hours): two shifts with a short change-over.
_SHIFTS_H = ((6.0, 13.75), (14.25, 22.0))
_PART_ID = re.compile(r"^BMP-(\d+)$")
_KEY_PLAN, _KEY_PART, _KEY_CAPTURE, _KEY_REWORK = 0, 1, 2, 3


@dataclass(frozen=True)
class PaintArchiveSummary:
    """What one run wrote."""

    root: Path
    parts: int
    captures: int
    defects: int
    labelled_views: int
    capture_ids: tuple[str, ...]


@dataclass(frozen=True)
class _CaptureTask:
    root: str
    station_id: str
    seed: int
    part_no: int
    part_id: str
    colour: str
    capture_index: int
    rework: bool
    capture_id: str
    captured_at: datetime
    size: tuple[int, int]
    n_segments: int
    schedule: str
    bit_depth: int


def _rng(seed: int, *key: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=key))


def _iso(t: datetime) -> str:
    return t.astimezone(UTC).strftime("%Y-%m-%dT%H:%M:%SZ")


def _existing_ids(root: Path) -> tuple[set[str], int]:
    """Capture folder names already in the archive and the highest ``BMP-n`` part number."""
    ids: set[str] = set()
    top = 0
    captures = root / "captures"
    if not captures.is_dir():
        return ids, top
    for folder in captures.glob("*/*/*"):
        if not folder.is_dir():
            continue
        ids.add(folder.name)
        part_id = None
        cj = folder / "capture.json"
        if cj.is_file():
            try:
                part_id = json.loads(cj.read_text(encoding="utf-8")).get("part_id")
            except (OSError, ValueError, AttributeError):
                part_id = None
        m = _PART_ID.match(str(part_id)) if part_id else None
        if m is None:  # incomplete or foreign capture: fall back on the folder name
            m = _PART_ID.match(folder.name.rsplit("-", 1)[0])
        if m:
            top = max(top, int(m.group(1)))
    return ids, top


def _prepare_root(root: Path, station_id: str, append: bool) -> None:
    """Create (or, with ``append``, check) the archive root and the station."""
    info = root / "archive.json"
    if append:
        if not info.is_file():
            raise ValueError(
                f"{root}: --append needs an existing archive, but there is no archive.json"
            )
        try:
            ArchiveInfo.model_validate_json(info.read_bytes())
        except ValueError as exc:
            raise ValueError(f"{info}: not a linesight archive-v1 archive.json ({exc})") from None
    else:
        if root.exists() and (not root.is_dir() or any(root.iterdir())):
            raise ValueError(
                f"{root} exists and is not empty; choose an empty folder or pass --append "
                "to add parts to the archive there"
            )
        write_archive_info(root)
    station = root / "stations" / station_id / "station.json"
    if station.is_file():
        try:
            existing = Station.model_validate_json(station.read_bytes())
        except ValueError as exc:
            raise ValueError(f"{station}: invalid station.json ({exc})") from None
        if existing.kind != "deflectometry":
            raise ValueError(
                f"{station}: station {station_id!r} is a {existing.kind!r} station, not deflectometry; "
                "choose another --station"
            )
    else:
        write_json(station, {"station_id": station_id, "kind": "deflectometry", "line": "L1"})


def _plan(
    *,
    root: Path,
    station_id: str,
    parts: int,
    seed: int,
    first_part_no: int,
    taken: set[str],
    days: int,
    start: date,
    size: tuple[int, int],
    n_segments: int,
    schedule: str,
    bit_depth: int,
) -> list[_CaptureTask]:
    """Part ids, colours and capture times of a run, in time order."""
    rng = _rng(seed, _KEY_PLAN, first_part_no)
    colours = list(COLOUR_MIX)
    weights = np.array([COLOUR_MIX[c] for c in colours])
    day_of = [i * days // parts for i in range(parts)]
    times: list[float] = []
    for d in range(days):
        n = day_of.count(d)
        hours = []
        for _ in range(n):
            lo, hi = _SHIFTS_H[int(rng.integers(len(_SHIFTS_H)))]
            hours.append(float(rng.uniform(lo, hi)))
        times.extend(sorted(hours))
    tasks: list[_CaptureTask] = []
    t0 = datetime(start.year, start.month, start.day, tzinfo=UTC)
    for i in range(parts):
        part_no = first_part_no + i
        part_id = f"BMP-{part_no:06d}"
        colour = colours[int(rng.choice(len(colours), p=weights / weights.sum()))]
        first = t0 + timedelta(days=day_of[i], seconds=round(times[i] * 3600.0))
        when = [first]
        rework = False
        if rng.uniform() < RECAPTURE_PROBABILITY:
            when.append(first + timedelta(seconds=round(float(rng.uniform(15.0, 120.0)) * 60.0)))
            rework = bool(rng.uniform() < 0.5)
        for k, t in enumerate(when):
            capture_id = f"{part_id}-{t:%H%M%S}"
            while capture_id in taken:  # never reuse an id (archive-v1: unique in the archive)
                t += timedelta(seconds=1)
                capture_id = f"{part_id}-{t:%H%M%S}"
            taken.add(capture_id)
            tasks.append(
                _CaptureTask(
                    str(root),
                    station_id,
                    seed,
                    part_no,
                    part_id,
                    colour,
                    k,
                    rework and k == 1,
                    capture_id,
                    t,
                    size,
                    n_segments,
                    schedule,
                    bit_depth,
                )
            )
    tasks.sort(key=lambda task: (task.captured_at, task.capture_id))
    return tasks


def _r(x: float, nd: int) -> float:
    v = round(float(x), nd)
    return 0.0 if v == 0 else v


def _write_capture(task: _CaptureTask) -> tuple[str, int, int]:
    """Render and write one capture; returns (capture_id, defects, labelled views)."""
    part = draw_part(
        _rng(task.seed, _KEY_PART, task.part_no), part_id=task.part_id, colour=task.colour
    )
    if task.rework:
        part = rework_part(_rng(task.seed, _KEY_REWORK, task.part_no), part)
    rng = _rng(task.seed, _KEY_CAPTURE, task.part_no, task.capture_index)
    plan = plan_capture(
        rng,
        part,
        size=task.size,
        n_segments=task.n_segments,
        schedule=task.schedule,
        bit_depth=task.bit_depth,
    )
    seeds = rng.integers(0, 2**63, size=len(plan.views))
    day = f"{task.captured_at:%Y-%m-%d}"
    folder = Path(task.root) / "captures" / day / task.station_id / task.capture_id
    regions = {}
    segments_json = []
    for seg_seed, view in zip(seeds, plan.views, strict=True):
        seg = render_segment(np.random.default_rng(int(seg_seed)), plan, view)
        names = [f"seg{seg.number:02d}/p{n + 1}.png" for n in range(len(seg.images))]
        for name, image in zip(names, seg.images, strict=True):
            write_png(folder / name, image)
        regions[seg.number] = seg.fringe_region
        segments_json.append(
            {
                "segment": seg.number,
                "images": names,
                "pixel_to_part_mm": [
                    [_r(x, 7) for x in row] for row in seg.pixel_to_part_mm.tolist()
                ],
            }
        )
    truth = label_defects(part.defects, plan.views, regions)
    labels = {
        "schema": "linesight.labels/1",
        "capture_id": task.capture_id,
        "defects": [
            {
                "defect_id": d.defect_id,
                "type": d.type,
                "part_uv_mm": [_r(d.part_uv_mm[0], 3), _r(d.part_uv_mm[1], 3)],
                "size_mm": _r(d.size_mm, 3),
                "height_um": _r(d.height_um, 3),
                "seen_in": [
                    {
                        "segment": s.segment,
                        "centroid_px": [_r(s.centroid_px[0], 3), _r(s.centroid_px[1], 3)],
                        "bbox_px": [int(b) for b in s.bbox_px],
                    }
                    for s in d.seen_in
                ],
            }
            for d in truth
        ],
        "simulation": {
            "generator": "linesight simulate paint",
            "seed": task.seed,
            "part_no": task.part_no,
            "schedule": plan.schedule,
            "reinspection": task.capture_index > 0,
            "reworked": task.rework,
        },
    }
    write_json(
        Path(task.root) / "labels" / day / task.station_id / task.capture_id / "labels.json", labels
    )
    capture = {
        "schema": "linesight.capture/1",
        "kind": "deflectometry",
        "capture_id": task.capture_id,
        "part_id": task.part_id,
        "station_id": task.station_id,
        "captured_at": _iso(task.captured_at),
        "part": {"family": part.family, "model": part.model, "colour": part.colour},
        "pattern": {"axis": plan.axis, "phase_shifts_rad": [float(s) for s in plan.shifts_rad]},
        "segments": segments_json,
    }
    write_json(folder / "capture.json", capture)  # last: the capture is now complete
    return task.capture_id, len(truth), sum(len(d.seen_in) for d in truth)


def _worker_init() -> None:
    import cv2

    cv2.setNumThreads(1)


def simulate_paint_archive(
    out: Path,
    *,
    parts: int,
    seed: int,
    size: tuple[int, int] = (1024, 768),
    n_segments: int = 24,
    days: int = 1,
    start: date = date(2026, 12, 1),
    station_id: str = "paint-01",
    schedule: str = "mixed",
    bit_depth: int = 8,
    jobs: int = 1,
    append: bool = False,
    progress: Callable[[int, int, str], None] | None = None,
) -> PaintArchiveSummary:
    """Write ``parts`` simulated bumpers (and ~5 % re-inspections) into an archive.

    Parameters
    ----------
    out : Path
        Archive root. Must be empty or absent, unless ``append``.
    parts : int
        New parts (>= 1). Part ids are ``BMP-nnnnnn``, numbered after any already there.
    seed : int
        Seed of the run (>= 0).
    size : (width, height)
        Image size, px; the field of view stays ``FIELD_OF_VIEW_MM`` wide.
    n_segments : int
        Segments per capture (24 = the paper's 6 x 4 grid).
    days : int
        Days the parts are spread over, from ``start``; captures happen in two shifts
        (06:00-13:45, 14:15-22:00 UTC).
    station_id : str
    schedule : str
        A phase-shift schedule name or ``mixed`` (one drawn per capture).
    bit_depth : {8, 16}
    jobs : int
        Worker processes (parallel over captures); the archive does not depend on it.
    append : bool
        Add to an existing archive; nothing already there is rewritten.
    progress : callable (done, total, capture_id), optional

    Returns
    -------
    PaintArchiveSummary
    """
    out = Path(out)
    if not isinstance(parts, int) or parts < 1:
        raise ValueError(f"parts must be a positive integer, got {parts!r}")
    if not isinstance(seed, int) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    if not isinstance(days, int) or days < 1:
        raise ValueError(f"days must be a positive integer, got {days!r}")
    if not isinstance(jobs, int) or jobs < 1:
        raise ValueError(f"jobs must be a positive integer, got {jobs!r}")
    if schedule != "mixed" and schedule not in PHASE_SCHEDULES:
        raise ValueError(
            f"unknown schedule {schedule!r}; valid: {sorted(PHASE_SCHEDULES)} or 'mixed'"
        )
    if bit_depth not in (8, 16):
        raise ValueError(f"bit_depth must be 8 or 16, got {bit_depth!r}")
    if not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9._-]*", station_id):
        raise ValueError(
            f"station id {station_id!r} must be letters, digits, '.', '_' or '-' (a folder name)"
        )
    w, h = int(size[0]), int(size[1])
    if w < 8 or h < 8:
        raise ValueError(f"size must be at least 8x8 px, got {w}x{h}")
    if not isinstance(n_segments, int) or n_segments < 1:
        raise ValueError(f"n_segments must be a positive integer, got {n_segments!r}")

    _prepare_root(out, station_id, append)
    taken, top = _existing_ids(out)
    tasks = _plan(
        root=out,
        station_id=station_id,
        parts=parts,
        seed=seed,
        first_part_no=top + 1,
        taken=taken,
        days=days,
        start=start,
        size=(w, h),
        n_segments=n_segments,
        schedule=schedule,
        bit_depth=bit_depth,
    )
    results = _run(tasks, jobs, progress)
    return PaintArchiveSummary(
        root=out,
        parts=parts,
        captures=len(results),
        defects=sum(r[1] for r in results),
        labelled_views=sum(r[2] for r in results),
        capture_ids=tuple(r[0] for r in results),
    )


def _run(
    tasks: Sequence[_CaptureTask], jobs: int, progress: Callable[[int, int, str], None] | None
) -> list[tuple[str, int, int]]:
    total = len(tasks)
    if jobs == 1 or total == 1:
        results = []
        for k, task in enumerate(tasks):
            results.append(_write_capture(task))
            if progress:
                progress(k + 1, total, task.capture_id)
        return results
    ctx = multiprocessing.get_context("spawn")  # no fork: OpenCV/BLAS threads must not be copied
    by_id: dict[str, tuple[str, int, int]] = {}
    with ProcessPoolExecutor(
        max_workers=min(jobs, total), mp_context=ctx, initializer=_worker_init
    ) as pool:
        futures = [pool.submit(_write_capture, t) for t in tasks]
        try:
            for done, fut in enumerate(as_completed(futures), start=1):
                res = fut.result()
                by_id[res[0]] = res
                if progress:
                    progress(done, total, res[0])
        except BaseException:
            for f in futures:
                f.cancel()
            raise
    return [by_id[t.capture_id] for t in tasks]


def parse_size(text: str) -> tuple[int, int]:
    """``"1024x768"`` -> ``(1024, 768)``; ``ValueError`` naming the expected form otherwise."""
    m = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", text)
    if not m:
        raise ValueError(f"size {text!r} must be WIDTHxHEIGHT in pixels, e.g. 1024x768")
    w, h = int(m.group(1)), int(m.group(2))
    if w < 8 or h < 8:
        raise ValueError(f"size {text!r} must be at least 8x8 px")
    return w, h
