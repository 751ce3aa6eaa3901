"""Property tests: mangled archive files never crash the reader, never make it read outside.

Hypothesis mangles a valid ``capture.json`` (random JSON documents; deletions, type
changes, insertions, wrong nesting; ``..`` and absolute paths, symlinks that lead out of
the capture folder, NaN / huge numbers, over-long names; broken bytes) and checks that

- ``Archive.open_capture`` and the image decoders raise nothing but
  :class:`CaptureInputError`, and
- no file outside the capture folder is opened, except ``archive.json`` and the station
  files (``station.json``, ``calibration/``, ``cad/``). This is enforced with an audit
  hook (``sys.addaudithook``) that records every ``open`` event while the reader runs.
"""

from __future__ import annotations

import copy
import json
import math
import os
import sys
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from inspection.io.archive import Archive, Capture, CaptureInputError
from tests.archive_builder import ArchiveBuilder, read_json, write_json, write_png

# --------------------------------------------------------------------------- audit hook

_OPENED: list[str] | None = None  # the open events of the current watch, or None


def _audit(event: str, args: tuple[Any, ...]) -> None:
    if event == "open" and _OPENED is not None and args:
        path = args[0]
        if isinstance(path, str | bytes | os.PathLike):
            _OPENED.append(os.fsdecode(path))


sys.addaudithook(_audit)  # cannot be removed; inert unless _OPENED is a list


@contextmanager
def watch_opens():
    global _OPENED
    _OPENED = opened = []
    try:
        yield opened
    finally:
        _OPENED = None


_LIBRARY_ROOTS = tuple(
    {os.path.realpath(p) for p in (sys.prefix, sys.base_prefix, sys.exec_prefix)}
)


def assert_only_allowed_reads(
    opened: list[str], archive_root: Path, capture_folder: Path, station_id: str
):
    root = Path(os.path.realpath(archive_root))
    station = root / "stations" / station_id
    allowed_files = {root / "archive.json"}
    allowed_dirs = [
        Path(os.path.realpath(capture_folder)),
        station / "calibration",
        station / "cad",
    ]
    for raw in opened:
        real = Path(os.path.realpath(raw))
        if str(real).startswith(_LIBRARY_ROOTS):
            continue  # Python or a library loading its own files, not archive data
        if real in allowed_files:
            continue
        if real.name == "station.json" and real.parent.parent == root / "stations":
            continue
        assert any(real.is_relative_to(d) for d in allowed_dirs), f"read outside the capture: {raw}"


# --------------------------------------------------------------------------- archives


@pytest.fixture(scope="module")
def fuzz_archive(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("fuzz")
    outside = tmp / "outside"
    outside.mkdir()
    write_png(outside / "p1.png", np.zeros((24, 32), np.uint8))
    write_png(outside / "top.png", np.zeros((24, 32, 3), np.uint8))
    write_json(outside / "capture.json", {"not": "yours"})
    b = ArchiveBuilder(tmp / "archive").paint_station().weld_station()
    paint = b.paint_capture(day="2026-12-01", n_shifts=3, segments=2, size=(16, 12))
    weld = b.weld_capture(day="2026-12-01")
    for cap in (paint, weld):
        (cap / "link_out.png").symlink_to(outside / "p1.png")
        (cap / "link_rgb_out.png").symlink_to(outside / "top.png")
        (cap / "linkdir_out").symlink_to(outside, target_is_directory=True)
        (cap / "link_archive.json").symlink_to(b.root / "archive.json")
    return {
        "builder": b,
        "paint": (paint, read_json(paint / "capture.json")),
        "weld": (weld, read_json(weld / "capture.json")),
    }


# --------------------------------------------------------------------------- strategies

SPECIAL = [
    math.nan,
    math.inf,
    -math.inf,
    1e308,
    -1e308,
    10**30,
    -1,
    0,
    "",
    " ",
    "../escape.png",
    "seg01/../../p1.png",
    "/etc/passwd",
    "C:\\Windows\\x.png",
    "link_out.png",
    "link_rgb_out.png",
    "linkdir_out/p1.png",
    "linkdir_out/top.png",
    "link_archive.json",
    "capture.json",
    "seg01",
    "seg01/p1.png",
    "top.png",
    "nul\x00.png",
    "a" * 300,
    "é/ü.png",
    "../../stations/paint-01/station.json",
    "2026-12-02T00:00:00Z",
    "2026-12-01T08:15:02",
    "deflectometry",
    "dual_view_weld",
    "weld-01-2026-11-30",
    "box-v1",
    "../../../archive",
    True,
    None,
    [],
    {},
    [[0, 0, 0], [0, 0, 0]],
]
KEYS = [
    "schema",
    "kind",
    "capture_id",
    "part_id",
    "station_id",
    "captured_at",
    "part",
    "pattern",
    "segments",
    "images",
    "segment",
    "pixel_to_part_mm",
    "phase_shifts_rad",
    "axis",
    "views",
    "camera",
    "image",
    "calibration_id",
    "cad_id",
    "extra",
]

# deep copies: SPECIAL holds mutable values ([], {}) that later mutations would change
specials = st.sampled_from(SPECIAL).map(copy.deepcopy)
json_scalars = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(min_value=-(2**70), max_value=2**70),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=12),
    specials,
)
json_values = st.recursive(
    json_scalars,
    lambda children: (
        st.lists(children, max_size=4)
        | st.dictionaries(st.sampled_from(KEYS) | st.text(max_size=6), children, max_size=4)
    ),
    max_leaves=12,
)


