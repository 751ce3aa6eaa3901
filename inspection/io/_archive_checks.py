"""Checks and parsers behind the archive reader (:mod:`inspection.io.archive`).

Private helpers of :class:`inspection.io.archive.Archive`: reading a JSON object safely,
checking its schema and validating it with the archive-v1 models (pydantic errors become
one line per problem, naming the file and field), plain-name and path checks that keep
every file inside its folder (symbolic links included), PNG header checks of image stacks,
the geometric checks of calibrations (rotation, camera matrix) and captures (phase shifts,
pixel maps), and the PLY reader of CAD models.

Every problem is a :class:`CaptureInputError` (defined here, public in
:mod:`inspection.io.archive`) whose message names the file and the problem.
"""

from __future__ import annotations

import json
import math
import os
import stat
from pathlib import Path
from typing import Any

import numpy as np
import trimesh
from pydantic import BaseModel, ValidationError

from inspection.io.images import ImageError, PngHeader, png_header
from inspection.io.models import CAPTURE_SCHEMA, PaintCapture, WeldCapture

_KINDS = ("deflectometry", "dual_view_weld")
_CAPTURE_MODELS: dict[str, type[PaintCapture] | type[WeldCapture]] = {
    "deflectometry": PaintCapture,
    "dual_view_weld": WeldCapture,
}
#: Largest JSON file read; a bigger one is refused rather than loaded into memory.
MAX_JSON_BYTES = 256 * 1024 * 1024
#: Tolerance on ``R @ R.T == I`` for calibration rotations.
ROTATION_TOLERANCE = 1e-6
#: Two phase shifts closer than this (mod 2 pi) count as the same shift.
SHIFT_TOLERANCE_RAD = 1e-6


class ArchiveError(Exception):
    """The archive as a whole cannot be read (no such folder, missing or invalid ``archive.json``)."""

    # Named by its public home, so tracebacks and pickles say inspection.io.archive.
    __module__ = "inspection.io.archive"


class CaptureInputError(Exception):
    """One capture cannot be inspected; ``str(exc)`` is the specific reason, naming the file."""

    __module__ = "inspection.io.archive"


# =========================================================================== JSON files


def _read_json_object(path: Path, name: str) -> dict[str, Any]:
    """Read a UTF-8 JSON file whose top level must be an object.

    ``name`` is how the file is named in messages. A UTF-8 byte-order mark is accepted;
    ``NaN`` / ``Infinity`` tokens are parsed (so that they can be ignored in unknown
    fields) and rejected by the models wherever a number is expected.
    """
    try:
        st = os.stat(path)
        if stat.S_ISDIR(st.st_mode):
            raise CaptureInputError(f"{name}: is a folder, not a file")
        if not stat.S_ISREG(st.st_mode):  # a FIFO or device would block or never end
            raise CaptureInputError(f"{name}: is not a regular file")
        with open(path, "rb") as fh:
            st = os.fstat(fh.fileno())
            if st.st_size > MAX_JSON_BYTES:
                raise CaptureInputError(
                    f"{name}: {st.st_size} bytes is too large for a JSON file "
                    f"(limit {MAX_JSON_BYTES // 2**20} MiB)"
                )
            raw = fh.read()
    except CaptureInputError:
        raise
    except FileNotFoundError:
        raise CaptureInputError(f"{name}: is missing") from None
    except IsADirectoryError:
        raise CaptureInputError(f"{name}: is a folder, not a file") from None
    except OSError as exc:
        raise CaptureInputError(f"{name}: cannot be read ({exc.strerror or exc})") from None
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise CaptureInputError(
            f"{name}: is not UTF-8 text (invalid byte at offset {exc.start})"
        ) from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise CaptureInputError(
            f"{name}: is not valid JSON ({exc.msg} at line {exc.lineno} column {exc.colno})"
        ) from None
    except RecursionError:
        raise CaptureInputError(f"{name}: is not usable JSON (nested too deeply)") from None
    if not isinstance(data, dict):
        raise CaptureInputError(
            f"{name}: the top level must be a JSON object, got {_json_type(data)}"
        )
    return data


