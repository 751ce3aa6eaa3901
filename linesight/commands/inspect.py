"""``linesight inspect``: records-v1's command."""

from __future__ import annotations

from datetime import UTC, datetime
from enum import StrEnum
from pathlib import Path

import typer


class Segmentation(StrEnum):
    model = "model"
    oracle = "oracle"


def _parse_inspected_at(value: str | None) -> datetime | None:
    if value is None or value == "capture":
        return None
    if value == "now":
        return datetime.now(UTC).replace(microsecond=0)
    try:
        ts = datetime.fromisoformat(value.replace("Z", "+00:00"))
    except ValueError:
        raise typer.BadParameter(
            f"{value!r} is not an ISO 8601 timestamp (e.g. 2026-12-02T01:00:00Z), 'now' or 'capture'"
        ) from None
    if ts.tzinfo is None:
        raise typer.BadParameter(f"{value!r} has no time zone; write it in UTC with a Z")
    return ts.astimezone(UTC)


def inspect(
    archive: Path = typer.Argument(..., help="Capture archive (archive-v1)."),
    out: Path = typer.Option(
        ..., "--out", help="Output folder for records.jsonl, decisions.jsonl, errors.jsonl, masks/."
    ),
    date: list[str] = typer.Option(None, "--date", help="Only this day (YYYY-MM-DD); repeatable."),
    station: list[str] = typer.Option(None, "--station", help="Only this station id; repeatable."),
    model: Path = typer.Option(
        None, "--model", help="Weld network checkpoint (default: the packaged model)."
    ),
    segmentation: Segmentation = typer.Option(
        Segmentation.model,
        "--segmentation",
        help="Weld masks from the network, or 'oracle' (labels/) to evaluate later stages.",
    ),
    config: Path = typer.Option(
        None, "--config", help="Settings file (TOML/JSON) with [paint] and [acceptance] tables."
    ),
    jobs: int = typer.Option(None, "--jobs", "-j", help="Worker processes (default: all cores)."),
    inspected_at: str = typer.Option(
        None,
        "--inspected-at",
        help="Timestamp for the records' inspected_at: ISO 8601 UTC, 'now', or 'capture' (default: each capture's captured_at, so reruns give identical records).",
    ),
    overlays: bool = typer.Option(
        False, "--overlays", help="Also write overlay images for people under OUT/overlays/."
    ),
) -> None:
    """Inspect every complete capture of ARCHIVE (or the given days / stations)."""
    from inspection.io.archive import ArchiveError
    from linesight.inspectors import InspectionContext
    from linesight.runner import OutputError, inspect_archive
    from linesight.settings import SettingsError, load_settings

    try:
        settings = load_settings(config)
    except SettingsError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None
    if model is not None and not model.is_file():
        typer.echo(f"error: {model}: no such model checkpoint", err=True)
        raise typer.Exit(2)
    ctx = InspectionContext(
        settings=settings,
        inspected_at=_parse_inspected_at(inspected_at),
        segmentation=segmentation.value,
        model_path=model,
        overlays_dir=(out / "overlays") if overlays else None,
    )
    try:
        summary = inspect_archive(
            archive, out, days=date or None, stations=station or None, ctx=ctx, jobs=jobs
        )
    except ArchiveError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None
    except OutputError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None
    s = summary
    typer.echo(
        f"{s.captures} capture(s): {s.inspected} inspected ({s.nok} NOK, {s.records} defect records), "
        f"{s.errors} reported in errors.jsonl; {s.seconds:.1f} s -> {out}"
    )
    for line in s.error_lines[:10]:
        typer.echo(f"  error {line['path']}: {line['error']}", err=True)
    if len(s.error_lines) > 10:
        typer.echo(f"  ... and {len(s.error_lines) - 10} more in errors.jsonl", err=True)


def register(app: typer.Typer, simulate_app: typer.Typer) -> None:
    app.command("inspect")(inspect)
