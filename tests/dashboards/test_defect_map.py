"""defect_map_figure and segment_footprint."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from dashboards.defect_map import defect_map_figure, segment_footprint


def test_footprint_known_answer():
    # 0.5 mm per pixel, offset (10, 20): a 4 x 2 px image spans u 9.75..11.75, v 19.75..20.75.
    outline = segment_footprint([[0.5, 0.0, 10.0], [0.0, 0.5, 20.0]], 4, 2)
    np.testing.assert_allclose(
        outline, [[9.75, 19.75], [11.75, 19.75], [11.75, 20.75], [9.75, 20.75], [9.75, 19.75]]
    )


def test_footprint_follows_a_rotation():
    # 90 degrees: u = -y, v = x. The outline's area is the image area times |det| (here 1).
    outline = segment_footprint([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0]], 10, 4)
    x, y = outline[:4, 0], outline[:4, 1]
    area = 0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))
    assert area == pytest.approx(40.0)
    assert outline[:, 0].max() == pytest.approx(0.5)  # u = -y, y >= -0.5


@pytest.mark.parametrize(
    ("affine", "w", "h", "message"),
    [
        ([[1, 0], [0, 1]], 4, 4, "2x3 affine"),
        ([[1, 0, 0], [0, 1, np.nan]], 4, 4, "finite"),
        ([[1, 0, 0], [0, 1, 0]], 0, 4, "positive"),
    ],
)
def test_footprint_bad_input(affine, w, h, message):
    with pytest.raises(ValueError, match=message):
        segment_footprint(affine, w, h)


def _records() -> pd.DataFrame:
    return pd.DataFrame(
        {
            "part_id": ["P1", "P1", "P1", "P2"],
            "capture_id": ["P1-a", "P1-a", "P1-b", "P2-a"],
            "u_mm": [10.0, 50.0, 10.5, 99.0],
            "v_mm": [5.0, 20.0, 5.2, 9.0],
            "area_mm2": [3.1, 0.5, 2.9, 1.0],
            "confidence": [0.9, 0.4, 0.85, 0.7],
            "record_id": ["d-1", "d-2", "d-3", "d-4"],
        }
    )


def _segments() -> pd.DataFrame:
    affine = [[0.1, 0.0, 0.0], [0.0, 0.1, 0.0]]
    shifted = [[0.1, 0.0, 40.0], [0.0, 0.1, 0.0]]
    return pd.DataFrame(
        {
            "part_id": ["P1"] * 4,
            "capture_id": ["P1-a", "P1-a", "P1-b", "P1-b"],
            "segment": [1, 2, 1, 2],
            "pixel_to_part_mm": [affine, shifted, affine, shifted],
            "width_px": [500] * 4,
            "height_px": [300] * 4,
        }
    )


def test_one_marker_trace_per_capture_of_the_part():
    fig = defect_map_figure(_records(), part_id="P1")
    recs = [t for t in fig.data if t.meta["role"] == "records"]
    assert [t.meta["capture_id"] for t in recs] == ["P1-a", "P1-b"]
    assert list(recs[0].x) == [10.0, 50.0] and list(recs[0].y) == [5.0, 20.0]
    assert list(recs[0].customdata[:, 0]) == ["d-1", "d-2"]
    assert recs[0].marker.symbol != recs[1].marker.symbol
    sizes = np.asarray(recs[0].marker.size)
    assert sizes[0] > sizes[1]  # larger area, larger marker
    assert fig.layout.yaxis.autorange == "reversed" and fig.layout.yaxis.scaleanchor == "x"


def test_footprints_once_per_segment_and_truth_marked():
    truth = pd.DataFrame(
        {
            "part_id": ["P1", "P2"],
            "u_mm": [10.2, 1.0],
            "v_mm": [5.1, 1.0],
            "defect_id": ["t1", "t2"],
            "size_mm": [2.0, 1.0],
        }
    )
    fig = defect_map_figure(_records(), part_id="P1", segments_frame=_segments(), truth_frame=truth)
    segs = [t for t in fig.data if t.meta["role"] == "segment"]
    assert [t.meta["segment"] for t in segs] == [
        1,
        2,
    ]  # same footprint in both captures: drawn once
    assert max(segs[1].x) == pytest.approx(40.0 + 499.5 * 0.1)
    truth_traces = [t for t in fig.data if t.meta["role"] == "truth"]
    assert len(truth_traces) == 1 and list(truth_traces[0].x) == [10.2]
    assert "t1" in truth_traces[0].text[0]


def test_part_without_records_but_with_segments_is_an_empty_map():
    segments = _segments().assign(part_id="P9")
    fig = defect_map_figure(_records(), part_id="P9", segments_frame=segments)
    assert not [t for t in fig.data if t.meta["role"] == "records"]
    assert any("no defect recorded" in a.text for a in fig.layout.annotations)


def test_unknown_part_and_bad_columns():
    with pytest.raises(ValueError, match="part 'P7' is in none of the frames"):
        defect_map_figure(_records(), part_id="P7")
    with pytest.raises(
        ValueError, match=r"records_frame is missing the column\(s\) \['area_mm2'\]"
    ):
        defect_map_figure(_records().drop(columns=["area_mm2"]), part_id="P1")
    bad = _segments()
    bad.at[1, "pixel_to_part_mm"] = [[0.1, 0.0], [0.0, 0.1]]
    with pytest.raises(
        ValueError, match=r"segments_frame row 1 \(capture P1-a, segment 2\): pixel_to_part_mm"
    ):
        defect_map_figure(_records(), part_id="P1", segments_frame=bad)
    with pytest.raises(ValueError, match="'u_mm' must be numeric"):
        defect_map_figure(_records().assign(u_mm="left"), part_id="P1")
