"""``linesight simulate paint OUT``: write a simulated paint deflectometry archive."""

from __future__ import annotations

import time
from datetime import date
from pathlib import Path

import typer


def simulate_paint(
    out: Path = typer.Argument(..., help="Archive folder to create (or extend with --append)."),
    parts: int = typer.Option(..., "--parts", min=1, help="Number of new parts (bumpers)."),
    seed: int = typer.Option(
        ..., "--seed", min=0, help="Seed: the same seed gives the same archive."
    ),
    size: str = typer.Option(
        "1024x768", "--size", help="Image size WIDTHxHEIGHT (field of view fixed)."
    ),
    segments: int = typer.Option(
        24, "--segments", min=1, help="Segments per part (24 = 6 x 4 grid)."
    ),
    days: int = typer.Option(1, "--days", min=1, help="Days the parts are spread over."),
    start: str = typer.Option(
        "2026-12-01", "--start", help="First production day (YYYY-MM-DD, UTC)."
    ),
    station: str = typer.Option("paint-01", "--station", help="Station id."),
    schedule: str = typer.Option(
        "mixed",
        "--schedule",
        help="Phase-shift schedule (7x2pi/7, 7xpi/2, 4xpi/2, 5x2pi/5, 3x2pi/3, 8x2pi/8, 6xnonuniform) or mixed.",
    ),
    bit_depth: int = typer.Option(8, "--bit-depth", help="PNG bit depth: 8 or 16."),
    jobs: int = typer.Option(
        1, "--jobs", min=1, help="Worker processes (the archive does not depend on it)."
    ),
    append: bool = typer.Option(
        False, "--append", help="Add parts to an existing archive without touching it."
    ),
) -> None:
    """Simulate painted bumpers inspected by deflectometry (archive-v1, with labels)."""
    from linesight.simulation.paint import parse_size, simulate_paint_archive

    try:
        wh = parse_size(size)
    except ValueError as exc:
        raise typer.BadParameter(str(exc), param_hint="--size") from None
    try:
        first_day = date.fromisoformat(start)
    except ValueError:
        raise typer.BadParameter(
            f"{start!r} is not a date (YYYY-MM-DD)", param_hint="--start"
        ) from None
    if bit_depth not in (8, 16):
        raise typer.BadParameter(f"must be 8 or 16, got {bit_depth}", param_hint="--bit-depth")

    def progress(done: int, total: int, capture_id: str) -> None:
        typer.echo(f"[{done}/{total}] {capture_id}")

    t0 = time.perf_counter()
    try:
        summary = simulate_paint_archive(
            out,
            parts=parts,
            seed=seed,
            size=wh,
            n_segments=segments,
            days=days,
            start=first_day,
            station_id=station,
            schedule=schedule,
            bit_depth=bit_depth,
            jobs=jobs,
            append=append,
            progress=progress,
        )
    except ValueError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(code=2) from None
    typer.echo(
        f"wrote {summary.captures} captures of {summary.parts} parts to {summary.root} "
        f"({summary.defects} labelled defects, {summary.labelled_views} segment views) "
        f"in {time.perf_counter() - t0:.1f} s"
    )


def register(app: typer.Typer, simulate_app: typer.Typer) -> None:
    simulate_app.command("paint")(simulate_paint)
