"""``linesight simulate weld OUT``: write a simulated dual-view weld archive (archive-v1)."""

from __future__ import annotations

from datetime import date
from pathlib import Path

import typer


def _parse_size(text: str | None) -> tuple[int, int] | None:
    if text is None:
        return None
    parts = text.lower().split("x")
    try:
        w, h = (int(p) for p in parts)
    except ValueError:
        raise typer.BadParameter(
            f"--size must be WIDTHxHEIGHT, e.g. 1296x972; got {text!r}"
        ) from None
    if w <= 0 or h <= 0:
        raise typer.BadParameter(f"--size must be positive, got {text!r}")
    if abs(w / 2592 - h / 1944) > 0.01 * (w / 2592):
        raise typer.BadParameter(
            f"--size {text} changes the aspect ratio of the 2592x1944 sensor; use e.g. "
            "2592x1944, 1296x972, 648x486 or 216x162"
        )
    return w, h


def simulate_weld(
    out: Path = typer.Argument(..., help="Archive folder to write (created if missing)."),
    captures: int = typer.Option(10, "--captures", min=0, help="Number of captures to simulate."),
    seed: int = typer.Option(0, "--seed", help="Random seed; same seed, same archive."),
    size: str = typer.Option(
        None, "--size", help="Image size WxH, the 2592x1944 sensor binned (default 1296x972)."
    ),
    dots: bool = typer.Option(False, "--dots", help="Also write circle-grid calibration images."),
    days: int = typer.Option(1, "--days", min=1, help="Spread the captures over this many days."),
    start: str = typer.Option("2026-12-01", "--start", help="First day (YYYY-MM-DD, UTC)."),
    station: str = typer.Option("weld-01", "--station", help="Station id."),
    jobs: int = typer.Option(
        1, "--jobs", min=1, help="Worker processes (the result does not depend on it)."
    ),
    append: bool = typer.Option(False, "--append", help="Add captures to an existing archive."),
) -> None:
    """Simulate dual-view battery-module weld captures with ground-truth labels."""
    from linesight.simulation.weld import SimulationError, simulate_weld_archive

    try:
        first = date.fromisoformat(start)
    except ValueError:
        raise typer.BadParameter(f"--start must be YYYY-MM-DD, got {start!r}") from None
    try:
        summary = simulate_weld_archive(
            out,
            captures=captures,
            seed=seed,
            size=_parse_size(size),
            dots=dots,
            days=days,
            start=first,
            station_id=station,
            jobs=jobs,
            append=append,
            progress=typer.echo,
        )
    except SimulationError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None
    kinds = ", ".join(f"{v} {k}" for k, v in sorted(summary.kinds.items())) or "none"
    defects = ", ".join(f"{v} {k}" for k, v in sorted(summary.defects.items())) or "none"
    typer.echo(
        f"wrote {len(summary.capture_ids)} weld captures of station {summary.station_id} to {out} "
        f"(kinds: {kinds}; defects: {defects}; calibration {summary.calibration_id})"
    )


def register(app: typer.Typer, simulate_app: typer.Typer) -> None:
    simulate_app.command("weld")(simulate_weld)
