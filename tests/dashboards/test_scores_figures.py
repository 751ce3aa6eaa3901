"""pr_table_figure and segment_colour_heatmap."""

from __future__ import annotations

import pandas as pd
import pytest

from dashboards.scores import pr_table_figure, segment_colour_heatmap
from inspection.metrics.tables import score_table


def _segment_table() -> pd.DataFrame:
    counts = pd.DataFrame(
        {"segment": [1, 2, 3], "tp": [3, 0, 0], "fp": [1, 0, 2], "fn": [1, 0, 0]}
    )  # segment 2 saw nothing: all NA; segment 3: recall NA, precision 0, F NA
    return score_table(counts, ["segment"]).to_frame()


def _cells(fig) -> dict[str, list[str]]:
    table = fig.data[0]
    headers = [h.replace("<b>", "").replace("</b>", "") for h in table.header.values]
    return dict(zip(headers, [list(c) for c in table.cells.values], strict=True))


def test_table_shows_ratios_and_na():
    cells = _cells(pr_table_figure(_segment_table(), title="by segment"))
    assert cells["Seg."] == ["1", "2", "3", "Average", "Mean of non-NA F-measure"]
    assert cells["TP"][:3] == ["3", "0", "0"]
    assert cells["Recall"][:3] == ["0.75", "NA", "NA"]
    assert cells["Precision"][:3] == ["0.75", "NA", "0.00"]
    assert cells["F-measure"][:3] == ["0.75", "NA", "NA"]
    # Summary rows: counts not defined -> blank; Average recall is the mean of non-NA rows.
    assert cells["TP"][3:] == ["", ""]
    assert cells["Recall"][3] == "0.75"
    assert cells["Precision"][3] == "0.38"  # mean(0.75, 0.0) = 0.375, rounded half up
    assert cells["Recall"][4] == ""  # the mean-of-F row defines only F


def test_table_keeps_extra_columns_and_order():
    counts = pd.DataFrame(
        {"colour": ["white", "red"], "samples": [2, 3], "tp": [1, 2], "fp": [0, 0], "fn": [1, 0]}
    )
    cells = _cells(pr_table_figure(score_table(counts, ["colour"]).to_frame(summary=False)))
    assert list(cells) == [
        "Colour",
        "Samples",
        "TP",
        "FP",
        "FN",
        "Recall",
        "Precision",
        "F-measure",
    ]
    assert cells["Recall"] == ["0.50", "1.00"]


def test_table_missing_column_names_it():
    frame = _segment_table().drop(columns=["precision"])
    with pytest.raises(ValueError, match=r"missing the column\(s\) \['precision'\]; required"):
        pr_table_figure(frame)
    with pytest.raises(ValueError, match="key column"):
        pr_table_figure(_segment_table().drop(columns=["segment"]))
    with pytest.raises(TypeError, match="DataFrame"):
        pr_table_figure({"tp": [1]})


def _counts() -> pd.DataFrame:
    return pd.DataFrame(
        {
            "segment": [1, 1, 2, 2, 1],
            "colour": ["white", "red", "white", "red", "white"],
            "tp": [2, 0, 4, 0, 2],
            "fp": [0, 0, 1, 0, 2],
            "fn": [1, 0, 0, 3, 1],
        }
    )


def test_heatmap_pools_rows_and_uses_eq_5_to_7():
    fig = segment_colour_heatmap(_counts())
    hm = fig.data[0]
    assert list(hm.y) == ["1", "2"] and list(hm.x) == ["white", "red"]
    # (1, white) pooled: tp 4, fp 2, fn 2 -> P = R = 2/3, F = 2/3
    assert hm.z[0][0] == pytest.approx(2 / 3)
    assert "TP 4, FP 2, FN 2" in hm.hovertext[0][0]
    # (2, white): tp 4, fp 1, fn 0 -> P 0.8, R 1, F = 2*0.8/1.8
    assert hm.z[1][0] == pytest.approx(1.6 / 1.8)
    assert hm.text[1][0] == "0.89"


def test_heatmap_na_cells_are_blank():
    fig = segment_colour_heatmap(_counts())
    hm = fig.data[0]
    assert hm.z[0][1] is None and hm.text[0][1] == ""  # (1, red): nothing at all -> NA
    assert "F NA" in hm.hovertext[0][1]
    assert hm.z[1][1] is None  # (2, red): tp 0, fn 3 -> R 0, P NA -> F NA
    assert hm.zmin == 0.0 and hm.zmax == 1.0


def test_heatmap_missing_combination_is_blank():
    counts = pd.DataFrame(
        {"segment": [1, 2], "colour": ["white", "red"], "tp": [1, 1], "fp": [0, 0], "fn": [0, 0]}
    )
    hm = segment_colour_heatmap(counts).data[0]
    assert hm.z[0][1] is None and "no inspections" in hm.hovertext[0][1]
    assert hm.z[0][0] == 1.0 and hm.z[1][1] == 1.0


@pytest.mark.parametrize(
    ("frame", "message"),
    [
        (_counts().drop(columns=["fn"]), r"missing the column\(s\) \['fn'\]"),
        (_counts().assign(fp=[0, -1, 0, 0, 0]), "whole counts >= 0"),
        (_counts().assign(tp=[0.5, 0, 0, 0, 0]), "whole counts >= 0"),
        (_counts().iloc[:0], "no rows"),
    ],
)
def test_heatmap_bad_input(frame, message):
    with pytest.raises(ValueError, match=message):
        segment_colour_heatmap(frame)
