"""Reading and validating capture archives (``shared/spec/archive-v1.md``).

This module is the one place where linesight reads an archive. It finds captures, checks
everything archive-v1 promises about them, and hands out validated :class:`Capture`
objects whose images are decoded only when asked for. Whatever is wrong with one capture
is a :class:`CaptureInputError` whose message names the file and the problem; the scan
turns it into a :class:`CaptureProblem` (one line of records-v1 ``errors.jsonl``) and goes
on with the rest of the archive.

Typical use::

    archive = Archive(Path("data/archive"))
    for item in archive.scan(days=["2026-12-01"]):
        if isinstance(item, CaptureProblem):
            errors.append(item.to_json())
            continue
        for seg in item.segments:
            stack = item.segment_images(seg)  # list of (H, W) uint8 | uint16, one per shift

What is checked where:

- :meth:`Archive.open_capture` reads ``capture.json``, the station, calibration and CAD
  files and (with ``check_images``) every image's PNG header: existence, signature,
  truncation, channel count, bit depth and size. It never decodes pixel data.
- :meth:`Capture.segment_images` and :meth:`Capture.view_image` decode; corrupt pixel
  data surfaces there, as :class:`CaptureInputError` too.

Nothing here reads ``labels/`` except :meth:`Archive.labels` and :meth:`Archive.label_mask`
(archive-v1: inspection must not read ground truth except in an explicit oracle mode;
the caller decides when to call them).

The choices made where archive-v1 is silent are listed in ``docs/archive.md``.
"""

from __future__ import annotations

import os
import re
import stat
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from datetime import date, datetime
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np
import trimesh

# Re-exported: the reader's limits stay importable from here.
from inspection.io._archive_checks import MAX_JSON_BYTES as MAX_JSON_BYTES
from inspection.io._archive_checks import ROTATION_TOLERANCE as ROTATION_TOLERANCE
from inspection.io._archive_checks import SHIFT_TOLERANCE_RAD as SHIFT_TOLERANCE_RAD
from inspection.io._archive_checks import (
    ArchiveError,
    CaptureInputError,
    _check_camera_matrix,
    _check_phase_shifts,
    _check_rotation,
    _check_schema,
    _describe,
    _header,
    _inside,
    _is_regular_map,
    _paint_stack_size,
    _parse_capture,
    _PathResolver,
    _plain_name,
    _read_json_object,
    _read_ply,
    _validate,
)
from inspection.io.images import ImageError, read_png
from inspection.io.models import (
    CAD_SCHEMA,
    CALIBRATION_SCHEMA,
    LABELS_SCHEMA,
    ArchiveInfo,
    CadInfo,
    Calibration,
    DotTarget,
    PaintCapture,
    PaintLabels,
    Station,
    WeldCapture,
    WeldLabels,
)

__all__ = [
    "Archive",
    "ArchiveError",
    "CadModel",
    "Capture",
    "CaptureInputError",
    "CaptureProblem",
    "CaptureRef",
    "INCOMPLETE_CAPTURE",
]

#: The reason given for a capture folder that has no ``capture.json`` (yet).
INCOMPLETE_CAPTURE = "incomplete capture: no capture.json"

_LABEL_MODELS: dict[str, type[PaintLabels] | type[WeldLabels]] = {
    "deflectometry": PaintLabels,
    "dual_view_weld": WeldLabels,
}
_DOT_IMAGE = re.compile(r"^(?P<camera>.+)_(?P<k>\d+)\.png$")


@dataclass(frozen=True)
class CaptureProblem:
    """One capture that could not be read: one line of records-v1 ``errors.jsonl``.

    Attributes
    ----------
    capture_id : str
        The capture folder's name (archive-v1 makes it the capture id; it is also what
        records-v1 asks for when ``capture.json`` cannot be read).
    path : str
        The capture folder relative to the archive root, POSIX separators
        (``captures/2026-12-01/paint-01/BMP-000123-081502``).
    error : str
        The specific reason; it names the file and the problem.
    """

    capture_id: str
    path: str
    error: str

    def to_json(self) -> dict[str, str]:
        """The ``errors.jsonl`` object: ``{"capture_id", "path", "error"}``."""
        return {"capture_id": self.capture_id, "path": self.path, "error": self.error}


@dataclass(frozen=True)
class CaptureRef:
    """Where one capture folder is: ``captures/<day>/<station_id>/<capture_id>/``.

    Attributes
    ----------
    day, station_id, capture_id : str
        The three folder names (the capture id is the folder's name).
    folder : Path
        Absolute path of the capture folder.
    path : str
        The folder relative to the archive root, POSIX separators.
    """

    day: str
    station_id: str
    capture_id: str
    folder: Path
    path: str


