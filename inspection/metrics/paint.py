"""Paint (deflectometry) detection scores of metrics-v1, per segment and per part colour.

Unit of truth: one ground-truth defect as seen in one segment (one ``seen_in`` entry of
``labels.json``). Unit of prediction: one observation of a defect record in that segment.
Within each (capture, segment) an observation matches a truth when their centroids are at
most ``10 px + half the diagonal of the truth's inclusive bbox`` apart; matching is
one-to-one and greedy by increasing distance. TP = matched truths, FN = unmatched truths,
FP = unmatched observations (metrics-v1, "Paint").

Typical use::

    truths = [t for lab in labels for t in paint_truths_from_labels(lab)]
    preds = paint_predictions_from_records(records)        # records-v1 dicts
    captures = [paint_capture_info(c) for c in labelled_captures]
    result = evaluate_paint(truths, preds, captures)
    print(result.by_segment.to_text())
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import pandas as pd

from inspection.io.models import PaintCapture, PaintLabels
from inspection.metrics.tables import ScoreTable, score_table

__all__ = [
    "MATCH_MARGIN_PX",
    "PaintCaptureInfo",
    "PaintEvaluation",
    "PaintMatch",
    "PaintMatching",
    "PaintPrediction",
    "PaintTruth",
    "evaluate_paint",
    "greedy_match",
    "match_paint_observations",
    "match_radius_px",
    "normalise_colour",
    "paint_capture_info",
    "paint_counts",
    "paint_predictions_from_records",
    "paint_table",
    "paint_truths_from_labels",
]

MATCH_MARGIN_PX = 10.0
"""The fixed part of the match radius (metrics-v1): 10 px plus half the bbox diagonal."""

UNKNOWN_COLOUR = "unknown"

GroupBy = Literal["segment", "colour", "part"]


# --------------------------------------------------------------------------- inputs


@dataclass(frozen=True)
class PaintTruth:
    """One ground-truth defect as seen in one segment (a ``seen_in`` entry).

    ``centroid_px`` is ``(x, y)`` in segment pixels (OpenCV convention); ``bbox_px`` is
    ``(x0, y0, x1, y1)``, inclusive.
    """

    capture_id: str
    segment: int
    centroid_px: tuple[float, float]
    bbox_px: tuple[int, int, int, int]
    defect_id: str


@dataclass(frozen=True)
class PaintPrediction:
    """One observation of a defect record in one segment.

    ``observation`` is the index of the observation in the record's ``observations`` list;
    with ``record_id`` it names the observation uniquely.
    """

    capture_id: str
    segment: int
    centroid_px: tuple[float, float]
    record_id: str
    observation: int = 0


@dataclass(frozen=True)
class PaintCaptureInfo:
    """What the tables need to know about one evaluated capture."""

    capture_id: str
    part_id: str
    colour: str | None
    segments: tuple[int, ...]


def _finite_xy(value: Any, where: str) -> tuple[float, float]:
    try:
        x, y = (float(v) for v in value)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{where}: centroid_px must be two numbers [x, y], got {value!r}") from exc
    if not (math.isfinite(x) and math.isfinite(y)):
        raise ValueError(f"{where}: centroid_px must be finite, got {value!r}")
    return x, y


def _bbox(value: Any, where: str) -> tuple[int, int, int, int]:
    try:
        x0, y0, x1, y1 = (int(v) for v in value)
    except (TypeError, ValueError) as exc:
        raise ValueError(
            f"{where}: bbox_px must be four integers [x0, y0, x1, y1], got {value!r}"
        ) from exc
    if x1 < x0 or y1 < y0:
        raise ValueError(f"{where}: bbox_px {list(value)} has x1 < x0 or y1 < y0 (it is inclusive)")
    return x0, y0, x1, y1


def paint_truths_from_labels(labels: PaintLabels) -> list[PaintTruth]:
    """One :class:`PaintTruth` per ``seen_in`` entry of a deflectometry ``labels.json``."""
    out = []
    for d in labels.defects:
        for s in d.seen_in:
            where = f"labels of {labels.capture_id}, defect {d.defect_id}, segment {s.segment}"
            out.append(
                PaintTruth(
                    capture_id=labels.capture_id,
                    segment=int(s.segment),
                    centroid_px=_finite_xy(s.centroid_px, where),
                    bbox_px=_bbox(s.bbox_px, where),
                    defect_id=d.defect_id,
                )
            )
    return out


def paint_predictions_from_records(records: Iterable[Mapping[str, Any]]) -> list[PaintPrediction]:
    """One :class:`PaintPrediction` per observation of each deflectometry record.

    ``records`` are records-v1 JSON dicts (lines of ``records.jsonl``); records of another
    ``kind`` (weld records in the same file) are skipped.
    """
    out = []
    for n, rec in enumerate(records):
        if rec.get("kind") != "deflectometry":
            continue
        rid = rec.get("record_id")
        cid = rec.get("capture_id")
        if not isinstance(rid, str) or not isinstance(cid, str):
            raise ValueError(
                f"record #{n}: needs string 'record_id' and 'capture_id', got {rid!r}, {cid!r}"
            )
        obs = rec.get("observations")
        if not isinstance(obs, list):
            raise ValueError(
                f"record {rid}: 'observations' must be a list, got {type(obs).__name__}"
            )
        for i, o in enumerate(obs):
            where = f"record {rid}, observation {i}"
            if not isinstance(o, Mapping) or "segment" not in o or "centroid_px" not in o:
                raise ValueError(f"{where}: needs 'segment' and 'centroid_px'")
            out.append(
                PaintPrediction(
                    capture_id=cid,
                    segment=int(o["segment"]),
                    centroid_px=_finite_xy(o["centroid_px"], where),
                    record_id=rid,
                    observation=i,
                )
            )
    return out


def paint_capture_info(capture: PaintCapture) -> PaintCaptureInfo:
    """Capture id, part id, colour and declared segments of a deflectometry capture."""
    return PaintCaptureInfo(
        capture_id=capture.capture_id,
        part_id=capture.part_id,
        colour=capture.part.colour,
        segments=tuple(s.segment for s in capture.segments),
    )


def normalise_colour(colour: str | None) -> str:
    """Group key of a free-text part colour: trimmed, case-folded, single spaces.

    archive-v1 leaves ``colour`` free text; the paper's own Table 3 writes both "Dark blue"
    and "Dark Blue". A capture without a colour is grouped as ``"unknown"``.
    """
    if colour is None or not colour.strip():
        return UNKNOWN_COLOUR
    return " ".join(colour.split()).casefold()


# --------------------------------------------------------------------------- matching


def match_radius_px(bbox_px: Any) -> np.ndarray:
    """Match radius of truths: ``10 px + half the diagonal of the inclusive bbox``.

    Parameters
    ----------
    bbox_px : array_like of shape (n, 4) or (4,)
        ``[x0, y0, x1, y1]`` inclusive pixel bboxes (width ``x1 - x0 + 1``).

    Returns
    -------
    ndarray of float64, shape (n,) or ()
        Radius in pixels.
    """
    b = np.asarray(bbox_px, dtype=np.float64)
    if b.shape[-1:] != (4,):
        raise ValueError(f"bbox_px must have shape (n, 4) or (4,), got {b.shape}")
    w = b[..., 2] - b[..., 0] + 1.0
    h = b[..., 3] - b[..., 1] + 1.0
    return MATCH_MARGIN_PX + 0.5 * np.hypot(w, h)


def greedy_match(
    truth_xy: np.ndarray, radius: np.ndarray, pred_xy: np.ndarray
) -> list[tuple[int, int, float]]:
    """One-to-one greedy matching by increasing centroid distance, within a radius.

    Written here rather than with ``scipy.optimize.linear_sum_assignment`` because
    metrics-v1 prescribes the greedy rule (not the optimal assignment).

    Parameters
    ----------
    truth_xy : ndarray of shape (n, 2), float
        Truth centroids, pixels.
    radius : ndarray of shape (n,), float
        Match radius of each truth, pixels (:func:`match_radius_px`).
    pred_xy : ndarray of shape (m, 2), float
        Predicted centroids, pixels.

    Returns
    -------
    list of (truth index, prediction index, distance)
        In the order they were matched. Equal distances are taken in increasing truth
        index, then prediction index, so the result is deterministic given the input order.
    """
    t = np.asarray(truth_xy, dtype=np.float64).reshape(-1, 2)
    p = np.asarray(pred_xy, dtype=np.float64).reshape(-1, 2)
    r = np.asarray(radius, dtype=np.float64).reshape(-1)
    if r.shape[0] != t.shape[0]:
        raise ValueError(f"radius has {r.shape[0]} entries for {t.shape[0]} truths")
    if t.shape[0] == 0 or p.shape[0] == 0:
        return []
    d = np.hypot(t[:, None, 0] - p[None, :, 0], t[:, None, 1] - p[None, :, 1])
    ti, pj = np.nonzero(d <= r[:, None])
    order = np.lexsort((pj, ti, d[ti, pj]))
    used_t: set[int] = set()
    used_p: set[int] = set()
    out = []
    for k in order:
        i, j = int(ti[k]), int(pj[k])
        if i in used_t or j in used_p:
            continue
        used_t.add(i)
        used_p.add(j)
        out.append((i, j, float(d[i, j])))
    return out


@dataclass(frozen=True)
class PaintMatch:
    """A matched (truth, observation) pair; ``distance_px`` between centroids."""

    capture_id: str
    segment: int
    defect_id: str
    record_id: str
    observation: int
    distance_px: float
    radius_px: float


@dataclass(frozen=True)
class PaintMatching:
    """Result of :func:`match_paint_observations`.

    ``matches`` are the TPs, ``unmatched_truths`` the FNs and ``unmatched_predictions`` the
    FPs, each sorted by (capture, segment, id).
    """

    matches: tuple[PaintMatch, ...]
    unmatched_truths: tuple[PaintTruth, ...]
    unmatched_predictions: tuple[PaintPrediction, ...]

    @property
    def matched_record_ids(self) -> frozenset[str]:
        """Records with at least one matched observation (for traceability coverage)."""
        return frozenset(m.record_id for m in self.matches)

    def to_frame(self) -> pd.DataFrame:
        """One row per truth and per unmatched observation (the evaluation-match table).

        Columns: ``capture_id``, ``segment`` (int64), ``outcome`` (``"TP"``, ``"FN"`` or
        ``"FP"``), ``defect_id`` and ``record_id`` (None where absent), ``observation``
        (Int64, <NA> for FN), ``distance_px`` and ``radius_px`` (float64, NaN where not
        defined).
        """
        rows: list[dict[str, Any]] = []
        for m in self.matches:
            rows.append(
                {
                    "capture_id": m.capture_id,
                    "segment": m.segment,
                    "outcome": "TP",
                    "defect_id": m.defect_id,
                    "record_id": m.record_id,
                    "observation": m.observation,
                    "distance_px": m.distance_px,
                    "radius_px": m.radius_px,
                }
            )
        for t in self.unmatched_truths:
            rows.append(
                {
                    "capture_id": t.capture_id,
                    "segment": t.segment,
                    "outcome": "FN",
                    "defect_id": t.defect_id,
                    "record_id": None,
                    "observation": None,
                    "distance_px": math.nan,
                    "radius_px": float(match_radius_px(t.bbox_px)),
                }
            )
        for p in self.unmatched_predictions:
            rows.append(
                {
                    "capture_id": p.capture_id,
                    "segment": p.segment,
                    "outcome": "FP",
                    "defect_id": None,
                    "record_id": p.record_id,
                    "observation": p.observation,
                    "distance_px": math.nan,
                    "radius_px": math.nan,
                }
            )
        cols = [
            "capture_id",
            "segment",
            "outcome",
            "defect_id",
            "record_id",
            "observation",
            "distance_px",
            "radius_px",
        ]
        frame = pd.DataFrame(rows, columns=cols)
        frame["segment"] = frame["segment"].astype("int64")
        frame["observation"] = frame["observation"].astype("Int64")
        frame["distance_px"] = frame["distance_px"].astype("float64")
        frame["radius_px"] = frame["radius_px"].astype("float64")
        return frame.sort_values(["capture_id", "segment", "outcome"], kind="stable").reset_index(
            drop=True
        )


def match_paint_observations(
    truths: Iterable[PaintTruth], predictions: Iterable[PaintPrediction]
) -> PaintMatching:
    """Match observations to truths within each (capture, segment) by the metrics-v1 rule.

    Inputs are sorted by id first (truths by ``defect_id``, observations by
    ``(record_id, observation)``), so equal distances are resolved the same way whatever
    order the caller passes.
    """
    by_cell_t: dict[tuple[str, int], list[PaintTruth]] = defaultdict(list)
    by_cell_p: dict[tuple[str, int], list[PaintPrediction]] = defaultdict(list)
    for t in truths:
        by_cell_t[(t.capture_id, t.segment)].append(t)
    for p in predictions:
        by_cell_p[(p.capture_id, p.segment)].append(p)
    matches: list[PaintMatch] = []
    fn: list[PaintTruth] = []
    fp: list[PaintPrediction] = []
    for cell in sorted(set(by_cell_t) | set(by_cell_p)):
        ts = sorted(by_cell_t.get(cell, []), key=lambda t: (t.defect_id, t.centroid_px))
        ps = sorted(by_cell_p.get(cell, []), key=lambda p: (p.record_id, p.observation))
        seen: set[str] = set()
        for t in ts:
            if t.defect_id in seen:
                raise ValueError(
                    f"capture {cell[0]}, segment {cell[1]}: defect {t.defect_id} is listed twice"
                )
            seen.add(t.defect_id)
        radius = match_radius_px([t.bbox_px for t in ts]) if ts else np.zeros(0)
        pairs = greedy_match(
            np.array([t.centroid_px for t in ts]).reshape(-1, 2),
            radius,
            np.array([p.centroid_px for p in ps]).reshape(-1, 2),
        )
        mt = {i for i, _, _ in pairs}
        mp = {j for _, j, _ in pairs}
        for i, j, d in sorted(pairs, key=lambda x: ts[x[0]].defect_id):
            matches.append(
                PaintMatch(
                    capture_id=cell[0],
                    segment=cell[1],
                    defect_id=ts[i].defect_id,
                    record_id=ps[j].record_id,
                    observation=ps[j].observation,
                    distance_px=d,
                    radius_px=float(radius[i]),
                )
            )
        fn.extend(t for i, t in enumerate(ts) if i not in mt)
        fp.extend(p for j, p in enumerate(ps) if j not in mp)
    return PaintMatching(tuple(matches), tuple(fn), tuple(fp))


# --------------------------------------------------------------------------- tables


def _capture_index(captures: Iterable[PaintCaptureInfo]) -> dict[str, PaintCaptureInfo]:
    index: dict[str, PaintCaptureInfo] = {}
    for c in captures:
        if c.capture_id in index:
            raise ValueError(f"capture {c.capture_id} is given twice in captures")
        index[c.capture_id] = c
    return index


def paint_counts(
    matching: PaintMatching, captures: Iterable[PaintCaptureInfo], by: GroupBy = "segment"
) -> pd.DataFrame:
    """TP/FP/FN per segment number, per part colour or per part, pooled over captures.

    Parameters
    ----------
    matching : PaintMatching
        From :func:`match_paint_observations`.
    captures : iterable of PaintCaptureInfo
        The evaluated (labelled) captures. Every segment a capture declares gets a row
        (all zeros where nothing was seen). Observations of captures not listed here are
        not scored (records of unlabelled captures); a truth of a capture not listed is
        an error.
    by : {"segment", "colour", "part"}
        ``"segment"``: pooled over captures (paper Table 2); ``"colour"``: per
        :func:`normalise_colour` key, pooled over segments; ``"part"``: per ``part_id``,
        pooled over segments, with its colour (the layout of the paper's Table 3).

    Returns
    -------
    DataFrame
        Key column(s) (``segment`` int64; ``colour``; or ``part`` and ``colour``), then
        ``samples`` (captures that declare the segment / of that colour / of that part),
        ``tp``, ``fp``, ``fn`` (int64), sorted by key.
    """
    index = _capture_index(captures)
    labelled = {m.capture_id for m in matching.matches}
    labelled |= {t.capture_id for t in matching.unmatched_truths}
    orphans = sorted(labelled - set(index))
    if orphans:
        raise ValueError(
            f"labels of capture(s) {orphans[:5]} have no entry in captures; pass the "
            "PaintCaptureInfo of every labelled capture"
        )
    if by not in ("segment", "colour", "part"):
        raise ValueError(f"by must be 'segment', 'colour' or 'part', got {by!r}")

    def group(capture: PaintCaptureInfo, segment: int) -> Any:
        if by == "segment":
            return segment
        if by == "colour":
            return normalise_colour(capture.colour)
        return capture.part_id

    samples: dict[Any, int] = defaultdict(int)
    for c in index.values():
        declared = {group(c, s) for s in c.segments} if by == "segment" else {group(c, 0)}
        for k in declared:
            samples[k] += 1
    counts: dict[Any, list[int]] = {k: [0, 0, 0] for k in samples}
    for m in matching.matches:
        counts.setdefault(group(index[m.capture_id], m.segment), [0, 0, 0])[0] += 1
    for p in matching.unmatched_predictions:
        if p.capture_id in index:
            counts.setdefault(group(index[p.capture_id], p.segment), [0, 0, 0])[1] += 1
    for t in matching.unmatched_truths:
        counts.setdefault(group(index[t.capture_id], t.segment), [0, 0, 0])[2] += 1

    rows = [
        {by: k, "samples": samples.get(k, 0), "tp": v[0], "fp": v[1], "fn": v[2]}
        for k, v in sorted(counts.items())
    ]
    frame = pd.DataFrame(rows, columns=[by, "samples", "tp", "fp", "fn"])
    if by == "part":
        colours: dict[str, set[str]] = defaultdict(set)
        for c in index.values():
            colours[c.part_id].add(normalise_colour(c.colour))
        frame.insert(1, "colour", [" / ".join(sorted(colours[p])) for p in frame["part"]])
    if by == "segment":
        frame["segment"] = frame["segment"].astype("int64")
    for c in ("samples", "tp", "fp", "fn"):
        frame[c] = frame[c].astype("int64")
    return frame


def paint_table(
    matching: PaintMatching, captures: Iterable[PaintCaptureInfo], by: GroupBy = "segment"
) -> ScoreTable:
    """Recall / precision / F per segment, colour or part, with the "Average" row.

    See :func:`paint_counts` for the grouping and :class:`~inspection.metrics.tables.ScoreTable`
    for the NA rules and the summary rows.
    """
    frame = paint_counts(matching, captures, by)
    key = ("part", "colour") if by == "part" else (by,)
    return score_table(frame, key=key)


@dataclass(frozen=True)
class PaintEvaluation:
    """Matching plus the per-segment and per-colour tables of one evaluation."""

    matching: PaintMatching
    by_segment: ScoreTable
    by_colour: ScoreTable


def evaluate_paint(
    truths: Iterable[PaintTruth],
    predictions: Iterable[PaintPrediction],
    captures: Sequence[PaintCaptureInfo],
) -> PaintEvaluation:
    """Match, then tabulate per segment and per colour (metrics-v1, "Paint")."""
    matching = match_paint_observations(truths, predictions)
    return PaintEvaluation(
        matching=matching,
        by_segment=paint_table(matching, captures, "segment"),
        by_colour=paint_table(matching, captures, "colour"),
    )
