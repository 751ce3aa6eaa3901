"""``make demo``: simulate an archive of a few days, run linesight's Dagster pipeline over
every partition, write the dashboards; print where everything went and the total time.

Run as ``python -m linesight.demo --data data``. Steps:

1. Simulate the default archive into ``<data>/archive`` (skipped when it exists): a paint
   station over a few days and, when the weld inspector is installed, a small weld
   station of 324x243 px thumbnails, inspected with ``oracle`` segmentation: the packaged
   network needs full-resolution views (its scratches are 0.1-0.4 mm wide). The
   simulator labels every capture; a plant labels few, so the demo moves the labels of
   every second paint capture of each day to ``<data>/held-out-labels/`` (put one back
   to "label" it); the retraining selection then proposes among the others.
2. Materialise every daily asset for every partition (day) of the archive with the
   ``linesight_daily`` job, then the all-days assets with ``linesight_all_days``, in a
   Dagster instance under ``<data>/dagster``, so that ``dagster dev`` shows the same runs
   (see ``docs/pipeline.md``).
3. Print where the results are (the all-days run also rebuilt the warehouse's DuckDB file).
"""

from __future__ import annotations

import argparse
import importlib.util
import shutil
import sys
import time
from dataclasses import dataclass
from datetime import date
from pathlib import Path

__all__ = ["main"]

PAINT = {"parts": 8, "seed": 7, "size": (768, 576), "segments": 12}
WELD = {"captures": 6, "seed": 11, "size": (324, 243)}
QUIET = {"loggers": {"console": {"config": {"log_level": "WARNING"}}}}


@dataclass(frozen=True)
class DemoPlan:
    data: Path
    days: int
    jobs: int
    weld: bool

    @property
    def archive(self) -> Path:
        return self.data / "archive"

    @property
    def segmentation(self) -> str:
        return "oracle" if self.weld else "model"


def _step(text: str) -> float:
    print(f"\n== {text}", flush=True)
    return time.perf_counter()


def _done(t0: float) -> None:
    print(f"   ({time.perf_counter() - t0:.1f} s)", flush=True)


def _weld_inspector_available() -> bool:
    return importlib.util.find_spec("linesight.weld_inspector") is not None


def _hold_out_labels(archive: Path, held_out: Path) -> int:
    """Move the labels of every second paint capture (per day and station) out of the archive.

    Weld labels stay: until the weld network is trained the demo inspects welds with
    ``oracle`` segmentation, which takes the masks from ``labels/``.
    """
    from inspection.io.archive import Archive

    paint = {st for st, s in Archive(archive).stations.items() if s.kind == "deflectometry"}
    moved = 0
    for station_dir in sorted((archive / "labels").glob("*/*")):
        if station_dir.name not in paint:
            continue
        for k, folder in enumerate(sorted(p for p in station_dir.iterdir() if p.is_dir())):
            if k % 2 == 1:
                target = held_out / folder.relative_to(archive / "labels")
                target.parent.mkdir(parents=True, exist_ok=True)
                shutil.move(str(folder), str(target))
                moved += 1
    return moved


def simulate(plan: DemoPlan, start: date) -> None:
    """Write the demo archive (paint, and weld when it can be inspected)."""
    from linesight.simulation.paint import simulate_paint_archive

    t0 = _step("simulate the archive")
    w, h = PAINT["size"]
    print(
        f"$ linesight simulate paint {plan.archive} --parts {PAINT['parts']} --seed {PAINT['seed']} "
        f"--size {w}x{h} --segments {PAINT['segments']} --days {plan.days} --jobs {plan.jobs}",
        flush=True,
    )
    paint = simulate_paint_archive(
        plan.archive,
        parts=PAINT["parts"],
        seed=PAINT["seed"],
        size=PAINT["size"],
        n_segments=PAINT["segments"],
        days=plan.days,
        start=start,
        jobs=plan.jobs,
    )
    print(f"   {paint.captures} paint captures of {paint.parts} parts, {paint.defects} defects")
    if plan.weld:
        from linesight.simulation.weld import simulate_weld_archive

        w, h = WELD["size"]
        print(
            f"$ linesight simulate weld {plan.archive} --captures {WELD['captures']} "
            f"--seed {WELD['seed']} --size {w}x{h} --days {plan.days} --append",
            flush=True,
        )
        weld = simulate_weld_archive(
            plan.archive,
            captures=WELD["captures"],
            seed=WELD["seed"],
            size=WELD["size"],
            days=plan.days,
            start=start,
            jobs=plan.jobs,
            append=True,
        )
        print(f"   {len(weld.capture_ids)} weld captures ({weld.kinds})")
    moved = _hold_out_labels(plan.archive, plan.data / "held-out-labels")
    print(f"   labels of {moved} captures moved to {plan.data / 'held-out-labels'}")
    _done(t0)