@dataclass(frozen=True, eq=False)
class CadModel:
    """A station's CAD model: the PLY mesh and its ``cad/<cad_id>.json``.

    Attributes
    ----------
    info : CadInfo
        The parsed ``cad/<cad_id>.json`` (face names, weld seams).
    vertices : ndarray of shape (n, 3), float64
        Mesh vertices in mm, module frame. Read-only.
    faces : ndarray of shape (m, 3), int64
        Vertex indices of each triangle, in the PLY's order. Read-only.
    triangle_face : ndarray of shape (m,), int32
        Index into :attr:`face_names` of the CAD face each triangle belongs to. Read-only.
    """

    info: CadInfo
    vertices: np.ndarray
    faces: np.ndarray
    triangle_face: np.ndarray

    @property
    def cad_id(self) -> str:
        return self.info.cad_id

    @property
    def face_names(self) -> list[str]:
        """Names of the CAD faces; ``face_names[triangle_face[i]]`` is triangle i's face."""
        return self.info.face_names

    @cached_property
    def _mesh(self) -> trimesh.Trimesh:
        return trimesh.Trimesh(
            vertices=self.vertices, faces=self.faces, process=False, validate=False
        )

    def to_trimesh(self) -> trimesh.Trimesh:
        """The mesh as a :class:`trimesh.Trimesh` (built once, ``process=False``: triangle
        order is the PLY's). The object is shared between callers: copy it before changing it."""
        return self._mesh