def _json_type(value: Any) -> str:
    if isinstance(value, bool):
        return "a boolean"
    if value is None:
        return "null"
    if isinstance(value, int | float):
        return "a number"
    if isinstance(value, str):
        return "a string"
    if isinstance(value, list):
        return "an array"
    return "an object"


def _check_schema(data: dict[str, Any], expected: str, name: str) -> None:
    schema = data.get("schema")
    if schema != expected:
        what = "no schema field" if "schema" not in data else f"unknown schema {schema!r}"
        raise CaptureInputError(f"{name}: {what} (expected {expected!r})")


def _parse_capture(data: dict[str, Any]) -> PaintCapture | WeldCapture:
    _check_schema(data, CAPTURE_SCHEMA, "capture.json")
    kind = data.get("kind")
    if not isinstance(kind, str) or kind not in _KINDS:
        what = "no kind field" if "kind" not in data else f"unknown kind {kind!r}"
        raise CaptureInputError(
            f"capture.json: {what} (expected 'deflectometry' or 'dual_view_weld')"
        )
    return _validate(_CAPTURE_MODELS[kind], data, "capture.json")


def _validate(model: type[BaseModel], data: dict[str, Any], name: str) -> Any:
    """Validate ``data`` with a pydantic model; errors become one line per problem."""
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        raise CaptureInputError(_format_validation(exc, name)) from None
    except RecursionError:
        raise CaptureInputError(f"{name}: is not usable JSON (nested too deeply)") from None


def _format_loc(loc: tuple[Any, ...]) -> str:
    out = ""
    for item in loc:
        if isinstance(item, int):
            out += f"[{item}]"
        else:
            out += f".{item}" if out else str(item)
    return out


def _format_validation(exc: ValidationError, name: str) -> str:
    """``capture.json: segments[0].images[1]: image path '../a.png' leaves its folder``, one per line."""
    lines = []
    for err in exc.errors(include_url=False):
        msg = str(err.get("msg", "invalid"))
        if msg == "Field required":
            msg = "required field is missing"
        for prefix in ("Value error, ", "Assertion failed, "):
            if msg.startswith(prefix):
                msg = msg[len(prefix) :]
        kind = err.get("type", "")
        value = err.get("input")
        if kind not in ("missing", "value_error") and "input" in err:
            if isinstance(value, str | int | float | bool) or value is None:
                shown = repr(value)
                shown = shown if len(shown) <= 40 else shown[:37] + "..."
                msg += f" (got {shown})"
            else:
                msg += f" (got {_json_type(value)})"
        loc = _format_loc(tuple(err.get("loc", ())))
        lines.append(f"{name}: {loc}: {msg}" if loc else f"{name}: {msg}")
    return "\n".join(dict.fromkeys(lines))  # unions can repeat a line; keep the first


# =========================================================================== names, shifts, maps, calibrations


def _plain_name(value: str, what: str) -> str:
    """An id used as a file name must not reach outside its folder; ``what`` names it."""
    if (
        not value
        or value != value.strip()
        or "/" in value
        or "\\" in value
        or "\x00" in value
        or value.startswith(".")
    ):
        raise CaptureInputError(
            f"{what} {value!r} cannot name a file (it must be a plain name: "
            "not empty, no '/' or '\\', not starting with '.')"
        )
    return value


def _check_phase_shifts(shifts: list[float]) -> None:
    """The shifts must let ``[1, cos d, sin d]`` reach rank 3: three distinct values mod 2 pi."""
    wrapped = sorted(math.remainder(s, 2 * math.pi) for s in shifts)
    distinct = [wrapped[0]]
    for s in wrapped[1:]:
        if s - distinct[-1] > SHIFT_TOLERANCE_RAD:
            distinct.append(s)
    if len(distinct) > 1 and distinct[-1] - distinct[0] > 2 * math.pi - SHIFT_TOLERANCE_RAD:
        distinct.pop()  # -pi and +pi are one shift
    if len(distinct) < 3:
        raise CaptureInputError(
            f"capture.json: pattern.phase_shifts_rad: {len(distinct)} distinct shift(s) modulo "
            "2 pi; at least 3 are needed to recover the phase"
        )