def _nodes(doc: Any, path: tuple = ()) -> list[tuple]:
    out = [path]
    if isinstance(doc, dict):
        for k, v in doc.items():
            out += _nodes(v, (*path, k))
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            out += _nodes(v, (*path, i))
    return out


def _get(doc: Any, path: tuple) -> Any:
    for k in path:
        doc = doc[k]
    return doc


def _set(doc: Any, path: tuple, value: Any) -> Any:
    if not path:
        return value
    _get(doc, path[:-1])[path[-1]] = value
    return doc


@st.composite
def mangled(draw, template: dict[str, Any]) -> bytes:
    """A mangled version of ``template`` as the bytes of a capture.json."""
    how = draw(st.sampled_from(["mutate"] * 6 + ["random", "bytes"]))
    if how == "random":
        return json.dumps(draw(json_values)).encode()
    doc = copy.deepcopy(template)
    for _ in range(draw(st.integers(1, 3))):
        path = draw(st.sampled_from(_nodes(doc)))
        node = _get(doc, path)
        op = draw(st.sampled_from(["delete", "replace", "special", "insert", "wrap"]))
        if op == "delete" and path:
            del _get(doc, path[:-1])[path[-1]]
        elif op == "replace":
            doc = _set(doc, path, draw(json_values))
        elif op == "special":
            doc = _set(doc, path, draw(specials))
        elif op == "insert" and isinstance(node, dict):
            node[draw(st.sampled_from(KEYS) | st.text(max_size=6))] = draw(json_values)
        elif op == "insert" and isinstance(node, list):
            node.insert(draw(st.integers(0, len(node))), draw(json_values | specials))
        elif op == "wrap":
            doc = _set(doc, path, draw(st.sampled_from([[node], {"value": node}])))
    text = json.dumps(doc, allow_nan=True).encode()
    if how == "bytes":
        cut = draw(st.integers(0, len(text)))
        junk = draw(st.binary(max_size=4))
        text = text[:cut] + junk + text[cut + draw(st.integers(0, 3)) :]
    return text


# --------------------------------------------------------------------------- the properties


def read_everything(b: ArchiveBuilder, folder: Path, check_images: bool) -> None:
    """Open the capture and decode every image; only CaptureInputError may escape."""
    archive = Archive(b.root)
    (ref,) = [r for r in archive.capture_refs() if r.folder == folder.resolve()]
    try:
        capture = archive.open_capture(ref, check_images=check_images)
    except CaptureInputError as exc:
        assert str(exc)  # a reason, never empty
        event("rejected by open_capture")
        return
    event("opened")
    assert isinstance(capture, Capture)
    try:
        if capture.kind == "deflectometry":
            for seg in capture.segments:
                images = capture.segment_images(seg)
                assert len(images) == len(capture.meta.pattern.phase_shifts_rad)
        else:
            for camera in capture.cameras:
                assert capture.view_image(camera).ndim == 3
    except CaptureInputError as exc:
        assert str(exc)


FUZZ = settings(
    max_examples=200,
    deadline=None,
    database=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)


@pytest.mark.parametrize("kind", ["paint", "weld"])
@FUZZ
@given(data=st.data())
def test_mangled_capture_json_only_raises_capture_input_error(fuzz_archive, kind, data):
    b = fuzz_archive["builder"]
    folder, template = fuzz_archive[kind]
    content = data.draw(mangled(template))
    check_images = data.draw(st.booleans())
    (folder / "capture.json").write_bytes(content)
    try:
        read_everything(b, folder, check_images)  # warm-up: imports, caches
        with watch_opens() as opened:
            read_everything(b, folder, check_images)
        assert_only_allowed_reads(opened, b.root, folder, template["station_id"])
    finally:
        write_json(folder / "capture.json", template)


STATION_FILES = {
    "calibration": "stations/weld-01/calibration/weld-01-2026-11-30.json",
    "cad": "stations/weld-01/cad/box-v1.json",
}


@pytest.mark.parametrize("which", sorted(STATION_FILES))
@settings(FUZZ, max_examples=100)
@given(data=st.data())
def test_mangled_station_files_only_raise_capture_input_error(fuzz_archive, which, data):
    b = fuzz_archive["builder"]
    folder, template = fuzz_archive["weld"]
    path = b.root / STATION_FILES[which]
    original = path.read_bytes()
    path.write_bytes(data.draw(mangled(json.loads(original))))
    try:
        with watch_opens() as opened:
            read_everything(b, folder, check_images=True)
        assert_only_allowed_reads(opened, b.root, folder, "weld-01")
    finally:
        path.write_bytes(original)


def test_the_audit_hook_sees_reads_outside(fuzz_archive, tmp_path):
    """The watch must be able to fail: a plain read outside the capture is caught."""
    b = fuzz_archive["builder"]
    folder, _ = fuzz_archive["paint"]
    elsewhere = tmp_path / "secret.txt"
    elsewhere.write_text("x")
    with watch_opens() as opened:
        elsewhere.read_text()
    with pytest.raises(AssertionError, match="read outside the capture"):
        assert_only_allowed_reads(opened, b.root, folder, "paint-01")
