"""benchmarks/weld_in_view.py: the split of length error and continuity by what is in view."""

from __future__ import annotations

import importlib.util
import json
import math
from pathlib import Path

import pandas as pd
import pytest

BENCH = Path(__file__).resolve().parents[2] / "benchmarks" / "weld_in_view.py"


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("weld_in_view", BENCH)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _truths():
    return pd.DataFrame(
        {
            "capture_id": ["c1", "c1", "c2", "c2"],
            "defect_id": ["d1", "d2", "d1", "d2"],
            "length_mm": [10.0, 8.0, 5.0, 4.0],
            "matched_length_mm": [10.2, 4.4, 0.0, 4.0],
            "length_error_pct": [2.0, 45.0, math.nan, 0.0],
            "cross_face": [True, True, False, False],
            "continuous": [True, False, None, None],
        }
    )


def test_known_answer_split(bench):
    # c1/d2 has 4 mm out of view; c1/d1 0.2 mm (within the tolerance); c2 carries nothing
    res = bench.in_view_breakdown(_truths(), {("c1", "d1"): 9.8, ("c1", "d2"): 4.0})
    assert res["all"]["n"] == 4 and res["all"]["n_matched"] == 3
    assert res["all"]["length_error_pct"] == pytest.approx((2.0 + 45.0 + 0.0) / 3)
    assert res["in view"]["n"] == 3 and res["in view"]["length_error_pct"] == pytest.approx(1.0)
    assert res["in view"]["continuity"] == 1.0 and res["all"]["continuity"] == 0.5
    h = res["partly hidden"]
    assert h["n"] == 1 and h["hidden_mm"] == pytest.approx(4.0)
    assert h["length_error_pct"] == pytest.approx(45.0)
    assert h["in_view_length_error_pct"] == pytest.approx(10.0)  # 4.4 against 4.0
    assert math.isnan(bench.in_view_breakdown(_truths(), {})["partly hidden"]["continuity"])


def test_main_reads_labels_and_the_evaluation(bench, tmp_path, capsys):
    lab = tmp_path / "a" / "labels" / "2026-12-01" / "weld-01" / "c1"
    lab.mkdir(parents=True)
    defects = [
        {"defect_id": "d1", "in_view_length_mm": 9.8},
        {"defect_id": "d2", "in_view_length_mm": 4.0},
    ]
    (lab / "labels.json").write_text(json.dumps({"capture_id": "c1", "defects": defects}))
    ev = tmp_path / "out" / "evaluation"
    ev.mkdir(parents=True)
    _truths().to_csv(ev / "weld_3d_truths.csv", index=False)
    assert bench.main([str(tmp_path / "a"), str(tmp_path / "out")]) == 0
    out = capsys.readouterr().out
    assert "partly hidden" in out and "10.00 %" in out
    assert bench.main([str(tmp_path / "a"), str(tmp_path / "missing")]) == 2
