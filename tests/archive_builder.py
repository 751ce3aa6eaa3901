"""A tiny, independent archive-v1 writer for tests.

It deliberately shares no code with linesight's simulators or :mod:`inspection.io.writer`
(plain ``json`` and ``cv2.imencode`` only), so that tests of the reader read archives
"written by another tool". Images are tiny (32x24 px by default) and synthetic:

- deflectometry: ``I_n = A + B cos(phi + delta_n)`` with a linear fringe phase along the
  pattern axis (8 px period) and A, B from the paint colour;
- weld: an RGB gradient per camera; a trivial calibration (pinhole, no distortion,
  proper rotations); a box PLY (12 triangles, written by trimesh) with six named faces.

Every file is written plainly (not atomically): tests break archives on purpose with
:meth:`ArchiveBuilder.edit_json`, :func:`write_json` or by overwriting files.

Example::

    b = ArchiveBuilder(tmp_path / "archive").paint_station("paint-01")
    cap = b.paint_capture(day="2026-12-01", n_shifts=7, segments=2)
    b.edit_json(cap / "capture.json", lambda d: d.update(kind="bogus"))
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import trimesh

__all__ = ["ArchiveBuilder", "read_json", "write_json", "write_png", "COLOUR_AB"]

#: Paint colour -> (A, B) as fractions of full scale: ambient + offset, modulation.
COLOUR_AB = {
    "black": (0.30, 0.20),
    "dark blue": (0.32, 0.22),
    "dark silver": (0.40, 0.28),
    "purple": (0.35, 0.24),
    "red": (0.42, 0.30),
    "white": (0.50, 0.40),
}
FRINGE_PERIOD_PX = 8.0
BOX_EXTENTS_MM = (60.0, 40.0, 10.0)
BOX_FACE_NAMES = ["x_max", "x_min", "y_max", "y_min", "top", "bottom"]


def read_json(path: Path) -> Any:
    """Read a JSON file (any top-level value)."""
    return json.loads(Path(path).read_text(encoding="utf-8"))


def write_json(path: Path, obj: Any) -> Path:
    """Write ``obj`` as JSON (``NaN`` allowed, so tests can write invalid numbers)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(obj, indent=1), encoding="utf-8")
    return path