class Capture:
    """A complete, validated capture. Images are decoded only when asked for.

    Made by :meth:`Archive.open_capture`; holds no reference to the archive, so it can be
    sent to worker processes.

    Attributes
    ----------
    ref : CaptureRef
        Where the capture folder is.
    meta : PaintCapture or WeldCapture
        The parsed ``capture.json``.
    station : Station
        The parsed ``station.json`` of its station.
    """

    def __init__(
        self,
        ref: CaptureRef,
        meta: PaintCapture | WeldCapture,
        station: Station,
        image_paths: dict[Any, list[tuple[str, str]]],
        image_sizes: dict[Any, tuple[int, int]],
        calibration: Calibration | None = None,
        cad: CadModel | None = None,
    ) -> None:
        self.ref = ref
        self.meta = meta
        self.station = station
        # segment number (paint) or camera name (weld) -> [(absolute path, name relative
        # to the capture folder)], in capture.json order
        self._paths = image_paths
        self._sizes = dict(image_sizes)
        self._calibration = calibration
        self._cad = cad

    def __repr__(self) -> str:
        return f"Capture({self.kind!r}, {self.ref.path!r})"

    # ------------------------------------------------------------------ identity
    @property
    def kind(self) -> str:
        """``"deflectometry"`` or ``"dual_view_weld"``."""
        return self.meta.kind

    @property
    def capture_id(self) -> str:
        return self.meta.capture_id

    @property
    def part_id(self) -> str:
        return self.meta.part_id

    @property
    def station_id(self) -> str:
        return self.meta.station_id

    @property
    def day(self) -> str:
        """The daily partition, ``YYYY-MM-DD`` (the UTC date of ``captured_at``)."""
        return self.ref.day

    @property
    def captured_at(self) -> datetime:
        """When the capture was taken, time-zone aware, UTC."""
        return self.meta.captured_at

    # ------------------------------------------------------------------ paint
    @property
    def segments(self) -> list[int]:
        """Segment numbers of a deflectometry capture, in ``capture.json`` order."""
        self._require("deflectometry", "segments")
        return [seg.segment for seg in self.meta.segments]

    def _segment_paths(self, segment: int) -> list[tuple[str, str]]:
        self._require("deflectometry", "segment images")
        try:
            return self._paths[segment]
        except KeyError:
            raise KeyError(
                f"capture {self.capture_id} has no segment {segment!r}; "
                f"segments: {', '.join(map(str, self.segments))}"
            ) from None

    def segment_size(self, segment: int) -> tuple[int, int]:
        """``(width, height)`` in pixels of the images of one segment, from the PNG headers.

        Raises
        ------
        KeyError
            No such segment number in this capture.
        CaptureInputError
            The headers cannot be read or disagree (only possible when the capture was
            opened with ``check_images=False``).
        """
        paths = self._segment_paths(segment)
        if segment not in self._sizes:
            headers = [_header(path, name) for path, name in paths]
            self._sizes[segment] = _paint_stack_size(headers, [n for _, n in paths])
        return self._sizes[segment]

    def segment_images(self, segment: int) -> list[np.ndarray]:
        """Decode the phase-shifted images of one segment.

        Parameters
        ----------
        segment : int
            The segment number as written in ``capture.json`` (``"segment": 1``), not a
            list index.

        Returns
        -------
        list of ndarray of shape (H, W), uint8 or uint16
            One image per phase shift, in ``pattern.phase_shifts_rad`` order; image n
            records ``I_n = A + B cos(phi + delta_n)``. All share one shape and dtype.

        Raises
        ------
        KeyError
            No such segment number in this capture.
        CaptureInputError
            An image is missing, not a PNG, truncated, of the wrong size or channel
            count, or its data cannot be decoded.
        """
        paths = self._segment_paths(segment)
        size = self.segment_size(segment)
        images = []
        for path, name in paths:
            try:
                img = read_png(path, channels=1, size=size, bit_depths=(8, 16), name=name)
            except ImageError as exc:
                raise CaptureInputError(str(exc)) from None
            if images and img.dtype != images[0].dtype:
                raise CaptureInputError(
                    f"{name}: {img.dtype.itemsize * 8}-bit, but {paths[0][1]} is "
                    f"{images[0].dtype.itemsize * 8}-bit; one segment has one bit depth"
                )
            images.append(img)
        return images

    # ------------------------------------------------------------------ weld
    @property
    def cameras(self) -> list[str]:
        """Camera names of a dual-view weld capture, in ``views`` order."""
        self._require("dual_view_weld", "cameras")
        return [view.camera for view in self.meta.views]

    def view_image(self, camera: str) -> np.ndarray:
        """Decode the raw (distorted) frame of one camera.

        Returns
        -------
        ndarray of shape (H, W, 3), uint8
            RGB, at the calibration's ``image_size`` of that camera.

        Raises
        ------
        KeyError
            The capture has no view of this camera.
        CaptureInputError
            The image is missing, not a PNG, truncated, not 8-bit RGB, of the wrong
            size, or its data cannot be decoded.
        """
        self._require("dual_view_weld", "view images")
        if camera not in self._paths:
            raise KeyError(
                f"capture {self.capture_id} has no view of camera {camera!r}; "
                f"cameras: {', '.join(self.cameras)}"
            )
        ((path, name),) = self._paths[camera]
        size = tuple(self.calibration.cameras[camera].image_size)
        try:
            return read_png(path, channels=3, size=size, bit_depths=(8,), name=name)
        except ImageError as exc:
            raise CaptureInputError(str(exc)) from None

    @property
    def calibration(self) -> Calibration:
        """The station calibration named by ``calibration_id`` (dual-view weld only)."""
        self._require("dual_view_weld", "a calibration")
        assert self._calibration is not None
        return self._calibration

    @property
    def cad(self) -> CadModel:
        """The CAD model named by ``part.cad_id`` (dual-view weld only)."""
        self._require("dual_view_weld", "a CAD model")
        assert self._cad is not None
        return self._cad

    def _require(self, kind: str, what: str) -> None:
        if self.kind != kind:
            raise AttributeError(
                f"capture {self.capture_id} is a {self.kind} capture; only {kind} captures have {what}"
            )


