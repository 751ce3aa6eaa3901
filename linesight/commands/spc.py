"""``linesight spc CHART --csv FILE --value COL``: a control chart of a CSV column, as JSON.

For engineers' ad-hoc use: reads the CSV with pandas, hands the arrays to
:mod:`inspection.spc` and prints its result (schema ``linesight.spc/1``, point
numbers from 1 as in qcc and Minitab) to stdout. Bad input exits with status 2
and one line on stderr naming the file, column or option and the problem.
"""

from __future__ import annotations

import json
import math
from collections.abc import Hashable
from pathlib import Path
from typing import Any

import typer

CHART_NAMES = ("p", "np", "c", "u", "imr", "xbar-r", "xbar-s", "ewma", "cusum")
ATTRIBUTE = ("p", "np", "c", "u")
SHEWHART = ("p", "np", "c", "u", "imr", "xbar-r", "xbar-s")
_NOK_WORDS = {"ok": 0.0, "nok": 1.0, "true": 1.0, "false": 0.0}


class InputError(Exception):
    """Bad input: the message names the file, column or option and the problem."""


def _line(index: int) -> int:
    """CSV line of a 0-based data row (line 1 is the header)."""
    return index + 2


def _numeric(frame, column: str, csv: Path, *, allow_words: bool = False):
    """A column as float64, or InputError naming the first bad cells by CSV line."""
    import numpy as np
    import pandas as pd

    raw = frame[column]
    if allow_words and (raw.dtype == object or pd.api.types.is_string_dtype(raw)):
        words = raw.astype(str).str.strip().str.lower()
        if words.isin(list(_NOK_WORDS)).all():
            return words.map(_NOK_WORDS).to_numpy(dtype=np.float64)
    values = pd.to_numeric(raw, errors="coerce")
    empty = raw.isna()
    bad = values.isna() & ~empty
    if empty.any():
        lines = ", ".join(str(_line(i)) for i in np.flatnonzero(empty.to_numpy())[:5])
        raise InputError(
            f"{csv}: column {column!r} has {int(empty.sum())} empty cell(s) (line {lines})"
        )
    if bad.any():
        idx = np.flatnonzero(bad.to_numpy())
        shown = ", ".join(f"line {_line(i)}: {raw.iloc[i]!r}" for i in idx[:3])
        hint = (
            " (OK/NOK words are accepted for p and np charts with --subgroup)"
            if allow_words
            else ""
        )
        raise InputError(
            f"{csv}: column {column!r} has {idx.size} non-numeric value(s): {shown}{hint}"
        )
    values = values.to_numpy(dtype=np.float64)
    inf = np.flatnonzero(~np.isfinite(values))
    if inf.size:
        raise InputError(f"{csv}: column {column!r} has an infinite value on line {_line(inf[0])}")
    return values


def _read(csv: Path, columns: dict[str, str | None]):
    import pandas as pd

    try:
        frame = pd.read_csv(csv)
    except FileNotFoundError:
        raise InputError(f"{csv}: no such file") from None
    except pd.errors.EmptyDataError:
        raise InputError(f"{csv}: the file is empty") from None
    except (pd.errors.ParserError, UnicodeDecodeError) as exc:
        raise InputError(f"{csv}: not a readable CSV file ({exc})") from None
    for option, column in columns.items():
        if column is not None and column not in frame.columns:
            raise InputError(
                f"{csv}: no column {column!r} (given as {option}); columns are: {', '.join(map(str, frame.columns))}"
            )
    if len(frame) == 0:
        raise InputError(f"{csv}: no data rows")
    return frame


def _label(value: Hashable) -> Any:
    item = value.item() if hasattr(value, "item") else value
    return item if isinstance(item, (int, float, str, bool)) else str(item)


def _design_option(name: str, value: Any, allowed: str, chart: str) -> None:
    if value is not None and chart != allowed:
        raise InputError(f"{name} applies to the {allowed} chart only, not {chart}")


def _check_numbers(chart: str, target, sigma, lam, limit_width, k, h) -> None:
    """Option values the chart functions would refuse, named by option before any file is read."""

    def check(name: str, v: Any, ok, requirement: str) -> None:
        if v is None:
            return
        number = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
        if not (number and ok(v)):
            raise InputError(f"{name} must be {requirement}, got {v!r}")

    if chart in ("p", "np"):
        check("--target", target, lambda v: 0 < v < 1, "a fraction nonconforming in (0, 1)")
    elif chart in ("c", "u"):
        check("--target", target, lambda v: v > 0, "a number of nonconformities per unit > 0")
    else:
        check("--target", target, lambda v: True, "a finite number")
    check("--sigma", sigma, lambda v: v > 0, "a number > 0")
    check("--lambda", lam, lambda v: 0 < v <= 1, "in (0, 1]")
    check("--L", limit_width, lambda v: v > 0, "a number > 0")
    check("--k", k, lambda v: v >= 0, "a number >= 0")
    check("--h", h, lambda v: v > 0, "a number > 0")


