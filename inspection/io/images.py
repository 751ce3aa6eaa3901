"""PNG decoding with the checks archive-v1 asks for, and nothing else.

``png_header`` reads only the signature and the IHDR chunk (cheap: used at scan time);
``read_png`` decodes the whole image and checks it against what the capture promises.
Errors are :class:`ImageError` with a message that names the file and the problem.
"""

from __future__ import annotations

import os
import stat
import struct
from dataclasses import dataclass

import cv2
import numpy as np

__all__ = ["ImageError", "PngHeader", "png_header", "read_png"]

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_CHANNELS = {0: 1, 2: 3, 3: 3, 4: 2, 6: 4}  # PNG colour type -> channels after decoding
# PNG colour type -> the bit depths the PNG specification allows for it (section 11.2.2)
_BIT_DEPTHS = {0: (1, 2, 4, 8, 16), 2: (8, 16), 3: (1, 2, 4, 8), 4: (8, 16), 6: (8, 16)}


# O_NONBLOCK: opening a FIFO must not wait for a writer (fstat then rejects it).
_OPEN_FLAGS = os.O_RDONLY | getattr(os, "O_BINARY", 0) | getattr(os, "O_NONBLOCK", 0)


class ImageError(ValueError):
    """An image that is missing, unreadable, truncated, not a PNG, or not what was promised."""


@dataclass(frozen=True)
class PngHeader:
    width: int
    height: int
    bit_depth: int
    colour_type: int

    @property
    def channels(self) -> int:
        return _CHANNELS.get(self.colour_type, 0)


def png_header(path: str | os.PathLike[str], *, name: str | None = None) -> PngHeader:
    """Read a PNG's IHDR and check the file ends with an IEND chunk (truncation check).

    Reads 33 bytes at the start and 12 at the end, nothing else, so it is cheap enough to
    run on every image of a large archive at scan time.

    Parameters
    ----------
    path : str or path-like
        The PNG file.
    name : str, optional
        How the file is named in error messages (e.g. its path relative to the capture
        folder, ``"seg01/p3.png"``); defaults to the file name.

    Raises
    ------
    ImageError
        Missing, empty, not a regular file, not a PNG, truncated, or an invalid IHDR.
    """
    path = os.fspath(path)  # no pathlib here: this runs for every image at scan time
    label = os.path.basename(path) if name is None else name
    try:
        fd = os.open(path, _OPEN_FLAGS)
    except FileNotFoundError:
        raise ImageError(f"{label}: image file is missing") from None
    except IsADirectoryError:
        raise ImageError(f"{label}: is a folder, not an image file") from None
    except OSError as exc:
        raise ImageError(f"{label}: cannot be read ({exc.strerror or exc})") from None
    try:
        st = os.fstat(fd)
        if stat.S_ISDIR(st.st_mode):
            raise ImageError(f"{label}: is a folder, not an image file")
        if not stat.S_ISREG(st.st_mode):
            raise ImageError(f"{label}: is not a regular file")
        size = st.st_size
        head = _pread(fd, 33, 0)
        tail = _pread(fd, 12, max(0, size - 12))
    except OSError as exc:
        raise ImageError(f"{label}: cannot be read ({exc.strerror or exc})") from None
    finally:
        os.close(fd)
    if size == 0:
        raise ImageError(f"{label}: image file is empty")
    if not PNG_SIGNATURE.startswith(head[:8]):
        raise ImageError(f"{label}: not a PNG file (bad signature)")
    if len(head) < 33 or head[12:16] != b"IHDR" or head[8:12] != b"\x00\x00\x00\x0d":
        raise ImageError(f"{label}: truncated PNG (no complete IHDR chunk)")
    width, height, bit_depth, colour_type = struct.unpack(">IIBB", head[16:26])
    if width == 0 or height == 0:
        raise ImageError(f"{label}: invalid PNG header (size {width}x{height})")
    if bit_depth not in _BIT_DEPTHS.get(colour_type, ()):
        raise ImageError(
            f"{label}: invalid PNG header (bit depth {bit_depth} with colour type {colour_type})"
        )
    if len(tail) < 12 or tail[4:8] != b"IEND":
        raise ImageError(f"{label}: truncated PNG (file does not end with an IEND chunk)")
    return PngHeader(width, height, bit_depth, colour_type)


def _seek_read(fd: int, n: int, offset: int) -> bytes:  # pragma: no cover - Windows
    os.lseek(fd, offset, os.SEEK_SET)
    return os.read(fd, n)


# ``os.pread`` where the platform has it (one system call), else seek + read.
_pread = getattr(os, "pread", _seek_read)


def read_png(
    path: str | os.PathLike[str],
    *,
    channels: int,
    size: tuple[int, int] | None = None,
    bit_depths: tuple[int, ...] = (8, 16),
    name: str | None = None,
) -> np.ndarray:
    """Decode a PNG and check channel count, bit depth and size.

    Parameters
    ----------
    path : str or path-like
    channels : {1, 3}
        1: grey, returned as (H, W) uint8 or uint16. 3: colour, returned as (H, W, 3)
        uint8 in **RGB** order (OpenCV's BGR is converted here, once).
    size : (width, height), optional
        The size the image must have.
    bit_depths : tuple of int
        Allowed bit depths per channel.
    name : str, optional
        How the file is named in error messages; defaults to the file name.

    Raises
    ------
    ImageError
        Missing, truncated, not a PNG, wrong size, wrong channel count or bit depth, or
        image data that cannot be decoded.
    """
    path = os.fspath(path)
    label = os.path.basename(path) if name is None else name
    hdr = png_header(path, name=label)
    if hdr.channels != channels:
        raise ImageError(
            f"{label}: has {hdr.channels} channel(s) (PNG colour type {hdr.colour_type}), "
            f"expected {channels}"
        )
    if hdr.bit_depth not in bit_depths:
        raise ImageError(f"{label}: bit depth {hdr.bit_depth}, expected one of {bit_depths}")
    if size is not None and (hdr.width, hdr.height) != tuple(size):
        raise ImageError(f"{label}: size {hdr.width}x{hdr.height}, expected {size[0]}x{size[1]}")
    try:
        data = np.fromfile(path, dtype=np.uint8)
    except OSError as exc:
        raise ImageError(f"{label}: cannot be read ({exc.strerror or exc})") from None
    flag = cv2.IMREAD_UNCHANGED if channels == 1 else cv2.IMREAD_COLOR
    try:
        img = cv2.imdecode(data, flag)
    except cv2.error as exc:  # e.g. more pixels than OpenCV's CV_IO_MAX_IMAGE_PIXELS
        reason = str(exc).strip().splitlines()[-1] if str(exc).strip() else "OpenCV error"
        raise ImageError(f"{label}: PNG cannot be decoded ({reason})") from None
    if img is None:
        raise ImageError(f"{label}: PNG data is corrupt and cannot be decoded")
    if channels == 3:
        if img.ndim != 3 or img.shape[2] != 3:
            raise ImageError(f"{label}: decoded to shape {img.shape}, expected three channels")
        img = cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
    elif img.ndim != 2:
        raise ImageError(f"{label}: decoded to shape {img.shape}, expected one channel")
    if img.shape[1] != hdr.width or img.shape[0] != hdr.height:
        raise ImageError(f"{label}: decoded size differs from its header (corrupt PNG)")
    return img
