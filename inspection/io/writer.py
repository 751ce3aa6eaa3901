"""Writing archive-v1 files: JSON and PNG, atomically.

Used by the simulators and the calibration command. Every file is written to a temporary
name in its destination folder and renamed into place, so a reader never sees half a file;
a capture's ``capture.json`` is written last (archive-v1: "writers write it last").
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any

import cv2
import numpy as np

__all__ = ["write_json", "write_png", "write_bytes_atomic", "write_archive_info", "dumps_json"]


def _is_flat(value: Any) -> bool:
    """A list of scalars, or of lists of scalars (a point, a matrix, a polyline)."""
    scalar = (int, float, str, bool, type(None))
    return isinstance(value, list) and all(
        isinstance(v, scalar) or (isinstance(v, list) and all(isinstance(w, scalar) for w in v))
        for v in value
    )


def _dumps(obj: Any, level: int) -> str:
    pad, inner = " " * level, " " * (level + 1)
    if isinstance(obj, dict) and obj:
        items = [
            f"{inner}{json.dumps(k, ensure_ascii=False)}: {_dumps(v, level + 1)}"
            for k, v in obj.items()
        ]
        return "{\n" + ",\n".join(items) + "\n" + pad + "}"
    if isinstance(obj, list) and obj and not _is_flat(obj):
        return "[\n" + ",\n".join(inner + _dumps(v, level + 1) for v in obj) + "\n" + pad + "]"
    return json.dumps(obj, ensure_ascii=False, allow_nan=False, separators=(", ", ": "))


def dumps_json(obj: Any) -> str:
    """Readable, deterministic JSON (UTF-8, keys in insertion order): objects one key a
    line, number arrays (points, matrices, polylines) on one line each."""
    return _dumps(obj, 0)


def write_bytes_atomic(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` via a temporary file in the same folder and ``os.replace``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_json(path: Path, obj: Any) -> None:
    write_bytes_atomic(path, (dumps_json(obj) + "\n").encode("utf-8"))


def write_png(path: Path, image: np.ndarray, *, compression: int = 3) -> None:
    """Write a PNG.

    Parameters
    ----------
    image : ndarray of shape (H, W) uint8/uint16, or (H, W, 3) uint8 in **RGB** order
        Three-channel images are given in RGB and stored as RGB (OpenCV's BGR is handled
        here, once).
    """
    img = np.asarray(image)
    if img.ndim == 3:
        if img.shape[2] != 3 or img.dtype != np.uint8:
            raise ValueError(
                f"colour PNGs must be (H, W, 3) uint8 RGB, got {img.shape} {img.dtype}"
            )
        img = cv2.cvtColor(img, cv2.COLOR_RGB2BGR)
    elif img.ndim != 2 or img.dtype not in (np.uint8, np.uint16):
        raise ValueError(f"grey PNGs must be (H, W) uint8 or uint16, got {img.shape} {img.dtype}")
    ok, buf = cv2.imencode(".png", img, [cv2.IMWRITE_PNG_COMPRESSION, int(compression)])
    if not ok:
        raise OSError(f"could not encode PNG for {path}")
    write_bytes_atomic(Path(path), buf.tobytes())


def write_archive_info(root: Path) -> None:
    """``archive.json`` at the archive root."""
    write_json(Path(root) / "archive.json", {"format": "linesight-archive", "version": 1})