def _build_inputs(chart: str, frame, csv: Path, value: str, size: str | None, subgroup: str | None):
    """(positional arguments of the chart function, subgroup labels or None)."""
    import numpy as np

    if size is not None and chart not in ("p", "np", "u"):
        extra = "; use the u chart for inspection units of varying size" if chart == "c" else ""
        raise InputError(f"--size applies to the p, np and u charts only, not {chart}{extra}")
    if subgroup is not None and chart == "imr":
        raise InputError(
            "--subgroup does not apply to the imr chart (use xbar-r or xbar-s for subgroups)"
        )
    if subgroup is None and chart in ("xbar-r", "xbar-s"):
        raise InputError(f"the {chart} chart needs --subgroup COL to group rows into subgroups")
    if size is None and subgroup is None and chart in ("p", "np", "u"):
        raise InputError(
            f"the {chart} chart needs --size COL (sample sizes), or --subgroup COL to count rows per sample"
        )

    x = _numeric(frame, value, csv, allow_words=chart in ("p", "np") and subgroup is not None)
    n = None if size is None else _numeric(frame, size, csv)
    if subgroup is None:
        if chart in ATTRIBUTE:
            return ((x,) if n is None else (x, n)), None
        return (x,), None

    keys = frame[subgroup]
    if keys.isna().any():
        line = _line(int(np.flatnonzero(keys.isna().to_numpy())[0]))
        raise InputError(
            f"{csv}: column {subgroup!r} (--subgroup) has an empty cell on line {line}"
        )
    codes, labels = keys.factorize(sort=False)  # subgroups in order of first appearance
    if chart in ATTRIBUTE:
        counts = np.bincount(codes, weights=x, minlength=len(labels))
        sizes = np.bincount(
            codes, weights=n if n is not None else np.ones_like(x), minlength=len(labels)
        )
        args = (counts,) if chart == "c" else (counts, sizes)
    else:
        args = ([x[codes == k] for k in range(len(labels))],)
    return args, [_label(v) for v in labels]


def spc(
    chart: str = typer.Argument(..., help=f"Chart: {', '.join(CHART_NAMES)}."),
    csv: Path = typer.Option(..., "--csv", help="CSV file with a header row; rows in time order."),
    value: str = typer.Option(
        ...,
        "--value",
        help="Column charted: counts (p, np, c, u) or measurements (imr, xbar-r, xbar-s, ewma, cusum).",
    ),
    size: str = typer.Option(
        None, "--size", help="Column of sample sizes: items (p, np) or inspection units (u)."
    ),
    subgroup: str = typer.Option(
        None,
        "--subgroup",
        help="Column grouping rows into subgroups (X-bar, EWMA, CUSUM) or samples (p, np, c, u: values summed per sample).",
    ),
    target: float = typer.Option(
        None,
        "--target",
        help="Known centre: fraction nonconforming (p, np), defects per unit (c, u), or mean.",
    ),
    sigma: float = typer.Option(
        None, "--sigma", help="Known process sigma of one observation (variables charts)."
    ),
    lam: float = typer.Option(
        None, "--lambda", help="EWMA weight of the newest point, in (0, 1] (default 0.2)."
    ),
    limit_width: float = typer.Option(
        None, "--L", help="Limit width in standard errors (default 3)."
    ),
    k: float = typer.Option(None, "--k", help="CUSUM reference value in sigma (default 0.5)."),
    h: float = typer.Option(None, "--h", help="CUSUM decision interval in sigma (default 5)."),
    asymptotic: bool = typer.Option(
        None, "--asymptotic/--exact", help="EWMA limits: steady-state or exact (default)."
    ),
    phase: int = typer.Option(
        None,
        "--phase",
        help="1: estimate limits (default without known parameters); 2: frozen limits.",
    ),
    rules: str = typer.Option(
        "we", "--rules", help="Run rules: we (Western Electric 1-4), nelson (1-8), none."
    ),
    exclude: str = typer.Option(
        None,
        "--exclude",
        help="Phase I: comma-separated rules whose points are removed (default: the limit rule; '' none).",
    ),
    max_iterations: int = typer.Option(
        10, "--max-iterations", help="Phase I estimation passes at most."
    ),
    limits_from: Path = typer.Option(
        None,
        "--limits-from",
        help="Apply the frozen parameters of an earlier JSON output (Phase II).",
    ),
) -> None:
    """Control chart of a CSV column: centre, limits, plotted statistic and flagged points as JSON."""
    try:
        payload = _run(
            chart, csv, value, size, subgroup, target, sigma, lam, limit_width, k, h, asymptotic,
            phase, rules, exclude, max_iterations, limits_from,
        )  # fmt: skip
    except InputError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None
    typer.echo(json.dumps(payload, indent=2, allow_nan=False))


