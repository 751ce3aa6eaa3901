"""Weld 3-D length and continuity, split by how much of each truth the cameras see.

Run from the repository root after ``linesight inspect`` and ``linesight evaluate``::

    .venv/bin/python benchmarks/weld_in_view.py ARCHIVE INSPECT_OUT

``linesight evaluate`` scores each record against the whole reference curve
(metrics-v1). Where a defect runs onto a face that neither camera sees (a busbar side
turned away from both), no method can measure that stretch, and the spec's length error
and continuity count it against the lifting; so do stretches outside both cameras'
frames. Simulated labels carry ``in_view_length_mm`` (docs/simulator-weld.md: the length
of the curve at least one true camera has in its frame and sees), which lets this script
separate the two ("partly hidden": hidden or out of frame): it reads
``INSPECT_OUT/evaluation/weld_3d_truths.csv`` and every ``labels.json`` of ARCHIVE and
prints, for all truths, for those fully in view and for those partly hidden, the spec's
mean length error and continuity recall, and for the partly hidden ones also the length
error against their in-view length. It is a diagnostic beside the spec's numbers, not a
replacement: the targets are judged on ``linesight evaluate``'s table.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import pandas as pd

#: A truth counts as fully in view when at most this much of it (mm) is hidden.
HIDDEN_TOLERANCE_MM = 0.5


def in_view_breakdown(
    truths: pd.DataFrame, in_view_mm: Mapping[tuple[str, str], float]
) -> dict[str, Any]:
    """Length error and continuity by group ("all", "in view", "partly hidden").

    Parameters
    ----------
    truths : DataFrame
        ``weld_3d_truths.csv`` of ``linesight evaluate``: columns ``capture_id``,
        ``defect_id``, ``length_mm``, ``matched_length_mm``, ``length_error_pct``
        (NaN unmatched), ``cross_face``, ``continuous``.
    in_view_mm : mapping of (capture_id, defect_id) to float
        In-view length of each truth; truths without one count as fully in view.

    Returns
    -------
    dict
        Per group: ``n`` truths, ``n_matched``, ``length_error_pct`` (spec, mean over
        matched), ``n_cross_face``, ``continuity`` (share, NaN without cross-face truths);
        the "partly hidden" group also ``hidden_mm`` (total hidden length) and
        ``in_view_length_error_pct`` (mean over matched of ``|matched - in view| / in
        view``).
    """
    t = truths.copy()
    key = list(zip(t["capture_id"].astype(str), t["defect_id"].astype(str), strict=True))
    t["in_view_mm"] = [float(in_view_mm.get(k, math.nan)) for k in key]
    t["in_view_mm"] = t["in_view_mm"].fillna(t["length_mm"])
    hidden = t["length_mm"] - t["in_view_mm"] > HIDDEN_TOLERANCE_MM
    matched = t["length_error_pct"].notna()
    out: dict[str, Any] = {}
    for name, sel in (("all", hidden | ~hidden), ("in view", ~hidden), ("partly hidden", hidden)):
        g = t[sel]
        m = g[matched[sel]]
        cf = g[g["cross_face"].astype(bool)]
        row: dict[str, Any] = {
            "n": int(len(g)),
            "n_matched": int(len(m)),
            "length_error_pct": float(m["length_error_pct"].mean()) if len(m) else math.nan,
            "n_cross_face": int(len(cf)),
            "continuity": float(cf["continuous"].astype(bool).mean()) if len(cf) else math.nan,
        }
        if name == "partly hidden":
            row["hidden_mm"] = float((g["length_mm"] - g["in_view_mm"]).sum())
            err = (m["matched_length_mm"] - m["in_view_mm"]).abs() / m["in_view_mm"].clip(
                lower=1e-9
            )
            row["in_view_length_error_pct"] = float(100.0 * err.mean()) if len(m) else math.nan
        out[name] = row
    return out


def read_in_view(archive: Path) -> dict[tuple[str, str], float]:
    """``in_view_length_mm`` of every labelled defect of a (simulated) weld archive."""
    out: dict[tuple[str, str], float] = {}
    for f in sorted(Path(archive).glob("labels/*/*/*/labels.json")):
        lab = json.loads(f.read_text(encoding="utf-8"))
        for d in lab.get("defects", []):
            if "in_view_length_mm" in d:
                out[(str(lab["capture_id"]), str(d["defect_id"]))] = float(d["in_view_length_mm"])
    return out


def _fmt(v: float, spec: str) -> str:
    return "NA" if isinstance(v, float) and math.isnan(v) else format(v, spec)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("archive", type=Path)
    ap.add_argument("inspect_out", type=Path, help="the folder `linesight inspect --out` wrote")
    args = ap.parse_args(argv)
    csv = args.inspect_out / "evaluation" / "weld_3d_truths.csv"
    if not csv.is_file():
        print(f"{csv}: not found; run `linesight evaluate` first", file=sys.stderr)
        return 2
    in_view = read_in_view(args.archive)
    if not in_view:
        print(f"{args.archive}: no labels with in_view_length_mm (not simulated since stop 10)")
        return 1
    res = in_view_breakdown(pd.read_csv(csv), in_view)
    print(
        f"{'truths':<16}{'n':>5}{'matched':>9}{'length %':>10}{'cross-face':>12}{'continuity':>12}"
    )
    for name, r in res.items():
        print(
            f"{name:<16}{r['n']:>5}{r['n_matched']:>9}{_fmt(r['length_error_pct'], '.2f'):>10}"
            f"{r['n_cross_face']:>12}{_fmt(100 * r['continuity'], '.1f') + ' %':>12}"
        )
    h = res["partly hidden"]
    print(
        f"partly hidden: {h['hidden_mm']:.1f} mm hidden in all; length error against the "
        f"in-view length {_fmt(h['in_view_length_error_pct'], '.2f')} %"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
