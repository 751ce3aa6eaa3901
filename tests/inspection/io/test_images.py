"""PNG header reading and decoding with the archive-v1 checks (inspection.io.images)."""

from __future__ import annotations

import os
import struct
import zlib
from pathlib import Path

import numpy as np
import pytest

from inspection.io.images import ImageError, png_header, read_png
from tests.archive_builder import write_png


def _grey(path: Path, w: int = 5, h: int = 3, dtype=np.uint8) -> Path:
    img = (np.arange(w * h).reshape(h, w) * 7).astype(dtype)
    return write_png(path, img)


def corrupt_idat(data: bytes) -> bytes:
    """Flip the bytes of the first IDAT chunk's data (header and IEND stay intact)."""
    i = data.index(b"IDAT")
    (length,) = struct.unpack(">I", data[i - 4 : i])
    body = bytes(b ^ 0x5A for b in data[i + 4 : i + 4 + length])
    return data[: i + 4] + body + data[i + 4 + length :]


def test_header_of_grey_rgb_and_16_bit(tmp_path):
    g = png_header(_grey(tmp_path / "g.png", 5, 3))
    assert (g.width, g.height, g.bit_depth, g.channels) == (5, 3, 8, 1)
    g16 = png_header(_grey(tmp_path / "g16.png", 4, 2, np.uint16))
    assert (g16.bit_depth, g16.channels) == (16, 1)
    rgb = png_header(write_png(tmp_path / "c.png", np.zeros((2, 6, 3), np.uint8)))
    assert (rgb.width, rgb.height, rgb.bit_depth, rgb.channels) == (6, 2, 8, 3)


@pytest.mark.parametrize(
    ("content", "reason"),
    [
        (b"", "image file is empty"),
        (b"hello, not an image at all" * 3, "not a PNG file (bad signature)"),
        (
            b"\x89PNG\r\n\x1a\n\x00\x00\x00\x0dIHDR\x00\x00",
            "truncated PNG (no complete IHDR chunk)",
        ),
    ],
)
def test_header_rejects_bad_files(tmp_path, content, reason):
    path = tmp_path / "x.png"
    path.write_bytes(content)
    with pytest.raises(
        ImageError, match=r"^x\.png: " + reason.replace("(", r"\(").replace(")", r"\)")
    ):
        png_header(path)


def test_header_detects_truncation_at_the_end(tmp_path):
    path = _grey(tmp_path / "t.png", 16, 16)
    path.write_bytes(path.read_bytes()[:-20])
    with pytest.raises(ImageError, match="does not end with an IEND chunk"):
        png_header(path)


def test_header_rejects_zero_size_and_bad_bit_depth(tmp_path):
    data = bytearray(_grey(tmp_path / "ok.png").read_bytes())
    zero = bytearray(data)
    zero[16:20] = struct.pack(">I", 0)
    (tmp_path / "zero.png").write_bytes(bytes(zero))
    with pytest.raises(ImageError, match=r"invalid PNG header \(size 0x3\)"):
        png_header(tmp_path / "zero.png")
    depth = bytearray(data)
    depth[24] = 3  # bit depth 3 does not exist
    (tmp_path / "depth.png").write_bytes(bytes(depth))
    with pytest.raises(ImageError, match="bit depth 3 with colour type 0"):
        png_header(tmp_path / "depth.png")


def test_header_missing_folder_and_fifo(tmp_path):
    with pytest.raises(ImageError, match="image file is missing"):
        png_header(tmp_path / "nope.png")
    (tmp_path / "dir.png").mkdir()
    with pytest.raises(ImageError, match="is a folder"):
        png_header(tmp_path / "dir.png")
    if hasattr(os, "mkfifo"):
        os.mkfifo(tmp_path / "fifo.png")
        with pytest.raises(ImageError, match="is not a regular file"):  # and does not block
            png_header(tmp_path / "fifo.png")


def test_name_is_used_in_messages(tmp_path):
    with pytest.raises(ImageError, match=r"^seg03/p1\.png: image file is missing$"):
        png_header(tmp_path / "p1.png", name="seg03/p1.png")
    with pytest.raises(ImageError, match=r"^seg03/p1\.png: image file is missing$"):
        read_png(tmp_path / "p1.png", channels=1, name="seg03/p1.png")


def test_read_png_round_trips_grey_8_and_16_bit(tmp_path):
    for dtype in (np.uint8, np.uint16):
        img = (np.arange(12).reshape(3, 4) * 1000 % 250).astype(dtype)
        out = read_png(write_png(tmp_path / f"{dtype.__name__}.png", img), channels=1)
        assert out.dtype == dtype
        np.testing.assert_array_equal(out, img)


def test_read_png_returns_rgb_order(tmp_path):
    img = np.zeros((2, 3, 3), np.uint8)
    img[..., 0] = 200  # red
    img[..., 2] = 10  # blue
    out = read_png(write_png(tmp_path / "c.png", img), channels=3, bit_depths=(8,))
    np.testing.assert_array_equal(out, img)


def test_read_png_checks_channels_size_and_depth(tmp_path):
    grey = _grey(tmp_path / "g.png", 5, 3)
    with pytest.raises(ImageError, match=r"has 1 channel\(s\).*expected 3"):
        read_png(grey, channels=3)
    with pytest.raises(ImageError, match="size 5x3, expected 4x3"):
        read_png(grey, channels=1, size=(4, 3))
    g16 = _grey(tmp_path / "g16.png", 5, 3, np.uint16)
    with pytest.raises(ImageError, match=r"bit depth 16, expected one of \(8,\)"):
        read_png(g16, channels=1, bit_depths=(8,))


def test_read_png_reports_corrupt_pixel_data(tmp_path):
    path = _grey(tmp_path / "c.png", 16, 16)
    path.write_bytes(corrupt_idat(path.read_bytes()))
    png_header(path)  # the header alone looks fine
    with pytest.raises(ImageError, match=r"^c\.png: PNG"):
        read_png(path, channels=1)


def test_read_png_reports_an_image_too_large_to_decode(tmp_path):
    # A valid header claiming 2.5e9 pixels: OpenCV refuses it (cv2.error) -> ImageError.
    width = height = 50_000
    ihdr = struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0)
    chunk = lambda kind, body: (  # noqa: E731
        struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body))
    )
    data = (
        b"\x89PNG\r\n\x1a\n"
        + chunk(b"IHDR", ihdr)
        + chunk(b"IDAT", zlib.compress(b"\0" * 10))
        + chunk(b"IEND", b"")
    )
    path = tmp_path / "huge.png"
    path.write_bytes(data)
    assert png_header(path).width == width
    with pytest.raises(ImageError, match=r"^huge\.png: PNG"):
        read_png(path, channels=1)
