"""Retraining data selection: which unlabelled captures are most worth labelling next (pure).

Frames in, a ranked manifest out; no files, database or clock. Four reasons make a
capture worth a person's time, each scored in [0, 1]:

``low_confidence``
    A record whose confidence lies near the detection threshold: the detector itself was
    unsure whether it saw a defect (paint: ``confidence_over_threshold`` is exactly 0.5 at
    the detection threshold, see :mod:`inspection.paint.attributes`).
``version_disagreement``
    Two inspection versions disagree on the capture (a decision flip, a defect only one
    version found, a capture only one version could decide), from
    :meth:`warehouse.Warehouse.diff_versions`.
``near_threshold``
    A decision quantity lies near its acceptance limit (records-v1 "Decision"): a paint
    defect's equivalent diameter near ``paint_min_size_mm``, a seam's scratch length near
    3 % of the seam. A small error in the measurement flips the decision there.
``under_represented``
    The capture shows a colour, defect class or segment the labels hold fewer examples of
    than the average value of that facet.

The score of a capture is the weighted sum of its reason scores; captures are ranked by
score (ties by capture id, so the result is deterministic), at most one capture per part
by default (the first of a part teaches most; a re-inspection of it little more), and the
first ``budget`` with a positive score are selected. Labelled captures are never selected.

Typical use (the Dagster asset ``retraining_selection`` does this per day)::

    counts = label_facet_counts(labelled_captures, label_defects)
    margins = paint_size_margins(records, rules.paint_min_size_mm)
    manifest = select_captures(candidates, records=records, margins=margins,
                               changes=diff, label_counts=counts, budget=20)
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from inspection.decisions import Seam, equivalent_diameter_mm, nearest_seam
from inspection.metrics.paint import normalise_colour

__all__ = [
    "MANIFEST_COLUMNS",
    "REASONS",
    "SelectionRules",
    "SelectionWeights",
    "capture_facets",
    "confidence_scores",
    "disagreement_scores",
    "label_facet_counts",
    "paint_size_margins",
    "representation_scores",
    "select_captures",
    "threshold_margin_scores",
    "weld_scratch_margins",
]

REASONS = ("low_confidence", "version_disagreement", "near_threshold", "under_represented")
"""Reason codes, in the order they are listed in a manifest row."""

MANIFEST_COLUMNS = (
    "rank",
    "capture_id",
    "part_id",
    "station_id",
    "kind",
    "day",
    "folder",
    "images",
    "score",
    "reason_codes",
    "reasons",
    *(f"score_{r}" for r in REASONS),
)
"""Columns of the manifest :func:`select_captures` returns, in order."""

CANDIDATE_COLUMNS = (
    "capture_id",
    "part_id",
    "station_id",
    "kind",
    "day",
    "folder",
    "images",
    "colour",
    "labelled",
)
RECORD_COLUMNS = ("capture_id", "record_id", "class", "confidence", "segments")
MARGIN_COLUMNS = ("capture_id", "rule", "value", "limit")
CHANGE_COLUMNS = ("capture_id", "change")
COUNT_COLUMNS = ("facet", "value", "n")
FACETS = ("colour", "class", "segment")

_SCORE_COLUMNS = ["capture_id", "score", "reason"]


@dataclass(frozen=True)
class SelectionWeights:
    """Weight of each reason in a capture's score (>= 0; 0 switches a reason off)."""

    low_confidence: float = 1.0
    version_disagreement: float = 1.0
    near_threshold: float = 1.0
    under_represented: float = 0.5

    def __post_init__(self) -> None:
        for name in REASONS:
            w = getattr(self, name)
            if not (isinstance(w, int | float) and math.isfinite(w) and w >= 0):
                raise ValueError(f"SelectionWeights.{name} must be a finite number >= 0, got {w!r}")


