"""traceability_trend_figure and processing_time_figure."""

from __future__ import annotations

import math

import pandas as pd
import pytest

from dashboards.trends import processing_time_figure, traceability_trend_figure


def _trace_frame() -> pd.DataFrame:
    return pd.DataFrame(
        {
            "day": ["2026-12-02", "2026-12-01", "2026-12-01", "2026-12-02"],
            "station_id": ["paint-01", "paint-01", "weld-01", "weld-01"],
            "traceability_coverage": [0.9, math.nan, 0.74, 0.91],
            "reinspection_rate": [0.1, 0.05, 0.0, 0.02],
            "lineage_complete_share": [1.0, 0.98, 1.0, 1.0],
        }
    )


def test_traceability_one_line_per_station_and_metric():
    fig = traceability_trend_figure(_trace_frame())
    assert len(fig.data) == 3 * 2
    metas = [(t.meta["metric"], t.meta["station_id"]) for t in fig.data]
    assert ("reinspection_rate", "weld-01") in metas
    paint = next(
        t
        for t in fig.data
        if t.meta == {"metric": "traceability_coverage", "station_id": "paint-01"}
    )
    assert list(paint.x) == ["2026-12-01", "2026-12-02"]  # sorted by day
    assert list(paint.y) == [None, 0.9]  # NA day is a gap
    assert sum(t.showlegend for t in fig.data) == 2  # one legend entry per station


def test_traceability_accepts_dates_and_timestamps():
    frame = _trace_frame()
    frame["day"] = pd.to_datetime(frame["day"])
    fig = traceability_trend_figure(frame)
    assert "2026-12-01" in list(fig.data[0].x)


@pytest.mark.parametrize(
    ("mutate", "message"),
    [
        (
            lambda f: f.drop(columns=["lineage_complete_share"]),
            r"\['lineage_complete_share'\]; required",
        ),
        (
            lambda f: f.assign(reinspection_rate=[0.1, 1.2, 0, 0]),
            r"'reinspection_rate' holds shares in \[0, 1\]",
        ),
        (lambda f: f.assign(station_id="paint-01"), "two rows for day"),
        (
            lambda f: f.assign(day=["x", "2026-12-01", "2026-12-01", "2026-12-02"]),
            "must hold dates",
        ),
    ],
)
def test_traceability_bad_input(mutate, message):
    with pytest.raises(ValueError, match=message):
        traceability_trend_figure(mutate(_trace_frame()))


def _processing() -> pd.DataFrame:
    return pd.DataFrame(
        {
            "day": ["2026-12-01"] * 4 + ["2026-12-02"] * 3,
            "capture_id": [f"c{i}" for i in range(7)],
            "station_id": [
                "weld-01",
                "weld-01",
                "paint-01",
                "paint-01",
                "weld-01",
                "weld-02",
                "paint-01",
            ],
            "kind": ["dual_view_weld"] * 2
            + ["deflectometry"] * 2
            + ["dual_view_weld"] * 2
            + ["deflectometry"],
            "processing_s": [4.0, 6.5, 40.0, 50.0, 7.0, 5.9, 30.0],
        }
    )


def test_processing_takt_line_per_kind_and_over_takt_marked():
    fig = processing_time_figure(_processing(), {"dual_view_weld": 6.0, "deflectometry": 45.0})
    takt = sorted(s.y0 for s in fig.layout.shapes)
    assert takt == [6.0, 45.0]
    over = {t.meta["kind"]: t for t in fig.data if t.meta["role"] == "over_takt"}
    assert sorted(over["dual_view_weld"].text) == ["c1 (weld-01)", "c4 (weld-01)"]
    assert list(over["deflectometry"].text) == ["c3 (paint-01)"]
    boxes = [t for t in fig.data if t.meta["role"] == "box"]
    assert {(b.meta["kind"], b.meta["station_id"]) for b in boxes} == {
        ("deflectometry", "paint-01"),
        ("dual_view_weld", "weld-01"),
        ("dual_view_weld", "weld-02"),
    }
    annotations = [a.text for a in fig.layout.annotations if a.text.startswith("takt")]
    assert "takt 6 s; 2 of 4 over (50.0%)" in annotations


def test_processing_single_takt_for_all_kinds_and_none_over():
    fig = processing_time_figure(_processing(), 100.0)
    assert [s.y0 for s in fig.layout.shapes] == [100.0, 100.0]
    assert not [t for t in fig.data if t.meta["role"] == "over_takt"]


@pytest.mark.parametrize(
    ("frame", "takt", "message"),
    [
        (_processing(), {"deflectometry": 45.0}, r"no takt for kind\(s\) \['dual_view_weld'\]"),
        (_processing(), 0.0, "positive number of seconds"),
        (_processing().drop(columns=["kind"]), 6.0, r"\['kind'\]; required"),
        (_processing().assign(processing_s=[1, 2, 3, 4, 5, 6, -1]), 6.0, "finite times >= 0"),
        (_processing().iloc[:0], 6.0, "no rows"),
    ],
)
def test_processing_bad_input(frame, takt, message):
    with pytest.raises(ValueError, match=message):
        processing_time_figure(frame, takt)