def _is_regular_map(affine: np.ndarray) -> bool:
    """Whether a 2x3 pixel -> mm affine map has an invertible linear part.

    Scale-free: ``|det| / (|row 0| |row 1|)`` is the sine of the angle between the rows,
    so fine and coarse pixel scales are judged alike.
    """
    with np.errstate(all="ignore"):
        lin = affine[:, :2]
        det = abs(float(np.linalg.det(lin)))
        norms = float(np.linalg.norm(lin[0]) * np.linalg.norm(lin[1]))
    return bool(det > 1e-9 * norms) and math.isfinite(det)


def _check_rotation(r: np.ndarray, what: str) -> None:
    with np.errstate(all="ignore"):  # huge entries overflow: err becomes inf or nan
        err = float(np.max(np.abs(r @ r.T - np.eye(3))))
        det = float(np.linalg.det(r))
    if not (err <= ROTATION_TOLERANCE and det > 0):
        raise CaptureInputError(
            f"{what} is not a rotation matrix (max |R R^T - I| = {err:.2g}, det = {det:.6g}; "
            f"needs orthonormal within {ROTATION_TOLERANCE:g} and det +1)"
        )


def _check_camera_matrix(k: np.ndarray, what: str) -> None:
    if not np.allclose([k[1, 0], k[2, 0], k[2, 1], k[2, 2]], [0.0, 0.0, 0.0, 1.0], atol=1e-9):
        raise CaptureInputError(
            f"{what} is not an OpenCV camera matrix (expected [[fx, s, cx], [0, fy, cy], [0, 0, 1]])"
        )
    if k[0, 0] <= 0 or k[1, 1] <= 0:
        raise CaptureInputError(f"{what}: focal lengths must be positive, got {k[0, 0]}, {k[1, 1]}")


# =========================================================================== paths


class _PathResolver:
    """Resolve image paths relative to a folder and refuse any that lead outside it.

    The models already reject ``..`` and absolute paths; this also follows symbolic links.
    ``os.path.realpath`` per image would ``lstat`` every component from the file-system
    root; instead each component below the (already resolved) folder is ``lstat``-ed once
    per capture, and only paths that pass through a symlink are resolved in full. Paths
    are plain strings here: this runs for every image at scan time, and pathlib objects
    cost more than the system calls.
    """

    def __init__(self, real_folder: Path | str, prefix: str = "") -> None:
        self.folder = os.fspath(real_folder)
        self.prefix = prefix
        self._plain_dirs: set[str] = set()

    def resolve(self, rel: str) -> str:
        """Absolute path of ``rel`` (POSIX separators) inside the folder.

        Raises
        ------
        CaptureInputError
            It passes through a symlink that leads outside the folder, or cannot be
            examined (e.g. a name too long for the file system).
        """
        label = self.prefix or f"{rel}: "
        parts = [p for p in rel.split("/") if p not in ("", ".")]
        current = self.folder
        for i, part in enumerate(parts):
            current = os.path.join(current, part)
            if current in self._plain_dirs:
                continue
            try:
                st = os.lstat(current)
            except FileNotFoundError:
                return os.path.join(self.folder, *parts)  # missing: png_header says so
            except (OSError, ValueError) as exc:
                reason = getattr(exc, "strerror", None) or exc
                raise CaptureInputError(f"{label}cannot be resolved ({reason})") from None
            if stat.S_ISLNK(st.st_mode):
                return _inside(self.folder, os.path.join(self.folder, *parts), label.rstrip(": "))
            if i < len(parts) - 1:
                self._plain_dirs.add(current)
        return current


