"""Named queries against hand-computed answers on a tiny, hand-made warehouse.

Day 1 (paint-01): BMP-1-1 NOK (2 records), BMP-2-1 NOK (1), BMP-3-1 OK, BMP-4-1 OK;
processing 1, 2, 3, 6 s. Day 2: BMP-5-1 NOK (1), BMP-6-1 OK (a second capture of part
BMP-5). Paint evaluation per (capture, segment) below; weld-01 on day 1 for the 2D and
decision queries.
"""

from __future__ import annotations

import math
from datetime import date

import pandas as pd
import pytest

from inspection.records import Decision
from warehouse import InspectionVersion, Run, SchemaError, Warehouse

V = InspectionVersion("model-a", "cfg-1", "0.1.0")
D1, D2 = date(2026, 12, 1), date(2026, 12, 2)
RUN = Run("run-1", "2026-12-03T00:00:00Z", "2026-12-03T01:00:00Z")


def _rec(make, cap, u, **kw):
    return make.paint(cap, (u, 1.0), **kw)


def _ecap(cap, part, colour, truth, traced, decision, kind="deflectometry"):
    return {
        "capture_id": cap,
        "part_id": part,
        "kind": kind,
        "colour": colour,
        "segments": [1, 2] if kind == "deflectometry" else None,
        "n_truth": int(truth),
        "truth_nok": truth,
        "decision": decision,
        "traced": traced,
    }


def _m(cap, seg, outcome, defect=None, record=None):
    return {
        "capture_id": cap,
        "segment": seg,
        "outcome": outcome,
        "defect_id": defect,
        "record_id": record,
        "observation": 0 if record else None,
        "distance_px": 1.0 if outcome == "TP" else None,
        "radius_px": 12.0 if defect else None,
    }


@pytest.fixture(scope="module")
def wh(tmp_path_factory, make) -> Warehouse:
    w = Warehouse(tmp_path_factory.mktemp("q") / "wh")
    r1 = [_rec(make, "BMP-1-1", 1.0), _rec(make, "BMP-1-1", 2.0), _rec(make, "BMP-2-1", 3.0)]
    d1 = [
        make.decision("BMP-1-1", "NOK", 2, processing_s=1.0),
        make.decision("BMP-2-1", "NOK", 1, processing_s=2.0),
        make.decision("BMP-3-1", "OK", 0, processing_s=3.0),
        make.decision("BMP-4-1", "OK", 0, processing_s=6.0),
    ]
    w.write_inspection_slice(D1, "paint-01", V, RUN, r1, d1)
    r2 = [_rec(make, "BMP-5-1", 4.0)]
    d2 = [
        make.decision("BMP-5-1", "NOK", 1, processing_s=2.0),
        Decision("BMP-6-1", "BMP-5", "paint-01", "OK", 0, (), "model-a", 4.0).to_json(),
    ]
    w.write_inspection_slice(D2, "paint-01", V, RUN, r2, d2)
    a, b, c = (r["record_id"] for r in r1)
    w.write_evaluation(
        D1,
        "paint-01",
        V,
        captures=[
            _ecap("BMP-1-1", "BMP-1", "red", True, True, "NOK"),
            _ecap("BMP-2-1", "BMP-2", "white", True, False, "NOK"),
            _ecap("BMP-3-1", "BMP-3", "red", False, False, "OK"),
        ],
        paint_matches=pd.DataFrame(
            [
                _m("BMP-1-1", 1, "TP", "d1", a),
                _m("BMP-1-1", 2, "FP", None, a),
                _m("BMP-1-1", 1, "TP", "d2", b),
                _m("BMP-2-1", 1, "FN", "d1"),
                _m("BMP-2-1", 2, "FP", None, c),
            ]
        ),
    )
    w.write_evaluation(
        D2,
        "paint-01",
        V,
        captures=[
            _ecap("BMP-5-1", "BMP-5", "red", True, True, "NOK"),
            _ecap("BMP-6-1", "BMP-5", "red", True, False, "OK"),
        ],
        paint_matches=[
            _m("BMP-5-1", 1, "TP", "d1", r2[0]["record_id"]),
            _m("BMP-6-1", 2, "FN", "d1"),
        ],
    )
    # weld-01, day 1
    wrec = [
        make.weld("MOD-1-1", ((0.0, 0.0, 0.0), (1.0, 0.0, 0.0))),
        make.weld("MOD-1-1", ((9.0, 0.0, 0.0), (9.0, 1.0, 0.0)), class_="missing_weld"),
    ]
    wdec = [
        make.decision("MOD-1-1", "NOK", 2, station="weld-01"),
        make.decision("MOD-2-1", "OK", 0, station="weld-01"),
    ]
    werr = [
        {
            "capture_id": "MOD-3-1",
            "path": "captures/2026-12-01/weld-01/MOD-3-1",
            "error": "edge.png is missing",
        }
    ]
    w.write_inspection_slice(D1, "weld-01", V, RUN, wrec, wdec, werr)
    w.write_evaluation(
        D1,
        "weld-01",
        V,
        captures=[
            _ecap("MOD-1-1", "MOD-1", None, True, True, "NOK", "dual_view_weld"),
            _ecap("MOD-2-1", "MOD-2", None, False, False, "OK", "dual_view_weld"),
            _ecap("MOD-3-1", "MOD-3", None, True, False, None, "dual_view_weld"),
        ],
        weld_views=[
            {
                "capture_id": "MOD-1-1",
                "camera": "top",
                "confusion": [90, 5, 0, 2, 3, 0, 0, 0, 0],
                "truth_defective": True,
                "predicted_defective": True,
                "has_prediction": True,
            },
            {
                "capture_id": "MOD-1-1",
                "camera": "edge",
                "confusion": [50, 0, 0, 0, 0, 0, 0, 0, 0],
                "truth_defective": False,
                "predicted_defective": False,
                "has_prediction": True,
            },
        ],
    )
    files = [{"path": "capture.json", "size_bytes": 10}]
    cap = {
        "station_id": "paint-01",
        "captured_at": "2026-12-01T08:00:00Z",
        "complete": True,
        "valid": True,
    }
    w.write_captures(
        D1,
        "paint-01",
        [
            {
                **cap,
                "capture_id": "BMP-1-1",
                "folder": "captures/2026-12-01/paint-01/BMP-1-1",
                "files": files,
            },
            {
                **cap,
                "capture_id": "BMP-2-1",
                "folder": "captures/2026-12-01/paint-01/BMP-2-1",
                "files": [],
            },
        ],
    )
    yield w
    w.close()


