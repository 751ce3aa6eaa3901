"""The ``linesight`` command line.

Each command lives in its own module under :mod:`linesight.commands` and registers itself
with :func:`register`; this module only assembles them.
"""

from __future__ import annotations

import importlib

import typer

from linesight import __version__

app = typer.Typer(
    name="linesight",
    help="Batch re-inspection, defect records and SPC for inline surface inspection.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
simulate_app = typer.Typer(
    help="Write simulated capture archives (test data).", no_args_is_help=True
)
app.add_typer(simulate_app, name="simulate")

# Command modules, in the order they appear in --help. Each defines register(app, simulate_app).
COMMAND_MODULES = [
    "validate",
    "simulate_paint",
    "simulate_weld",
    "inspect",
    "evaluate",
    "spc",
    "calibrate",
    "train",
    "schemas",
]


def _version(value: bool) -> None:
    if value:
        typer.echo(f"linesight {__version__}")
        raise typer.Exit()


@app.callback()
def _main(
    version: bool = typer.Option(
        False, "--version", callback=_version, is_eager=True, help="Print the version."
    ),
) -> None:
    """linesight."""


for _name in COMMAND_MODULES:
    try:
        _mod = importlib.import_module(f"linesight.commands.{_name}")
    except ModuleNotFoundError as exc:  # a command not written yet must not break the others
        if exc.name != f"linesight.commands.{_name}":
            raise
        continue
    _mod.register(app, simulate_app)


def main() -> None:  # pragma: no cover - console entry point
    app()


if __name__ == "__main__":  # pragma: no cover
    main()
