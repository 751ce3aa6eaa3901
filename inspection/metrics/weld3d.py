"""Weld (dual view) 3D localisation scores of metrics-v1.

Every polyline (truth ``polyline_mm`` of ``labels.json``, record ``polyline_mm`` of
records-v1) is sampled at 0.5 mm steps of arc length, endpoints included. A record matches
a truth of the same class in the same capture when at least 50 % of the record's samples
lie within 3 mm of the truth polyline (the distance to the curve, i.e. to its segments);
a record matches at most one truth, the one with the most samples within 3 mm. From the
matches: point-to-curve error (mean, 95th percentile), length error per matched truth,
cross-face continuity recall, 3D defect recall and uncertainty coverage.

All lengths in millimetres, points in the module frame.
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Collection, Iterable, Mapping
from dataclasses import dataclass, field
from fractions import Fraction
from typing import Any

import numpy as np
import pandas as pd

from inspection.io.models import WeldLabels

__all__ = [
    "MATCH_DISTANCE_MM",
    "MATCH_MIN_FRACTION",
    "MAX_GAP_MM",
    "SAMPLE_STEP_MM",
    "LocalisationMetrics",
    "TruthLocalisation",
    "WeldMatch",
    "WeldPrediction",
    "WeldTruth",
    "evaluate_localisation",
    "far_stretches_mm",
    "point_to_polyline_distance",
    "polyline_length_mm",
    "sample_polyline",
    "weld_predictions_from_records",
    "weld_truths_from_labels",
]

SAMPLE_STEP_MM = 0.5
MATCH_DISTANCE_MM = 3.0
MATCH_MIN_FRACTION = 0.5
MAX_GAP_MM = 2.0
WELD_CLASSES = ("scratch", "missing_weld")

# Peak size of the (points x segments x 3) float64 temporaries in point_to_polyline_distance.
_CHUNK_BYTES = 32 * 2**20


# --------------------------------------------------------------------------- geometry


def _polyline(polyline_mm: Any, name: str = "polyline_mm") -> np.ndarray:
    try:
        p = np.asarray(polyline_mm, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a list of [x, y, z] numbers: {exc}") from exc
    if p.ndim != 2 or p.shape[1] != 3 or p.shape[0] < 1:
        raise ValueError(f"{name} must have shape (n, 3) with n >= 1, got {p.shape}")
    if not np.all(np.isfinite(p)):
        raise ValueError(f"{name} holds non-finite coordinates")
    return p


def polyline_length_mm(polyline_mm: Any) -> float:
    """Arc length of a polyline.

    Parameters
    ----------
    polyline_mm : array_like of shape (n, 3), float
        Vertices in order, mm.

    Returns
    -------
    float
        Sum of the segment lengths, mm (0 for one vertex).
    """
    p = _polyline(polyline_mm)
    return float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum())


def _sample_with_arc(polyline_mm: Any, step_mm: float) -> tuple[np.ndarray, np.ndarray]:
    if not step_mm > 0:
        raise ValueError(f"step_mm must be > 0, got {step_mm}")
    p = _polyline(polyline_mm)
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
    keep = np.concatenate(
        [[True], seg > 0]
    )  # drop repeated vertices: np.interp needs increasing xp
    p = p[keep]
    s = np.concatenate([[0.0], np.cumsum(seg[seg > 0])])
    total = float(s[-1])
    if total == 0.0:
        return p[:1].copy(), np.zeros(1)
    n = int(math.floor(total / step_mm + 1e-9))
    arc = np.arange(n + 1, dtype=np.float64) * step_mm
    if total - arc[-1] > 1e-9 * max(1.0, total):
        arc = np.append(arc, total)
    else:
        arc[-1] = total
    pts = np.column_stack([np.interp(arc, s, p[:, k]) for k in range(3)])
    return pts, arc


def sample_polyline(polyline_mm: Any, step_mm: float = SAMPLE_STEP_MM) -> np.ndarray:
    """Points along a polyline at constant arc-length steps, both endpoints included.

    Samples sit at arc length ``0, step, 2 step, ...`` and at the total length ``L``
    (the last step is shorter unless ``L`` is a multiple of ``step``).

    Parameters
    ----------
    polyline_mm : array_like of shape (n, 3), float
        Vertices, mm, module frame; ``n >= 1`` (one vertex, or all vertices equal, gives
        one sample).
    step_mm : float
        Arc-length step, mm (metrics-v1: 0.5).

    Returns
    -------
    ndarray of shape (k, 3), float64
        ``k = floor(L / step) + 1``, plus one when ``L`` is not a multiple of ``step``.
    """
    return _sample_with_arc(polyline_mm, step_mm)[0]


def point_to_polyline_distance(points_mm: Any, polyline_mm: Any) -> np.ndarray:
    """Distance from each point to a polyline as a curve (nearest point on any segment).

    Vectorised over points x segments in numpy (chunked to bound memory). Written here
    because trimesh and scipy offer point-to-mesh and point-to-point queries but not
    point-to-3D-polyline distance.

    Parameters
    ----------
    points_mm : array_like of shape (k, 3), float
        Query points, mm.
    polyline_mm : array_like of shape (n, 3), float
        Curve vertices, mm; one vertex is a point.

    Returns
    -------
    ndarray of shape (k,), float64
        Euclidean distance to the curve, mm.
    """
    q = np.asarray(points_mm, dtype=np.float64).reshape(-1, 3)
    p = _polyline(polyline_mm)
    if p.shape[0] == 1:
        p = np.vstack([p, p])
    a = p[:-1]
    d = p[1:] - a
    dd = np.einsum("ij,ij->i", d, d)
    inv = np.divide(1.0, dd, out=np.zeros_like(dd), where=dd > 0)  # zero-length: t = 0
    out = np.empty(q.shape[0])
    chunk = max(1, _CHUNK_BYTES // (24 * a.shape[0]))
    for lo in range(0, q.shape[0], chunk):
        w = q[lo : lo + chunk, None, :] - a[None, :, :]  # (c, s, 3)
        t = np.clip(np.einsum("csk,sk->cs", w, d) * inv, 0.0, 1.0)
        r = w - t[..., None] * d[None, :, :]
        out[lo : lo + chunk] = np.sqrt(np.einsum("csk,csk->cs", r, r).min(axis=1))
    return out


def far_stretches_mm(arc_mm: Any, distance_mm: Any, max_distance_mm: float) -> np.ndarray:
    """Lengths of the stretches of a sampled curve that lie farther than a distance.

    A stretch is a maximal run of samples with ``distance > max_distance_mm``. Its ends
    are placed where the distance, interpolated linearly in arc length between a near and
    a far sample, crosses ``max_distance_mm`` (at the curve's end when the run reaches it),
    so a stretch is measured to better than the sampling step.

    Parameters
    ----------
    arc_mm : array_like of shape (k,), float
        Increasing arc-length positions of the samples, mm.
    distance_mm : array_like of shape (k,), float
        Distance of each sample to the other curve, mm.
    max_distance_mm : float

    Returns
    -------
    ndarray of shape (m,), float64
        One length per far stretch, mm, in order along the curve.
    """
    s = np.asarray(arc_mm, dtype=np.float64).reshape(-1)
    d = np.asarray(distance_mm, dtype=np.float64).reshape(-1)
    if s.shape != d.shape:
        raise ValueError(f"arc_mm {s.shape} and distance_mm {d.shape} must have the same shape")
    far = d > max_distance_mm
    if not far.any():
        return np.zeros(0)
    edges = np.diff(np.concatenate([[0], far.astype(np.int8), [0]]))
    starts = np.flatnonzero(edges == 1)
    ends = np.flatnonzero(edges == -1) - 1  # inclusive index of the last far sample

    def crossing(i_near: int, i_far: int) -> float:
        f = (max_distance_mm - d[i_near]) / (d[i_far] - d[i_near])
        return float(s[i_near] + f * (s[i_far] - s[i_near]))

    out = []
    for i, j in zip(starts, ends, strict=True):
        lo = s[0] if i == 0 else crossing(i - 1, i)
        hi = s[-1] if j == s.size - 1 else crossing(j + 1, j)
        out.append(hi - lo)
    return np.asarray(out, dtype=np.float64)


# --------------------------------------------------------------------------- inputs


@dataclass(frozen=True, eq=False)
class WeldTruth:
    """One labelled 3D weld defect: ``polyline_mm`` (n, 3) float64, module frame, mm."""

    capture_id: str
    defect_id: str
    class_: str
    polyline_mm: np.ndarray
    cad_faces: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        where = f"capture {self.capture_id}, truth {self.defect_id}: polyline_mm"
        object.__setattr__(self, "polyline_mm", _polyline(self.polyline_mm, where))


@dataclass(frozen=True, eq=False)
class WeldPrediction:
    """One weld defect record: polyline (n, 3) float64 mm, its ``length_mm`` and ``bound95_mm``."""

    capture_id: str
    record_id: str
    class_: str
    polyline_mm: np.ndarray
    length_mm: float
    bound95_mm: float
    part_id: str = ""

    def __post_init__(self) -> None:
        where = f"record {self.record_id}: polyline_mm"
        object.__setattr__(self, "polyline_mm", _polyline(self.polyline_mm, where))


def weld_truths_from_labels(labels: WeldLabels) -> list[WeldTruth]:
    """One :class:`WeldTruth` per defect of a weld ``labels.json``."""
    return [
        WeldTruth(
            capture_id=labels.capture_id,
            defect_id=d.defect_id,
            class_=d.class_,
            polyline_mm=np.asarray(d.polyline_mm, dtype=np.float64),
            cad_faces=tuple(d.cad_faces),
        )
        for d in labels.defects
    ]


def _number(rec: Mapping[str, Any], value: Any, name: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        v = math.nan
    if not math.isfinite(v) or v < 0:
        raise ValueError(
            f"record {rec.get('record_id')}: {name} must be a finite number >= 0, got {value!r}"
        )
    return v


def weld_predictions_from_records(records: Iterable[Mapping[str, Any]]) -> list[WeldPrediction]:
    """One :class:`WeldPrediction` per ``dual_view_weld`` record (records-v1 dicts).

    Records of another ``kind`` are skipped.
    """
    out = []
    for n, rec in enumerate(records):
        if rec.get("kind") != "dual_view_weld":
            continue
        rid, cid = rec.get("record_id"), rec.get("capture_id")
        if not isinstance(rid, str) or not isinstance(cid, str):
            raise ValueError(
                f"record #{n}: needs string 'record_id' and 'capture_id', got {rid!r}, {cid!r}"
            )
        unc = rec.get("uncertainty")
        if not isinstance(unc, Mapping) or "bound95_mm" not in unc:
            raise ValueError(f"record {rid}: needs 'uncertainty': {{'bound95_mm': ...}}")
        if "polyline_mm" not in rec or "length_mm" not in rec:
            raise ValueError(f"record {rid}: needs 'polyline_mm' and 'length_mm'")
        out.append(
            WeldPrediction(
                capture_id=cid,
                record_id=rid,
                class_=str(rec.get("class")),
                polyline_mm=rec["polyline_mm"],
                length_mm=_number(rec, rec["length_mm"], "length_mm"),
                bound95_mm=_number(rec, unc["bound95_mm"], "uncertainty.bound95_mm"),
                part_id=str(rec.get("part_id", "")),
            )
        )
    return out


# --------------------------------------------------------------------------- results


@dataclass(frozen=True)
class WeldMatch:
    """A record matched to a truth: sample counts and its point-to-curve errors (mm)."""

    capture_id: str
    record_id: str
    defect_id: str
    class_: str
    n_samples: int
    n_within: int
    mean_error_mm: float
    max_error_mm: float
    n_within_bound95: int


@dataclass(frozen=True)
class TruthLocalisation:
    """Outcome for one truth defect.

    ``length_error_pct`` is NaN without a match; ``continuous`` is None for truths on a
    single CAD face (not part of continuity recall).
    """

    capture_id: str
    defect_id: str
    class_: str
    length_mm: float
    record_ids: tuple[str, ...]
    matched_length_mm: float
    length_error_pct: float
    cross_face: bool
    continuous: bool | None
    longest_gap_mm: float


def _nan_to_none(v: Any) -> Any:
    return None if isinstance(v, float) and math.isnan(v) else v


@dataclass(frozen=True)
class LocalisationMetrics:
    """3D localisation scores of metrics-v1 (NaN = NA where a denominator is empty).

    Attributes
    ----------
    recall : float
        Share of truths with at least one matching record ("3D defect recall").
    recall_by_class : dict of str to float
    point_error_mean_mm, point_error_p95_mm : float
        Over every sample of every matched record, distance to its truth polyline
        (95th percentile with numpy's default linear interpolation).
    length_error_mean_pct : float
        Mean over matched truths of ``|sum matched length_mm - truth length| / truth length``, in %.
    continuity_recall : float
        Over truths whose ``cad_faces`` has two or more faces: exactly one matching record
        and no stretch of the truth longer than ``max_gap_mm`` farther than
        ``max_distance_mm`` from it.
    uncertainty_coverage : float
        Share of matched samples whose error is at most the record's ``bound95_mm``.
    """

    matches: tuple[WeldMatch, ...]
    truths: tuple[TruthLocalisation, ...]
    unmatched_record_ids: tuple[str, ...]
    n_records: int
    recall: float
    recall_by_class: dict[str, float]
    point_error_mean_mm: float
    point_error_p95_mm: float
    length_error_mean_pct: float
    n_cross_face: int
    n_continuous: int
    continuity_recall: float
    n_matched_samples: int
    uncertainty_coverage: float
    settings: dict[str, float] = field(default_factory=dict)

    @property
    def matched_record_ids(self) -> frozenset[str]:
        """Records that match a truth (for traceability coverage)."""
        return frozenset(m.record_id for m in self.matches)

    def matches_frame(self) -> pd.DataFrame:
        """One row per matched record (the evaluation-match table)."""
        cols = [f for f in WeldMatch.__dataclass_fields__]
        return pd.DataFrame([m.__dict__ for m in self.matches], columns=cols).rename(
            columns={"class_": "class"}
        )

    def truths_frame(self) -> pd.DataFrame:
        """One row per truth defect; ``record_ids`` joined by spaces."""
        cols = [f for f in TruthLocalisation.__dataclass_fields__]
        rows = [{**t.__dict__, "record_ids": " ".join(t.record_ids)} for t in self.truths]
        return pd.DataFrame(rows, columns=cols).rename(columns={"class_": "class"})

    def to_json(self) -> dict[str, Any]:
        """Summary numbers as a JSON-ready dict; NA is ``None``."""
        return {
            "n_truths": len(self.truths),
            "n_records": self.n_records,
            "n_matched_records": len(self.matches),
            "n_unmatched_records": len(self.unmatched_record_ids),
            "recall": _nan_to_none(self.recall),
            "recall_by_class": {k: _nan_to_none(v) for k, v in self.recall_by_class.items()},
            "point_error_mean_mm": _nan_to_none(self.point_error_mean_mm),
            "point_error_p95_mm": _nan_to_none(self.point_error_p95_mm),
            "length_error_mean_pct": _nan_to_none(self.length_error_mean_pct),
            "n_cross_face": self.n_cross_face,
            "n_continuous": self.n_continuous,
            "continuity_recall": _nan_to_none(self.continuity_recall),
            "n_matched_samples": self.n_matched_samples,
            "uncertainty_coverage": _nan_to_none(self.uncertainty_coverage),
            "settings": dict(self.settings),
        }


# --------------------------------------------------------------------------- evaluation


def _share(num: int, den: int) -> float:
    return num / den if den else math.nan


def evaluate_localisation(
    truths: Iterable[WeldTruth],
    predictions: Iterable[WeldPrediction],
    *,
    captures: Collection[str] | None = None,
    step_mm: float = SAMPLE_STEP_MM,
    max_distance_mm: float = MATCH_DISTANCE_MM,
    min_fraction: float = MATCH_MIN_FRACTION,
    max_gap_mm: float = MAX_GAP_MM,
) -> LocalisationMetrics:
    """Match weld records to truth defects and compute the metrics-v1 3D scores.

    Parameters
    ----------
    truths : iterable of WeldTruth
        Every labelled defect of the evaluated captures.
    predictions : iterable of WeldPrediction
        Weld records.
    captures : collection of str, optional
        The evaluated (labelled) capture ids, including clean ones, whose unmatched
        records count as unmatched. Records of other captures are not scored. Default:
        every capture that has a truth or a record.
    step_mm, max_distance_mm, min_fraction, max_gap_mm : float
        metrics-v1 settings: 0.5 mm sampling, 3 mm match distance, 50 % of the record's
        samples, 2 mm longest allowed gap for continuity.

    Returns
    -------
    LocalisationMetrics

    Notes
    -----
    Ties for a record's truth (equal sample counts within ``max_distance_mm``) go to the
    truth with the smaller mean distance, then the smaller ``defect_id``.
    """
    if not 0.0 < min_fraction <= 1.0:
        raise ValueError(f"min_fraction must be in (0, 1], got {min_fraction}")
    need = Fraction(min_fraction).limit_denominator(10**6)
    truths = list(truths)
    preds = list(predictions)
    scope = None if captures is None else set(captures)
    by_capture_t: dict[str, list[WeldTruth]] = defaultdict(list)
    for t in truths:
        if scope is not None and t.capture_id not in scope:
            raise ValueError(
                f"truth {t.defect_id} belongs to capture {t.capture_id}, not in captures"
            )
        by_capture_t[t.capture_id].append(t)
    for cid, ts in by_capture_t.items():
        ids = [t.defect_id for t in ts]
        if len(set(ids)) != len(ids):
            raise ValueError(f"capture {cid}: a defect_id is listed twice in {sorted(ids)}")
    seen: set[str] = set()
    scored: list[WeldPrediction] = []
    for p in sorted(preds, key=lambda p: p.record_id):
        if p.record_id in seen:
            raise ValueError(f"record_id {p.record_id} appears twice in the records")
        seen.add(p.record_id)
        if scope is None or p.capture_id in scope:
            scored.append(p)

    truth_len: dict[tuple[str, str], float] = {}
    for t in truths:
        key = (t.capture_id, t.defect_id)
        truth_len[key] = polyline_length_mm(t.polyline_mm)
        if truth_len[key] == 0.0:
            raise ValueError(f"capture {t.capture_id}: truth {t.defect_id} has zero length")

    matches: list[WeldMatch] = []
    errors: list[np.ndarray] = []
    covered = 0
    matched_to: dict[tuple[str, str], list[WeldPrediction]] = defaultdict(list)
    unmatched: list[str] = []
    for p in scored:
        samples = sample_polyline(p.polyline_mm, step_mm)
        best: tuple[tuple[float, float, str], WeldTruth, np.ndarray] | None = None
        for t in by_capture_t.get(p.capture_id, []):
            if t.class_ != p.class_:
                continue
            dist = point_to_polyline_distance(samples, t.polyline_mm)
            n_within = int(np.count_nonzero(dist <= max_distance_mm))
            # n_within / n >= min_fraction in integers (exact at 50 %).
            if n_within * need.denominator < need.numerator * samples.shape[0]:
                continue
            rank = (-n_within, float(dist.mean()), t.defect_id)
            if best is None or rank < best[0]:
                best = (rank, t, dist)
        if best is None:
            unmatched.append(p.record_id)
            continue
        _, t, dist = best
        in_bound = int(np.count_nonzero(dist <= p.bound95_mm))
        matches.append(
            WeldMatch(
                capture_id=p.capture_id,
                record_id=p.record_id,
                defect_id=t.defect_id,
                class_=t.class_,
                n_samples=int(dist.size),
                n_within=int(np.count_nonzero(dist <= max_distance_mm)),
                mean_error_mm=float(dist.mean()),
                max_error_mm=float(dist.max()),
                n_within_bound95=in_bound,
            )
        )
        errors.append(dist)
        covered += in_bound
        matched_to[(t.capture_id, t.defect_id)].append(p)

    outcomes: list[TruthLocalisation] = []
    for t in sorted(truths, key=lambda t: (t.capture_id, t.defect_id)):
        key = (t.capture_id, t.defect_id)
        recs = matched_to.get(key, [])
        length = truth_len[key]
        matched_len = float(sum(r.length_mm for r in recs))
        cross = len(set(t.cad_faces)) >= 2
        gap = math.nan
        continuous: bool | None = None
        if len(recs) == 1:
            pts, arc = _sample_with_arc(t.polyline_mm, step_mm)
            d = point_to_polyline_distance(pts, recs[0].polyline_mm)
            stretches = far_stretches_mm(arc, d, max_distance_mm)
            gap = float(stretches.max()) if stretches.size else 0.0
        if cross:
            continuous = len(recs) == 1 and gap <= max_gap_mm
        outcomes.append(
            TruthLocalisation(
                capture_id=t.capture_id,
                defect_id=t.defect_id,
                class_=t.class_,
                length_mm=length,
                record_ids=tuple(r.record_id for r in recs),
                matched_length_mm=matched_len,
                length_error_pct=100.0 * abs(matched_len - length) / length if recs else math.nan,
                cross_face=cross,
                continuous=continuous,
                longest_gap_mm=gap,
            )
        )

    all_err = np.concatenate(errors) if errors else np.zeros(0)
    found = [o for o in outcomes if o.record_ids]
    cross_face = [o for o in outcomes if o.cross_face]
    classes = sorted({*WELD_CLASSES, *(o.class_ for o in outcomes)})
    return LocalisationMetrics(
        matches=tuple(sorted(matches, key=lambda m: (m.capture_id, m.record_id))),
        truths=tuple(outcomes),
        unmatched_record_ids=tuple(unmatched),
        n_records=len(scored),
        recall=_share(len(found), len(outcomes)),
        recall_by_class={
            c: _share(sum(o.class_ == c for o in found), sum(o.class_ == c for o in outcomes))
            for c in classes
        },
        point_error_mean_mm=float(all_err.mean()) if all_err.size else math.nan,
        point_error_p95_mm=float(np.percentile(all_err, 95)) if all_err.size else math.nan,
        length_error_mean_pct=float(np.mean([o.length_error_pct for o in found]))
        if found
        else math.nan,
        n_cross_face=len(cross_face),
        n_continuous=sum(bool(o.continuous) for o in cross_face),
        continuity_recall=_share(sum(bool(o.continuous) for o in cross_face), len(cross_face)),
        n_matched_samples=int(all_err.size),
        uncertainty_coverage=_share(covered, int(all_err.size)),
        settings={
            "step_mm": step_mm,
            "max_distance_mm": max_distance_mm,
            "min_fraction": min_fraction,
            "max_gap_mm": max_gap_mm,
        },
    )
