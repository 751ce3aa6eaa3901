"""Batch inspection of an archive: every complete capture inspected or reported, none lost.

Used by ``linesight inspect`` and by the Dagster assets. Captures are inspected in worker
processes (all cores by default); results come back in archive order (day, station,
capture folder), so output files are deterministic whatever the number of workers.

Every capture is inspected with one BLAS thread (``threadpoolctl``; OpenCV and torch get
one thread in the workers too): the geometry's linear algebra is on 3x3 to 6x6 matrices,
where OpenBLAS's threads only wait for each other, and beside another busy process they
spin -- measured 2026-12-22 beside a training on the 2-core machine: 1.85 s per module
for the weld geometry stage with the default threads, 0.19 s with one (docs/lifting.md).
"""

from __future__ import annotations

import importlib.util
import json
import multiprocessing
import os
import time
import traceback
from collections.abc import Iterable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

from threadpoolctl import threadpool_limits

from inspection.io.archive import Archive, CaptureInputError, CaptureRef
from linesight.inspectors import (
    CaptureOutcome,
    InspectionContext,
    UnsupportedCapture,
    get_inspector,
)

__all__ = [
    "BatchSummary",
    "OutputError",
    "default_jobs",
    "inspect_archive",
    "inspect_refs",
    "write_outputs",
]


class OutputError(OSError):
    """The output folder cannot be created or written."""