def _rows(frame: pd.DataFrame, cols: list[str]) -> list[tuple]:
    return [
        tuple(None if (isinstance(v, float) and math.isnan(v)) or v is pd.NA else v for v in r)
        for r in frame[cols].itertuples(index=False)
    ]


def test_p_series(wh):
    got = wh.query("p_series", station="paint-01")
    assert _rows(got, ["day", "n", "nonconforming", "p"]) == [
        (pd.Timestamp(D1), 4, 2, 0.5),
        (pd.Timestamp(D2), 2, 1, 0.5),
    ]
    assert wh.query("p_series", station="paint-01", start="2026-12-02")["n"].tolist() == [2]
    assert wh.query("p_series", end=D1, station="weld-01")["n"].tolist() == [2]


def test_u_series_and_c_np_inputs(wh):
    got = wh.query("u_series", station="paint-01")
    assert _rows(got, ["n", "defects", "u"]) == [(4, 3, 0.75), (2, 1, 0.5)]
    weld = wh.query("u_series", station="weld-01", defect_class="missing_weld")
    assert _rows(weld, ["n", "defects", "u"]) == [(2, 1, 0.5)]
    cnp = wh.query("c_np_inputs", station="paint-01", version=V)
    assert _rows(cnp, ["n", "np", "c"]) == [(4, 2, 3), (2, 1, 1)]


def test_pr_segment_daily_and_cumulative(wh):
    got = wh.query("pr_segment", station="paint-01")
    cols = [
        "segment",
        "samples",
        "tp",
        "fp",
        "fn",
        "recall",
        "precision",
        "f",
        "cum_tp",
        "cum_fp",
        "cum_fn",
        "cum_recall",
        "cum_precision",
        "cum_f",
    ]
    rows = _rows(got, cols)
    assert rows[0] == (
        1,
        3,
        2,
        0,
        1,
        pytest.approx(2 / 3),
        1.0,
        pytest.approx(0.8),
        2,
        0,
        1,
        pytest.approx(2 / 3),
        1.0,
        pytest.approx(0.8),
    )
    assert rows[1] == (1, 2, 1, 0, 0, 1.0, 1.0, 1.0, 3, 0, 1, 0.75, 1.0, pytest.approx(6 / 7))
    assert rows[2] == (2, 3, 0, 2, 0, None, 0.0, None, 0, 2, 0, None, 0.0, None)
    assert rows[3] == (2, 2, 0, 0, 1, 0.0, None, None, 0, 2, 1, 0.0, 0.0, None)


