"""Recall / precision / F-measure, NA rules, the Average row and the table outputs."""

from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd
import pytest

from inspection.metrics.tables import (
    MEAN_F_LABEL,
    f_measure,
    format_ratio,
    precision_ratio,
    recall_ratio,
    score_table,
)


def test_ratios_known_answers_and_na():
    tp, fp, fn = np.array([6, 0, 0, 0]), np.array([4, 0, 3, 0]), np.array([0, 0, 1, 2])
    r, p = recall_ratio(tp, fn), precision_ratio(tp, fp)
    np.testing.assert_allclose(r, [1.0, np.nan, 0.0, 0.0])
    np.testing.assert_allclose(p, [0.6, np.nan, 0.0, np.nan])
    f = f_measure(p, r)
    assert f[0] == pytest.approx(0.75)
    # P = R = 0: zero denominator -> NA (paper Table 2, segment 11); P or R NA -> NA.
    assert np.isnan(f[1:]).all()


def test_f_measure_is_harmonic_mean_and_symmetric():
    rng = np.random.default_rng(0)
    p, r = rng.uniform(0.01, 1, 50), rng.uniform(0.01, 1, 50)
    f = f_measure(p, r)
    np.testing.assert_allclose(f, f_measure(r, p))
    np.testing.assert_allclose(1 / f, 0.5 * (1 / p + 1 / r))
    assert np.all(f <= np.maximum(p, r) + 1e-12) and np.all(f >= np.minimum(p, r) - 1e-12)


def test_counts_must_be_whole_and_non_negative():
    with pytest.raises(ValueError, match="tp must be >= 0"):
        recall_ratio([-1], [0])
    with pytest.raises(ValueError, match="whole counts"):
        precision_ratio([1.5], [0])


def test_format_ratio_rounds_half_up_and_writes_na():
    assert format_ratio(0.875) == "0.88"
    assert format_ratio(0.125) == "0.13"
    assert format_ratio(2 / 3) == "0.67"
    assert format_ratio(1.0) == "1.00"
    assert format_ratio(math.nan) == "NA"
    assert format_ratio(None) == "NA"
    assert format_ratio(pd.NA) == "NA"
    assert format_ratio(0.8656, decimals=3) == "0.866"


def _table():
    counts = pd.DataFrame(
        {
            "segment": [1, 2, 3],
            "samples": [2, 2, 1],
            "tp": [3, 0, 1],
            "fp": [1, 0, 1],
            "fn": [1, 0, 0],
        }
    )
    return score_table(counts, key=["segment"])


def test_average_row_is_mean_of_non_na_and_f_of_means():
    t = _table()
    # rows: (R .75, P .75), (NA, NA), (R 1, P .5)
    assert t.average_recall == pytest.approx((0.75 + 1.0) / 2)
    assert t.average_precision == pytest.approx((0.75 + 0.5) / 2)
    a_r, a_p = 0.875, 0.625
    assert t.average_f_measure == pytest.approx(2 * a_r * a_p / (a_r + a_p))
    assert t.mean_f_measure == pytest.approx((0.75 + 2 * 0.5 / 1.5) / 2)
    assert t.mean_f_measure != pytest.approx(t.average_f_measure)


def test_all_na_table_has_na_summary():
    t = score_table(
        pd.DataFrame({"segment": [1], "tp": [0], "fp": [0], "fn": [0]}), key=["segment"]
    )
    assert math.isnan(t.average_recall) and math.isnan(t.average_f_measure)
    assert "NA" in t.to_text().splitlines()[-2]


def test_frame_json_and_text_outputs():
    t = _table()
    frame = t.to_frame()
    assert list(frame["segment"])[-2:] == ["Average", MEAN_F_LABEL]
    assert frame["tp"].isna().sum() == 2
    assert frame.loc[frame["segment"] == "Average", "recall"].iloc[0] == pytest.approx(0.875)
    frame.to_csv()  # CSV-ready
    js = json.loads(json.dumps(t.to_json()))  # JSON-ready, NA -> null
    assert js["rows"][1]["recall"] is None and js["rows"][0]["tp"] == 3
    assert js["average"]["recall"] == pytest.approx(0.875)
    text = t.to_text().splitlines()
    assert text[0].split() == [
        "Seg.",
        "Samples",
        "TP",
        "FP",
        "FN",
        "Recall",
        "Precision",
        "F-measure",
    ]
    assert text[2].split() == ["2", "2", "0", "0", "0", "NA", "NA", "NA"]
    assert text[4].split() == ["Average", "0.88", "0.63", "0.73"]


def test_score_table_rejects_bad_counts():
    with pytest.raises(ValueError, match="missing the column"):
        score_table(pd.DataFrame({"segment": [1], "tp": [1]}), key=["segment"])
    with pytest.raises(ValueError, match="twice"):
        score_table(
            pd.DataFrame({"segment": [1, 1], "tp": [1, 1], "fp": [0, 0], "fn": [0, 0]}),
            key=["segment"],
        )


def test_empty_table_still_formats():
    t = score_table(
        pd.DataFrame({"colour": [], "tp": [], "fp": [], "fn": []}).astype(
            {"tp": int, "fp": int, "fn": int}
        ),
        key=["colour"],
    )
    assert t.rows.empty and math.isnan(t.average_recall)
    assert t.to_text().splitlines()[0].split()[0] == "Colour"
    assert len(t.to_frame()) == 2
