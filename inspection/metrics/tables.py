"""Detection scores (recall, precision, F-measure) and the tables that report them.

The ratios are Eq. 5-7 of the paint paper (``shared/seeds/001_fddeafbe1636839d.txt``),
with the NA rules of metrics-v1: a ratio whose denominator is zero is NA, and F is NA when
precision or recall is. NA is carried as ``NaN`` in float arrays and DataFrames, and
written ``"NA"`` in text and ``null`` in JSON.

A :class:`ScoreTable` holds one row per group (segment number, part colour, part) with its
TP/FP/FN counts and ratios, plus the paper's "Average" row: recall and precision are the
means of the rows whose value is not NA, and F is the F-measure of those two means (this
reproduces the printed Average row of the paper's Table 2). The mean of the non-NA F rows
is reported beside it, labelled as such, because it is *not* the same number.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from decimal import ROUND_HALF_UP, Decimal
from typing import Any

import numpy as np
import pandas as pd

__all__ = [
    "COLUMN_HEADERS",
    "COUNT_COLUMNS",
    "RATIO_COLUMNS",
    "ScoreTable",
    "f_measure",
    "format_ratio",
    "precision_ratio",
    "recall_ratio",
    "score_table",
]

COUNT_COLUMNS = ("tp", "fp", "fn")
RATIO_COLUMNS = ("recall", "precision", "f_measure")

AVERAGE_LABEL = "Average"
MEAN_F_LABEL = "Mean of non-NA F-measure"

COLUMN_HEADERS = {
    "segment": "Seg.",
    "part": "Part",
    "colour": "Colour",
    "samples": "Samples",
    "tp": "TP",
    "fp": "FP",
    "fn": "FN",
    "recall": "Recall",
    "precision": "Precision",
    "f_measure": "F-measure",
}
"""Column headers of the paper's Tables 2 and 3 (``ScoreTable.to_text``, the dashboards)."""


def _counts(values: Any, name: str) -> np.ndarray:
    """Counts as int64; negative or non-integral values are an error naming ``name``."""
    arr = np.asarray(values)
    if arr.dtype.kind == "f":
        if not np.all(np.isfinite(arr)) or np.any(arr != np.round(arr)):
            raise ValueError(f"{name} must hold whole counts, got {arr.tolist()}")
    elif arr.dtype.kind not in "iub":
        raise TypeError(f"{name} must hold integer counts, got dtype {arr.dtype}")
    arr = arr.astype(np.int64)
    if np.any(arr < 0):
        raise ValueError(f"{name} must be >= 0, got {arr.tolist()}")
    return arr


def _ratio(num: np.ndarray, den: np.ndarray) -> np.ndarray:
    out = np.full(np.broadcast(num, den).shape, np.nan)
    np.divide(num, den, out=out, where=den != 0)
    return out


def recall_ratio(tp: Any, fn: Any) -> np.ndarray:
    """Recall ``TP / (TP + FN)`` (paint paper, Eq. 5); NaN (NA) where ``TP + FN = 0``.

    Parameters
    ----------
    tp, fn : array_like of int, any matching shape
        True-positive and false-negative counts.

    Returns
    -------
    ndarray of float64, the broadcast shape
    """
    tp, fn = _counts(tp, "tp"), _counts(fn, "fn")
    return _ratio(tp.astype(np.float64), (tp + fn).astype(np.float64))


def precision_ratio(tp: Any, fp: Any) -> np.ndarray:
    """Precision ``TP / (TP + FP)`` (paint paper, Eq. 6); NaN (NA) where ``TP + FP = 0``.

    Parameters
    ----------
    tp, fp : array_like of int, any matching shape
        True-positive and false-positive counts.

    Returns
    -------
    ndarray of float64, the broadcast shape
    """
    tp, fp = _counts(tp, "tp"), _counts(fp, "fp")
    return _ratio(tp.astype(np.float64), (tp + fp).astype(np.float64))