class Archive:
    """An archive-v1 capture archive on disk.

    Parameters
    ----------
    root : Path
        The archive folder (the one holding ``archive.json``).

    Attributes
    ----------
    root : Path
        Absolute archive folder.
    info : ArchiveInfo
        The parsed ``archive.json``.
    stations : dict of str to Station
        The valid stations, by station id. Stations whose ``station.json`` is missing or
        invalid are absent here and listed in :attr:`station_problems`; their captures
        fail :meth:`open_capture` with that reason.
    station_problems : dict of str to str
        Station folder name -> why its ``station.json`` cannot be used.

    Raises
    ------
    ArchiveError
        No such folder, or ``archive.json`` missing or invalid.
    """

    def __init__(self, root: Path) -> None:
        root = Path(root)
        if not _exists(root):
            raise ArchiveError(f"{root}: no such archive folder")
        if not _is_dir(root):
            raise ArchiveError(
                f"{root}: is not a folder (an archive is a folder with archive.json)"
            )
        self.root = root.resolve()
        info_path = self.root / "archive.json"
        if not _exists(info_path):
            raise ArchiveError(f"{root}: no archive.json, so this is not a linesight archive")
        try:
            data = _read_json_object(info_path, "archive.json")
            if data.get("format") != "linesight-archive":
                raise CaptureInputError(
                    f"archive.json: format is {data.get('format')!r}, expected 'linesight-archive'"
                )
            if data.get("version") != 1:
                raise CaptureInputError(
                    f"archive.json: version {data.get('version')!r} is not supported "
                    "(this reader reads archive version 1)"
                )
            self.info = _validate(ArchiveInfo, data, "archive.json")
        except CaptureInputError as exc:
            raise ArchiveError(f"{root}: {exc}") from None
        self.stations: dict[str, Station] = {}
        self.station_problems: dict[str, str] = {}
        self._load_stations()
        self._calibrations: dict[tuple[str, str], Calibration | CaptureInputError] = {}
        self._cads: dict[tuple[str, str], CadModel | CaptureInputError] = {}

    def __repr__(self) -> str:
        return f"Archive({str(self.root)!r})"

    # ------------------------------------------------------------------ stations
    def _load_stations(self) -> None:
        for entry in _subfolders(self.root / "stations"):
            sid = entry.name
            name = f"stations/{sid}/station.json"
            try:
                path = Path(entry.path) / "station.json"
                if not _exists(path):
                    raise CaptureInputError(f"{name}: is missing")
                station = _validate(Station, _read_json_object(path, name), name)
                if station.station_id != sid:
                    raise CaptureInputError(
                        f"{name}: station_id {station.station_id!r} differs from its folder {sid!r}"
                    )
            except CaptureInputError as exc:
                self.station_problems[sid] = str(exc)
            else:
                self.stations[sid] = station

    def _station(self, station_id: str) -> Station:
        if station_id in self.stations:
            return self.stations[station_id]
        if station_id in self.station_problems:
            raise CaptureInputError(self.station_problems[station_id])
        raise CaptureInputError(
            f"stations/{station_id}/station.json: is missing (no such station in the archive)"
        )

    # ------------------------------------------------------------------ listing
    def days(self) -> list[str]:
        """The day folders under ``captures/``, sorted (normally ``YYYY-MM-DD``)."""
        return [e.name for e in _subfolders(self.root / "captures")]

    def capture_refs(
        self,
        days: Iterable[str | date] | str | date | None = None,
        stations: Iterable[str] | str | None = None,
    ) -> Iterator[CaptureRef]:
        """Every capture folder, complete or not, sorted by day, station, folder name.

        Parameters
        ----------
        days : iterable of str or date, optional
            Only these day folders (``"2026-12-01"``); all when omitted.
        stations : iterable of str, optional
            Only these station folders; all when omitted.

        Hidden entries (names starting with ``.``), ``*.tmp`` entries and plain files are
        skipped.
        """
        day_filter = _selection(days)
        station_filter = _selection(stations)
        for day_entry in _subfolders(self.root / "captures"):
            day = day_entry.name
            if day_filter is not None and day not in day_filter:
                continue
            for st_entry in _subfolders(Path(day_entry.path)):
                sid = st_entry.name
                if station_filter is not None and sid not in station_filter:
                    continue
                for cap_entry in _subfolders(Path(st_entry.path)):
                    yield CaptureRef(
                        day=day,
                        station_id=sid,
                        capture_id=cap_entry.name,
                        folder=Path(cap_entry.path),
                        path=f"captures/{day}/{sid}/{cap_entry.name}",
                    )

    def scan(
        self,
        days: Iterable[str | date] | str | date | None = None,
        stations: Iterable[str] | str | None = None,
        *,
        check_images: bool = True,
    ) -> Iterator[Capture | CaptureProblem]:
        """Open every capture folder: a :class:`Capture` for each valid one, a
        :class:`CaptureProblem` for each incomplete or invalid one, in
        :meth:`capture_refs` order.

        A capture id met a second time in the same scan (archive-v1: ids are unique in
        the archive) is a problem for every folder after the first.
        """
        seen: dict[str, str] = {}
        for ref in self.capture_refs(days, stations):
            try:
                capture = self.open_capture(ref, check_images=check_images)
                if capture.capture_id in seen:
                    raise CaptureInputError(
                        f"capture.json: capture_id {capture.capture_id!r} is not unique: "
                        f"{seen[capture.capture_id]} has it too"
                    )
                seen[capture.capture_id] = ref.path
            except CaptureInputError as exc:
                yield CaptureProblem(capture_id=ref.capture_id, path=ref.path, error=str(exc))
            else:
                yield capture

    # ------------------------------------------------------------------ one capture
    def open_capture(self, ref: CaptureRef, *, check_images: bool = True) -> Capture:
        """Read and validate one capture.

        Parameters
        ----------
        ref : CaptureRef
            From :meth:`capture_refs`.
        check_images : bool
            Also read every image's PNG header (missing, not a PNG, truncated, channel
            count, bit depth, size). Pixel data is never decoded here.

        Raises
        ------
        CaptureInputError
            Anything that keeps the capture from being inspected; the message names the
            file (relative to the capture folder, or to the archive root for station
            files) and the problem.
        """
        folder = Path(ref.folder)
        try:
            real_folder = os.path.realpath(folder)
        except (OSError, ValueError) as exc:
            raise CaptureInputError(f"capture folder cannot be resolved ({exc})") from None
        meta_path = folder / "capture.json"
        try:
            meta_stat = os.lstat(meta_path)
        except FileNotFoundError:
            raise CaptureInputError(INCOMPLETE_CAPTURE) from None
        except OSError as exc:
            raise CaptureInputError(
                f"capture.json: cannot be read ({exc.strerror or exc})"
            ) from None
        if stat.S_ISLNK(meta_stat.st_mode):
            _inside(real_folder, meta_path, "capture.json")
        meta = _parse_capture(_read_json_object(meta_path, "capture.json"))

        if meta.capture_id != ref.capture_id:
            raise CaptureInputError(
                f"capture.json: capture_id {meta.capture_id!r} differs from its folder name "
                f"{ref.capture_id!r}"
            )
        if meta.station_id != ref.station_id:
            raise CaptureInputError(
                f"capture.json: station_id {meta.station_id!r} differs from its station "
                f"folder {ref.station_id!r}"
            )
        if not meta.part_id.strip():
            raise CaptureInputError("capture.json: part_id is empty")
        utc_day = meta.captured_at.date().isoformat()
        if utc_day != ref.day:
            raise CaptureInputError(
                f"capture.json: captured_at {meta.captured_at:%Y-%m-%dT%H:%M:%SZ} is on UTC "
                f"day {utc_day}, but the capture is in day folder {ref.day!r}"
            )
        station = self._station(ref.station_id)
        if station.kind != meta.kind:
            raise CaptureInputError(
                f"capture.json: kind {meta.kind!r}, but station {station.station_id} is a "
                f"{station.kind!r} station (stations/{station.station_id}/station.json)"
            )
        if isinstance(meta, PaintCapture):
            return self._open_paint(ref, meta, station, real_folder, check_images)
        return self._open_weld(ref, meta, station, real_folder, check_images)

    def _open_paint(
        self,
        ref: CaptureRef,
        meta: PaintCapture,
        station: Station,
        real_folder: str,
        check_images: bool,
    ) -> Capture:
        _check_phase_shifts(meta.pattern.phase_shifts_rad)
        resolver = _PathResolver(real_folder)
        paths: dict[int, list[tuple[str, str]]] = {}
        for i, seg in enumerate(meta.segments):
            if not _is_regular_map(np.asarray(seg.pixel_to_part_mm, dtype=np.float64)):
                raise CaptureInputError(
                    f"capture.json: segments[{i}].pixel_to_part_mm: the 2x2 linear part is "
                    "singular; pixels must map onto a surface area"
                )
            paths[seg.segment] = [(resolver.resolve(rel), rel) for rel in seg.images]
        sizes: dict[int, tuple[int, int]] = {}
        if check_images:
            first: tuple[tuple[int, int], str] | None = None
            for segment, seg_paths in paths.items():
                headers = [_header(p, n) for p, n in seg_paths]
                size = _paint_stack_size(headers, [n for _, n in seg_paths])
                if first is None:
                    first = (size, seg_paths[0][1])
                elif size != first[0]:
                    raise CaptureInputError(
                        f"{seg_paths[0][1]}: size {size[0]}x{size[1]}, but {first[1]} is "
                        f"{first[0][0]}x{first[0][1]}; all images of a capture share one size"
                    )
                sizes[segment] = size
        return Capture(ref, meta, station, paths, sizes)

    def _open_weld(
        self,
        ref: CaptureRef,
        meta: WeldCapture,
        station: Station,
        real_folder: str,
        check_images: bool,
    ) -> Capture:
        cal_id = _plain_name(meta.calibration_id, "capture.json: calibration_id")
        cad_id = _plain_name(meta.part.cad_id or "", "capture.json: part.cad_id")
        calibration = self.calibration(ref.station_id, cal_id)
        cad = self.cad(ref.station_id, cad_id)
        resolver = _PathResolver(real_folder)
        paths: dict[str, list[tuple[str, str]]] = {}
        for view in meta.views:
            if station.cameras is not None and view.camera not in station.cameras:
                raise CaptureInputError(
                    f"capture.json: view camera {view.camera!r} is not a camera of station "
                    f"{station.station_id} (station.json cameras: {', '.join(station.cameras)})"
                )
            if view.camera not in calibration.cameras:
                raise CaptureInputError(
                    f"capture.json: view camera {view.camera!r} is not in calibration "
                    f"{cal_id} (cameras: {', '.join(sorted(calibration.cameras))})"
                )
            paths[view.camera] = [(resolver.resolve(view.image), view.image)]
        if check_images:
            for camera, ((path, name),) in paths.items():
                hdr = _header(path, name)
                want = tuple(calibration.cameras[camera].image_size)
                if hdr.channels != 3 or hdr.bit_depth != 8:
                    raise CaptureInputError(f"{name}: {_describe(hdr)}; weld images are 8-bit RGB")
                if (hdr.width, hdr.height) != want:
                    raise CaptureInputError(
                        f"{name}: size {hdr.width}x{hdr.height}, but calibration {cal_id} "
                        f"gives camera {camera!r} image_size {want[0]}x{want[1]}"
                    )
        return Capture(ref, meta, station, paths, {}, calibration=calibration, cad=cad)

    # ------------------------------------------------------------------ station files
    def calibration(self, station_id: str, calibration_id: str) -> Calibration:
        """``stations/<station_id>/calibration/<calibration_id>.json``, validated, cached.

        Beyond the model (3x3 ``K`` and ``R``, 3 ``t``, 5 ``dist``, all finite) it checks
        that ``R`` is a rotation (orthonormal within 1e-6, determinant +1), that ``K`` is
        an OpenCV camera matrix (last row ``[0, 0, 1]``, positive focal lengths), and that
        the ids in the file match its station folder and file name.

        Raises
        ------
        CaptureInputError
            Unknown calibration id (names the missing file) or an invalid file.
        """
        key = (station_id, calibration_id)
        if key not in self._calibrations:
            try:
                self._calibrations[key] = self._load_calibration(station_id, calibration_id)
            except CaptureInputError as exc:
                self._calibrations[key] = exc
        return _cached(self._calibrations[key])

    def _load_calibration(self, station_id: str, calibration_id: str) -> Calibration:
        _plain_name(station_id, "station_id")
        _plain_name(calibration_id, "calibration_id")
        name = f"stations/{station_id}/calibration/{calibration_id}.json"
        path = self.root / name
        if not _is_file(path):
            raise CaptureInputError(
                f"unknown calibration_id {calibration_id!r}: {name} does not exist"
            )
        data = _read_json_object(path, name)
        _check_schema(data, CALIBRATION_SCHEMA, name)
        cal = _validate(Calibration, data, name)
        if cal.calibration_id != calibration_id:
            raise CaptureInputError(
                f"{name}: calibration_id {cal.calibration_id!r} differs from its file name"
            )
        if cal.station_id != station_id:
            raise CaptureInputError(
                f"{name}: station_id {cal.station_id!r} differs from its station folder {station_id!r}"
            )
        if not cal.cameras:
            raise CaptureInputError(f"{name}: cameras is empty")
        for camera, cam in cal.cameras.items():
            _check_rotation(np.asarray(cam.R, dtype=np.float64), f"{name}: cameras.{camera}.R")
            _check_camera_matrix(np.asarray(cam.K, dtype=np.float64), f"{name}: cameras.{camera}.K")
        return cal

    def cad(self, station_id: str, cad_id: str) -> CadModel:
        """``stations/<station_id>/cad/<cad_id>.ply`` and ``.json``, validated, cached.

        The PLY is read with trimesh, ``process=False``, so triangles keep their file
        order (``triangle_face[i]`` belongs to triangle i).

        Raises
        ------
        CaptureInputError
            Unknown cad id (names the missing file), an unreadable PLY, a ``triangle_face``
            whose length differs from the triangle count, or out-of-range indices.
        """
        key = (station_id, cad_id)
        if key not in self._cads:
            try:
                self._cads[key] = self._load_cad(station_id, cad_id)
            except CaptureInputError as exc:
                self._cads[key] = exc
        return _cached(self._cads[key])

    def _load_cad(self, station_id: str, cad_id: str) -> CadModel:
        _plain_name(station_id, "station_id")
        _plain_name(cad_id, "cad_id")
        json_name = f"stations/{station_id}/cad/{cad_id}.json"
        ply_name = f"stations/{station_id}/cad/{cad_id}.ply"
        for name in (json_name, ply_name):
            if not _is_file(self.root / name):
                raise CaptureInputError(f"unknown cad_id {cad_id!r}: {name} does not exist")
        data = _read_json_object(self.root / json_name, json_name)
        _check_schema(data, CAD_SCHEMA, json_name)
        info = _validate(CadInfo, data, json_name)
        if info.cad_id != cad_id:
            raise CaptureInputError(
                f"{json_name}: cad_id {info.cad_id!r} differs from its file name"
            )
        vertices, faces = _read_ply(self.root / ply_name, ply_name)
        if len(info.triangle_face) != len(faces):
            raise CaptureInputError(
                f"{json_name}: triangle_face has {len(info.triangle_face)} entries, but "
                f"{cad_id}.ply has {len(faces)} triangles; there must be one per triangle"
            )
        triangle_face = np.asarray(info.triangle_face, dtype=np.int32)
        for arr in (vertices, faces, triangle_face):
            arr.setflags(write=False)
        return CadModel(info=info, vertices=vertices, faces=faces, triangle_face=triangle_face)

    def dot_image_paths(self, station_id: str, calibration_id: str) -> dict[str, list[Path]]:
        """The raw calibration images ``calibration/<calibration_id>/dots/<camera>_<k>.png``.

        Returns
        -------
        dict of str to list of Path
            Camera name -> image paths in ascending ``k`` (numerically). The file stem
            (``top_3``) is the key ``target.json`` extras may refer to.
        """
        dots = self._dots_folder(station_id, calibration_id)
        found: dict[str, list[tuple[int, Path]]] = {}
        for entry in _entries(dots):
            m = _DOT_IMAGE.match(entry.name)
            if m and entry.is_file():
                found.setdefault(m["camera"], []).append((int(m["k"]), Path(entry.path)))
        return {cam: [p for _, p in sorted(items)] for cam, items in sorted(found.items())}

    def dots(
        self, station_id: str, calibration_id: str
    ) -> tuple[DotTarget, dict[str, list[np.ndarray]]]:
        """The optional raw calibration images of a calibration, decoded.

        Returns
        -------
        target : DotTarget
            ``dots/target.json``: the circle grid (rows, cols, spacing in mm).
        images : dict of str to list of ndarray
            Camera name -> images in ascending ``k`` (see :meth:`dot_image_paths`). Each is
            (H, W) uint8 when stored as one channel, or (H, W, 3) uint8 RGB when stored in
            colour; 8-bit only.

        Raises
        ------
        CaptureInputError
            No ``dots`` folder or ``target.json``, an invalid target, or an image that
            cannot be decoded.
        """
        folder = self._dots_folder(station_id, calibration_id)
        rel = f"stations/{station_id}/calibration/{calibration_id}/dots"
        name = f"{rel}/target.json"
        if not _is_file(folder / "target.json"):
            raise CaptureInputError(f"{name}: is missing")
        target = _validate(DotTarget, _read_json_object(folder / "target.json", name), name)
        if target.rows < 2 or target.cols < 2 or target.spacing_mm <= 0:
            raise CaptureInputError(
                f"{name}: needs rows >= 2, cols >= 2 and spacing_mm > 0, got "
                f"{target.rows}, {target.cols}, {target.spacing_mm}"
            )
        images: dict[str, list[np.ndarray]] = {}
        for camera, paths in self.dot_image_paths(station_id, calibration_id).items():
            images[camera] = []
            for path in paths:
                label = f"{rel}/{path.name}"
                channels = 1 if _header(path, label).channels == 1 else 3
                try:
                    img = read_png(path, channels=channels, bit_depths=(8,), name=label)
                except ImageError as exc:
                    raise CaptureInputError(str(exc)) from None
                images[camera].append(img)
        return target, images

    def _dots_folder(self, station_id: str, calibration_id: str) -> Path:
        _plain_name(station_id, "station_id")
        _plain_name(calibration_id, "calibration_id")
        rel = f"stations/{station_id}/calibration/{calibration_id}/dots"
        folder = self.root / rel
        if not _is_dir(folder):
            raise CaptureInputError(f"{rel}: no such folder (this calibration has no dot images)")
        return folder

    # ------------------------------------------------------------------ ground truth
    def labels(self, capture: Capture | CaptureRef) -> PaintLabels | WeldLabels | None:
        """The ground truth ``labels/<day>/<station>/<capture_id>/labels.json``, if any.

        Only for evaluation or an explicitly requested oracle mode (archive-v1).

        Returns
        -------
        PaintLabels or WeldLabels or None
            By the capture's kind (its station's kind for a :class:`CaptureRef`); ``None``
            when the capture has no labels.

        Raises
        ------
        CaptureInputError
            ``labels.json`` exists but is invalid, or names another capture.
        """
        ref = capture.ref if isinstance(capture, Capture) else capture
        kind = capture.kind if isinstance(capture, Capture) else self._station(ref.station_id).kind
        folder = self._label_folder(ref)
        path = folder / "labels.json"
        name = f"labels/{ref.day}/{ref.station_id}/{ref.capture_id}/labels.json"
        if not _is_file(path):
            return None
        data = _read_json_object(path, name)
        _check_schema(data, LABELS_SCHEMA, name)
        labels = _validate(_LABEL_MODELS[kind], data, name)
        if labels.capture_id != ref.capture_id:
            raise CaptureInputError(
                f"{name}: capture_id {labels.capture_id!r} differs from its folder {ref.capture_id!r}"
            )
        return labels

    def label_mask(self, capture: Capture | CaptureRef, camera: str) -> np.ndarray | None:
        """The ground-truth class mask of one weld view, if labelled.

        Returns
        -------
        ndarray of shape (H, W), uint8, or None
            Raw (distorted) pixel coordinates, at the camera's calibrated ``image_size``
            when a :class:`Capture` is given; 0 background, 1 scratch, 2 missing weld.
            ``None`` when the capture has no labels or no mask for this camera.

        Raises
        ------
        CaptureInputError
            The mask is missing, outside the labels folder, not a one-channel 8-bit PNG,
            of the wrong size, or holds values other than 0, 1, 2.
        """
        labels = self.labels(capture)
        if labels is None or not isinstance(labels, WeldLabels) or camera not in labels.masks:
            return None
        ref = capture.ref if isinstance(capture, Capture) else capture
        folder = self._label_folder(ref)
        rel = labels.masks[camera]
        name = f"labels/{ref.day}/{ref.station_id}/{ref.capture_id}/{rel}"
        path = _PathResolver(os.path.realpath(folder), prefix=f"{name}: ").resolve(rel)
        size = None
        if isinstance(capture, Capture) and camera in capture.calibration.cameras:
            size = tuple(capture.calibration.cameras[camera].image_size)
        try:
            mask = read_png(path, channels=1, size=size, bit_depths=(8,), name=name)
        except ImageError as exc:
            raise CaptureInputError(str(exc)) from None
        bad = np.setdiff1d(np.unique(mask), np.array([0, 1, 2], dtype=np.uint8))
        if bad.size:
            raise CaptureInputError(
                f"{name}: holds values {bad[:5].tolist()}; masks hold 0 background, "
                "1 scratch, 2 missing weld"
            )
        return mask

    def _label_folder(self, ref: CaptureRef) -> Path:
        return self.root / "labels" / ref.day / ref.station_id / ref.capture_id


