"""Decision and traceability scores of metrics-v1 ("Decisions and traceability").

The unit is the capture: a part captured twice counts twice.

- :func:`decision_confusion`: over labelled captures, truth NOK when ``labels.json`` lists
  a defect, predicted from ``decisions.jsonl``; a capture with no decision has its own
  column (it was lost or failed).
- :func:`reinspection_rate`: share of decided captures that were decided NOK.
- :func:`traceability_coverage`: share of truly defective captures with at least one
  matching record (paint: a record with a matched observation; weld: a record matching a
  3D truth) stored under the part's id. The same share counted per distinct ``part_id``
  is reported beside it (see ``docs/metrics.md`` for why both).
"""

from __future__ import annotations

import math
from collections.abc import Collection, Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import pandas as pd

from inspection.io.models import PaintLabels, WeldLabels

__all__ = [
    "DecisionConfusion",
    "TraceabilityCoverage",
    "decision_confusion",
    "labels_truth_nok",
    "reinspection_rate",
    "traceability_coverage",
]

Labels = PaintLabels | WeldLabels

NO_DECISION = "no decision"


def labels_truth_nok(labels: Iterable[Labels]) -> dict[str, bool]:
    """Capture id -> truly NOK (``labels.json`` lists at least one defect).

    A capture labelled twice is an error naming it.
    """
    out: dict[str, bool] = {}
    for lab in labels:
        if lab.capture_id in out:
            raise ValueError(f"capture {lab.capture_id} has two labels")
        out[lab.capture_id] = len(lab.defects) > 0
    return out


def _decision_index(decisions: Iterable[Mapping[str, Any]]) -> dict[str, str]:
    """Capture id -> "OK" / "NOK" from records-v1 decision dicts, validated."""
    out: dict[str, str] = {}
    for n, d in enumerate(decisions):
        cid = d.get("capture_id")
        if not isinstance(cid, str):
            raise ValueError(f"decision #{n}: needs a string 'capture_id', got {cid!r}")
        value = d.get("decision")
        if value not in ("OK", "NOK"):
            raise ValueError(
                f"decision of capture {cid}: 'decision' must be 'OK' or 'NOK', got {value!r}"
            )
        if cid in out:
            raise ValueError(
                f"capture {cid} has two decisions; evaluate one inspection run at a time"
            )
        out[cid] = value
    return out


@dataclass(frozen=True)
class DecisionConfusion:
    """Capture-level confusion of truth (OK / NOK) against decision (OK / NOK / none).

    ``<truth>_<predicted>`` counts; NOK is the positive class.
    """

    ok_ok: int
    ok_nok: int
    ok_none: int
    nok_ok: int
    nok_nok: int
    nok_none: int

    @property
    def n_captures(self) -> int:
        return self.ok_ok + self.ok_nok + self.ok_none + self.nok_ok + self.nok_nok + self.nok_none

    def to_frame(self) -> pd.DataFrame:
        """2x3 frame: index truth (``OK``, ``NOK``), columns ``OK``, ``NOK``, ``no decision``."""
        return pd.DataFrame(
            [[self.ok_ok, self.ok_nok, self.ok_none], [self.nok_ok, self.nok_nok, self.nok_none]],
            index=pd.Index(["OK", "NOK"], name="truth"),
            columns=pd.Index(["OK", "NOK", NO_DECISION], name="decision"),
        )

    def to_json(self) -> dict[str, int]:
        return {
            "ok_ok": self.ok_ok,
            "ok_nok": self.ok_nok,
            "ok_none": self.ok_none,
            "nok_ok": self.nok_ok,
            "nok_nok": self.nok_nok,
            "nok_none": self.nok_none,
        }


def decision_confusion(
    truth_nok: Mapping[str, bool], decisions: Iterable[Mapping[str, Any]]
) -> DecisionConfusion:
    """Confusion matrix of decisions over labelled captures.

    Parameters
    ----------
    truth_nok : mapping of capture id to bool
        The labelled captures and whether each is truly NOK (:func:`labels_truth_nok`).
    decisions : iterable of dict
        records-v1 decision dicts (lines of ``decisions.jsonl``); decisions of unlabelled
        captures are ignored here.

    Returns
    -------
    DecisionConfusion
    """
    decided = _decision_index(decisions)
    cells = {(t, p): 0 for t in ("ok", "nok") for p in ("ok", "nok", "none")}
    for cid, nok in truth_nok.items():
        cells[("nok" if nok else "ok", decided.get(cid, "none").lower())] += 1
    return DecisionConfusion(**{f"{t}_{p}": v for (t, p), v in cells.items()})