def f_measure(precision: Any, recall: Any) -> np.ndarray:
    """F-measure ``2 P R / (P + R)`` (paint paper, Eq. 7, equal weights).

    NaN (NA) where P or R is NaN, and where ``P + R = 0`` (zero denominator, metrics-v1):
    the paper prints NA for its segment 11 (P = R = 0) too.

    Parameters
    ----------
    precision, recall : array_like of float in [0, 1] or NaN, matching shapes

    Returns
    -------
    ndarray of float64, the broadcast shape
    """
    p = np.asarray(precision, dtype=np.float64)
    r = np.asarray(recall, dtype=np.float64)
    return _ratio(2.0 * p * r, p + r)  # NaN propagates through the numerator and the sum


def format_ratio(value: float | None, decimals: int = 2) -> str:
    """A ratio as the paper prints it: fixed ``decimals``, rounded half up; ``"NA"`` for NaN.

    Half-up rounding on the shortest decimal repr (so ``0.875`` gives ``"0.88"`` and
    ``0.125`` gives ``"0.13"``), which is what a reader checking the numbers by hand expects;
    Python's ``format`` rounds binary halves to even.
    """
    if value is None or pd.isna(value):
        return "NA"
    q = Decimal(1).scaleb(-decimals)
    return str(Decimal(repr(float(value))).quantize(q, rounding=ROUND_HALF_UP))


def _nanmean(values: np.ndarray) -> float:
    values = values[~np.isnan(values)]
    return float(values.mean()) if values.size else math.nan


@dataclass(frozen=True)
class ScoreTable:
    """Per-group detection scores with the paper's summary rows.

    Attributes
    ----------
    rows : DataFrame
        One row per group: the key columns (``key``), any extra columns given to
        :func:`score_table` (e.g. ``samples``), ``tp``, ``fp``, ``fn`` (int64) and
        ``recall``, ``precision``, ``f_measure`` (float64, NaN = NA).
    key : tuple of str
        The columns that name a group (``("segment",)``, ``("colour",)``, ...).
    average_recall, average_precision : float
        Means of the non-NA recall / precision rows (NaN when every row is NA).
    average_f_measure : float
        F-measure of ``average_precision`` and ``average_recall`` (the "Average" row).
    mean_f_measure : float
        Mean of the non-NA F rows; a different number, reported beside it.
    """

    rows: pd.DataFrame
    key: tuple[str, ...]
    average_recall: float
    average_precision: float
    average_f_measure: float
    mean_f_measure: float

    def to_frame(self, *, summary: bool = True) -> pd.DataFrame:
        """The rows, then (``summary=True``) the "Average" row and the mean-of-F row.

        In the summary rows the first key column holds the label (so it becomes a string
        column), counts are ``<NA>`` and ratios not defined for that row are NaN. Ready for
        ``to_csv``.
        """
        frame = self.rows.copy()
        if not summary:
            return frame
        counts = [c for c in frame.columns if c not in self.key and c not in RATIO_COLUMNS]
        for c in counts:
            frame[c] = frame[c].astype("Int64")
        first = self.key[0]
        frame[first] = frame[first].astype(object)
        extra = pd.DataFrame(
            [
                {
                    first: AVERAGE_LABEL,
                    "recall": self.average_recall,
                    "precision": self.average_precision,
                    "f_measure": self.average_f_measure,
                },
                {first: MEAN_F_LABEL, "f_measure": self.mean_f_measure},
            ]
        )
        for c in counts:
            extra[c] = pd.array([pd.NA, pd.NA], dtype="Int64")
        return pd.concat(
            [frame, extra[frame.columns.intersection(extra.columns)]], ignore_index=True
        )

    def to_json(self) -> dict[str, Any]:
        """JSON-ready dict: ``{"key": [...], "rows": [...], "average": {...}}``; NA is ``None``."""

        def plain(v: Any) -> Any:
            if isinstance(v, np.integer):
                return int(v)
            if isinstance(v, (float, np.floating)):
                return None if math.isnan(v) else float(v)
            return v

        rows = [{k: plain(v) for k, v in rec.items()} for rec in self.rows.to_dict("records")]
        return {
            "key": list(self.key),
            "rows": rows,
            "average": {
                "recall": plain(self.average_recall),
                "precision": plain(self.average_precision),
                "f_measure": plain(self.average_f_measure),
                "mean_f_measure": plain(self.mean_f_measure),
            },
        }

    def to_text(self, decimals: int = 2) -> str:
        """The table as the paper prints it: aligned columns, ratios to ``decimals``, "NA"."""
        cols = list(self.rows.columns)
        header = [COLUMN_HEADERS.get(c, c) for c in cols]
        body: list[list[str]] = []
        for rec in self.rows.to_dict("records"):
            body.append(
                [
                    format_ratio(rec[c], decimals) if c in RATIO_COLUMNS else str(rec[c])
                    for c in cols
                ]
            )
        sep = "  "
        widths = [max([len(header[i]), *(len(r[i]) for r in body)]) for i in range(len(cols))]

        def join(cells: list[str], ws: list[int]) -> str:
            return sep.join(c.ljust(w) for c, w in zip(cells, ws, strict=True)).rstrip()

        lines = [join(header, widths), *(join(r, widths) for r in body)]
        # Summary rows: the label spans the columns before the ratios it labels.
        n_lead = len(cols) - len(RATIO_COLUMNS)
        lead = sum(widths[:n_lead]) + len(sep) * (n_lead - 1)
        averages = (self.average_recall, self.average_precision, self.average_f_measure)
        lines.append(
            join(
                [AVERAGE_LABEL, *(format_ratio(v, decimals) for v in averages)],
                [lead, *widths[n_lead:]],
            )
        )
        lead_f = lead + len(sep) + widths[n_lead] + len(sep) + widths[n_lead + 1]
        lines.append(
            join([MEAN_F_LABEL, format_ratio(self.mean_f_measure, decimals)], [lead_f, widths[-1]])
        )
        return "\n".join(lines)


