"""The archive reader (inspection.io.archive): what it accepts, and every bad-input case.

Archives come from :mod:`tests.archive_builder`, a writer that shares no code with the
simulators. Each archive-v1 "Bad input" case has a test asserting its specific reason.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np
import pytest

from inspection.io.archive import (
    INCOMPLETE_CAPTURE,
    Archive,
    ArchiveError,
    CadModel,
    Capture,
    CaptureInputError,
    CaptureProblem,
    CaptureRef,
)
from inspection.io.models import PaintLabels, WeldLabels
from tests.archive_builder import (
    BOX_FACE_NAMES,
    ArchiveBuilder,
    box_cad,
    fringe_images,
    read_json,
    write_json,
    write_png,
)
from tests.inspection.io.test_images import corrupt_idat

# --------------------------------------------------------------------------- helpers


def ref_of(archive: Archive, folder: Path) -> CaptureRef:
    folder = Path(folder).resolve()
    (ref,) = [r for r in archive.capture_refs() if r.folder.resolve() == folder]
    return ref


def open_one(builder: ArchiveBuilder, folder: Path, **kw) -> Capture:
    archive = Archive(builder.root)
    return archive.open_capture(ref_of(archive, folder), **kw)


def reason(builder: ArchiveBuilder, folder: Path, **kw) -> str:
    """The CaptureInputError message open_capture gives for this capture folder."""
    with pytest.raises(CaptureInputError) as exc:
        open_one(builder, folder, **kw)
    return str(exc.value)


def edit(folder: Path, fn) -> None:
    data = read_json(folder / "capture.json")
    fn(data)
    write_json(folder / "capture.json", data)


@pytest.fixture
def paint(archive_builder: ArchiveBuilder) -> tuple[ArchiveBuilder, Path]:
    b = archive_builder.paint_station("paint-01")
    return b, b.paint_capture(day="2026-12-01", n_shifts=4, segments=2)


@pytest.fixture
def weld(archive_builder: ArchiveBuilder) -> tuple[ArchiveBuilder, Path]:
    b = archive_builder.weld_station("weld-01")
    return b, b.weld_capture(day="2026-12-01")


# --------------------------------------------------------------------------- the archive


def test_archive_errors_name_the_problem(tmp_path):
    with pytest.raises(ArchiveError, match="no such archive folder"):
        Archive(tmp_path / "nope")
    (tmp_path / "file").write_text("x")
    with pytest.raises(ArchiveError, match="is not a folder"):
        Archive(tmp_path / "file")
    (tmp_path / "empty").mkdir()
    with pytest.raises(ArchiveError, match="no archive.json"):
        Archive(tmp_path / "empty")


@pytest.mark.parametrize(
    ("content", "message"),
    [
        ("{not json", "archive.json: is not valid JSON"),
        ("[1, 2]", "archive.json: the top level must be a JSON object, got an array"),
        ('{"format": "other", "version": 1}', "format is 'other', expected 'linesight-archive'"),
        ('{"format": "linesight-archive", "version": 2}', "version 2 is not supported"),
    ],
)
def test_invalid_archive_json(tmp_path, content, message):
    (tmp_path / "archive.json").write_text(content)
    with pytest.raises(ArchiveError, match=message.replace("[", r"\[")):
        Archive(tmp_path)


def test_an_empty_archive_has_no_days(archive_builder):
    archive = Archive(archive_builder.root)
    assert archive.days() == []
    assert list(archive.scan()) == []
    assert archive.stations == {}


def test_scan_reads_the_paint_archive(paint_archive):
    archive = Archive(paint_archive.root)
    assert archive.days() == ["2026-12-01", "2026-12-02"]
    items = list(archive.scan())
    assert all(isinstance(c, Capture) for c in items)
    assert [c.ref.folder for c in items] == [f.resolve() for f in paint_archive.captures]
    first = items[0]
    assert first.kind == "deflectometry"
    assert first.station_id == "paint-01" and first.day == "2026-12-01"
    assert first.capture_id == first.ref.capture_id == first.meta.capture_id
    assert first.part_id == first.meta.part_id
    assert first.ref.path == f"captures/2026-12-01/paint-01/{first.capture_id}"
    assert first.station.kind == "deflectometry"
    assert first.segments == [1, 2]
    assert first.captured_at.isoformat() == "2026-12-01T08:15:02+00:00"


def test_segment_images_are_the_written_fringes(paint_archive):
    archive = Archive(paint_archive.root)
    eight, sixteen, _ = archive.scan()
    shifts = eight.meta.pattern.phase_shifts_rad
    images = eight.segment_images(2)
    expected = fringe_images((32, 24), shifts, bit_depth=8, colour="black")
    assert len(images) == len(shifts) == 7
    for got, want in zip(images, expected, strict=True):
        assert got.dtype == np.uint8 and got.shape == (24, 32)
        np.testing.assert_array_equal(got, want)
    deep = sixteen.segment_images(1)
    assert deep[0].dtype == np.uint16
    np.testing.assert_array_equal(
        deep[3], fringe_images((32, 24), shifts, bit_depth=16, colour="white")[3]
    )
    assert eight.segment_size(1) == (32, 24)


def test_unknown_segment_or_camera_is_a_key_error(paint_archive, weld_archive):
    (cap, *_) = Archive(paint_archive.root).scan()
    with pytest.raises(KeyError, match="no segment 9; segments: 1, 2"):
        cap.segment_images(9)
    with pytest.raises(AttributeError, match="only dual_view_weld captures have a calibration"):
        _ = cap.calibration
    (weld_cap, _) = Archive(weld_archive.root).scan()
    with pytest.raises(KeyError, match="no view of camera 'side'"):
        weld_cap.view_image("side")
    with pytest.raises(AttributeError, match="only deflectometry captures have segments"):
        _ = weld_cap.segments


def test_filters_by_day_and_station(paint_archive):
    b = paint_archive
    b.paint_station("paint-02").paint_capture(station_id="paint-02", day="2026-12-02")
    archive = Archive(b.root)
    assert len(list(archive.capture_refs())) == 4
    assert [r.day for r in archive.capture_refs(days="2026-12-02")] == ["2026-12-02"] * 2
    assert [
        r.station_id for r in archive.capture_refs(days=["2026-12-02"], stations=["paint-02"])
    ] == ["paint-02"]
    from datetime import date

    assert len(list(archive.scan(days=[date(2026, 12, 1)]))) == 2
    assert list(archive.capture_refs(days=["2027-01-01"])) == []


def test_refs_are_sorted_and_skip_temporary_hidden_and_stray_entries(archive_builder):
    b = archive_builder.paint_station()
    c2 = b.paint_capture("B-2", day="2026-12-01")
    c1 = b.paint_capture("A-1", day="2026-12-01")
    day = c1.parent
    (day / ".hidden").mkdir()
    (day / "C-3.tmp").mkdir()
    (day / "notes.txt").write_text("a stray file")
    (b.root / "captures" / ".staging").mkdir()
    (c1 / ".capture.json.x1.tmp").write_text("{")  # a writer's temporary file
    (c1 / "README").write_text("unknown extra file")
    archive = Archive(b.root)
    assert [r.capture_id for r in archive.capture_refs()] == ["A-1", "B-2"]
    assert [c.capture_id for c in archive.scan()] == ["A-1", "B-2"]
    assert c2.exists()


def test_unknown_extra_fields_are_ignored(paint):
    b, cap = paint

    def add(d):
        d["firmware"] = {"version": "9.1", "nan_here": math.nan}
        d["segments"][0]["exposure_us"] = 800
        d["pattern"]["period_px"] = 8

    edit(cap, add)
    assert open_one(b, cap).capture_id == cap.name


def test_weld_capture_images_calibration_and_cad(weld_archive):
    archive = Archive(weld_archive.root)
    cap, other = archive.scan()
    assert cap.kind == "dual_view_weld" and cap.cameras == ["top", "edge"]
    top = cap.view_image("top")
    assert top.shape == (24, 32, 3) and top.dtype == np.uint8
    # the builder writes R = x ramp, G = y ramp: RGB order, not OpenCV's BGR
    assert top[0, -1, 0] == 255 and top[-1, 0, 1] == 255 and top[0, 0, 2] == 0
    assert cap.calibration.cameras["top"].image_size == [32, 24]
    cad = cap.cad
    assert isinstance(cad, CadModel)
    mesh, triangle_face = box_cad()
    np.testing.assert_allclose(cad.vertices, mesh.vertices)
    np.testing.assert_array_equal(cad.faces, mesh.faces)  # PLY order kept
    assert cad.vertices.dtype == np.float64 and cad.faces.dtype == np.int64
    assert cad.triangle_face.dtype == np.int32 and cad.triangle_face.tolist() == triangle_face
    assert cad.face_names == BOX_FACE_NAMES
    assert cad.to_trimesh() is cad.to_trimesh()
    assert cad.to_trimesh().is_watertight
    with pytest.raises(ValueError):
        cad.vertices[0, 0] = 1.0  # read-only: shared between captures
    assert other.cad is cad  # cached per station


def test_calibration_and_cad_are_read_once_per_station(weld_archive, monkeypatch):
    for _ in range(3):
        weld_archive.weld_capture(day="2026-12-02")
    archive = Archive(weld_archive.root)
    calls = {"cal": 0, "cad": 0}
    real_cal, real_cad = archive._load_calibration, archive._load_cad

    def count_cal(*a):
        calls["cal"] += 1
        return real_cal(*a)

    def count_cad(*a):
        calls["cad"] += 1
        return real_cad(*a)

    monkeypatch.setattr(archive, "_load_calibration", count_cal)
    monkeypatch.setattr(archive, "_load_cad", count_cad)
    assert len([c for c in archive.scan() if isinstance(c, Capture)]) == 5
    assert calls == {"cal": 1, "cad": 1}


def test_labels_are_read_only_on_request(paint_archive, weld_archive):
    archive = Archive(paint_archive.root)
    first, second, _ = archive.scan()
    labels = archive.labels(first)
    assert isinstance(labels, PaintLabels)
    assert labels.defects[0].seen_in[0].segment == 1
    assert archive.labels(second) is None
    assert archive.labels(first.ref) == labels  # a CaptureRef works too

    warchive = Archive(weld_archive.root)
    wcap, wother = warchive.scan()
    wl = warchive.labels(wcap)
    assert isinstance(wl, WeldLabels) and wl.defects[0].class_ == "scratch"
    mask = warchive.label_mask(wcap, "edge")
    assert mask.shape == (24, 32) and mask.dtype == np.uint8
    assert set(np.unique(mask).tolist()) == {0, 1, 2}
    assert warchive.label_mask(wother, "edge") is None
    assert warchive.label_mask(wcap.ref, "top").shape == (24, 32)


def test_bad_labels_are_specific(weld_archive):
    b = weld_archive
    cap = b.captures[0]
    labels_dir = b.label_dir(cap)
    archive = Archive(b.root)
    c = next(iter(archive.scan()))
    write_png(labels_dir / "top_mask.png", np.full((24, 32), 3, np.uint8))
    with pytest.raises(CaptureInputError, match=r"top_mask\.png: holds values \[3\]"):
        archive.label_mask(c, "top")
    write_png(labels_dir / "top_mask.png", np.zeros((20, 32), np.uint8))
    with pytest.raises(CaptureInputError, match="size 32x20, expected 32x24"):
        archive.label_mask(c, "top")
    b.edit_json(labels_dir / "labels.json", lambda d: d.update(capture_id="someone-else"))
    with pytest.raises(
        CaptureInputError, match="capture_id 'someone-else' differs from its folder"
    ):
        archive.labels(c)
    b.edit_json(labels_dir / "labels.json", lambda d: d.update(schema="linesight.labels/9"))
    with pytest.raises(CaptureInputError, match="labels.json: unknown schema 'linesight.labels/9'"):
        archive.labels(c)


def test_dots(weld_archive):
    b = weld_archive
    b.dots("weld-01", n=3)
    archive = Archive(b.root)
    target, images = archive.dots("weld-01", "weld-01-2026-11-30")
    assert (target.rows, target.cols, target.spacing_mm) == (4, 5, 10.0)
    assert sorted(images) == ["edge", "top"]
    assert [im.shape for im in images["top"]] == [(24, 32)] * 3
    paths = archive.dot_image_paths("weld-01", "weld-01-2026-11-30")
    assert [p.name for p in paths["top"]] == ["top_0.png", "top_1.png", "top_2.png"]
    with pytest.raises(CaptureInputError, match="no such folder"):
        archive.dots("weld-01", "other-calibration")
    # extra target.json fields (per-image poses, ...) are kept for the calibration command
    target_json = (
        b.station_dir("weld-01") / "calibration" / "weld-01-2026-11-30" / "dots" / "target.json"
    )
    b.edit_json(target_json, lambda d: d.update(fixture_poses={"top_1": {"t": [0, 0, 1]}}))
    target, _ = archive.dots("weld-01", "weld-01-2026-11-30")
    assert target.model_extra["fixture_poses"] == {"top_1": {"t": [0, 0, 1]}}


# --------------------------------------------------------------------------- bad input
# One test per archive-v1 "Bad input" case (and the extra checks), asserting the reason.


def test_missing_capture_json_is_incomplete_and_reported(archive_builder):
    b = archive_builder.paint_station()
    good = b.paint_capture(day="2026-12-01")
    half = b.paint_capture(day="2026-12-01", time="09:00:00", complete=False)
    assert reason(b, half) == INCOMPLETE_CAPTURE == "incomplete capture: no capture.json"
    items = list(Archive(b.root).scan())
    problems = [i for i in items if isinstance(i, CaptureProblem)]
    assert [p.to_json() for p in problems] == [
        {
            "capture_id": half.name,
            "path": f"captures/2026-12-01/paint-01/{half.name}",
            "error": INCOMPLETE_CAPTURE,
        }
    ]
    assert [c.capture_id for c in items if isinstance(c, Capture)] == [good.name]
    b.complete(half)  # the writer finishes: the capture becomes valid
    assert open_one(b, half).capture_id == half.name


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (b"\xff\xfe{\x00}", "capture.json: is not UTF-8 text (invalid byte at offset 0)"),
        (b'{"schema": ', "capture.json: is not valid JSON (Expecting value at line 1 column 12)"),
        (b"[]", "capture.json: the top level must be a JSON object, got an array"),
        (b'"text"', "capture.json: the top level must be a JSON object, got a string"),
        (b"[" * 100_000 + b"]" * 100_000, "capture.json: is not usable JSON (nested too deeply)"),
    ],
)
def test_unreadable_capture_json(paint, content, message):
    b, cap = paint
    (cap / "capture.json").write_bytes(content)
    assert reason(b, cap) == message


def test_capture_json_that_is_a_folder_or_fifo(paint):
    b, cap = paint
    (cap / "capture.json").unlink()
    (cap / "capture.json").mkdir()
    assert reason(b, cap) == "capture.json: is a folder, not a file"
    if hasattr(os, "mkfifo"):
        (cap / "capture.json").rmdir()
        os.mkfifo(cap / "capture.json")
        assert reason(b, cap) == "capture.json: is not a regular file"


def test_utf8_bom_is_accepted(paint):
    b, cap = paint
    text = (cap / "capture.json").read_bytes()
    (cap / "capture.json").write_bytes(b"\xef\xbb\xbf" + text)
    assert open_one(b, cap).capture_id == cap.name


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (
            {"schema": "linesight.capture/2"},
            "capture.json: unknown schema 'linesight.capture/2' (expected 'linesight.capture/1')",
        ),
        ({"schema": None}, "capture.json: unknown schema None (expected 'linesight.capture/1')"),
        (
            {"kind": "xray"},
            "capture.json: unknown kind 'xray' (expected 'deflectometry' or 'dual_view_weld')",
        ),
        (
            {"kind": 3},
            "capture.json: unknown kind 3 (expected 'deflectometry' or 'dual_view_weld')",
        ),
    ],
)
def test_unknown_schema_or_kind(paint, change, message):
    b, cap = paint
    edit(cap, lambda d: d.update(change))
    assert reason(b, cap) == message


def test_missing_schema_or_kind(paint):
    b, cap = paint
    edit(cap, lambda d: d.pop("kind"))
    assert (
        reason(b, cap)
        == "capture.json: no kind field (expected 'deflectometry' or 'dual_view_weld')"
    )
    edit(cap, lambda d: d.pop("schema"))
    assert reason(b, cap) == "capture.json: no schema field (expected 'linesight.capture/1')"


def test_validation_errors_are_one_line_per_problem(paint):
    b, cap = paint

    def break_(d):
        d.pop("part_id")
        d["segments"][0]["images"][1] = 7
        d["segments"][1]["pixel_to_part_mm"][0][2] = "far"

    edit(cap, break_)
    lines = reason(b, cap).splitlines()
    assert lines == [
        "capture.json: part_id: required field is missing",
        "capture.json: segments[0].images[1]: Input should be a valid string (got 7)",
        "capture.json: segments[1].pixel_to_part_mm[0][2]: Input should be a valid number, "
        "unable to parse string as a number (got 'far')",
    ]


def test_fewer_than_three_phase_shifts(paint):
    b, cap = paint

    def two(d):
        d["pattern"]["phase_shifts_rad"] = [0.0, 3.14]
        for seg in d["segments"]:
            seg["images"] = seg["images"][:2]

    edit(cap, two)
    assert (
        reason(b, cap)
        == "capture.json: pattern.phase_shifts_rad: needs at least 3 phase shifts, got 2"
    )


def test_shift_count_differs_from_image_count(paint):
    b, cap = paint
    edit(cap, lambda d: d["segments"][1]["images"].pop())
    assert reason(b, cap) == (
        "capture.json: segment 2 has 3 images but the pattern has 4 phase shifts; the counts must be equal"
    )


@pytest.mark.parametrize(
    "shifts", [[0.0, 0.0, 0.0], [0.0, 2 * math.pi, 1.0], [-math.pi, math.pi, 0.0, 0.0]]
)
def test_degenerate_phase_shifts(paint, shifts):
    b, cap = paint

    def set_(d):
        d["pattern"]["phase_shifts_rad"] = shifts
        for seg in d["segments"]:
            seg["images"] = (seg["images"] * 2)[: len(shifts)]

    edit(cap, set_)
    assert "distinct shift(s) modulo 2 pi; at least 3 are needed" in reason(b, cap)


def test_singular_pixel_to_part_map(paint):
    b, cap = paint
    edit(cap, lambda d: d["segments"][0].update(pixel_to_part_mm=[[0.1, 0.2, 0], [0.2, 0.4, 0]]))
    assert reason(b, cap) == (
        "capture.json: segments[0].pixel_to_part_mm: the 2x2 linear part is singular; "
        "pixels must map onto a surface area"
    )


def test_capture_id_station_id_and_day_must_match_the_folders(paint):
    b, cap = paint
    edit(cap, lambda d: d.update(capture_id="other"))
    assert (
        reason(b, cap)
        == f"capture.json: capture_id 'other' differs from its folder name '{cap.name}'"
    )
    edit(cap, lambda d: d.update(capture_id=cap.name, station_id="paint-09"))
    assert (
        reason(b, cap)
        == "capture.json: station_id 'paint-09' differs from its station folder 'paint-01'"
    )
    edit(cap, lambda d: d.update(station_id="paint-01", captured_at="2026-12-01T23:30:00-01:00"))
    assert reason(b, cap) == (
        "capture.json: captured_at 2026-12-02T00:30:00Z is on UTC day 2026-12-02, "
        "but the capture is in day folder '2026-12-01'"
    )


def test_empty_part_id(paint):
    b, cap = paint
    edit(cap, lambda d: d.update(part_id="  "))
    assert reason(b, cap) == "capture.json: part_id is empty"


def test_station_json_missing_invalid_or_of_another_kind(paint):
    b, cap = paint
    station_json = b.station_dir("paint-01") / "station.json"
    station_json.unlink()
    assert reason(b, cap) == "stations/paint-01/station.json: is missing"
    station_json.write_text('{"station_id": "paint-01", "kind": "laser"}')
    assert reason(b, cap).startswith("stations/paint-01/station.json: kind: Input should be")
    assert "paint-01" in Archive(b.root).station_problems
    write_json(station_json, {"station_id": "paint-07", "kind": "deflectometry"})
    assert (
        reason(b, cap)
        == "stations/paint-01/station.json: station_id 'paint-07' differs from its folder 'paint-01'"
    )
    write_json(station_json, {"station_id": "paint-01", "kind": "dual_view_weld"})
    assert reason(b, cap) == (
        "capture.json: kind 'deflectometry', but station paint-01 is a 'dual_view_weld' "
        "station (stations/paint-01/station.json)"
    )


def test_station_folder_missing(paint):
    b, cap = paint
    import shutil

    shutil.rmtree(b.station_dir("paint-01"))
    assert (
        reason(b, cap)
        == "stations/paint-01/station.json: is missing (no such station in the archive)"
    )


@pytest.mark.parametrize(
    ("path", "message"),
    [
        (
            "../escape.png",
            "capture.json: segments[0].images[0]: image path '../escape.png' leaves its folder ('..')",
        ),
        (
            "seg01/../../x.png",
            "capture.json: segments[0].images[0]: image path 'seg01/../../x.png' leaves its folder ('..')",
        ),
        (
            "/etc/passwd",
            "capture.json: segments[0].images[0]: image path '/etc/passwd' is absolute; it must be relative to its folder",
        ),
    ],
)
def test_path_outside_the_capture_folder(paint, path, message):
    b, cap = paint
    edit(cap, lambda d: d["segments"][0]["images"].__setitem__(0, path))
    assert reason(b, cap) == message


def test_symlink_leading_outside_the_capture_folder(paint, tmp_path):
    b, cap = paint
    outside = write_png(tmp_path / "outside.png", np.zeros((24, 32), np.uint8))
    img = cap / "seg01" / "p1.png"
    img.unlink()
    img.symlink_to(outside)
    message = reason(b, cap)
    assert message.startswith("seg01/p1.png: is a symbolic link that leads outside its folder")
    # a symlinked folder that leads outside is caught the same way
    b2 = ArchiveBuilder(tmp_path / "b2").paint_station()
    cap2 = b2.paint_capture()
    os.rename(cap2 / "seg02", tmp_path / "seg02_elsewhere")
    (cap2 / "seg02").symlink_to(tmp_path / "seg02_elsewhere")
    assert reason(b2, cap2).startswith("seg02/p1.png: is a symbolic link that leads outside")


def test_symlink_inside_the_capture_folder_is_fine(paint):
    b, cap = paint
    img = cap / "seg01" / "p1.png"
    (cap / "raw").mkdir()
    os.rename(img, cap / "raw" / "p1.png")
    img.symlink_to(cap / "raw" / "p1.png")
    assert open_one(b, cap).segment_images(1)[0].shape == (24, 32)


def test_capture_json_symlink_leading_outside(paint, tmp_path):
    b, cap = paint
    os.rename(cap / "capture.json", tmp_path / "elsewhere.json")
    (cap / "capture.json").symlink_to(tmp_path / "elsewhere.json")
    assert reason(b, cap).startswith(
        "capture.json: is a symbolic link that leads outside its folder"
    )


def test_image_missing(paint):
    b, cap = paint
    (cap / "seg02" / "p3.png").unlink()
    assert reason(b, cap) == "seg02/p3.png: image file is missing"
    assert open_one(b, cap, check_images=False).segments == [1, 2]  # headers not read
    with pytest.raises(CaptureInputError, match=r"^seg02/p3\.png: image file is missing$"):
        open_one(b, cap, check_images=False).segment_images(2)


def test_image_truncated(paint):
    b, cap = paint
    img = cap / "seg01" / "p2.png"
    img.write_bytes(img.read_bytes()[:-30])
    assert reason(b, cap) == "seg01/p2.png: truncated PNG (file does not end with an IEND chunk)"
    img.write_bytes(img.read_bytes()[:20])
    assert reason(b, cap) == "seg01/p2.png: truncated PNG (no complete IHDR chunk)"


def test_image_not_a_png(paint):
    b, cap = paint
    ok, buf = __import__("cv2").imencode(".jpg", np.zeros((24, 32), np.uint8))
    (cap / "seg01" / "p4.png").write_bytes(buf.tobytes())
    assert reason(b, cap) == "seg01/p4.png: not a PNG file (bad signature)"


def test_image_of_the_wrong_size(paint):
    b, cap = paint
    write_png(cap / "seg01" / "p3.png", np.zeros((24, 30), np.uint8))
    assert reason(b, cap) == (
        "seg01/p3.png: size 30x24, but seg01/p1.png is 32x24; all images of a capture share one size"
    )


def test_segments_of_different_sizes(paint):
    b, cap = paint
    for i in range(1, 5):
        write_png(cap / "seg02" / f"p{i}.png", np.zeros((20, 32), np.uint8))
    assert reason(b, cap) == (
        "seg02/p1.png: size 32x20, but seg01/p1.png is 32x24; all images of a capture share one size"
    )


def test_image_of_the_wrong_channel_count_or_depth(paint):
    b, cap = paint
    write_png(cap / "seg02" / "p2.png", np.zeros((24, 32, 3), np.uint8))
    assert reason(b, cap) == (
        "seg02/p2.png: 8-bit RGB (3 channel(s)); deflectometry images are one-channel 8 or 16 bit"
    )
    write_png(cap / "seg02" / "p2.png", np.zeros((24, 32), np.uint16))
    assert (
        reason(b, cap)
        == "seg02/p2.png: 16-bit, but seg02/p1.png is 8-bit; one segment has one bit depth"
    )


def test_corrupt_pixel_data_surfaces_when_decoding(paint):
    b, cap = paint
    img = cap / "seg02" / "p1.png"
    img.write_bytes(corrupt_idat(img.read_bytes()))
    capture = open_one(b, cap)  # headers are fine
    capture.segment_images(1)
    with pytest.raises(CaptureInputError, match=r"^seg02/p1\.png: PNG"):
        capture.segment_images(2)


def test_weld_image_checks(weld):
    b, cap = weld
    write_png(cap / "edge.png", np.zeros((24, 32), np.uint8))
    assert reason(b, cap) == "edge.png: 8-bit grey (1 channel(s)); weld images are 8-bit RGB"
    write_png(cap / "edge.png", np.zeros((24, 32, 3), np.uint8))
    write_png(cap / "top.png", np.zeros((30, 40, 3), np.uint8))
    assert reason(b, cap) == (
        "top.png: size 40x30, but calibration weld-01-2026-11-30 gives camera 'top' image_size 32x24"
    )
    (cap / "top.png").unlink()
    assert reason(b, cap) == "top.png: image file is missing"
    write_png(cap / "top.png", np.zeros((24, 32, 3), np.uint8))
    (cap / "top.png").write_bytes(corrupt_idat((cap / "top.png").read_bytes()))
    with pytest.raises(CaptureInputError, match=r"^top\.png: PNG"):
        open_one(b, cap).view_image("top")


def test_unknown_calibration_id_or_cad_id(weld):
    b, cap = weld
    edit(cap, lambda d: d.update(calibration_id="weld-01-1999-01-01"))
    assert reason(b, cap) == (
        "unknown calibration_id 'weld-01-1999-01-01': "
        "stations/weld-01/calibration/weld-01-1999-01-01.json does not exist"
    )
    edit(
        cap,
        lambda d: d.update(
            calibration_id="weld-01-2026-11-30", part=dict(d["part"], cad_id="nope")
        ),
    )
    assert reason(b, cap) == "unknown cad_id 'nope': stations/weld-01/cad/nope.json does not exist"
    (b.station_dir("weld-01") / "cad" / "box-v1.ply").unlink()
    edit(cap, lambda d: d["part"].update(cad_id="box-v1"))
    assert (
        reason(b, cap) == "unknown cad_id 'box-v1': stations/weld-01/cad/box-v1.ply does not exist"
    )


@pytest.mark.parametrize("field", ["calibration_id", "cad_id"])
@pytest.mark.parametrize("value", ["../../../archive", "a/b", ".hidden", ""])
def test_ids_that_would_reach_outside_are_rejected(weld, field, value):
    b, cap = weld
    if field == "cad_id":
        edit(cap, lambda d: d["part"].update(cad_id=value))
    else:
        edit(cap, lambda d: d.update(calibration_id=value))
    message = reason(b, cap)
    if field == "cad_id" and value == "":
        assert message == "capture.json: part.cad_id is required for dual_view_weld captures"
    else:
        where = "part.cad_id" if field == "cad_id" else "calibration_id"
        assert message.startswith(f"capture.json: {where} {value!r} cannot name a file")


def test_view_camera_not_in_calibration_or_station(weld):
    b, cap = weld
    edit(cap, lambda d: d["views"].append({"camera": "side", "image": "side.png"}))
    assert reason(b, cap) == (
        "capture.json: view camera 'side' is not a camera of station weld-01 (station.json cameras: top, edge)"
    )
    b.edit_json(b.station_dir("weld-01") / "station.json", lambda d: d.pop("cameras"))
    assert reason(b, cap) == (
        "capture.json: view camera 'side' is not in calibration weld-01-2026-11-30 (cameras: edge, top)"
    )


def _edit_calibration(b: ArchiveBuilder, fn) -> None:
    b.edit_json(b.station_dir("weld-01") / "calibration" / "weld-01-2026-11-30.json", fn)


CAL = "stations/weld-01/calibration/weld-01-2026-11-30.json"


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        (
            "K",
            [[40, 0, 16], [0, 40, 12]],
            "cameras.top.K: List should have at least 3 items after validation, not 2",
        ),
        (
            "t",
            [0.0, 0.0],
            "cameras.top.t: List should have at least 3 items after validation, not 2",
        ),
        (
            "dist",
            [0, 0, 0, 0, 0, 0],
            "cameras.top.dist: List should have at most 5 items after validation, not 6",
        ),
        (
            "R",
            [[1, 0, 0], [0, 1, 0], [0, 0]],
            "cameras.top.R[2]: List should have at least 3 items after validation, not 2",
        ),
        (
            "K",
            [[math.nan, 0, 16], [0, 40, 12], [0, 0, 1]],
            "cameras.top.K[0][0]: nan is not a finite number",
        ),
        ("t", [0.0, 0.0, math.inf], "cameras.top.t[2]: inf is not a finite number"),
        ("dist", [0, 0, 0, 0, 1e400], "cameras.top.dist[4]: inf is not a finite number"),
        (
            "K",
            [[40, 0, 16], [0, 40, 12], [0, 0, 2]],
            "cameras.top.K is not an OpenCV camera matrix",
        ),
        (
            "K",
            [[-40, 0, 16], [0, 40, 12], [0, 0, 1]],
            "cameras.top.K: focal lengths must be positive",
        ),
        (
            "R",
            [[1, 0, 0], [0, 1, 0], [0, 0, -1]],
            "cameras.top.R is not a rotation matrix (max |R R^T - I| = 0, det = -1",
        ),
        (
            "R",
            [[1, 0.01, 0], [0, 1, 0], [0, 0, 1]],
            "cameras.top.R is not a rotation matrix (max |R R^T - I| = 0.01",
        ),
    ],
)
def test_calibration_matrices(weld, field, value, message):
    b, cap = weld
    _edit_calibration(b, lambda d: d["cameras"]["top"].update({field: value}))
    assert reason(b, cap).startswith(f"{CAL}: {message}")


def test_calibration_rotation_tolerance(weld):
    b, cap = weld
    theta = 0.3
    r = [
        [math.cos(theta), -math.sin(theta), 0.0],
        [math.sin(theta), math.cos(theta), 0.0],
        [0.0, 0.0, 1.0],
    ]
    r_rounded = [[round(v, 9) for v in row] for row in r]  # within 1e-6: accepted
    _edit_calibration(b, lambda d: d["cameras"]["top"].update(R=r_rounded))
    assert r_rounded == open_one(b, cap).calibration.cameras["top"].R


def test_calibration_ids_must_match_the_file(weld):
    b, cap = weld
    _edit_calibration(b, lambda d: d.update(station_id="weld-02"))
    assert (
        reason(b, cap) == f"{CAL}: station_id 'weld-02' differs from its station folder 'weld-01'"
    )
    _edit_calibration(b, lambda d: d.update(station_id="weld-01", calibration_id="x"))
    assert reason(b, cap) == f"{CAL}: calibration_id 'x' differs from its file name"
    _edit_calibration(
        b, lambda d: d.update(calibration_id="weld-01-2026-11-30", schema="linesight.calibration/0")
    )
    assert (
        reason(b, cap)
        == f"{CAL}: unknown schema 'linesight.calibration/0' (expected 'linesight.calibration/1')"
    )


CAD_JSON = "stations/weld-01/cad/box-v1.json"


def test_triangle_face_length_differs_from_the_triangle_count(weld):
    b, cap = weld
    b.edit_json(
        b.station_dir("weld-01") / "cad" / "box-v1.json", lambda d: d["triangle_face"].pop()
    )
    assert reason(b, cap) == (
        f"{CAD_JSON}: triangle_face has 11 entries, but box-v1.ply has 12 triangles; there must be one per triangle"
    )


def test_triangle_face_index_out_of_range(weld):
    b, cap = weld
    b.edit_json(
        b.station_dir("weld-01") / "cad" / "box-v1.json",
        lambda d: d["triangle_face"].__setitem__(0, 6),
    )
    assert reason(b, cap) == f"{CAD_JSON}: triangle_face holds 1 indices outside 0..5 (e.g. 6)"


def test_ply_unreadable_or_with_bad_vertex_indices(weld):
    b, cap = weld
    ply = b.station_dir("weld-01") / "cad" / "box-v1.ply"
    ply.write_bytes(b"this is not a ply file")
    assert reason(b, cap).startswith(
        "stations/weld-01/cad/box-v1.ply: cannot be read as a PLY triangle mesh"
    )
    # a fresh archive object, because the failure is cached per station
    ascii_ply = (
        "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
        "element face 1\nproperty list uchar int vertex_indices\nend_header\n"
        "0 0 0\n1 0 0\n0 1 0\n3 0 1 7\n"
    )
    ply.write_text(ascii_ply)
    b.edit_json(
        b.station_dir("weld-01") / "cad" / "box-v1.json", lambda d: d.update(triangle_face=[0])
    )
    assert (
        reason(b, cap)
        == "stations/weld-01/cad/box-v1.ply: face vertex indices outside 0..2 (found 0..7)"
    )


def test_cached_station_failures_are_reported_for_every_capture(weld):
    b, cap = weld
    cap2 = b.weld_capture(day="2026-12-01", time="12:00:00")
    _edit_calibration(b, lambda d: d["cameras"]["top"].update(t=[0, 0]))
    problems = list(Archive(b.root).scan())
    assert [type(p) for p in problems] == [CaptureProblem, CaptureProblem]
    assert {p.capture_id for p in problems} == {cap.name, cap2.name}
    assert problems[0].error == problems[1].error


def test_duplicate_capture_ids_are_reported(archive_builder):
    b = archive_builder.paint_station()
    b.paint_capture("BMP-1-x", day="2026-12-01")
    b.paint_capture("BMP-1-x", day="2026-12-02", time="01:00:00")
    first, second = Archive(b.root).scan()
    assert isinstance(first, Capture)
    assert isinstance(second, CaptureProblem)
    assert second.error == (
        "capture.json: capture_id 'BMP-1-x' is not unique: captures/2026-12-01/paint-01/BMP-1-x has it too"
    )


def test_the_rest_carries_on(archive_builder):
    b = archive_builder.paint_station()
    b.weld_station()
    folders = [b.paint_capture(day="2026-12-01", time=f"0{h}:00:00") for h in range(1, 6)]
    welds = [b.weld_capture(day="2026-12-01", time=f"1{h}:00:00") for h in range(3)]
    bad = folders[2]
    (bad / "seg01" / "p5.png").write_bytes(b"garbage")
    items = list(Archive(b.root).scan())
    good = [i for i in items if isinstance(i, Capture)]
    problems = [i for i in items if isinstance(i, CaptureProblem)]
    assert len(good) == 7
    assert problems == [
        CaptureProblem(
            capture_id=bad.name,
            path=f"captures/2026-12-01/paint-01/{bad.name}",
            error="seg01/p5.png: not a PNG file (bad signature)",
        )
    ]
    assert {c.capture_id for c in good} == {f.name for f in folders + welds} - {bad.name}
    assert json.loads(json.dumps(problems[0].to_json())) == problems[0].to_json()


def test_captures_can_be_pickled_for_worker_processes(weld_archive, paint_archive):
    import pickle

    for b in (weld_archive, paint_archive):
        cap = next(iter(Archive(b.root).scan()))
        clone = pickle.loads(pickle.dumps(cap))
        assert clone.capture_id == cap.capture_id
        if clone.kind == "deflectometry":
            np.testing.assert_array_equal(clone.segment_images(1)[0], cap.segment_images(1)[0])
        else:
            np.testing.assert_array_equal(clone.view_image("edge"), cap.view_image("edge"))
