"""3-D weld view: the module's CAD mesh with each defect curve and its uncertainty."""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np
import pandas as pd
import plotly.graph_objects as go
import trimesh

from dashboards._frames import CLASS_COLOURS, FONT, TEMPLATE, require_columns
from inspection.records import WeldRecord

__all__ = ["WELD_RECORD_COLUMNS", "uncertainty_tube", "weld_3d_figure", "weld_records_frame"]

WELD_RECORD_COLUMNS = ("record_id", "class", "polyline_mm", "sigma_mm", "bound95_mm")
"""Columns of the weld records frame that :func:`weld_3d_figure` needs."""

_CAD_COLOUR = "#C8CCD2"
_OTHER_CLASS_COLOUR = "#555555"


def weld_records_frame(records: Iterable[WeldRecord | Mapping[str, Any]]) -> pd.DataFrame:
    """Weld records (dataclasses or records-v1 JSON objects) as one row each.

    Parameters
    ----------
    records : iterable of WeldRecord or mapping
        :class:`inspection.records.WeldRecord` or decoded ``linesight.defect/1`` lines of
        kind ``dual_view_weld`` (with the nested ``uncertainty`` object).

    Returns
    -------
    DataFrame
        Columns ``record_id``, ``capture_id``, ``part_id``, ``class``, ``polyline_mm``
        (list of [x, y, z] mm, module frame), ``sigma_mm`` (list, one per vertex),
        ``bound95_mm``, ``length_mm``, ``cad_faces``, ``point_source``.
    """
    rows = []
    for k, rec in enumerate(records):
        d = rec.to_json() if isinstance(rec, WeldRecord) else rec
        if not isinstance(d, Mapping) or d.get("kind") != "dual_view_weld":
            raise ValueError(f"weld_records_frame: record {k} is not a dual_view_weld record")
        unc = d.get("uncertainty") or {}
        try:
            rows.append(
                {
                    "record_id": d["record_id"],
                    "capture_id": d.get("capture_id"),
                    "part_id": d.get("part_id"),
                    "class": d["class"],
                    "polyline_mm": [list(p) for p in d["polyline_mm"]],
                    "sigma_mm": list(unc.get("sigma_mm", [])),
                    "bound95_mm": unc.get("bound95_mm", float("nan")),
                    "length_mm": d.get("length_mm", float("nan")),
                    "cad_faces": list(d.get("cad_faces", [])),
                    "point_source": list(d.get("point_source", [])),
                }
            )
        except KeyError as exc:
            raise ValueError(
                f"weld_records_frame: record {k} has no field {exc.args[0]!r}"
            ) from None
    columns = [
        "record_id",
        "capture_id",
        "part_id",
        "class",
        "polyline_mm",
        "sigma_mm",
        "bound95_mm",
    ]
    return pd.DataFrame(rows, columns=[*columns, "length_mm", "cad_faces", "point_source"])


def uncertainty_tube(
    polyline_mm: Any, radius_mm: float, *, sections: int = 12
) -> tuple[np.ndarray, np.ndarray]:
    """Surface of the points within ``radius_mm`` of a polyline (a chain of capsules).

    Each segment is a cylinder of the radius and each vertex a sphere, built with
    :mod:`trimesh.creation` and concatenated (not merged by a boolean union, which would
    need a CSG engine; the overlaps are inside the surface and do not change what is
    enclosed). With ``radius_mm = bound95_mm`` this is the region that holds the true
    curve with 95 % confidence (records-v1).

    Parameters
    ----------
    polyline_mm : (n, 3) array_like of float
        Vertices in mm, module frame; n >= 1.
    radius_mm : float
        Tube radius in mm, > 0.
    sections : int
        Facets around each cylinder.

    Returns
    -------
    vertices : (m, 3) float64
        mm, module frame.
    faces : (k, 3) int64
        Triangles, indices into ``vertices``.
    """
    p = np.asarray(polyline_mm, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3 or len(p) == 0 or not np.all(np.isfinite(p)):
        raise ValueError(
            f"uncertainty_tube: polyline_mm must be finite (n, 3) with n >= 1, got shape {p.shape}"
        )
    if not np.isfinite(radius_mm) or radius_mm <= 0:
        raise ValueError(f"uncertainty_tube: radius_mm must be > 0, got {radius_mm}")
    parts = []
    for a, b in zip(p[:-1], p[1:], strict=True):
        if np.linalg.norm(b - a) > 1e-9:
            parts.append(
                trimesh.creation.cylinder(
                    radius=radius_mm, segment=np.stack([a, b]), sections=sections
                )
            )
    for q in p:
        sphere = trimesh.creation.icosphere(subdivisions=1, radius=radius_mm)
        sphere.apply_translation(q)
        parts.append(sphere)
    mesh = trimesh.util.concatenate(parts)
    return np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int64)


