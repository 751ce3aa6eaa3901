"""PNG decoding with the checks archive-v1 asks for, and nothing else.

``png_header`` reads only the signature and the IHDR chunk (cheap: used at scan time);
``read_png`` decodes the whole image and checks it against what the capture promises.
Errors are :class:`ImageError` with a message that names the file and the problem.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

__all__ = ["ImageError", "PngHeader", "png_header", "read_png"]

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_CHANNELS = {0: 1, 2: 3, 3: 3, 4: 2, 6: 4}  # PNG colour type -> channels after decoding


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


def png_header(path: Path) -> PngHeader:
    """Read a PNG's IHDR and check the file ends with an IEND chunk (truncation check)."""
    path = Path(path)
    try:
        with open(path, "rb") as fh:
            head = fh.read(33)
            fh.seek(0, 2)
            size = fh.tell()
            fh.seek(max(0, size - 12))
            tail = fh.read(12)
    except FileNotFoundError:
        raise ImageError(f"{path.name}: image file is missing") from None
    except IsADirectoryError:
        raise ImageError(f"{path.name}: is a folder, not an image file") from None
    except OSError as exc:
        raise ImageError(f"{path.name}: cannot be read ({exc.strerror or exc})") from None
    if size == 0:
        raise ImageError(f"{path.name}: image file is empty")
    if head[:8] != PNG_SIGNATURE:
        raise ImageError(f"{path.name}: not a PNG file (bad signature)")
    if len(head) < 33 or head[12:16] != b"IHDR":
        raise ImageError(f"{path.name}: truncated PNG (no complete IHDR chunk)")
    width, height, bit_depth, colour_type = struct.unpack(">IIBB", head[16:26])
    if tail[4:8] != b"IEND":
        raise ImageError(f"{path.name}: truncated PNG (file does not end with an IEND chunk)")
    return PngHeader(width, height, bit_depth, colour_type)


def read_png(
    path: Path,
    *,
    channels: int,
    size: tuple[int, int] | None = None,
    bit_depths: tuple[int, ...] = (8, 16),
) -> np.ndarray:
    """Decode a PNG and check channel count, bit depth and size.

    Parameters
    ----------
    path : Path
    channels : {1, 3}
        1: grey, returned as (H, W) uint8 or uint16. 3: colour, returned as (H, W, 3)
        uint8 in **RGB** order (OpenCV's BGR is converted here, once).
    size : (width, height), optional
        The size the image must have.
    bit_depths : tuple of int
        Allowed bit depths per channel.

    Raises
    ------
    ImageError
        Missing, truncated, not a PNG, wrong size, wrong channel count or bit depth.
    """
    path = Path(path)
    hdr = png_header(path)
    if hdr.channels != channels:
        raise ImageError(
            f"{path.name}: has {hdr.channels} channel(s) (PNG colour type {hdr.colour_type}), "
            f"expected {channels}"
        )
    if hdr.bit_depth not in bit_depths:
        raise ImageError(f"{path.name}: bit depth {hdr.bit_depth}, expected one of {bit_depths}")
    if size is not None and (hdr.width, hdr.height) != tuple(size):
        raise ImageError(
            f"{path.name}: size {hdr.width}x{hdr.height}, expected {size[0]}x{size[1]}"
        )
    data = np.fromfile(path, dtype=np.uint8)
    flag = cv2.IMREAD_UNCHANGED if channels == 1 else cv2.IMREAD_COLOR
    img = cv2.imdecode(data, flag)
    if img is None:
        raise ImageError(f"{path.name}: PNG data is corrupt and cannot be decoded")
    if channels == 3:
        img = cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
    elif img.ndim != 2:
        raise ImageError(f"{path.name}: decoded to shape {img.shape}, expected one channel")
    if img.shape[1] != hdr.width or img.shape[0] != hdr.height:
        raise ImageError(f"{path.name}: decoded size differs from its header (corrupt PNG)")
    return img
