"""Write a simulated dual-view weld archive (archive-v1) from :mod:`inspection.simulate.weld`.

Layout written (``<cal>`` is the calibration id, ``<day>`` the UTC date of the capture):

```
OUT/archive.json
OUT/stations/<station>/station.json
OUT/stations/<station>/calibration/<cal>.json        estimated calibration + uncertainty
OUT/stations/<station>/calibration/<cal>/dots/...    with --dots: target.json, <camera>_<k>.png
OUT/stations/<station>/cad/<cad_id>.ply, .json
OUT/captures/<day>/<station>/<capture_id>/top.png, edge.png, capture.json (written last)
OUT/labels/<day>/<station>/<capture_id>/labels.json, <camera>_mask.png, <camera>_depth.png
OUT/truth/stations/<station>/calibration/<cal>.json  the TRUE calibration (evaluation only)
OUT/truth/stations/<station>/calibration/<cal>/dots_poses.json   true dot-target poses
```

``truth/`` is not part of archive-v1; readers ignore it. Depth PNGs are 16-bit, in units of
0.01 mm, 0 where the ray missed the module.

Every capture has its own seed (``SeedSequence(seed, spawn_key=(3, k))`` for the k-th
capture of the station, ``(4, part_number)`` for part-level draws), so the archive is the
same whatever ``jobs`` is.
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from datetime import UTC, date, datetime, time, timedelta
from pathlib import Path
from typing import Any

import numpy as np

from inspection.io.models import CadInfo, Calibration, Station
from inspection.io.writer import write_archive_info, write_bytes_atomic, write_json, write_png
from inspection.simulate.weld import (
    DEFAULT_SIZE,
    SimulatedCapture,
    WeldStation,
    make_station,
    simulate_capture,
    station_from_cameras,
)
from inspection.simulate.weld_dots import DotTargetSpec, dot_calibration_set
from inspection.weld.camera import Camera, cameras_from_calibration

__all__ = ["SimulationError", "WeldArchiveSummary", "simulate_weld_archive", "write_capture"]

DEPTH_UNIT_MM = 0.01
REINSPECTION_RATE = 0.05
SHIFT_HOURS = (6, 22)


class SimulationError(ValueError):
    """The archive cannot be written as asked (existing station without --append, size clash...)."""


@dataclass
class WeldArchiveSummary:
    """What a run wrote."""

    root: Path
    station_id: str
    calibration_id: str
    capture_ids: list[str] = field(default_factory=list)
    kinds: dict[str, int] = field(default_factory=dict)
    defects: dict[str, int] = field(default_factory=dict)
    dots: int = 0


@dataclass(frozen=True)
class _Planned:
    index: int  # k-th capture of the station
    part_number: int
    capture_id: str
    captured_at: datetime


def _iso(ts: datetime) -> str:
    return ts.astimezone(UTC).strftime("%Y-%m-%dT%H:%M:%SZ")


def _existing_captures(root: Path, station_id: str) -> tuple[int, int, set[str]]:
    """(number of capture folders, highest part number, capture ids) already in the archive."""
    ids: set[str] = set()
    top = 0
    captures = root / "captures"
    if captures.is_dir():
        for day in captures.iterdir():
            folder = day / station_id
            if not folder.is_dir():
                continue
            for cap in folder.iterdir():
                if cap.is_dir():
                    ids.add(cap.name)
                    m = re.match(r"MOD-(\d+)-", cap.name)
                    if m:
                        top = max(top, int(m.group(1)))
    return len(ids), top, ids


def _plan(
    seed: int, k0: int, first_part: int, n: int, days: int, start: date, taken: set[str]
) -> list[_Planned]:
    """Capture ids and times: shift hours, ~5 % re-inspections of parts of this run."""
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(2, k0)))
    out: list[_Planned] = []
    by_day: dict[int, list[int]] = {}
    for i in range(n):
        by_day.setdefault(i * days // max(n, 1), []).append(i)
    seconds: list[int] = []
    for d in range(days):
        count = len(by_day.get(d, []))
        secs = np.sort(rng.integers(SHIFT_HOURS[0] * 3600, SHIFT_HOURS[1] * 3600, count))
        for j in range(1, count):  # strictly increasing: a re-inspection is always later
            secs[j] = max(secs[j], secs[j - 1] + 1)
        seconds += [d * 86400 + int(s) for s in secs]
    part = first_part
    parts: list[int] = []
    reinspected: set[int] = set()
    for i in range(n):
        earlier = [p for p in parts if p not in reinspected]
        if earlier and rng.random() < REINSPECTION_RATE:
            p = int(earlier[int(rng.integers(len(earlier)))])
            reinspected.add(p)
        else:
            part += 1
            p = part
        parts.append(p)
        ts = datetime.combine(start, time(0, 0), tzinfo=UTC) + timedelta(seconds=seconds[i])
        cid = f"MOD-{p:06d}-{ts:%H%M%S}"
        while cid in taken:  # a clash with an appended archive: move by a second
            ts += timedelta(seconds=1)
            cid = f"MOD-{p:06d}-{ts:%H%M%S}"
        taken.add(cid)
        out.append(_Planned(k0 + i, p, cid, ts))
    return out


def _depth_png(depth_mm: np.ndarray) -> np.ndarray:
    q = np.where(np.isfinite(depth_mm), np.round(depth_mm / DEPTH_UNIT_MM), 0.0)
    return np.clip(q, 0, 65535).astype(np.uint16)


def write_capture(
    root: Path,
    station: WeldStation,
    capture: SimulatedCapture,
    *,
    part_id: str,
    captured_at: datetime,
) -> Path:
    """Write one simulated capture (images, labels, masks, depth; ``capture.json`` last).

    Returns the capture folder.
    """
    day = captured_at.astimezone(UTC).date().isoformat()
    cap_dir = Path(root) / "captures" / day / station.station_id / capture.capture_id
    lab_dir = Path(root) / "labels" / day / station.station_id / capture.capture_id
    views = []
    masks: dict[str, str] = {}
    depths: dict[str, str] = {}
    for name, view in capture.views.items():
        write_png(cap_dir / f"{name}.png", view.image)
        views.append({"camera": name, "image": f"{name}.png"})
        write_png(lab_dir / f"{name}_mask.png", view.mask)
        masks[name] = f"{name}_mask.png"
        write_png(lab_dir / f"{name}_depth.png", _depth_png(view.depth_mm))
        depths[name] = f"{name}_depth.png"
    write_json(
        lab_dir / "labels.json",
        capture.labels_dict(masks, depths, calibration_id=station.calibration_id),
    )
    write_json(
        cap_dir / "capture.json",
        {
            "schema": "linesight.capture/1",
            "kind": "dual_view_weld",
            "capture_id": capture.capture_id,
            "part_id": part_id,
            "station_id": station.station_id,
            "captured_at": _iso(captured_at),
            "part": {
                "family": "battery_module",
                "model": station.cad.params.model,
                "cad_id": station.cad.cad_id,
            },
            "calibration_id": station.calibration_id,
            "views": views,
        },
    )
    return cap_dir


# --------------------------------------------------------------------------- station files
def _write_station(root: Path, station: WeldStation, valid_from: str, line: str) -> None:
    sdir = root / "stations" / station.station_id
    write_json(sdir / "station.json", station.station_dict(line))
    write_json(
        sdir / "calibration" / f"{station.calibration_id}.json",
        station.calibration_dict(valid_from),
    )
    write_bytes_atomic(sdir / "cad" / f"{station.cad.cad_id}.ply", station.cad.to_ply())
    write_json(sdir / "cad" / f"{station.cad.cad_id}.json", station.cad.to_cad_dict())
    tdir = root / "truth" / "stations" / station.station_id / "calibration"
    write_json(
        tdir / f"{station.calibration_id}.json", station.calibration_dict(valid_from, truth=True)
    )


def _write_dots(root: Path, station: WeldStation, seed: int) -> int:
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(1,)))
    spec = DotTargetSpec()
    images, fixture, truth = dot_calibration_set(rng, station.cameras, station.aim_mm, spec=spec)
    ddir = root / "stations" / station.station_id / "calibration" / station.calibration_id / "dots"
    for name, img in images.items():
        write_png(ddir / f"{name}.png", img)
    target = spec.to_dict()
    target["fixture_poses"] = fixture
    target["pose_convention"] = (
        "X_module = R @ X_target + t; X_target = [c * spacing_mm, r * spacing_mm, 0]"
    )
    write_json(ddir / "target.json", target)
    tdir = root / "truth" / "stations" / station.station_id / "calibration" / station.calibration_id
    write_json(
        tdir / "dots_poses.json", {"poses": truth, "pose_convention": target["pose_convention"]}
    )
    return len(images)


def _load_station(root: Path, station_id: str) -> WeldStation:
    """Rebuild a simulated station from its files (estimate + truth) for --append."""
    sdir = root / "stations" / station_id
    st = Station.model_validate_json((sdir / "station.json").read_text(encoding="utf-8"))
    if st.kind != "dual_view_weld":
        raise SimulationError(
            f"station {station_id!r} in {root} is a {st.kind} station, not dual_view_weld"
        )
    tdir = root / "truth" / "stations" / station_id / "calibration"
    truths = sorted(tdir.glob("*.json")) if tdir.is_dir() else []
    if not truths:
        raise SimulationError(
            f"station {station_id!r} in {root} has no simulator truth calibration under {tdir}; "
            "only archives written by `linesight simulate weld` can be appended to"
        )
    cals = []
    for path in truths:
        est_path = sdir / "calibration" / path.name
        true_cal = Calibration.model_validate_json(path.read_text(encoding="utf-8"))
        est_cal = Calibration.model_validate_json(est_path.read_text(encoding="utf-8"))
        cals.append((true_cal.valid_from or datetime.min.replace(tzinfo=UTC), true_cal, est_cal))
    _, true_cal, est_cal = max(cals, key=lambda c: c[0])
    true = cameras_from_calibration(true_cal)
    est = cameras_from_calibration(est_cal)
    unc = est_cal.uncertainty.model_dump() if est_cal.uncertainty else {}
    station = station_from_cameras(station_id, est_cal.calibration_id, true, est, unc)
    cad_json = sdir / "cad" / f"{station.cad.cad_id}.json"
    if cad_json.is_file():
        info = CadInfo.model_validate_json(cad_json.read_text(encoding="utf-8"))
        if len(info.triangle_face) != len(station.cad.faces):
            raise SimulationError(
                f"{cad_json}: {len(info.triangle_face)} triangles, but this simulator's module has "
                f"{len(station.cad.faces)}; the archive was written by another simulator version"
            )
    return station


# --------------------------------------------------------------------------- workers
_WORKER: dict[str, Any] = {}


def _station_recipe(station: WeldStation) -> dict[str, Any]:
    return {
        "station_id": station.station_id,
        "calibration_id": station.calibration_id,
        "true": {n: c.to_calibration_dict() for n, c in station.cameras.items()},
        "est": {n: c.to_calibration_dict() for n, c in station.calibration.items()},
        "uncertainty": station.uncertainty,
    }


def _cams(d: dict[str, Any]) -> dict[str, Camera]:
    return {
        n: Camera(n, c["K"], c["dist"], c["R"], c["t"], tuple(c["image_size"]))
        for n, c in d.items()
    }


def _init_worker(recipe: dict[str, Any], root: str, seed: int) -> None:
    _WORKER["station"] = station_from_cameras(
        recipe["station_id"],
        recipe["calibration_id"],
        _cams(recipe["true"]),
        _cams(recipe["est"]),
        recipe["uncertainty"],
    )
    _WORKER["root"] = Path(root)
    _WORKER["seed"] = seed


def _run_one(item: _Planned) -> tuple[str, str, dict[str, int]]:
    station: WeldStation = _WORKER["station"]
    seed = _WORKER["seed"]
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(3, item.index)))
    part_rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(4, item.part_number)))
    cap = simulate_capture(rng, station, capture_id=item.capture_id, part_rng=part_rng)
    write_capture(
        _WORKER["root"],
        station,
        cap,
        part_id=f"MOD-{item.part_number:06d}",
        captured_at=item.captured_at,
    )
    counts: dict[str, int] = {}
    for d in cap.defects:
        counts[d.defect_class] = counts.get(d.defect_class, 0) + 1
    return item.capture_id, cap.kind, counts


# --------------------------------------------------------------------------- entry point
def simulate_weld_archive(
    out: Path,
    *,
    captures: int,
    seed: int,
    size: tuple[int, int] | None = None,
    dots: bool = False,
    days: int = 1,
    start: date = date(2026, 12, 1),
    station_id: str = "weld-01",
    jobs: int = 1,
    append: bool = False,
    line: str = "L2",
    progress: Callable[[str], None] | None = None,
) -> WeldArchiveSummary:
    """Write (or extend) a simulated dual-view weld archive.

    Parameters
    ----------
    out : Path
        Archive root (created when missing).
    captures : int
        Captures to add (>= 0).
    seed : int
    size : (width, height), optional
        Image size; default 1296 x 972 (2x binned). With ``append`` the station's size is
        used and a different ``size`` is an error.
    dots : bool
        Also write circle-grid calibration images (when the station has none yet).
    days : int
        Spread the captures over this many days from ``start``.
    start : date
    station_id : str
    jobs : int
        Worker processes; the result does not depend on it.
    append : bool
        Add captures to an existing archive without touching what is there.
    line : str
        ``station.json`` line.
    progress : callable, optional
        Called with one line of text per capture written.

    Returns
    -------
    WeldArchiveSummary

    Raises
    ------
    SimulationError
        The station exists and ``append`` is off; ``append`` with a different ``size``;
        invalid counts.
    """
    root = Path(out)
    if captures < 0 or days < 1 or jobs < 1:
        raise SimulationError(
            f"need captures >= 0, days >= 1, jobs >= 1 (got {captures}, {days}, {jobs})"
        )
    sdir = root / "stations" / station_id
    exists = (sdir / "station.json").is_file()
    if exists and not append:
        raise SimulationError(
            f"{root} already holds station {station_id!r}; pass --append to add captures to it"
        )
    root.mkdir(parents=True, exist_ok=True)
    if not (root / "archive.json").is_file():
        write_archive_info(root)
    else:
        info = json.loads((root / "archive.json").read_text(encoding="utf-8"))
        if info != {"format": "linesight-archive", "version": 1}:
            raise SimulationError(f"{root / 'archive.json'} is not a linesight archive v1: {info}")
    summary_dots = 0
    if exists:
        station = _load_station(root, station_id)
        if size is not None and tuple(size) != station.image_size:
            raise SimulationError(
                f"station {station_id!r} in {root} has images of {station.image_size[0]}x"
                f"{station.image_size[1]}; --size {size[0]}x{size[1]} differs"
            )
    else:
        valid_day = start - timedelta(days=1)
        cal_id = f"{station_id}-{valid_day.isoformat()}"
        station = make_station(
            np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(0,))),
            size=DEFAULT_SIZE if size is None else tuple(size),
            station_id=station_id,
            calibration_id=cal_id,
        )
        valid_from = _iso(datetime.combine(valid_day, time(6, 0), tzinfo=UTC))
        _write_station(root, station, valid_from, line)
        if dots:
            summary_dots = _write_dots(root, station, seed)
            if progress:
                progress(f"wrote {summary_dots} dot-target images")
    if exists and dots:
        ddir = sdir / "calibration" / station.calibration_id / "dots"
        if not (ddir / "target.json").is_file():
            summary_dots = _write_dots(root, station, seed)
    k0, top_part, taken = _existing_captures(root, station_id)
    plan = _plan(seed, k0, top_part, captures, days, start, taken)
    summary = WeldArchiveSummary(root, station_id, station.calibration_id, dots=summary_dots)
    recipe = _station_recipe(station)
    if jobs == 1 or len(plan) <= 1:
        _WORKER.update(station=station, root=root, seed=seed)
        _collect(summary, map(_run_one, plan), progress)
    else:
        workers = min(jobs, len(plan), os.cpu_count() or 1)
        with ProcessPoolExecutor(
            workers, initializer=_init_worker, initargs=(recipe, str(root), seed)
        ) as pool:
            _collect(summary, pool.map(_run_one, plan), progress)
    return summary


def _collect(
    summary: WeldArchiveSummary, results: Any, progress: Callable[[str], None] | None
) -> None:
    for cid, kind, counts in results:
        summary.capture_ids.append(cid)
        summary.kinds[kind] = summary.kinds.get(kind, 0) + 1
        for k, v in counts.items():
            summary.defects[k] = summary.defects.get(k, 0) + v
        if progress:
            detail = ", ".join(f"{v} {k}" for k, v in sorted(counts.items())) or "no defects"
            progress(f"{cid}: {kind} ({detail})")
