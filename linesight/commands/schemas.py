"""``linesight schemas OUTDIR``: export the JSON Schemas of every archive-v1 file."""

from __future__ import annotations

from pathlib import Path

import typer


def schemas(
    outdir: Path = typer.Argument(Path("docs/schemas"), help="Folder to write *.schema.json into."),
) -> None:
    """Export JSON Schemas of the archive-v1 files (capture, labels, calibration, CAD, ...)."""
    from inspection.io.models import model_schemas
    from inspection.io.writer import write_json

    for name, schema in model_schemas().items():
        write_json(outdir / f"{name}.schema.json", schema)
        typer.echo(f"wrote {outdir / (name + '.schema.json')}")


def register(app: typer.Typer, simulate_app: typer.Typer) -> None:
    app.command("schemas")(schemas)