def _instance(home: Path):
    import dagster as dg

    home.mkdir(parents=True, exist_ok=True)
    config = home / "dagster.yaml"
    if not config.exists():
        config.write_text("telemetry:\n  enabled: false\n")
    return dg.DagsterInstance.from_config(str(home))


QUALITY_CHECKS = {"scores_above_floors"}
"""Non-blocking checks: below its floor the inspection needs work, the demo still worked."""


def _report_run(label: str, result) -> tuple[list[str], list[str]]:
    """One line for a run; returns its problems (failed run, failed blocking checks) and
    its warnings (quality checks below their floors)."""
    problems, warnings = [], []
    checks = result.get_asset_check_evaluations()
    failed = [f"{e.asset_key.to_user_string()}:{e.check_name}" for e in checks if not e.passed]
    mats = result.get_asset_materialization_events()
    line = f"   {label}: {'ok' if result.success else 'FAILED'}, {len(mats)} materialisations, "
    line += f"{sum(e.passed for e in checks)}/{len(checks)} checks passed"
    print(line + (f" (failed: {', '.join(failed)})" if failed else ""), flush=True)
    if not result.success:
        problems.append(f"run {label} failed (see run {result.run_id} in dagster dev)")
    for e in checks:
        if not e.passed:
            text = f"{label}: check {e.check_name} failed" + (
                f": {e.description}" if e.description else ""
            )
            (warnings if e.check_name in QUALITY_CHECKS else problems).append(text)
    return problems, warnings


def materialise(plan: DemoPlan) -> tuple[list[str], list[str]]:
    """Run the daily job for every partition of the archive, then the all-days job."""
    from inspection.io.archive import Archive
    from pipelines.definitions import build_definitions, local_resources
    from pipelines.partitions import daily_partitions

    t0 = _step("materialise every asset for every partition (Dagster)")
    defs = build_definitions(
        local_resources(plan.data, segmentation=plan.segmentation, jobs=plan.jobs)
    )
    instance = _instance(plan.data / "dagster")
    valid = set(daily_partitions.get_partition_keys())
    days = Archive(plan.archive).days()
    problems: list[str] = []
    warnings: list[str] = []
    daily = defs.resolve_job_def("linesight_daily")
    for day in days:
        if day not in valid:
            problems.append(
                f"day {day} is not a partition of the pipeline (see pipelines/partitions.py)"
            )
            print(f"   {day}: skipped, not a partition", flush=True)
            continue
        result = daily.execute_in_process(
            partition_key=day, instance=instance, run_config=QUIET, raise_on_error=False
        )
        p, w = _report_run(day, result)
        problems, warnings = problems + p, warnings + w
    result = defs.resolve_job_def("linesight_all_days").execute_in_process(
        instance=instance, run_config=QUIET, raise_on_error=False
    )
    p, w = _report_run("all days", result)
    _done(t0)
    return problems + p, warnings + w


def main(argv: list[str] | None = None) -> None:
    from linesight.runner import default_jobs
    from pipelines.partitions import FIRST_DAY

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--data", type=Path, default=Path("data"), help="Data folder (default: data)."
    )
    parser.add_argument(
        "--jobs", type=int, default=None, help="Worker processes (default: all cores)."
    )
    parser.add_argument("--days", type=int, default=3, help="Days to simulate (default: 3).")
    parser.add_argument("--no-weld", action="store_true", help="Paint station only.")
    args = parser.parse_args(argv)
    if args.days < 1:
        parser.error("--days must be at least 1")
    plan = DemoPlan(
        data=args.data.absolute(),
        days=args.days,
        jobs=args.jobs or default_jobs(),
        weld=not args.no_weld and _weld_inspector_available(),
    )
    t_start = time.perf_counter()
    if (plan.archive / "archive.json").exists():
        print(f"using the existing archive {plan.archive} (delete it to simulate a new one)")
    else:
        simulate(plan, date.fromisoformat(FIRST_DAY))
    problems, warnings = materialise(plan)
    total = time.perf_counter() - t_start
    env = f"DAGSTER_HOME={plan.data / 'dagster'} LINESIGHT_DATA={plan.data}"
    if plan.segmentation != "model":
        env += f" LINESIGHT_SEGMENTATION={plan.segmentation}"
    print(
        f"\narchive     {plan.archive}\n"
        f"warehouse   {plan.data / 'warehouse'} (DuckDB views: linesight.duckdb)\n"
        f"dashboards  {plan.data / 'dashboards' / 'index.html'}\n"
        f"labelling   {plan.data / 'selection'}/<day>/labelling_manifest.{{parquet,csv}}\n"
        f"browse      {env} .venv/bin/dagster dev -m pipelines.definitions\n"
        f"demo finished in {total:.1f} s (inspection on up to {plan.jobs} worker processes)"
        + (f" with {len(problems)} problem(s):" if problems else ""),
        flush=True,
    )
    for p in problems:
        print(f"  - {p}")
    for w in warnings:
        print(f"  warning: {w}")
    if problems:
        sys.exit(1)


if __name__ == "__main__":
    main()
