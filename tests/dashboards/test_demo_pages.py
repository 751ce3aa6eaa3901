"""demo_frames feeds every figure; dashboard_pages assembles the standard pages."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from dashboards.demo import DEMO_TAKT_S, demo_frames, demo_module_mesh
from dashboards.pages import DashboardData, dashboard_pages, data_date_range


@pytest.fixture(scope="module")
def demo() -> DashboardData:
    return demo_frames(np.random.default_rng(11))


def test_same_seed_same_frames(demo: DashboardData):
    again = demo_frames(np.random.default_rng(11))
    pd.testing.assert_frame_equal(demo.processing, again.processing)
    pd.testing.assert_frame_equal(demo.paint_records, again.paint_records)
    assert demo.spc_results == again.spc_results


def test_standard_pages_from_demo(demo: DashboardData):
    pages = dashboard_pages(demo)
    assert [p.slug for p in pages] == [
        "spc",
        "scores",
        "traceability",
        "processing",
        "defect-maps",
        "weld-3d",
    ]
    by_slug = {p.slug: p for p in pages}
    assert len(by_slug["spc"].figures) == len(demo.spc_results) == 3
    assert len(by_slug["scores"].figures) == 3
    assert len(by_slug["defect-maps"].figures) == demo.paint_records["part_id"].nunique()
    assert data_date_range(demo) == ("2026-11-02", "2026-11-21")


def test_demo_spc_has_flags_and_day_labels(demo: DashboardData):
    flagged = [r for r in demo.spc_results.values() if r["flagged"]]
    assert flagged, "the demo's shifted last week should flag at least one chart"
    fig = dashboard_pages(demo)[0].figures[0]
    assert list(fig.layout.xaxis.ticktext)[0] == "2026-11-02"


def test_demo_has_na_and_over_takt(demo: DashboardData):
    assert demo.segment_scores["recall"].isna().any()  # segment 24 saw nothing
    weld = demo.processing[demo.processing["kind"] == "dual_view_weld"]
    assert (weld["processing_s"] > DEMO_TAKT_S["dual_view_weld"]).any()


def test_pages_left_out_without_data():
    assert dashboard_pages(DashboardData()) == []
    only = DashboardData(traceability=demo_frames(np.random.default_rng(0)).traceability)
    assert [p.slug for p in dashboard_pages(only)] == ["traceability"]


def test_defect_map_limit_keeps_the_parts_with_most_records(demo: DashboardData):
    pages = dashboard_pages(demo, max_defect_maps=2)
    maps = next(p for p in pages if p.slug == "defect-maps")
    counts = demo.paint_records["part_id"].value_counts()
    top = sorted(counts.items(), key=lambda kv: (-kv[1], kv[0]))[:2]
    assert [f.layout.title.text for f in maps.figures] == [f"Defect map, part {p}" for p, _ in top]
    assert f"{len(counts) - 2} more part(s)" in maps.description


def test_demo_mesh_faces_named_by_normal():
    v, f, names, tf = demo_module_mesh()
    assert len(tf) == len(f) and tf.max() == len(names) - 1
    normals = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    top = tf == names.index("top")
    assert np.all(normals[top][:, 2] > 0) and top.sum() == 2