def test_pr_tables_pooled(wh):
    seg = wh.query("pr_segment_table", station="paint-01")
    assert _rows(seg, ["segment", "samples", "tp", "fp", "fn", "recall", "precision", "f"]) == [
        (1, 5, 3, 0, 1, 0.75, 1.0, pytest.approx(6 / 7)),
        (2, 5, 0, 2, 1, 0.0, 0.0, None),
    ]
    col = wh.query("pr_colour_table", station="paint-01")
    assert _rows(col, ["colour", "samples", "tp", "fp", "fn", "recall", "precision", "f"]) == [
        ("red", 4, 3, 1, 1, 0.75, 0.75, 0.75),
        ("white", 1, 0, 1, 1, 0.0, 0.0, None),
    ]
    daily = wh.query("pr_colour", station="paint-01", end=D1)
    assert _rows(daily, ["colour", "samples", "tp", "fp", "fn"]) == [
        ("red", 2, 2, 1, 0),
        ("white", 1, 0, 1, 1),
    ]


def test_traceability_and_reinspection(wh):
    got = wh.query("traceability", station="paint-01")
    cols = [
        "decided",
        "decided_nok",
        "reinspection_rate",
        "defective_captures",
        "covered_captures",
        "coverage",
        "defective_parts",
        "covered_parts",
        "part_coverage",
    ]
    assert _rows(got, cols) == [
        (4, 2, 0.5, 2, 1, 0.5, 2, 1, 0.5),
        (2, 1, 0.5, 2, 1, 0.5, 1, 1, 1.0),
    ]


def test_decision_confusion_counts_undecided_captures_apart(wh):
    got = wh.query("decision_confusion", station="weld-01")
    assert _rows(got, ["truth_nok", "predicted_nok", "predicted_ok", "no_decision"]) == [
        (True, 1, 0, 1),
        (False, 0, 1, 0),
    ]


def test_processing_time(wh):
    got = wh.query("processing_time", station="paint-01")
    assert _rows(got, ["n", "mean_s", "median_s", "p95_s", "max_s"])[0] == (
        4,
        3.0,
        2.5,
        pytest.approx(5.55),
        6.0,
    )


def test_weld_segmentation_pools_views(wh):
    (row,) = _rows(
        wh.query("weld_segmentation"),
        ["views", "pixel_accuracy", "iou_background", "iou_scratch", "iou_missing_weld", "miou"],
    )
    assert row == (
        2,
        pytest.approx(143 / 150),
        pytest.approx(140 / 147),
        pytest.approx(0.3),
        None,
        pytest.approx((140 / 147 + 0.3) / 2),
    )


def test_lineage_share(wh):
    got = wh.query("lineage", station="paint-01")
    assert _rows(got, ["n_records", "n_complete", "complete_share"]) == [
        (3, 2, pytest.approx(2 / 3)),
        (1, 0, 0.0),
    ]


def test_derived_paint_counts_match_the_metrics_module(wh):
    """eval_paint_counts equals inspection.metrics.paint.paint_counts on the same matching."""
    from inspection.metrics.paint import (
        PaintCaptureInfo,
        PaintMatch,
        PaintMatching,
        PaintPrediction,
        PaintTruth,
        paint_counts,
    )

    stored = (
        wh.read("eval_paint_counts", day=D1).groupby("segment")[["samples", "tp", "fp", "fn"]].sum()
    )
    matching = PaintMatching(
        matches=(
            PaintMatch("BMP-1-1", 1, "d1", "r1", 0, 1.0, 12.0),
            PaintMatch("BMP-1-1", 1, "d2", "r2", 0, 1.0, 12.0),
        ),
        unmatched_truths=(PaintTruth("BMP-2-1", 1, (0.0, 0.0), (0, 0, 1, 1), "d1"),),
        unmatched_predictions=(
            PaintPrediction("BMP-1-1", 2, (0.0, 0.0), "r1", 1),
            PaintPrediction("BMP-2-1", 2, (0.0, 0.0), "r3", 0),
        ),
    )
    caps = [
        PaintCaptureInfo(c, c[:5], colour, (1, 2))
        for c, colour in (("BMP-1-1", "red"), ("BMP-2-1", "white"), ("BMP-3-1", "red"))
    ]
    ref = paint_counts(matching, caps, by="segment").set_index("segment")
    assert stored.to_dict() == ref[["samples", "tp", "fp", "fn"]].to_dict()