def write_png(path: Path, image: np.ndarray) -> Path:
    """Write a PNG: (H, W) uint8/uint16 grey, or (H, W, 3) uint8 **RGB**."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    img = np.asarray(image)
    if img.ndim == 3:
        img = cv2.cvtColor(img, cv2.COLOR_RGB2BGR)
    ok, buf = cv2.imencode(".png", img)
    assert ok, f"cv2 could not encode {path}"
    path.write_bytes(buf.tobytes())
    return path


def fringe_images(
    size: tuple[int, int],
    shifts: Sequence[float],
    *,
    bit_depth: int = 8,
    colour: str = "black",
    axis: str = "x",
    phase: np.ndarray | None = None,
) -> list[np.ndarray]:
    """Phase-shifted fringe images ``I_n = A + B cos(phi + delta_n)`` (archive-v1).

    Parameters
    ----------
    size : (width, height)
    shifts : sequence of float
        ``delta_n`` in radians.
    phase : ndarray of shape (height, width), optional
        ``phi`` in radians; default a linear ramp along ``axis``, period 8 px.

    Returns
    -------
    list of ndarray of shape (height, width), uint8 or uint16
    """
    w, h = size
    if phase is None:
        yy, xx = np.mgrid[0:h, 0:w].astype(np.float64)
        phase = 2 * np.pi * (xx if axis == "x" else yy) / FRINGE_PERIOD_PX
    a, b = COLOUR_AB.get(colour, (0.4, 0.3))
    full = 2**bit_depth - 1
    dtype = np.uint8 if bit_depth == 8 else np.uint16
    return [
        np.clip(np.rint(full * (a + b * np.cos(phase + d))), 0, full).astype(dtype) for d in shifts
    ]


def box_cad() -> tuple[trimesh.Trimesh, list[int]]:
    """A box (``BOX_EXTENTS_MM``, centred at the origin) and one face index per triangle."""
    mesh = trimesh.creation.box(extents=BOX_EXTENTS_MM)
    normals = np.asarray(mesh.face_normals)
    axis = np.argmax(np.abs(normals), axis=1)
    sign = np.sign(normals[np.arange(len(normals)), axis])
    # x_max, x_min, y_max, y_min, top (z max), bottom (z min)
    triangle_face = [int(2 * ax + (0 if s > 0 else 1)) for ax, s in zip(axis, sign, strict=True)]
    return mesh, triangle_face


def rotation_x(angle: float) -> list[list[float]]:
    c, s = math.cos(angle), math.sin(angle)
    return [[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]]


class ArchiveBuilder:
    """Build a minimal valid archive-v1 archive, one file at a time.

    Parameters
    ----------
    root : Path
        The archive folder; created with its ``archive.json``.

    Attributes
    ----------
    root : Path
    captures : list of Path
        Every capture folder built, in build order.
    """

    def __init__(self, root: Path) -> None:
        self.root = Path(root)
        self.root.mkdir(parents=True, exist_ok=True)
        write_json(self.root / "archive.json", {"format": "linesight-archive", "version": 1})
        self.captures: list[Path] = []
        #: capture.json contents of captures built with ``complete=False``, by folder
        self.pending: dict[Path, dict[str, Any]] = {}
        self._stations: dict[str, dict[str, Any]] = {}
        self._count = 0

    # ------------------------------------------------------------------ stations
    def paint_station(self, station_id: str = "paint-01", *, line: str = "L1") -> ArchiveBuilder:
        """Write ``stations/<station_id>/station.json`` of a deflectometry station."""
        write_json(
            self.station_dir(station_id) / "station.json",
            {"station_id": station_id, "kind": "deflectometry", "line": line},
        )
        self._stations[station_id] = {"kind": "deflectometry"}
        return self

    def weld_station(
        self,
        station_id: str = "weld-01",
        *,
        cameras: Sequence[str] = ("top", "edge"),
        image_size: tuple[int, int] | dict[str, tuple[int, int]] = (32, 24),
        calibration_id: str | None = None,
        cad_id: str = "box-v1",
        line: str = "L2",
    ) -> ArchiveBuilder:
        """Write a dual-view weld station: station.json, one calibration, one CAD model."""
        calibration_id = calibration_id or f"{station_id}-2026-11-30"
        write_json(
            self.station_dir(station_id) / "station.json",
            {
                "station_id": station_id,
                "kind": "dual_view_weld",
                "line": line,
                "cameras": list(cameras),
            },
        )
        sizes = image_size if isinstance(image_size, dict) else dict.fromkeys(cameras, image_size)
        self._stations[station_id] = {
            "kind": "dual_view_weld",
            "cameras": list(cameras),
            "sizes": {c: tuple(sizes[c]) for c in cameras},
            "calibration_id": calibration_id,
            "cad_id": cad_id,
        }
        self.weld_calibration(station_id, calibration_id)
        self.weld_cad(station_id, cad_id)
        return self

    def weld_calibration(self, station_id: str, calibration_id: str) -> Path:
        """Write ``calibration/<calibration_id>.json``: pinhole cameras, no distortion."""
        st = self._stations[station_id]
        cams = {}
        for i, camera in enumerate(st["cameras"]):
            w, h = st["sizes"][camera]
            cams[camera] = {
                "image_size": [w, h],
                "K": [[40.0, 0.0, (w - 1) / 2], [0.0, 40.0, (h - 1) / 2], [0.0, 0.0, 1.0]],
                "dist": [0.0, 0.0, 0.0, 0.0, 0.0],
                "R": rotation_x(math.pi if i == 0 else math.pi / 2),
                "t": [0.0, 0.0, 300.0],
            }
        sigma = {c: {"f": 3.0, "c": 1.0, "rvec": 0.0005, "t_mm": 0.2} for c in st["cameras"]}
        return write_json(
            self.station_dir(station_id) / "calibration" / f"{calibration_id}.json",
            {
                "schema": "linesight.calibration/1",
                "calibration_id": calibration_id,
                "station_id": station_id,
                "valid_from": "2026-11-30T06:00:00Z",
                "cameras": cams,
                "uncertainty": {"pixel_sigma": 0.5, "camera_sigma": sigma},
            },
        )

    def weld_cad(self, station_id: str, cad_id: str) -> Path:
        """Write ``cad/<cad_id>.ply`` (a box, via trimesh) and ``cad/<cad_id>.json``."""
        mesh, triangle_face = box_cad()
        folder = self.station_dir(station_id) / "cad"
        folder.mkdir(parents=True, exist_ok=True)
        (folder / f"{cad_id}.ply").write_bytes(mesh.export(file_type="ply"))
        z = BOX_EXTENTS_MM[2] / 2
        return write_json(
            folder / f"{cad_id}.json",
            {
                "schema": "linesight.cad/1",
                "cad_id": cad_id,
                "face_names": BOX_FACE_NAMES,
                "triangle_face": triangle_face,
                "weld_seams": [
                    {
                        "seam_id": "S1",
                        "polyline_mm": [[-20.0, 0.0, z], [20.0, 0.0, z]],
                        "width_mm": 4.0,
                    }
                ],
            },
        )

    def dots(
        self,
        station_id: str,
        calibration_id: str | None = None,
        *,
        n: int = 2,
        rows: int = 4,
        cols: int = 5,
        spacing_mm: float = 10.0,
    ) -> Path:
        """Write ``calibration/<id>/dots/``: ``target.json`` and ``n`` grey images per camera."""
        st = self._stations[station_id]
        calibration_id = calibration_id or st["calibration_id"]
        folder = self.station_dir(station_id) / "calibration" / calibration_id / "dots"
        write_json(
            folder / "target.json",
            {"rows": rows, "cols": cols, "spacing_mm": spacing_mm, "symmetric": True},
        )
        for camera in st["cameras"]:
            w, h = st["sizes"][camera]
            for k in range(n):
                img = np.full((h, w), 255, np.uint8)
                for r in range(rows):
                    for c in range(cols):
                        x = int((c + 1) * w / (cols + 1)) + k
                        y = int((r + 1) * h / (rows + 1))
                        cv2.circle(img, (x, y), 1, 0, -1)
                write_png(folder / f"{camera}_{k}.png", img)
        return folder

    # ------------------------------------------------------------------ captures
    def paint_capture(
        self,
        capture_id: str | None = None,
        *,
        station_id: str | None = None,
        day: str = "2026-12-01",
        time: str = "08:15:02",
        part_id: str | None = None,
        n_shifts: int = 7,
        shifts: Sequence[float] | None = None,
        segments: int = 2,
        size: tuple[int, int] = (32, 24),
        bit_depth: int = 8,
        colour: str = "black",
        axis: str = "x",
        phase: np.ndarray | None = None,
        complete: bool = True,
    ) -> Path:
        """Write one deflectometry capture; returns its folder.

        ``shifts`` default to ``n_shifts`` equal steps over one period. Segment k
        (1-based) has images ``segKK/pN.png``. ``complete=False`` leaves out
        ``capture.json`` (an incomplete capture).
        """
        station_id = station_id or self._default_station("deflectometry")
        n = self._next()
        hhmmss = time.replace(":", "")
        capture_id = capture_id or f"BMP-{n:06d}-{hhmmss}"
        part_id = part_id or f"BMP-{n:06d}"
        if shifts is None:
            shifts = [round(2 * math.pi * i / n_shifts, 6) for i in range(n_shifts)]
        folder = self.capture_dir(day, station_id, capture_id)
        seg_json = []
        for k in range(1, segments + 1):
            names = [f"seg{k:02d}/p{i + 1}.png" for i in range(len(shifts))]
            images = fringe_images(
                size, shifts, bit_depth=bit_depth, colour=colour, axis=axis, phase=phase
            )
            for name, img in zip(names, images, strict=True):
                write_png(folder / name, img)
            seg_json.append(
                {
                    "segment": k,
                    "images": names,
                    "pixel_to_part_mm": [[0.12, 0.0, 100.0 * (k - 1)], [0.0, 0.12, 0.0]],
                }
            )
        meta = {
            "schema": "linesight.capture/1",
            "kind": "deflectometry",
            "capture_id": capture_id,
            "part_id": part_id,
            "station_id": station_id,
            "captured_at": f"{day}T{time}Z",
            "part": {"family": "bumper", "model": "SUV-front", "colour": colour},
            "pattern": {"axis": axis, "phase_shifts_rad": list(shifts)},
            "segments": seg_json,
        }
        return self._finish(folder, meta, complete)

    def weld_capture(
        self,
        capture_id: str | None = None,
        *,
        station_id: str | None = None,
        day: str = "2026-12-01",
        time: str = "10:12:33",
        part_id: str | None = None,
        calibration_id: str | None = None,
        cad_id: str | None = None,
        complete: bool = True,
    ) -> Path:
        """Write one dual-view weld capture (``<camera>.png`` per camera); returns its folder."""
        station_id = station_id or self._default_station("dual_view_weld")
        st = self._stations[station_id]
        n = self._next()
        capture_id = capture_id or f"MOD-{n:06d}-{time.replace(':', '')}"
        part_id = part_id or f"MOD-{n:06d}"
        folder = self.capture_dir(day, station_id, capture_id)
        views = []
        for i, camera in enumerate(st["cameras"]):
            w, h = st["sizes"][camera]
            yy, xx = np.mgrid[0:h, 0:w]
            img = np.stack(
                [
                    (xx * 255 // max(w - 1, 1)),
                    (yy * 255 // max(h - 1, 1)),
                    np.full_like(xx, 60 * i),
                ],
                axis=-1,
            ).astype(np.uint8)
            write_png(folder / f"{camera}.png", img)
            views.append({"camera": camera, "image": f"{camera}.png"})
        meta = {
            "schema": "linesight.capture/1",
            "kind": "dual_view_weld",
            "capture_id": capture_id,
            "part_id": part_id,
            "station_id": station_id,
            "captured_at": f"{day}T{time}Z",
            "part": {"family": "battery_module", "model": "M12", "cad_id": cad_id or st["cad_id"]},
            "calibration_id": calibration_id or st["calibration_id"],
            "views": views,
        }
        return self._finish(folder, meta, complete)

    def complete(self, folder: Path) -> Path:
        """Write the ``capture.json`` of a capture built with ``complete=False``."""
        return write_json(Path(folder) / "capture.json", self.pending.pop(Path(folder)))

    # ------------------------------------------------------------------ labels
    def paint_labels(self, capture: Path, defects: list[dict[str, Any]] | None = None) -> Path:
        """Write ``labels.json`` for a paint capture folder; default: one fish eye in segment 1."""
        meta = read_json(Path(capture) / "capture.json")
        if defects is None:
            defects = [
                {
                    "defect_id": "d1",
                    "type": "fisheye",
                    "part_uv_mm": [1.9, 1.4],
                    "size_mm": 0.5,
                    "seen_in": [
                        {"segment": 1, "centroid_px": [16.0, 12.0], "bbox_px": [14, 10, 18, 14]}
                    ],
                }
            ]
        folder = self.label_dir(Path(capture))
        return write_json(
            folder / "labels.json",
            {"schema": "linesight.labels/1", "capture_id": meta["capture_id"], "defects": defects},
        )

    def weld_labels(
        self,
        capture: Path,
        defects: list[dict[str, Any]] | None = None,
        *,
        masks: bool = True,
    ) -> Path:
        """Write ``labels.json`` (+ ``<camera>_mask.png`` with values 0/1/2) for a weld capture."""
        capture = Path(capture)
        meta = read_json(capture / "capture.json")
        st = self._stations[meta["station_id"]]
        folder = self.label_dir(capture)
        mask_names = {}
        if masks:
            for camera in st["cameras"]:
                w, h = st["sizes"][camera]
                mask = np.zeros((h, w), np.uint8)
                cv2.line(mask, (2, 2), (w // 2, h // 2), 1, 1)
                cv2.line(mask, (w - 6, h - 4), (w - 2, h - 4), 2, 1)
                write_png(folder / f"{camera}_mask.png", mask)
                mask_names[camera] = f"{camera}_mask.png"
        if defects is None:
            z = BOX_EXTENTS_MM[2] / 2
            defects = [
                {
                    "defect_id": "d1",
                    "class": "scratch",
                    "polyline_mm": [[-5.0, 2.0, z], [5.0, 2.0, z]],
                    "cad_faces": ["top"],
                }
            ]
        return write_json(
            folder / "labels.json",
            {
                "schema": "linesight.labels/1",
                "capture_id": meta["capture_id"],
                "masks": mask_names,
                "defects": defects,
            },
        )

    # ------------------------------------------------------------------ breaking things
    def edit_json(self, path: Path, edit: Callable[[Any], object]) -> Path:
        """Load a JSON file, let ``edit`` change it in place (its return value is ignored),
        write it back. To replace a file's whole content use :func:`write_json`."""
        data = read_json(path)
        edit(data)
        return write_json(path, data)

    # ------------------------------------------------------------------ paths
    def station_dir(self, station_id: str) -> Path:
        return self.root / "stations" / station_id

    def capture_dir(self, day: str, station_id: str, capture_id: str) -> Path:
        return self.root / "captures" / day / station_id / capture_id

    def label_dir(self, capture: Path) -> Path:
        """The ``labels/`` folder mirroring a capture folder."""
        rel = Path(capture).relative_to(self.root / "captures")
        return self.root / "labels" / rel

    # ------------------------------------------------------------------ internals
    def _default_station(self, kind: str) -> str:
        ids = [sid for sid, st in self._stations.items() if st["kind"] == kind]
        if ids:
            return ids[-1]
        if kind == "deflectometry":
            self.paint_station()
            return "paint-01"
        self.weld_station()
        return "weld-01"

    def _next(self) -> int:
        self._count += 1
        return self._count

    def _finish(self, folder: Path, meta: dict[str, Any], complete: bool) -> Path:
        folder.mkdir(parents=True, exist_ok=True)
        if complete:
            write_json(folder / "capture.json", meta)  # written last, as archive-v1 asks
        else:
            self.pending[folder] = meta
        self.captures.append(folder)
        return folder