def score_table(counts: pd.DataFrame, key: Sequence[str]) -> ScoreTable:
    """Add recall, precision and F to per-group counts and compute the summary rows.

    Parameters
    ----------
    counts : DataFrame
        One row per group, in the order to report: the ``key`` columns, integer columns
        ``tp``, ``fp``, ``fn``, and optionally other descriptive columns (kept as given,
        e.g. ``samples``).
    key : sequence of str
        The columns that name a group; must be present and unique together.

    Returns
    -------
    ScoreTable
    """
    key = tuple(key)
    if not key:
        raise ValueError("score_table needs at least one key column")
    missing = [c for c in (*key, *COUNT_COLUMNS) if c not in counts.columns]
    if missing:
        raise ValueError(
            f"counts is missing the column(s) {missing}; it has {list(counts.columns)}"
        )
    if counts.duplicated(list(key)).any():
        dup = counts.loc[counts.duplicated(list(key)), list(key)].iloc[0].tolist()
        raise ValueError(f"counts has the group {dup} twice; key {list(key)} must be unique")
    rows = counts.drop(columns=[c for c in RATIO_COLUMNS if c in counts.columns]).copy()
    rows = rows.reset_index(drop=True)
    tp, fp, fn = (_counts(rows[c].to_numpy(), c) for c in COUNT_COLUMNS)
    for c, v in zip(COUNT_COLUMNS, (tp, fp, fn), strict=True):
        rows[c] = v
    rec = recall_ratio(tp, fn)
    prec = precision_ratio(tp, fp)
    rows["recall"] = rec
    rows["precision"] = prec
    rows["f_measure"] = f_measure(prec, rec)
    avg_r = _nanmean(rec)
    avg_p = _nanmean(prec)
    return ScoreTable(
        rows=rows,
        key=key,
        average_recall=avg_r,
        average_precision=avg_p,
        average_f_measure=float(f_measure(avg_p, avg_r)),
        mean_f_measure=_nanmean(rows["f_measure"].to_numpy()),
    )
