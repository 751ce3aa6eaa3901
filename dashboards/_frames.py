"""Input checks and the shared look of the dashboard figures."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pandas as pd

# Colours (Okabe-Ito, readable by colour-blind viewers), one meaning each on every page.
STATISTIC_COLOUR = "#0072B2"
CENTER_COLOUR = "#009E73"
LIMIT_COLOUR = "#D55E00"
FLAG_COLOUR = "#CC0000"
EXCLUDED_COLOUR = "#999999"
TAKT_COLOUR = "#D55E00"
TRUTH_COLOUR = "#000000"
CLASS_COLOURS = {
    "surface_defect": "#CC79A7",
    "scratch": "#E69F00",
    "missing_weld": "#CC0000",
}
SERIES_COLOURS = ("#0072B2", "#E69F00", "#009E73", "#CC79A7", "#56B4E9", "#D55E00", "#F0E442")

TEMPLATE = "plotly_white"
FONT = {"family": "DejaVu Sans, Helvetica, Arial, sans-serif", "size": 12}


def require_columns(
    frame: object, columns: Sequence[str], *, function: str, name: str = "frame"
) -> pd.DataFrame:
    """Check that ``frame`` is a DataFrame with ``columns``; return it.

    Raises
    ------
    TypeError
        When ``frame`` is not a :class:`pandas.DataFrame`.
    ValueError
        Naming the missing column(s) and listing every required one.
    """
    if not isinstance(frame, pd.DataFrame):
        raise TypeError(
            f"{function}: {name} must be a pandas DataFrame, got {type(frame).__name__}"
        )
    missing = [c for c in columns if c not in frame.columns]
    if missing:
        raise ValueError(
            f"{function}: {name} is missing the column(s) {missing}; "
            f"required: {list(columns)}; it has {list(frame.columns)}"
        )
    return frame


def float_column(
    frame: pd.DataFrame, column: str, *, function: str, name: str = "frame"
) -> np.ndarray:
    """A column as (n,) float64, NA as NaN; a non-numeric value is an error naming the column."""
    try:
        return (
            pd.to_numeric(frame[column], errors="raise")
            .astype("Float64")
            .to_numpy(dtype=np.float64, na_value=np.nan)
        )
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{function}: {name} column {column!r} must be numeric ({exc})") from None


def share_column(
    frame: pd.DataFrame, column: str, *, function: str, name: str = "frame"
) -> np.ndarray:
    """A share in [0, 1] as (n,) float64 (NaN = NA); values outside [0, 1] are an error."""
    values = float_column(frame, column, function=function, name=name)
    bad = np.isfinite(values) & ((values < 0) | (values > 1))
    if bad.any() or np.isinf(values).any():
        first = values[bad | np.isinf(values)][0]
        raise ValueError(
            f"{function}: {name} column {column!r} holds shares in [0, 1] (NaN for NA), got {first}"
        )
    return values


def day_column(
    frame: pd.DataFrame, column: str = "day", *, function: str, name: str = "frame"
) -> pd.Series:
    """The ``day`` column as ``YYYY-MM-DD`` strings (dates, timestamps or ISO strings in)."""
    try:
        days = pd.to_datetime(frame[column], utc=True, format="mixed")
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{function}: {name} column {column!r} must hold dates ({exc})") from None
    if days.isna().any():
        raise ValueError(f"{function}: {name} column {column!r} has a missing date")
    return days.dt.strftime("%Y-%m-%d")


def nan_to_none(values: np.ndarray) -> list[float | None]:
    """(n,) float -> list with ``None`` for NaN (a gap in a plotly line, a blank heatmap cell)."""
    return [None if not np.isfinite(v) else float(v) for v in np.asarray(values, dtype=np.float64)]