def _run(
    chart, csv, value, size, subgroup, target, sigma, lam, limit_width, k, h, asymptotic,
    phase, rules, exclude, max_iterations, limits_from,
) -> dict[str, Any]:  # fmt: skip
    from inspection.spc import CHARTS, RULE_SETS, ProcessParameters
    from inspection.spc.rules import select_rules

    if chart not in CHARTS:
        raise InputError(f"unknown chart {chart!r}; valid: {', '.join(CHARTS)}")
    if rules not in RULE_SETS:
        raise InputError(f"--rules {rules!r} is not a rule set; valid: {', '.join(RULE_SETS)}")
    if phase is not None and phase not in (1, 2):
        raise InputError(f"--phase must be 1 or 2, got {phase}")
    if max_iterations < 1:
        raise InputError(f"--max-iterations must be at least 1, got {max_iterations}")
    _design_option("--lambda", lam, "ewma", chart)
    _design_option("--asymptotic/--exact", asymptotic, "ewma", chart)
    _design_option("--k", k, "cusum", chart)
    _design_option("--h", h, "cusum", chart)
    if limit_width is not None and chart == "cusum":
        raise InputError(
            "--L does not apply to the cusum chart; its limit is the decision interval --h"
        )
    if sigma is not None and chart in ATTRIBUTE:
        raise InputError(
            f"--sigma does not apply to the {chart} chart: its sigma follows from the centre (--target)"
        )
    _check_numbers(chart, target, sigma, lam, limit_width, k, h)
    if exclude is not None and chart not in SHEWHART:
        raise InputError(
            f"--exclude applies to Shewhart charts only; {chart} estimates in a single pass"
        )

    design: dict[str, Any] = {}
    if limits_from is not None:
        if target is not None or sigma is not None:
            raise InputError("give either --limits-from or --target/--sigma, not both")
        try:
            document = json.loads(Path(limits_from).read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise InputError(f"{limits_from}: no such file (--limits-from)") from None
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise InputError(f"{limits_from}: not a readable JSON file ({exc})") from None
        try:
            frozen = ProcessParameters.from_dict(document, source=str(limits_from))
        except ValueError as exc:
            raise InputError(str(exc)) from None
        if frozen.chart != chart:
            raise InputError(f"{limits_from}: holds limits of a {frozen.chart} chart, not {chart}")
        target, sigma, design = frozen.center, frozen.sigma, dict(frozen.design)
        _check_numbers(
            chart,
            target,
            sigma,
            design.get("lambda"),
            design.get("nsigmas"),
            design.get("k"),
            design.get("h"),
        )

    known = target is not None and (chart in ATTRIBUTE or sigma is not None)
    if phase == 2 and not known:
        need = "--target" if chart in ATTRIBUTE else "--target and --sigma"
        raise InputError(f"--phase 2 needs frozen parameters: {need}, or --limits-from FILE")
    if phase == 1 and known:
        raise InputError(
            "--phase 1 estimates parameters, but all are given; use --phase 2 (or leave --phase out)"
        )
    if known and exclude is not None:
        raise InputError("--exclude applies to Phase I only")

    kwargs: dict[str, Any] = {"rules": rules}
    if chart in ATTRIBUTE:
        kwargs["center"] = target
    else:
        kwargs["center"], kwargs["sigma"] = target, sigma
    if chart == "cusum":
        kwargs["k"] = k if k is not None else design.get("k", 0.5)
        kwargs["h"] = h if h is not None else design.get("h", 5.0)
    else:
        kwargs["nsigmas"] = limit_width if limit_width is not None else design.get("nsigmas", 3.0)
    if chart == "ewma":
        kwargs["lam"] = lam if lam is not None else design.get("lambda", 0.2)
        kwargs["asymptotic"] = (
            asymptotic if asymptotic is not None else design.get("limits") == "asymptotic"
        )
    if chart in SHEWHART:
        kwargs["max_iterations"] = max_iterations
        if exclude is not None:
            kwargs["exclude"] = tuple(name.strip() for name in exclude.split(",") if name.strip())
            try:
                select_rules(rules, kwargs["exclude"])
            except ValueError as exc:
                raise InputError(f"--exclude: {exc}") from None

    frame = _read(csv, {"--value": value, "--size": size, "--subgroup": subgroup})
    args, labels = _build_inputs(chart, frame, csv, value, size, subgroup)
    try:
        result = CHARTS[chart](*args, **kwargs)
    except (ValueError, TypeError, KeyError) as exc:
        message = exc.args[0] if isinstance(exc, KeyError) and exc.args else str(exc)
        raise InputError(f"{csv}: {message}") from None
    payload = result.to_dict()
    payload["source"] = {"csv": str(csv), "value": value, "size": size, "subgroup": subgroup}
    if labels is not None:
        payload["labels"] = labels
    if limits_from is not None:
        payload["source"]["limits_from"] = str(limits_from)
    return payload


def register(app: typer.Typer, simulate_app: typer.Typer) -> None:
    app.command("spc")(spc)
