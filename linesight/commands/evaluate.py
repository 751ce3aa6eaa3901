"""``linesight evaluate ARCHIVE OUTDIR``: metrics-v1 tables of an inspection."""

from __future__ import annotations

from pathlib import Path

import typer


def evaluate(
    archive: Path = typer.Argument(..., help="The capture archive, with labels/."),
    outdir: Path = typer.Argument(..., help="The folder `linesight inspect --out` wrote."),
    date: list[str] = typer.Option(None, "--date", help="Only this day (YYYY-MM-DD); repeatable."),
    station: list[str] = typer.Option(None, "--station", help="Only this station id; repeatable."),
    report: Path = typer.Option(
        None, "--report", help="Where to write CSV/JSON (default OUTDIR/evaluation)."
    ),
) -> None:
    """Print the per-segment and per-colour tables (paint), the weld 2D/3D scores and the
    decision / traceability figures, and write them as CSV and JSON."""
    from inspection.io.archive import Archive, ArchiveError
    from linesight.evaluation import EvaluationError, collect_inputs, evaluate_inputs, write_report

    try:
        arch = Archive(archive)
        inputs = collect_inputs(arch, outdir, days=date or None, stations=station or None)
    except (ArchiveError, EvaluationError) as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None
    result = evaluate_inputs(inputs)
    typer.echo(result.to_text())
    written = write_report(result, report or (outdir / "evaluation"))
    typer.echo(f"\nwrote {', '.join(str(p) for p in written)}")


def register(app: typer.Typer, simulate_app: typer.Typer) -> None:
    app.command("evaluate")(evaluate)