def test_spc_points_round_trip_in_point_order(wh):
    pts = pd.DataFrame(
        {
            "series": ["all"] * 3,
            "point": [2, 1, 3],
            "day": [D2, D1, date(2026, 12, 3)],
            "statistic": [0.5, 0.25, 0.9],
            "center": [0.4] * 3,
            "lcl": [0.0] * 3,
            "ucl": [0.8] * 3,
            "rules": [[], [], ["WE1"]],
            "phase": [1, 1, 1],
            "excluded": [False, False, True],
            "n": [4.0, 2.0, 5.0],
        }
    )
    wh.write_spc("paint-01", V, "p", pts)
    got = wh.query("spc_chart", station="paint-01", version=V, chart="p")
    assert got["point"].tolist() == [1, 2, 3]
    assert [list(r) for r in got["rules"]] == [[], [], ["WE1"]]
    with pytest.raises(SchemaError, match=r"duplicate key\(s\) \['series', 'point'\]"):
        wh.write_spc("paint-01", V, "p", pd.concat([pts, pts]))


def test_row_counts_and_query_errors(wh):
    counts = wh.query("row_counts").set_index("table_name")["n_rows"]
    assert counts["records"] == 6 and counts["decisions"] == 8 and counts["errors"] == 1
    with pytest.raises(KeyError, match="unknown query 'p_chart'; the queries are"):
        wh.query("p_chart")
    with pytest.raises(TypeError, match=r"has no parameter\(s\) \['colour'\]"):
        wh.query("p_series", colour="red")


def test_metrics_module_frames_load_as_they_are(tmp_path, make):
    """PaintMatching.to_frame() and LocalisationMetrics frames are evaluation rows as given."""
    from inspection.metrics.paint import PaintMatch, PaintMatching, PaintTruth
    from inspection.metrics.weld3d import TruthLocalisation, WeldMatch

    w = Warehouse(tmp_path / "wh")
    rec = make.paint("BMP-1-1", (1.0, 1.0))
    w.write_inspection_slice(D1, "paint-01", V, RUN, [rec], [make.decision("BMP-1-1", "NOK", 1)])
    matching = PaintMatching(
        matches=(PaintMatch("BMP-1-1", 3, "d1", rec["record_id"], 0, 1.5, 12.0),),
        unmatched_truths=(PaintTruth("BMP-1-1", 4, (0.0, 0.0), (0, 0, 1, 1), "d2"),),
        unmatched_predictions=(),
    )
    caps = [_ecap("BMP-1-1", "BMP-1", "red", True, True, "NOK")]
    w.write_evaluation(D1, "paint-01", V, captures=caps, paint_matches=matching.to_frame())
    # declared segments 1 and 2 have rows of zeros; 3 and 4 (undeclared) still count
    assert w.query("pr_segment_table")[["segment", "samples", "tp", "fn"]].values.tolist() == [
        [1, 1, 0, 0],
        [2, 1, 0, 0],
        [3, 0, 1, 0],
        [4, 0, 0, 1],
    ]
    wrec = make.weld("MOD-1-1", ((0.0, 0.0, 0.0), (1.0, 0.0, 0.0)))
    w.write_inspection_slice(
        D1, "weld-01", V, RUN, [wrec], [make.decision("MOD-1-1", "NOK", 1, station="weld-01")]
    )
    wm = pd.DataFrame(
        [WeldMatch("MOD-1-1", wrec["record_id"], "d1", "scratch", 3, 3, 0.2, 0.4, 3).__dict__]
    ).rename(columns={"class_": "class"})
    wt = pd.DataFrame(
        [
            {
                **TruthLocalisation(
                    "MOD-1-1",
                    "d1",
                    "scratch",
                    1.0,
                    (wrec["record_id"],),
                    5.6,
                    460.0,
                    True,
                    True,
                    0.0,
                ).__dict__,
                "record_ids": wrec["record_id"],
            }
        ]
    ).rename(columns={"class_": "class"})
    w.write_evaluation(
        D1,
        "weld-01",
        V,
        captures=[_ecap("MOD-1-1", "MOD-1", None, True, True, "NOK", "dual_view_weld")],
        weld_matches=wm,
        weld_truths=wt,
    )
    assert w.read("eval_weld_truths")["record_ids"].map(list).tolist() == [[wrec["record_id"]]]
    w.close()