def _inside(real_folder: Path | str, path: Path | str, name: str) -> str:
    """Resolve ``path`` through its symlinks; it must stay inside ``real_folder``."""
    folder = os.fspath(real_folder)
    try:
        real = os.path.realpath(path)
    except (OSError, ValueError) as exc:
        raise CaptureInputError(f"{name}: cannot be resolved ({exc})") from None
    if real != folder and not real.startswith(folder.rstrip(os.sep) + os.sep):
        raise CaptureInputError(
            f"{name}: is a symbolic link that leads outside its folder (to {real}); "
            "paths must stay inside the folder of the file that names them"
        )
    return real


# =========================================================================== images and meshes


def _header(path: Path | str, name: str) -> PngHeader:
    try:
        return png_header(path, name=name)
    except ImageError as exc:
        raise CaptureInputError(str(exc)) from None


def _describe(hdr: PngHeader) -> str:
    kinds = {0: "grey", 2: "RGB", 3: "palette", 4: "grey + alpha", 6: "RGBA"}
    return f"{hdr.bit_depth}-bit {kinds.get(hdr.colour_type, 'unknown colour type')} ({hdr.channels} channel(s))"


def _paint_stack_size(headers: list[PngHeader], names: list[str]) -> tuple[int, int]:
    """Check one segment's headers: one channel, 8 or 16 bit, one size and depth; return the size."""
    for hdr, name in zip(headers, names, strict=True):
        if hdr.channels != 1 or hdr.bit_depth not in (8, 16):
            raise CaptureInputError(
                f"{name}: {_describe(hdr)}; deflectometry images are one-channel 8 or 16 bit"
            )
    first, first_name = headers[0], names[0]
    for hdr, name in zip(headers[1:], names[1:], strict=True):
        if (hdr.width, hdr.height) != (first.width, first.height):
            raise CaptureInputError(
                f"{name}: size {hdr.width}x{hdr.height}, but {first_name} is "
                f"{first.width}x{first.height}; all images of a capture share one size"
            )
        if hdr.bit_depth != first.bit_depth:
            raise CaptureInputError(
                f"{name}: {hdr.bit_depth}-bit, but {first_name} is {first.bit_depth}-bit; "
                "one segment has one bit depth"
            )
    return first.width, first.height


def _read_ply(path: Path, name: str) -> tuple[np.ndarray, np.ndarray]:
    """Read a triangle mesh from PLY with trimesh, keeping the file's triangle order.

    The file is opened here and handed to trimesh as a stream, so trimesh has no
    resolver and reads nothing beside the PLY (no texture files).
    """
    try:
        with open(path, "rb") as fh:
            mesh = trimesh.load(
                fh, file_type="ply", process=False, force="mesh", skip_materials=True
            )
    except OSError as exc:
        raise CaptureInputError(f"{name}: cannot be read ({exc.strerror or exc})") from None
    except Exception as exc:  # trimesh raises KeyError, ValueError, IndexError, ... on bad files
        raise CaptureInputError(
            f"{name}: cannot be read as a PLY triangle mesh ({type(exc).__name__}: {exc})"
        ) from None
    faces = getattr(mesh, "faces", None)
    vertices = getattr(mesh, "vertices", None)
    if faces is None or vertices is None or len(faces) == 0:
        raise CaptureInputError(f"{name}: holds no triangles")
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces)
    if faces.ndim != 2 or faces.shape[1] != 3:
        raise CaptureInputError(f"{name}: faces are not triangles (shape {faces.shape})")
    faces = faces.astype(np.int64)
    if vertices.ndim != 2 or vertices.shape[1] != 3 or not np.all(np.isfinite(vertices)):
        raise CaptureInputError(f"{name}: vertices must be finite (x, y, z) numbers")
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise CaptureInputError(
            f"{name}: face vertex indices outside 0..{len(vertices) - 1} "
            f"(found {int(faces.min())}..{int(faces.max())})"
        )
    return vertices, faces