@dataclass(frozen=True)
class SelectionRules:
    """How near is "near", and how the reasons add up.

    Attributes
    ----------
    detection_threshold : float
        Confidence of a detection exactly at the detector's threshold (0.5 for the paint
        core's ``confidence_over_threshold``).
    confidence_band : float
        A record scores ``1 - |confidence - detection_threshold| / confidence_band``
        (0 outside the band).
    margin_band : float
        A decision quantity scores ``1 - |value / limit - 1| / margin_band``: relative
        distance to its acceptance limit (0 outside the band).
    weights : SelectionWeights
    one_per_part : bool
        Select at most one capture per ``part_id`` (the best scored).
    """

    detection_threshold: float = 0.5
    confidence_band: float = 0.2
    margin_band: float = 0.25
    weights: SelectionWeights = field(default_factory=SelectionWeights)
    one_per_part: bool = True

    def __post_init__(self) -> None:
        if not (math.isfinite(self.detection_threshold) and 0 < self.detection_threshold < 1):
            raise ValueError(
                f"SelectionRules.detection_threshold must be in (0, 1), got {self.detection_threshold!r}"
            )
        for name in ("confidence_band", "margin_band"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise ValueError(f"SelectionRules.{name} must be a number > 0, got {v!r}")


# --------------------------------------------------------------------------- input checks


def _frame(frame: pd.DataFrame | None, columns: Sequence[str], name: str) -> pd.DataFrame:
    """``frame`` with its required columns checked; ``None`` -> an empty frame."""
    if frame is None:
        return pd.DataFrame({c: pd.Series(dtype=object) for c in columns})
    if not isinstance(frame, pd.DataFrame):
        raise TypeError(f"{name} must be a pandas DataFrame, got {type(frame).__name__}")
    missing = [c for c in columns if c not in frame.columns]
    if missing:
        raise ValueError(f"{name}: missing column(s) {missing}; required columns: {list(columns)}")
    return frame


def _finite_column(frame: pd.DataFrame, column: str, name: str) -> np.ndarray:
    values = pd.to_numeric(frame[column], errors="coerce").to_numpy(dtype=np.float64)
    bad = np.flatnonzero(~np.isfinite(values))
    if bad.size:
        raise ValueError(
            f"{name}.{column}: row(s) {bad[:5].tolist()} are not finite numbers "
            f"(got {frame[column].iloc[int(bad[0])]!r})"
        )
    return values


def _best_per_capture(scored: pd.DataFrame) -> pd.DataFrame:
    """Highest score per capture (ties: the first row), only positive scores."""
    scored = scored[scored["score"] > 0]
    if scored.empty:
        return pd.DataFrame(columns=_SCORE_COLUMNS)
    order = scored.sort_values(["capture_id", "score"], ascending=[True, False], kind="stable")
    return order.drop_duplicates("capture_id")[_SCORE_COLUMNS].reset_index(drop=True)


def _band_score(distance: np.ndarray, band: float) -> np.ndarray:
    """``1 - distance / band``, clipped to [0, 1]."""
    return np.clip(1.0 - np.abs(distance) / band, 0.0, 1.0)


# --------------------------------------------------------------------------- reasons


def confidence_scores(
    records: pd.DataFrame, *, detection_threshold: float = 0.5, band: float = 0.2
) -> pd.DataFrame:
    """Per capture: how close its least certain record is to the detection threshold.

    Parameters
    ----------
    records : DataFrame
        One row per defect record: ``capture_id``, ``record_id``, ``class``,
        ``confidence`` (float in [0, 1]).
    detection_threshold, band : float
        See :class:`SelectionRules`.

    Returns
    -------
    DataFrame
        ``capture_id``, ``score`` in (0, 1], ``reason`` (text naming the record), one row
        per capture with a record inside the band, sorted by capture id.
    """
    records = _frame(records, ("capture_id", "record_id", "class", "confidence"), "records")
    if records.empty:
        return pd.DataFrame(columns=_SCORE_COLUMNS)
    conf = _finite_column(records, "confidence", "records")
    score = _band_score(conf - detection_threshold, band)
    reasons = [
        f"low confidence: {cls} record {rid} at {c:.2f} (detection threshold {detection_threshold:g})"
        for cls, rid, c in zip(records["class"], records["record_id"], conf, strict=True)
    ]
    scored = pd.DataFrame(
        {"capture_id": records["capture_id"].to_numpy(), "score": score, "reason": reasons}
    )
    return _best_per_capture(scored)


def threshold_margin_scores(margins: pd.DataFrame, *, band: float = 0.25) -> pd.DataFrame:
    """Per capture: how close its decision quantities come to their acceptance limits.

    Parameters
    ----------
    margins : DataFrame
        ``capture_id``, ``rule`` (what is measured, text), ``value`` and ``limit`` (same
        unit, ``limit > 0``), from :func:`paint_size_margins` / :func:`weld_scratch_margins`.
    band : float
        Relative band around the limit (see :class:`SelectionRules`).

    Returns
    -------
    DataFrame
        ``capture_id``, ``score``, ``reason``; one row per capture within the band.
    """
    margins = _frame(margins, MARGIN_COLUMNS, "margins")
    if margins.empty:
        return pd.DataFrame(columns=_SCORE_COLUMNS)
    value = _finite_column(margins, "value", "margins")
    limit = _finite_column(margins, "limit", "margins")
    if (limit <= 0).any():
        i = int(np.flatnonzero(limit <= 0)[0])
        raise ValueError(f"margins.limit: row {i} is {limit[i]!r}; limits must be > 0")
    score = _band_score(value / limit - 1.0, band)
    reasons = [
        f"near a decision threshold: {rule} {v:.2f} against limit {lim:.2f}"
        for rule, v, lim in zip(margins["rule"], value, limit, strict=True)
    ]
    scored = pd.DataFrame(
        {"capture_id": margins["capture_id"].to_numpy(), "score": score, "reason": reasons}
    )
    return _best_per_capture(scored)


_CHANGE_SCORE = {
    "decision_flip": 1.0,
    "new": 0.5,
    "vanished": 0.5,
    "capture_added": 0.5,
    "capture_dropped": 0.5,
}


def disagreement_scores(changes: pd.DataFrame) -> pd.DataFrame:
    """Per capture: how much two inspection versions disagree on it.

    Parameters
    ----------
    changes : DataFrame
        Rows of :meth:`warehouse.Warehouse.diff_versions`: ``capture_id``, ``change`` in
        ``decision_flip``, ``new``, ``vanished``, ``capture_added``, ``capture_dropped``
        (optional ``old_decision``, ``new_decision``).

    Returns
    -------
    DataFrame
        ``capture_id``, ``score`` (1 for a decision flip; 0.5 per other change, at most 1),
        ``reason``.
    """
    changes = _frame(changes, CHANGE_COLUMNS, "changes")
    if changes.empty:
        return pd.DataFrame(columns=_SCORE_COLUMNS)
    unknown = sorted(set(changes["change"]) - set(_CHANGE_SCORE))
    if unknown:
        raise ValueError(
            f"changes.change: unknown value(s) {unknown}; known: {sorted(_CHANGE_SCORE)}"
        )
    rows = []
    for cid, group in changes.groupby("capture_id", sort=True):
        kinds = group["change"].tolist()
        score = min(1.0, sum(_CHANGE_SCORE[k] for k in kinds))
        parts = []
        if "decision_flip" in kinds:
            flip = group[group["change"] == "decision_flip"].iloc[0]
            parts.append(
                f"decision {flip.get('old_decision', '?')} -> {flip.get('new_decision', '?')}"
            )
        for k, text in (
            ("new", "defect(s) only the new version found"),
            ("vanished", "defect(s) only the old version found"),
        ):
            if kinds.count(k):
                parts.append(f"{kinds.count(k)} {text}")
        for k, text in (
            ("capture_added", "decided by the new version only"),
            ("capture_dropped", "decided by the old version only"),
        ):
            if k in kinds:
                parts.append(text)
        rows.append((cid, score, "versions disagree: " + ", ".join(parts)))
    return pd.DataFrame(rows, columns=_SCORE_COLUMNS)


def capture_facets(candidates: pd.DataFrame, records: pd.DataFrame | None) -> pd.DataFrame:
    """The facet values each candidate capture shows: its colour, its records' classes and
    the segments its records were seen in.

    Parameters
    ----------
    candidates : DataFrame
        ``capture_id``, ``colour`` (free text or None; weld captures have none).
    records : DataFrame or None
        ``capture_id``, ``class``, ``segments`` (list of segment numbers; empty for weld).

    Returns
    -------
    DataFrame
        ``capture_id``, ``facet`` (``colour``, ``class``, ``segment``), ``value`` (str),
        without duplicates, sorted.
    """
    candidates = _frame(candidates, ("capture_id", "colour"), "candidates")
    records = _frame(records, ("capture_id", "class", "segments"), "records")
    rows: list[tuple[str, str, str]] = []
    for cid, colour in zip(candidates["capture_id"], candidates["colour"], strict=True):
        if isinstance(colour, str) and colour.strip():
            rows.append((cid, "colour", normalise_colour(colour)))
    for cid, cls, segs in zip(
        records["capture_id"], records["class"], records["segments"], strict=True
    ):
        rows.append((cid, "class", str(cls)))
        for s in _as_list(segs):
            rows.append((cid, "segment", str(int(s))))
    out = pd.DataFrame(rows, columns=["capture_id", "facet", "value"]).drop_duplicates()
    return out.sort_values(["capture_id", "facet", "value"]).reset_index(drop=True)


def label_facet_counts(
    labelled_captures: pd.DataFrame, label_defects: pd.DataFrame
) -> pd.DataFrame:
    """How many labelled examples each colour, defect class and segment has.

    Parameters
    ----------
    labelled_captures : DataFrame
        One row per labelled capture: ``capture_id``, ``colour`` (None for weld).
    label_defects : DataFrame
        One row per ground-truth defect: ``capture_id``, ``class`` (weld ``scratch`` /
        ``missing_weld``; None for paint, counted as ``surface_defect``), ``segments``
        (paint: the segments of its ``seen_in``; empty for weld).

    Returns
    -------
    DataFrame
        ``facet``, ``value``, ``n`` (int64): colours count labelled captures, classes and
        segments count labelled defects. Sorted by facet and value.
    """
    labelled_captures = _frame(labelled_captures, ("capture_id", "colour"), "labelled_captures")
    label_defects = _frame(label_defects, ("capture_id", "class", "segments"), "label_defects")
    counts: dict[tuple[str, str], int] = {}

    def add(facet: str, value: str) -> None:
        counts[(facet, value)] = counts.get((facet, value), 0) + 1

    for colour in labelled_captures["colour"]:
        if isinstance(colour, str) and colour.strip():
            add("colour", normalise_colour(colour))
    for cls, segs in zip(label_defects["class"], label_defects["segments"], strict=True):
        add("class", str(cls) if isinstance(cls, str) and cls else "surface_defect")
        for s in _as_list(segs):
            add("segment", str(int(s)))
    rows = [(f, v, n) for (f, v), n in sorted(counts.items())]
    out = pd.DataFrame(rows, columns=list(COUNT_COLUMNS))
    out["n"] = out["n"].astype("int64")
    return out


def representation_scores(facets: pd.DataFrame, label_counts: pd.DataFrame) -> pd.DataFrame:
    """Per capture: how under-represented in the labels the rarest facet value it shows is.

    For each facet, the values are those the labels count plus those the candidates show
    (a value never labelled counts 0). A value with ``n`` labelled examples scores
    ``max(0, 1 - n / mean)``, ``mean`` being the mean count over the facet's values: only
    values below the average count, and a value nobody labelled yet scores 1.

    Parameters
    ----------
    facets : DataFrame
        :func:`capture_facets`.
    label_counts : DataFrame
        :func:`label_facet_counts`.

    Returns
    -------
    DataFrame
        ``capture_id``, ``score``, ``reason``.
    """
    facets = _frame(facets, ("capture_id", "facet", "value"), "facets")
    label_counts = _frame(label_counts, COUNT_COLUMNS, "label_counts")
    if facets.empty:
        return pd.DataFrame(columns=_SCORE_COLUMNS)
    known = {
        (f, str(v)): int(n) for f, v, n in label_counts[list(COUNT_COLUMNS)].itertuples(index=False)
    }
    score_of: dict[tuple[str, str], tuple[float, int, float]] = {}
    for facet in sorted(set(facets["facet"])):
        values = {v for (f, v) in known if f == facet}
        values |= set(facets.loc[facets["facet"] == facet, "value"].astype(str))
        n = {v: known.get((facet, v), 0) for v in values}
        mean = sum(n.values()) / len(n)
        for v, k in n.items():
            score_of[(facet, v)] = (1.0 if mean == 0 else max(0.0, 1.0 - k / mean), k, mean)
    rows = []
    for cid, facet, value in facets[["capture_id", "facet", "value"]].itertuples(index=False):
        s, k, mean = score_of[(facet, str(value))]
        label = f"{facet} {value!r}" if facet != "segment" else f"segment {value}"
        rows.append(
            (cid, s, f"under-represented in the labels: {label} ({k} labelled, mean {mean:.1f})")
        )
    return _best_per_capture(pd.DataFrame(rows, columns=_SCORE_COLUMNS))


# --------------------------------------------------------------------------- decision margins


def paint_size_margins(records: pd.DataFrame, limit_mm: float) -> pd.DataFrame:
    """Each paint record's equivalent diameter against the paint acceptance limit.

    Parameters
    ----------
    records : DataFrame
        ``capture_id``, ``record_id``, ``area_mm2`` (float, mm^2); rows with a null area
        (weld records) are skipped.
    limit_mm : float
        ``AcceptanceRules.paint_min_size_mm`` (mm, > 0).

    Returns
    -------
    DataFrame
        ``capture_id``, ``rule``, ``value`` (equivalent diameter, mm), ``limit`` (mm).
    """
    records = _frame(records, ("capture_id", "record_id", "area_mm2"), "records")
    if not (math.isfinite(limit_mm) and limit_mm > 0):
        raise ValueError(f"limit_mm must be a number > 0, got {limit_mm!r}")
    paint = records[records["area_mm2"].notna()]
    rows = [
        (cid, f"surface_defect {rid} equivalent diameter (mm)", equivalent_diameter_mm(a), limit_mm)
        for cid, rid, a in zip(
            paint["capture_id"], paint["record_id"], paint["area_mm2"], strict=True
        )
    ]
    return pd.DataFrame(rows, columns=list(MARGIN_COLUMNS))


def weld_scratch_margins(
    records: pd.DataFrame, seams: Mapping[str, Sequence[Seam]], fraction: float
) -> pd.DataFrame:
    """Scratch length per seam of each weld capture against ``fraction`` of the seam length.

    Each scratch record is assigned to its nearest seam, as :func:`inspection.decisions.decide_weld`
    does, and the lengths on one seam are summed.

    Parameters
    ----------
    records : DataFrame
        ``capture_id``, ``class``, ``polyline_mm`` ((k, 3) mm, module frame), ``length_mm``.
        Records of other classes are ignored.
    seams : mapping of capture id to sequence of Seam
        The CAD seams of each weld capture's module; captures without seams are skipped.
    fraction : float
        ``AcceptanceRules.weld_scratch_fraction`` (0.03: the weld paper's 3 % rule).

    Returns
    -------
    DataFrame
        ``capture_id``, ``rule``, ``value`` (scratch length on the seam, mm), ``limit``
        (``fraction`` x seam length, mm).
    """
    records = _frame(records, ("capture_id", "class", "polyline_mm", "length_mm"), "records")
    if not (math.isfinite(fraction) and fraction > 0):
        raise ValueError(f"fraction must be a number > 0, got {fraction!r}")
    totals: dict[tuple[str, str], float] = {}
    lengths: dict[tuple[str, str], float] = {}
    scratches = records[records["class"] == "scratch"]
    for cid, poly, length in zip(
        scratches["capture_id"], scratches["polyline_mm"], scratches["length_mm"], strict=True
    ):
        seam = nearest_seam(np.asarray(_as_list(poly), dtype=np.float64), list(seams.get(cid, ())))
        if seam is None:
            continue
        key = (cid, seam.seam_id)
        totals[key] = totals.get(key, 0.0) + float(length)
        lengths[key] = seam.length_mm
    rows = [
        (cid, f"scratch length on seam {sid} (mm)", total, fraction * lengths[(cid, sid)])
        for (cid, sid), total in sorted(totals.items())
        if lengths[(cid, sid)] > 0
    ]
    return pd.DataFrame(rows, columns=list(MARGIN_COLUMNS))


# --------------------------------------------------------------------------- selection


def select_captures(
    candidates: pd.DataFrame,
    *,
    budget: int,
    records: pd.DataFrame | None = None,
    margins: pd.DataFrame | None = None,
    changes: pd.DataFrame | None = None,
    label_counts: pd.DataFrame | None = None,
    rules: SelectionRules | None = None,
) -> pd.DataFrame:
    """Rank unlabelled captures by how much labelling them is worth; keep the best ``budget``.

    Parameters
    ----------
    candidates : DataFrame
        One row per inspected capture: ``capture_id`` (unique), ``part_id``, ``station_id``,
        ``kind``, ``day`` (``YYYY-MM-DD``), ``folder`` (capture folder relative to the
        archive root), ``images`` (list of image paths relative to the archive root),
        ``colour`` (paint; None for weld), ``labelled`` (bool: has ``labels.json``; these
        are never selected).
    budget : int
        Most captures to select (>= 0).
    records : DataFrame, optional
        Defect records of the candidates: ``capture_id``, ``record_id``, ``class``,
        ``confidence``, ``segments`` (list of int; empty for weld).
    margins : DataFrame, optional
        Decision quantities against their limits (:func:`paint_size_margins`,
        :func:`weld_scratch_margins`).
    changes : DataFrame, optional
        Version differences (:meth:`warehouse.Warehouse.diff_versions` rows).
    label_counts : DataFrame, optional
        :func:`label_facet_counts` of all labels so far; None: the under-representation
        reason is not scored.
    rules : SelectionRules, optional

    Returns
    -------
    DataFrame
        The manifest, columns :data:`MANIFEST_COLUMNS`: ``rank`` from 1, the candidate's
        identity and paths, ``score`` (weighted sum), ``reason_codes`` (list of
        :data:`REASONS` that scored), ``reasons`` (list of texts, one per reason code),
        and one ``score_<reason>`` column per reason. Sorted by rank.

    Raises
    ------
    ValueError
        A missing column, a repeated capture id, a negative budget, non-finite numbers.
    """
    rules = rules or SelectionRules()
    if isinstance(budget, bool) or not isinstance(budget, int | np.integer) or budget < 0:
        raise ValueError(f"budget must be an integer >= 0, got {budget!r}")
    candidates = _frame(candidates, CANDIDATE_COLUMNS, "candidates")
    dup = candidates["capture_id"][candidates["capture_id"].duplicated()]
    if len(dup):
        raise ValueError(f"candidates.capture_id: {sorted(set(dup))[:3]} appear more than once")
    records = _frame(records, RECORD_COLUMNS, "records")
    parts: dict[str, pd.DataFrame] = {
        "low_confidence": confidence_scores(
            records, detection_threshold=rules.detection_threshold, band=rules.confidence_band
        ),
        "version_disagreement": disagreement_scores(_frame(changes, CHANGE_COLUMNS, "changes")),
        "near_threshold": threshold_margin_scores(
            _frame(margins, MARGIN_COLUMNS, "margins"), band=rules.margin_band
        ),
        "under_represented": (
            representation_scores(capture_facets(candidates, records), label_counts)
            if label_counts is not None
            else pd.DataFrame(columns=_SCORE_COLUMNS)
        ),
    }
    pool = candidates[~candidates["labelled"].astype(bool)].copy()
    ids = pool["capture_id"].tolist()
    total = np.zeros(len(ids), dtype=np.float64)
    codes: list[list[str]] = [[] for _ in ids]
    texts: list[list[str]] = [[] for _ in ids]
    for name in REASONS:
        part, weight = parts[name], float(getattr(rules.weights, name))
        score_of = dict(zip(part["capture_id"], part["score"], strict=True))
        reason_of = dict(zip(part["capture_id"], part["reason"], strict=True))
        s = np.array([float(score_of.get(c, 0.0)) for c in ids], dtype=np.float64)
        pool[f"score_{name}"] = s
        total += weight * s
        for i in np.flatnonzero((s > 0) & (weight > 0)):
            codes[i].append(name)
            texts[i].append(reason_of[ids[i]])
    pool["score"] = total
    pool["reason_codes"] = codes
    pool["reasons"] = texts
    pool = pool[pool["score"] > 0].sort_values(
        ["score", "capture_id"], ascending=[False, True], kind="stable"
    )
    if rules.one_per_part:
        pool = pool.drop_duplicates("part_id", keep="first")
    pool = pool.head(int(budget)).reset_index(drop=True)
    pool["rank"] = np.arange(1, len(pool) + 1, dtype=np.int64)
    pool["images"] = [list(_as_list(v)) for v in pool["images"]]
    return pool[list(MANIFEST_COLUMNS)].reset_index(drop=True)


def _as_list(value: Any) -> list[Any]:
    """A list from a list, tuple, numpy array or None (Arrow list columns come back as arrays)."""
    if value is None:
        return []
    if isinstance(value, float) and math.isnan(value):
        return []
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, Iterable) and not isinstance(value, str | bytes):
        return [v.tolist() if isinstance(v, np.ndarray) else v for v in value]
    raise ValueError(f"expected a list, got {value!r}")