def _check_mesh(
    mesh_vertices: Any, mesh_faces: Any, face_names: Sequence[str], triangle_face: Any
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    fn = "weld_3d_figure"
    v = np.asarray(mesh_vertices, dtype=np.float64)
    f = np.asarray(mesh_faces)
    t = np.asarray(triangle_face)
    if v.ndim != 2 or v.shape[1] != 3 or not np.all(np.isfinite(v)):
        raise ValueError(f"{fn}: mesh_vertices must be finite (V, 3) mm, got shape {v.shape}")
    if f.ndim != 2 or f.shape[1] != 3 or f.dtype.kind not in "iu":
        raise ValueError(
            f"{fn}: mesh_faces must be (F, 3) integer vertex indices, got {f.shape} {f.dtype}"
        )
    if f.size and (f.min() < 0 or f.max() >= len(v)):
        raise ValueError(f"{fn}: mesh_faces index a vertex outside 0..{len(v) - 1}")
    if t.shape != (len(f),) or t.dtype.kind not in "iu":
        raise ValueError(
            f"{fn}: triangle_face must hold one integer face index per triangle ({len(f)}), got shape {t.shape}"
        )
    if t.size and (t.min() < 0 or t.max() >= len(face_names)):
        raise ValueError(
            f"{fn}: triangle_face names a face outside 0..{len(face_names) - 1} (face_names)"
        )
    return v, f.astype(np.int64), t.astype(np.int64)


def _vertex_array(value: Any, k: int, record_id: str, column: str, width: int | None) -> np.ndarray:
    try:
        a = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(
            f"weld_3d_figure: records row {k} ({record_id}): {column} is not numeric"
        ) from None
    ok = (a.ndim == 2 and a.shape[1] == width) if width else a.ndim == 1
    if not ok or len(a) == 0:
        want = f"(n, {width})" if width else "(n,)"
        raise ValueError(
            f"weld_3d_figure: records row {k} ({record_id}): {column} must be {want}, got {a.shape}"
        )
    return a


def weld_3d_figure(
    mesh_vertices: Any,
    mesh_faces: Any,
    face_names: Sequence[str],
    triangle_face: Any,
    records: pd.DataFrame,
    *,
    title: str | None = None,
    show_uncertainty: bool = True,
) -> go.Figure:
    """The module's CAD mesh with each defect's 3-D polyline and its 95 % uncertainty tube.

    Parameters
    ----------
    mesh_vertices : (V, 3) array_like of float
        CAD mesh vertices, mm, module frame (archive-v1 ``cad/<cad_id>.ply``).
    mesh_faces : (F, 3) array_like of int
        Triangles, indices into ``mesh_vertices``.
    face_names : sequence of str
        Name of each CAD face (``cad/<cad_id>.json``).
    triangle_face : (F,) array_like of int
        Index into ``face_names`` of each triangle.
    records : DataFrame
        Weld records (see :func:`weld_records_frame`): ``record_id``, ``class``,
        ``polyline_mm`` ((n, 3) mm per row), ``sigma_mm`` (n per row, mm, 1 sigma per
        vertex) and ``bound95_mm`` (mm); ``point_source`` is used in the hover when present.
    title : str, optional
        Figure title.
    show_uncertainty : bool
        Draw the tube of radius ``bound95_mm`` around each polyline.

    Returns
    -------
    plotly.graph_objects.Figure
        One light-grey ``Mesh3d`` per CAD face (``meta`` ``{"role": "cad", "face": name}``,
        the face name on hover, one legend entry for all); per record a ``Scatter3d``
        polyline coloured by class whose vertex hover gives sigma and point source
        (``"polyline"``), and a translucent ``Mesh3d`` tube (``"bound95"``). Equal axis
        scale (``aspectmode="data"``).

    Raises
    ------
    ValueError
        When the mesh arrays do not fit together, a required column is missing, or a
        record's polyline, sigma or bound is malformed.
    """
    v, f, t = _check_mesh(mesh_vertices, mesh_faces, face_names, triangle_face)
    require_columns(records, WELD_RECORD_COLUMNS, function="weld_3d_figure", name="records")
    fig = go.Figure()
    first = True
    for index, name in enumerate(face_names):
        tris = f[t == index]
        if not len(tris):
            continue
        used, local = np.unique(tris, return_inverse=True)
        local = local.reshape(-1, 3)
        xyz = v[used]
        fig.add_trace(
            go.Mesh3d(
                x=xyz[:, 0],
                y=xyz[:, 1],
                z=xyz[:, 2],
                i=local[:, 0],
                j=local[:, 1],
                k=local[:, 2],
                color=_CAD_COLOUR,
                opacity=0.5,
                flatshading=True,
                name="CAD mesh",
                legendgroup="cad",
                showlegend=first,
                hovertemplate=f"CAD face {name}<extra></extra>",
                meta={"role": "cad", "face": str(name)},
            )
        )
        first = False
    shown_class: set[str] = set()
    bound_legend = True
    for k, rec in enumerate(records.to_dict("records")):
        rid = str(rec["record_id"])
        cls = str(rec["class"])
        colour = CLASS_COLOURS.get(cls, _OTHER_CLASS_COLOUR)
        line = _vertex_array(rec["polyline_mm"], k, rid, "polyline_mm", 3)
        if not np.all(np.isfinite(line)):
            raise ValueError(f"weld_3d_figure: records row {k} ({rid}): polyline_mm is not finite")
        sigma = _vertex_array(rec["sigma_mm"], k, rid, "sigma_mm", None)
        if len(sigma) != len(line):
            raise ValueError(
                f"weld_3d_figure: records row {k} ({rid}): {len(sigma)} sigma_mm for {len(line)} vertices"
            )
        bound = float(rec["bound95_mm"]) if rec["bound95_mm"] is not None else float("nan")
        sources = rec.get("point_source")
        sources = (
            list(sources)
            if isinstance(sources, Sequence | np.ndarray) and len(sources) == len(line)
            else [""] * len(line)
        )
        hover = [
            f"{rid} ({cls})<br>vertex {i + 1} of {len(line)}<br>sigma {s:.2f} mm"
            + (f", {src}" if src else "")
            + f"<br>bound95 {bound:.2f} mm"
            for i, (s, src) in enumerate(zip(sigma, sources, strict=True))
        ]
        fig.add_trace(
            go.Scatter3d(
                x=line[:, 0],
                y=line[:, 1],
                z=line[:, 2],
                mode="lines+markers",
                name=cls,
                legendgroup=cls,
                showlegend=cls not in shown_class,
                line={"color": colour, "width": 6},
                marker={
                    "color": colour,
                    "size": np.clip(2.0 + 6.0 * np.nan_to_num(sigma), 2.0, 10.0),
                },
                text=hover,
                hovertemplate="%{text}<br>(%{x:.1f}, %{y:.1f}, %{z:.1f}) mm<extra></extra>",
                meta={"role": "polyline", "record_id": rid},
            )
        )
        shown_class.add(cls)
        if show_uncertainty and np.isfinite(bound) and bound > 0:
            tv, tf = uncertainty_tube(line, bound)
            fig.add_trace(
                go.Mesh3d(
                    x=tv[:, 0],
                    y=tv[:, 1],
                    z=tv[:, 2],
                    i=tf[:, 0],
                    j=tf[:, 1],
                    k=tf[:, 2],
                    color=colour,
                    opacity=0.25,
                    name="95 % bound",
                    legendgroup="bound95",
                    showlegend=bound_legend,
                    hovertemplate=f"{rid}: 95 % bound, radius {bound:.2f} mm<extra></extra>",
                    meta={"role": "bound95", "record_id": rid},
                )
            )
            bound_legend = False
    fig.update_layout(
        title=title,
        template=TEMPLATE,
        font=FONT,
        height=640,
        scene={
            "aspectmode": "data",
            # From in front of the y = 0 face and above, far enough to see a long module whole.
            "camera": {"eye": {"x": 1.1, "y": -2.4, "z": 1.5}},
            "xaxis": {"title": {"text": "x (mm)"}},
            "yaxis": {"title": {"text": "y (mm)"}},
            "zaxis": {"title": {"text": "z (mm)"}},
        },
        margin={"l": 0, "r": 0, "t": 50 if title else 10, "b": 0},
        legend={"itemsizing": "constant"},
    )
    return fig