# =========================================================================== helpers


def _cached(value: Any) -> Any:
    """Return a cached result, or raise the cached failure as a fresh exception."""
    if isinstance(value, CaptureInputError):
        raise CaptureInputError(str(value))
    return value


def _stat(path: Path) -> os.stat_result | None:
    """``os.stat`` or ``None``: a name too long, a loop of links or a missing file all mean
    "not there" (``Path.is_file`` raises on some of these in Python 3.11)."""
    try:
        return os.stat(path)
    except (OSError, ValueError):
        return None


def _exists(path: Path) -> bool:
    return _stat(path) is not None


def _is_file(path: Path) -> bool:
    st = _stat(path)
    return st is not None and stat.S_ISREG(st.st_mode)


def _is_dir(path: Path) -> bool:
    st = _stat(path)
    return st is not None and stat.S_ISDIR(st.st_mode)


def _skipped(name: str) -> bool:
    """Temporary or hidden entries that a reader must not treat as data."""
    return name.startswith(".") or name.endswith(".tmp")


def _entries(folder: Path) -> list[os.DirEntry[str]]:
    try:
        with os.scandir(folder) as it:
            return sorted((e for e in it if not _skipped(e.name)), key=lambda e: e.name)
    except FileNotFoundError:
        return []
    except NotADirectoryError:
        raise ArchiveError(f"{folder}: is a file, expected a folder") from None
    except OSError as exc:
        raise ArchiveError(f"{folder}: cannot be listed ({exc.strerror or exc})") from None


def _subfolders(folder: Path) -> list[os.DirEntry[str]]:
    """Sorted sub-folders of ``folder`` (following symlinks), hidden and temporary ones skipped."""
    out = []
    for entry in _entries(folder):
        try:
            if entry.is_dir():
                out.append(entry)
        except OSError:
            continue
    return out


def _selection(values: Iterable[Any] | str | date | None) -> set[str] | None:
    if values is None:
        return None
    if isinstance(values, str | date):
        values = [values]
    return {v.isoformat() if isinstance(v, date) else str(v) for v in values}
