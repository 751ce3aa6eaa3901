"""weld_3d_figure, uncertainty_tube and weld_records_frame."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
import trimesh

from dashboards.weld3d import uncertainty_tube, weld_3d_figure, weld_records_frame
from inspection.records import WeldRecord


def _distance_to_polyline(points: np.ndarray, line: np.ndarray) -> np.ndarray:
    best = np.full(len(points), np.inf)
    for a, b in zip(line[:-1], line[1:], strict=True):
        ab = b - a
        t = np.clip((points - a) @ ab / (ab @ ab), 0.0, 1.0)
        best = np.minimum(best, np.linalg.norm(points - (a + t[:, None] * ab), axis=1))
    return best


def test_tube_surface_lies_within_the_radius_and_reaches_it():
    line = np.array([[0.0, 0.0, 0.0], [10.0, 0.0, 0.0], [10.0, 5.0, 3.0]])
    v, f = uncertainty_tube(line, 1.5)
    d = _distance_to_polyline(v, line)
    assert d.max() == pytest.approx(1.5, abs=1e-9)
    assert f.min() >= 0 and f.max() < len(v)
    # The tube encloses the polyline +- radius along every axis.
    np.testing.assert_allclose(v.min(axis=0), line.min(axis=0) - 1.5, atol=0.2)
    np.testing.assert_allclose(v.max(axis=0), line.max(axis=0) + 1.5, atol=0.2)


def test_tube_of_one_vertex_is_a_sphere_and_bad_input_fails():
    v, _ = uncertainty_tube([[1.0, 2.0, 3.0]], 2.0)
    np.testing.assert_allclose(np.linalg.norm(v - [1.0, 2.0, 3.0], axis=1), 2.0)
    with pytest.raises(ValueError, match="radius_mm must be > 0"):
        uncertainty_tube([[0, 0, 0], [1, 0, 0]], 0.0)
    with pytest.raises(ValueError, match=r"\(n, 3\)"):
        uncertainty_tube([[0, 0], [1, 0]], 1.0)


def _mesh():
    box = trimesh.creation.box(extents=(10.0, 4.0, 2.0))
    triangle_face = (box.face_normals[:, 2] > 0.5).astype(np.int64)  # 1: top, 0: the rest
    return np.asarray(box.vertices), np.asarray(box.faces), ("sides", "top"), triangle_face


def _weld_record(cls: str, line, sigma, bound: float, rid: str = "") -> WeldRecord:
    return WeldRecord(
        record_id=rid,
        capture_id="MOD-1-1",
        part_id="MOD-1",
        station_id="weld-01",
        class_=cls,
        confidence=0.9,
        model_version="m1",
        inspected_at="2026-12-01T10:00:00Z",
        polyline_mm=tuple(map(tuple, line)),
        length_mm=1.0,
        cad_faces=("top",),
        sigma_mm=tuple(sigma),
        bound95_mm=bound,
        point_source=("triangulated",) * len(line),
        views=("top", "edge"),
    )


def _records() -> pd.DataFrame:
    return weld_records_frame(
        [
            _weld_record("scratch", [[0, 0, 1], [2, 0, 1], [3, 1, 1]], [0.3, 0.4, 0.5], 1.1, "d-a"),
            _weld_record("missing_weld", [[-2, 1, 1], [-1, 1, 1]], [0.2, 0.2], 0.6, "d-b"),
        ]
    )


def test_records_frame_from_dataclasses_and_json_is_the_same():
    recs = [_weld_record("scratch", [[0, 0, 1], [2, 0, 1]], [0.3, 0.4], 1.1, "d-a")]
    a = weld_records_frame(recs)
    b = weld_records_frame([r.to_json() for r in recs])
    pd.testing.assert_frame_equal(a, b)
    assert a.loc[0, "sigma_mm"] == [0.3, 0.4] and a.loc[0, "bound95_mm"] == 1.1
    with pytest.raises(ValueError, match="record 0 is not a dual_view_weld record"):
        weld_records_frame([{"kind": "deflectometry"}])


def test_cad_faces_polylines_and_tubes():
    v, f, names, tf = _mesh()
    fig = weld_3d_figure(v, f, names, tf, _records(), title="module")
    cad = [t for t in fig.data if t.meta["role"] == "cad"]
    assert [t.meta["face"] for t in cad] == ["sides", "top"]
    assert sum(len(t.i) for t in cad) == len(f)  # every triangle drawn once
    assert len(cad[1].i) == 2 and "CAD face top" in cad[1].hovertemplate
    lines = [t for t in fig.data if t.meta["role"] == "polyline"]
    assert [t.meta["record_id"] for t in lines] == ["d-a", "d-b"]
    assert lines[0].line.color != lines[1].line.color  # coloured by class
    assert list(lines[0].x) == [0, 2, 3]
    assert "sigma 0.40 mm, triangulated" in lines[0].text[1]
    tubes = [t for t in fig.data if t.meta["role"] == "bound95"]
    assert [t.meta["record_id"] for t in tubes] == ["d-a", "d-b"]
    tube_xyz = np.column_stack([tubes[0].x, tubes[0].y, tubes[0].z])
    assert _distance_to_polyline(
        tube_xyz, np.array([[0, 0, 1], [2, 0, 1], [3, 1, 1]], float)
    ).max() == pytest.approx(1.1)
    assert fig.layout.scene.aspectmode == "data"


def test_without_uncertainty_no_tubes():
    v, f, names, tf = _mesh()
    fig = weld_3d_figure(v, f, names, tf, _records(), show_uncertainty=False)
    assert not [t for t in fig.data if t.meta["role"] == "bound95"]


def test_bad_mesh_and_records():
    v, f, names, tf = _mesh()
    with pytest.raises(ValueError, match="one integer face index per triangle"):
        weld_3d_figure(v, f, names, tf[:-1], _records())
    with pytest.raises(ValueError, match=r"triangle_face names a face outside 0..1"):
        weld_3d_figure(v, f, names, tf + 1, _records())
    with pytest.raises(ValueError, match="index a vertex outside"):
        weld_3d_figure(v[:3], f, names, tf, _records())
    bad = _records()
    bad.at[0, "sigma_mm"] = [0.3]
    with pytest.raises(ValueError, match=r"records row 0 \(d-a\): 1 sigma_mm for 3 vertices"):
        weld_3d_figure(v, f, names, tf, bad)
    with pytest.raises(ValueError, match=r"missing the column\(s\) \['bound95_mm'\]"):
        weld_3d_figure(v, f, names, tf, _records().drop(columns=["bound95_mm"]))
