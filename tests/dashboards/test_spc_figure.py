"""spc_chart_figure on tiny hand-made results and on real ChartResult output."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from dashboards.spc import spc_chart_figure
from inspection.spc import cusum_chart, imr_chart


def _result() -> dict:
    """Two panels over 4 points; point 3 flagged on the first, point 2 on the second."""
    return {
        "schema": "linesight.spc/1",
        "chart": "xbar-r",
        "phase": 1,
        "rules": "we",
        "n_points": 4,
        "excluded": [3],
        "labels": ["2026-12-01", "2026-12-02", "2026-12-03", "2026-12-04"],
        "panels": [
            {
                "name": "xbar",
                "statistic": [1.0, 1.2, 3.5, 0.9],
                "center": [1.0, 1.0, 1.0, 1.0],
                "lcl": [0.2, 0.1, 0.2, 0.2],  # per-point limits
                "ucl": [1.8, 1.9, 1.8, 1.8],
                "se": [0.27, 0.3, 0.27, 0.27],
                "flagged": [{"point": 3, "rules": ["WE1"]}],
            },
            {
                "name": "r",
                "statistic": [0.5, 2.0, 0.4, 0.6],
                "center": [0.6, 0.6, 0.6, 0.6],
                "lcl": [None, None, None, None],
                "ucl": [1.5, 1.5, 1.5, 1.5],
                "se": [0.2, 0.2, 0.2, 0.2],
                "flagged": [{"point": 2, "rules": ["WE1", "WE2"]}],
            },
        ],
    }


def _traces(fig, panel: str, role: str):
    return [t for t in fig.data if t.meta == {"panel": panel, "role": role}]


def test_traces_per_panel_and_flagged_points_marked():
    fig = spc_chart_figure(_result())
    roles = [t.meta["role"] for t in fig.data if t.meta["panel"] == "xbar"]
    assert roles == ["statistic", "center", "ucl", "lcl", "excluded", "flagged"]
    flagged = _traces(fig, "xbar", "flagged")[0]
    assert list(flagged.x) == [3] and list(flagged.y) == [3.5]
    assert "WE1: 1 point beyond the control limits" in flagged.text[0]
    r_flag = _traces(fig, "r", "flagged")[0]
    assert list(r_flag.x) == [2]
    assert "WE2" in r_flag.text[0] and "2 of 3" in r_flag.text[0]
    # Each panel has its own y axis (subplot).
    assert _traces(fig, "xbar", "statistic")[0].yaxis != _traces(fig, "r", "statistic")[0].yaxis


def test_limits_are_step_lines_and_missing_limit_is_a_gap():
    fig = spc_chart_figure(_result())
    lcl = _traces(fig, "xbar", "lcl")[0]
    assert lcl.line.shape == "hvh"
    assert list(lcl.y) == [0.2, 0.1, 0.2, 0.2]
    assert list(_traces(fig, "r", "lcl")[0].y) == [None] * 4
    assert list(_traces(fig, "r", "ucl")[0].y) == [1.5] * 4


def test_excluded_points_and_labels():
    fig = spc_chart_figure(_result())
    assert list(_traces(fig, "xbar", "excluded")[0].x) == [3]
    assert list(fig.layout.xaxis.ticktext) == _result()["labels"]
    override = ["a", "b", "c", "d"]
    fig = spc_chart_figure(_result(), labels=override)
    assert list(fig.layout.xaxis.ticktext) == override


def test_no_flags_no_flag_trace():
    result = _result()
    for p in result["panels"]:
        p["flagged"] = []
    result["excluded"] = []
    fig = spc_chart_figure(result)
    assert {t.meta["role"] for t in fig.data} == {"statistic", "center", "ucl", "lcl"}


def test_real_imr_chart_flags_the_outlier():
    rng = np.random.default_rng(3)
    x = rng.normal(10.0, 0.1, 30)
    x[17] = 12.0
    result = imr_chart(x).to_dict()
    fig = spc_chart_figure(result)
    flagged = _traces(fig, "i", "flagged")[0]
    assert 18 in list(flagged.x)  # 1-based point number
    expected = [f["point"] for f in result["panels"][0]["flagged"]]
    assert list(flagged.x) == expected


def test_cusum_lower_limit_absent_upper_present():
    rng = np.random.default_rng(4)
    result = cusum_chart(rng.normal(0.0, 1.0, 20), center=0.0, sigma=1.0).to_dict()
    fig = spc_chart_figure(result)
    names = [p["name"] for p in result["panels"]]
    assert names == ["cusum_upper", "cusum_lower"]
    upper = _traces(fig, "cusum_upper", "ucl")[0]
    assert all(v == pytest.approx(5.0) for v in upper.y)


@pytest.mark.parametrize(
    ("mutate", "message"),
    [
        (lambda r: r.update(schema="other/1"), "not a linesight.spc/1"),
        (lambda r: r.update(panels=[]), "non-empty list"),
        (lambda r: r["panels"][0].pop("ucl"), r"panels\[0\] is missing \['ucl'\]"),
        (
            lambda r: r["panels"][1].update(statistic=[1.0, 2.0]),
            r"panels\[1\].statistic must be a list of 4",
        ),
        (lambda r: r["panels"][0].update(flagged=[{"point": 5, "rules": []}]), "numbered 1..4"),
        (lambda r: r["panels"][0].update(flagged=[{"point": 0, "rules": []}]), "numbered 1..4"),
        (lambda r: r.update(labels=["only one"]), "1 labels for 4 points"),
        (lambda r: r["panels"][0].update(center=["x", 1, 1, 1]), "numbers or null"),
    ],
)
def test_bad_result_is_a_clear_error(mutate, message):
    result = copy.deepcopy(_result())
    mutate(result)
    with pytest.raises(ValueError, match=message):
        spc_chart_figure(result)
