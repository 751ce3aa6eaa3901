"""benchmarks/warehouse_scale.py runs end to end at a tiny size and counts what it loaded."""

from __future__ import annotations

import importlib.util
from pathlib import Path

BENCH = Path(__file__).resolve().parents[2] / "benchmarks" / "warehouse_scale.py"


def test_benchmark_runs_at_a_tiny_size(tmp_path):
    spec = importlib.util.spec_from_file_location("warehouse_scale", BENCH)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    out = mod.main(
        [
            "--records",
            "3000",
            "--days",
            "1",
            "--repeat",
            "1",
            "--quiet",
            "--root",
            str(tmp_path / "wh"),
        ]
    )
    assert out["rows"]["records"] == 3000
    assert out["load"]["slices"] == 5
    assert out["rows"]["runs"] == 5
    # every decided capture is one row of the p series' n
    assert set(mod.TARGET_QUERIES) <= set(out["queries"])
    assert out["queries"]["p_series"]["rows"] == 5
    assert out["rows"]["eval_paint_counts"] > 0 and out["rows"]["eval_weld_matches"] > 0