def default_jobs() -> int:
    """All cores this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - non-Linux
        return max(1, os.cpu_count() or 1)


# --------------------------------------------------------------------------- workers

_WORKER: dict[str, object] = {}


def _init_worker(root: str, ctx: InspectionContext) -> None:
    import cv2

    cv2.setNumThreads(1)
    threadpool_limits(limits=1, user_api="blas")  # for the worker's life
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:  # pragma: no cover
        pass
    _WORKER["archive"] = Archive(Path(root))
    _WORKER["ctx"] = ctx


def _problem_outcome(ref: CaptureRef, error: str, kind: str = "") -> CaptureOutcome:
    return CaptureOutcome(
        capture_id=ref.capture_id,
        path=ref.path,
        day=ref.day,
        station_id=ref.station_id,
        kind=kind,
        error=error,
    )


def inspect_one(archive: Archive, ref: CaptureRef, ctx: InspectionContext) -> CaptureOutcome:
    """Inspect one capture; every failure becomes an outcome with a specific error."""
    t0 = time.perf_counter()
    try:
        capture = archive.open_capture(ref)
    except CaptureInputError as exc:
        return _problem_outcome(ref, str(exc))
    try:
        outcome = get_inspector(capture.kind)(capture, archive, ctx)
    except (CaptureInputError, UnsupportedCapture) as exc:
        return _problem_outcome(ref, str(exc), capture.kind)
    except Exception as exc:  # a bug must not take the batch down: report it for this capture
        tb = traceback.extract_tb(exc.__traceback__)[-1]
        where = f"{Path(tb.filename).name}:{tb.lineno}"
        return _problem_outcome(
            ref,
            f"internal error while inspecting: {type(exc).__name__}: {exc} ({where})",
            capture.kind,
        )
    outcome.processing_s = outcome.processing_s or (time.perf_counter() - t0)
    return outcome


def _worker_inspect(ref: CaptureRef) -> CaptureOutcome:
    return inspect_one(_WORKER["archive"], ref, _WORKER["ctx"])  # type: ignore[arg-type]


# Modules the worker processes need, imported once by the fork server so that each worker
# starts in milliseconds instead of re-importing OpenCV, trimesh and torch (seconds).
_PRELOAD = [
    "linesight.runner",
    "linesight.inspectors",
    "inspection.io.archive",
    "inspection.paint",
    "linesight.weld_inspector",
]


def _pool_context() -> multiprocessing.context.BaseContext:
    """A ``forkserver`` context with the inspection modules preloaded.

    The fork server is a fresh, single-threaded process, so forking from it is safe even
    when this process runs threads (Dagster, OpenMP); plain ``fork`` would not be.
    """
    ctx = multiprocessing.get_context("forkserver")
    preload = [m for m in _PRELOAD if importlib.util.find_spec(m) is not None]
    ctx.set_forkserver_preload(preload)
    return ctx


def inspect_refs(
    archive: Archive,
    refs: Sequence[CaptureRef],
    ctx: InspectionContext,
    *,
    jobs: int | None = None,
) -> Iterator[CaptureOutcome]:
    """Inspect captures, in parallel when ``jobs > 1``; yields outcomes in ``refs`` order."""
    jobs = default_jobs() if jobs is None else max(1, int(jobs))
    jobs = min(jobs, max(1, len(refs)))
    if jobs == 1:
        for ref in refs:
            with threadpool_limits(limits=1, user_api="blas"):
                outcome = inspect_one(archive, ref, ctx)
            yield outcome
        return
    mp = _pool_context()
    with ProcessPoolExecutor(
        max_workers=jobs, mp_context=mp, initializer=_init_worker, initargs=(str(archive.root), ctx)
    ) as pool:
        yield from pool.map(_worker_inspect, refs, chunksize=1)


# --------------------------------------------------------------------------- outputs


@dataclass
class BatchSummary:
    captures: int = 0
    inspected: int = 0
    errors: int = 0
    records: int = 0
    nok: int = 0
    seconds: float = 0.0
    error_lines: list[dict[str, str]] = field(default_factory=list)

    def to_json(self) -> dict[str, object]:
        return {
            "captures": self.captures,
            "inspected": self.inspected,
            "errors": self.errors,
            "records": self.records,
            "nok": self.nok,
            "seconds": round(self.seconds, 3),
        }


def _writable(out_dir: Path) -> None:
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        probe = out_dir / f".write-test-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise OutputError(
            f"{out_dir}: output folder is not writable ({exc.strerror or exc})"
        ) from None


def _jsonl(path: Path, rows: Iterable[dict]) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "w", encoding="utf-8") as fh:
        for row in rows:
            fh.write(json.dumps(row, ensure_ascii=False, allow_nan=False) + "\n")
    os.replace(tmp, path)


def _duplicate(o: CaptureOutcome, first_path: str) -> CaptureOutcome:
    return CaptureOutcome(
        capture_id=o.capture_id,
        path=o.path,
        day=o.day,
        station_id=o.station_id,
        kind=o.kind,
        error=f"capture.json: capture_id {o.capture_id!r} is not unique: {first_path} has it too",
    )


def write_outputs(out_dir: Path, outcomes: Iterable[CaptureOutcome]) -> BatchSummary:
    """Write records.jsonl, decisions.jsonl, errors.jsonl and masks/ (records-v1)."""
    from inspection.io.writer import write_png

    summary = BatchSummary()
    records: list[dict] = []
    decisions: list[dict] = []
    errors: list[dict] = []
    seen: dict[str, str] = {}
    for o in outcomes:
        summary.captures += 1
        if o.error is None and o.capture_id in seen:
            # archive-v1: capture ids are unique in the archive; the first folder keeps it
            o = _duplicate(o, seen[o.capture_id])
        elif o.error is None:
            seen[o.capture_id] = o.path
        if o.error is not None:
            errors.append(o.error_json())
            continue
        summary.inspected += 1
        records.extend(o.records)
        decisions.append(o.decision)  # type: ignore[arg-type]
        if o.decision and o.decision.get("decision") == "NOK":
            summary.nok += 1
        for camera, mask in sorted(o.masks.items()):
            write_png(out_dir / "masks" / o.capture_id / f"{camera}.png", mask)
    _jsonl(out_dir / "records.jsonl", records)
    _jsonl(out_dir / "decisions.jsonl", decisions)
    _jsonl(out_dir / "errors.jsonl", errors)
    summary.records = len(records)
    summary.errors = len(errors)
    summary.error_lines = errors
    return summary


def inspect_archive(
    root: Path,
    out_dir: Path,
    *,
    days: Sequence[str] | None = None,
    stations: Sequence[str] | None = None,
    ctx: InspectionContext | None = None,
    jobs: int | None = None,
) -> BatchSummary:
    """``linesight inspect``: inspect every complete capture of ``root`` into ``out_dir``.

    Raises
    ------
    ArchiveError
        ``root`` is not a readable archive.
    OutputError
        ``out_dir`` cannot be written.
    """
    t0 = time.perf_counter()
    ctx = ctx or InspectionContext()
    archive = Archive(Path(root))
    out_dir = Path(out_dir)
    _writable(out_dir)
    refs = list(archive.capture_refs(days=days, stations=stations))
    summary = write_outputs(out_dir, inspect_refs(archive, refs, ctx, jobs=jobs))
    summary.seconds = time.perf_counter() - t0
    return summary
