"""``linesight validate ARCHIVE``: check a capture archive against archive-v1.

Prints, per day and station, how many captures are complete and valid, incomplete (no
``capture.json`` yet) or invalid, with each problem's reason. ``--decode`` also decodes
every image (headers alone are read otherwise); ``--labels`` also checks the ground truth
under ``labels/``; ``--json`` prints one JSON object instead of tables.

Exit status: 0 when every selected capture is valid (and, with ``--labels``, every label
file), 1 otherwise (an incomplete capture is not valid), 2 when the archive cannot be
read at all.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import typer

_DAY = re.compile(r"^\d{4}-\d{2}-\d{2}$")


@dataclass
class _Group:
    """Counts and problems of one (day, station)."""

    day: str
    station: str
    valid: int = 0
    incomplete: int = 0
    invalid: int = 0
    problems: list[dict[str, str]] = field(default_factory=list)
    label_problems: list[dict[str, str]] = field(default_factory=list)

    def to_json(self) -> dict[str, Any]:
        return {
            "day": self.day,
            "station": self.station,
            "valid": self.valid,
            "incomplete": self.incomplete,
            "invalid": self.invalid,
            "problems": self.problems,
            "label_problems": self.label_problems,
        }


def validate_archive(
    root: Path,
    *,
    days: list[str] | None = None,
    stations: list[str] | None = None,
    decode: bool = False,
    labels: bool = False,
) -> dict[str, Any]:
    """Validate an archive and return the summary that ``--json`` prints.

    Raises
    ------
    inspection.io.archive.ArchiveError
        The archive cannot be read at all.
    """
    from inspection.io.archive import (
        INCOMPLETE_CAPTURE,
        Archive,
        CaptureInputError,
        CaptureProblem,
    )

    archive = Archive(root)
    groups: dict[tuple[str, str], _Group] = {}
    for item in archive.scan(days or None, stations or None):
        key = _day_station(item.path if isinstance(item, CaptureProblem) else item.ref.path)
        group = groups.setdefault(key, _Group(*key))
        if isinstance(item, CaptureProblem):
            if item.error == INCOMPLETE_CAPTURE:
                group.incomplete += 1
            else:
                group.invalid += 1
            group.problems.append(item.to_json())
            continue
        try:
            if decode:
                _decode_all(item)
        except CaptureInputError as exc:
            group.invalid += 1
            group.problems.append(
                CaptureProblem(item.capture_id, item.ref.path, str(exc)).to_json()
            )
            continue
        group.valid += 1
        if labels:
            try:
                _check_labels(archive, item)
            except CaptureInputError as exc:
                group.label_problems.append(
                    {"capture_id": item.capture_id, "path": item.ref.path, "error": str(exc)}
                )
    ordered = [groups[k] for k in sorted(groups)]
    totals = {
        "captures": sum(g.valid + g.incomplete + g.invalid for g in ordered),
        "valid": sum(g.valid for g in ordered),
        "incomplete": sum(g.incomplete for g in ordered),
        "invalid": sum(g.invalid for g in ordered),
        "label_problems": sum(len(g.label_problems) for g in ordered),
    }
    ok = totals["incomplete"] == 0 and totals["invalid"] == 0 and totals["label_problems"] == 0
    return {
        "archive": str(archive.root),
        "ok": ok,
        "decoded": decode,
        "labels_checked": labels,
        "totals": totals,
        "station_problems": dict(sorted(archive.station_problems.items())),
        "groups": [g.to_json() for g in ordered],
    }


def _day_station(path: str) -> tuple[str, str]:
    """``captures/<day>/<station>/<capture_id>`` -> ``(day, station)``."""
    _, day, station, _ = path.split("/")
    return day, station


def _decode_all(capture: Any) -> None:
    if capture.kind == "deflectometry":
        for segment in capture.segments:
            capture.segment_images(segment)
    else:
        for camera in capture.cameras:
            capture.view_image(camera)


def _check_labels(archive: Any, capture: Any) -> None:
    from inspection.io.archive import CaptureInputError

    labels = archive.labels(capture)
    if labels is not None and capture.kind == "dual_view_weld":
        for camera in labels.masks:
            if camera not in capture.cameras:
                raise CaptureInputError(
                    f"labels.json: masks names camera {camera!r}, which the capture has no view of"
                )
            archive.label_mask(capture, camera)


def _print_summary(summary: dict[str, Any]) -> None:
    from rich.console import Console
    from rich.table import Table

    console = Console(soft_wrap=True, highlight=False)
    t = summary["totals"]
    table = Table(title=f"Archive {summary['archive']}", title_justify="left")
    for col in ("day", "station", "valid", "incomplete", "invalid"):
        table.add_column(col, justify="right" if col not in ("day", "station") else "left")
    if summary["labels_checked"]:
        table.add_column("label problems", justify="right")
    for g in summary["groups"]:
        row = [g["day"], g["station"], str(g["valid"]), str(g["incomplete"]), str(g["invalid"])]
        if summary["labels_checked"]:
            row.append(str(len(g["label_problems"])))
        table.add_row(*row)
    console.print(table)
    for sid, reason in summary["station_problems"].items():
        console.print(f"[yellow]station {sid}:[/] {reason}", markup=True)
    for g in summary["groups"]:
        for p in g["problems"]:
            console.print(f"[red]{p['path']}[/]: ", markup=True, end="")
            console.print(p["error"], markup=False)
        for p in g["label_problems"]:
            console.print(f"[yellow]labels of {p['path']}[/]: ", markup=True, end="")
            console.print(p["error"], markup=False)
    if t["captures"] == 0:
        console.print("[yellow]no capture folders match the selection[/]", markup=True)
    checked = "images decoded" if summary["decoded"] else "image headers checked"
    verdict = "[green]valid[/]" if summary["ok"] else "[red]NOT valid[/]"
    console.print(
        f"{t['captures']} capture(s): {t['valid']} valid, {t['incomplete']} incomplete, "
        f"{t['invalid']} invalid ({checked}); archive {verdict}",
        markup=True,
    )


def validate(
    archive: Path = typer.Argument(..., help="The archive folder (the one holding archive.json)."),
    date: list[str] = typer.Option(None, "--date", help="Only this day (YYYY-MM-DD); repeatable."),
    station: list[str] = typer.Option(None, "--station", help="Only this station id; repeatable."),
    decode: bool = typer.Option(False, "--decode", help="Also decode every image fully."),
    labels: bool = typer.Option(False, "--labels", help="Also check labels/ (ground truth)."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object instead of tables."),
) -> None:
    """Check an archive against archive-v1: a summary per day and station with every problem.

    Exits 0 when every capture is valid, 1 otherwise, 2 when the archive cannot be read.
    """
    from inspection.io.archive import ArchiveError

    for d in date or []:
        if not _DAY.match(d):
            raise typer.BadParameter(f"{d!r} is not a day (YYYY-MM-DD)", param_hint="--date")
    try:
        summary = validate_archive(
            archive, days=date or None, stations=station or None, decode=decode, labels=labels
        )
    except ArchiveError as exc:
        if as_json:
            typer.echo(json.dumps({"archive": str(archive), "ok": False, "error": str(exc)}))
        else:
            typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None
    if as_json:
        typer.echo(json.dumps(summary, indent=1))
    else:
        _print_summary(summary)
    raise typer.Exit(0 if summary["ok"] else 1)


def register(app: typer.Typer, simulate_app: typer.Typer) -> None:
    app.command("validate")(validate)