def reinspection_rate(decisions: Iterable[Mapping[str, Any]]) -> float:
    """Share of decided captures decided NOK (NaN with no decisions).

    Every decision given counts, labelled or not: the rate is an operational number of the
    line, not a score against truth.
    """
    decided = _decision_index(decisions)
    if not decided:
        return math.nan
    return sum(v == "NOK" for v in decided.values()) / len(decided)


@dataclass(frozen=True)
class TraceabilityCoverage:
    """Traceability coverage, per capture (metrics-v1's unit) and per distinct part.

    Attributes
    ----------
    coverage : float
        ``n_covered_captures / n_defective_captures`` (NaN when none is defective).
    part_coverage : float
        ``n_covered_parts / n_defective_parts``: a part (``part_id``) is defective when one
        of its labelled captures is, and covered when one of its defective captures is.
    uncovered_capture_ids : tuple of str
        Truly defective captures without a traceable matching record, sorted.
    """

    n_defective_captures: int
    n_covered_captures: int
    coverage: float
    n_defective_parts: int
    n_covered_parts: int
    part_coverage: float
    uncovered_capture_ids: tuple[str, ...]

    def to_json(self) -> dict[str, Any]:
        def num(v: float) -> float | None:
            return None if math.isnan(v) else v

        return {
            "n_defective_captures": self.n_defective_captures,
            "n_covered_captures": self.n_covered_captures,
            "coverage": num(self.coverage),
            "n_defective_parts": self.n_defective_parts,
            "n_covered_parts": self.n_covered_parts,
            "part_coverage": num(self.part_coverage),
            "uncovered_capture_ids": list(self.uncovered_capture_ids),
        }


def traceability_coverage(
    truth_nok: Mapping[str, bool],
    part_ids: Mapping[str, str],
    records: Iterable[Mapping[str, Any]],
    matched_record_ids: Collection[str],
) -> TraceabilityCoverage:
    """Share of truly defective captures (and parts) with a traceable matching record.

    Parameters
    ----------
    truth_nok : mapping of capture id to bool
        Labelled captures and their truth (:func:`labels_truth_nok`).
    part_ids : mapping of capture id to part id
        The ``part_id`` of each labelled capture, from its ``capture.json``.
    records : iterable of dict
        records-v1 defect records (any kind); each needs ``record_id``, ``capture_id`` and
        ``part_id``.
    matched_record_ids : collection of str
        Records that matched a truth: ``PaintMatching.matched_record_ids`` and/or
        ``LocalisationMetrics.matched_record_ids``.

    Returns
    -------
    TraceabilityCoverage

    Notes
    -----
    A capture is covered when a matched record of that capture carries the capture's
    ``part_id`` (the id the MES files it under); a matched record filed under another
    part id does not make its part traceable.
    """
    matched = set(matched_record_ids)
    traced: set[str] = set()  # capture ids with a matched record under their part id
    for n, rec in enumerate(records):
        rid = rec.get("record_id")
        if rid not in matched:
            continue
        cid = rec.get("capture_id")
        if cid in part_ids and rec.get("part_id") == part_ids[cid]:
            traced.add(cid)
        elif not isinstance(cid, str):
            raise ValueError(f"record #{n} ({rid}): needs a string 'capture_id'")
    defective = sorted(cid for cid, nok in truth_nok.items() if nok)
    missing = [cid for cid in defective if cid not in part_ids]
    if missing:
        raise ValueError(f"no part_id given for labelled capture(s) {missing[:5]}")
    covered = [cid for cid in defective if cid in traced]
    parts = {part_ids[cid] for cid in defective}
    covered_parts = {part_ids[cid] for cid in covered}
    return TraceabilityCoverage(
        n_defective_captures=len(defective),
        n_covered_captures=len(covered),
        coverage=len(covered) / len(defective) if defective else math.nan,
        n_defective_parts=len(parts),
        n_covered_parts=len(covered_parts),
        part_coverage=len(covered_parts) / len(parts) if parts else math.nan,
        uncovered_capture_ids=tuple(cid for cid in defective if cid not in traced),
    )
