"""Typed models of every JSON file in a capture archive (archive-v1).

The models follow ``shared/spec/archive-v1.md`` to the letter: required fields are
required, unknown extra fields are ignored (never rejected), numbers must be finite,
image paths must stay inside the folder of the JSON file that names them.

They validate *structure*. Checks that need other files (does the image exist, is the
calibration id known, does ``triangle_face`` match the PLY) live in
:mod:`inspection.io.archive`.
"""

from __future__ import annotations

import math
import re
from datetime import UTC, datetime
from typing import Annotated, Any, Literal

from pydantic import (
    AfterValidator,
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    field_validator,
    model_validator,
)

__all__ = [
    "ArchiveInfo",
    "Calibration",
    "CameraCalibration",
    "CameraSigma",
    "CadInfo",
    "DotTarget",
    "PaintCapture",
    "PaintLabels",
    "PaintTruthDefect",
    "Pattern",
    "SeenIn",
    "Segment",
    "Station",
    "Uncertainty",
    "WeldCapture",
    "WeldLabels",
    "WeldSeam",
    "WeldTruthDefect",
    "WeldView",
    "safe_relative_path",
    "CAPTURE_SCHEMA",
    "LABELS_SCHEMA",
    "CALIBRATION_SCHEMA",
    "CAD_SCHEMA",
]

CAPTURE_SCHEMA = "linesight.capture/1"
LABELS_SCHEMA = "linesight.labels/1"
CALIBRATION_SCHEMA = "linesight.calibration/1"
CAD_SCHEMA = "linesight.cad/1"


class _Model(BaseModel):
    """Base: ignore unknown fields (archive-v1 Conventions), immutable."""

    model_config = ConfigDict(extra="ignore", frozen=True)


def safe_relative_path(value: str) -> str:
    """Reject absolute paths and any path that climbs out of its folder.

    archive-v1: "Image paths inside a JSON file are relative to that file's folder and
    must stay inside it (``..`` or absolute paths are invalid input)".
    """
    if not isinstance(value, str) or not value.strip():
        raise ValueError("image path must be a non-empty string")
    if "\x00" in value:
        raise ValueError(f"image path {value!r} contains a NUL byte")
    # Plain string tests rather than PurePosixPath / PureWindowsPath: the same decisions,
    # but this runs for every image of every capture at scan time (pathlib is ~10x slower).
    posix = value.replace("\\", "/")
    if posix.startswith("/") or _DRIVE.match(value):
        raise ValueError(f"image path {value!r} is absolute; it must be relative to its folder")
    if ".." in posix.split("/"):
        raise ValueError(f"image path {value!r} leaves its folder ('..')")
    return value


_DRIVE = re.compile(r"^[A-Za-z]:")  # a Windows drive, with or without a root ("C:x", "C:\\x")


RelPath = Annotated[str, AfterValidator(safe_relative_path)]


def _finite(value: float) -> float:
    if not math.isfinite(value):
        raise ValueError(f"{value!r} is not a finite number")
    return value


Finite = Annotated[float, AfterValidator(_finite)]
Vec3 = Annotated[list[Finite], Field(min_length=3, max_length=3)]
Vec2 = Annotated[list[Finite], Field(min_length=2, max_length=2)]
Row3 = Annotated[list[Finite], Field(min_length=3, max_length=3)]
Mat3 = Annotated[list[Row3], Field(min_length=3, max_length=3)]
Mat2x3 = Annotated[list[Row3], Field(min_length=2, max_length=2)]


def _iso_text(value: Any) -> Any:
    """archive-v1 times are ISO 8601 text; pydantic alone would also take unix seconds."""
    if not isinstance(value, str | datetime):
        raise ValueError(
            f"timestamp must be ISO 8601 UTC text (e.g. 2026-12-01T08:15:02Z), got {value!r}"
        )
    return value


def _utc(value: datetime) -> datetime:
    if value.tzinfo is None:
        raise ValueError(
            "timestamp must carry a time zone (ISO 8601 UTC, e.g. 2026-12-01T08:15:02Z)"
        )
    return value.astimezone(UTC)


UtcDatetime = Annotated[datetime, BeforeValidator(_iso_text), AfterValidator(_utc)]


# --------------------------------------------------------------------------- archive


class ArchiveInfo(_Model):
    """``archive.json``."""

    format: Literal["linesight-archive"]
    version: Literal[1]


class Station(_Model):
    """``stations/<station_id>/station.json``."""

    station_id: str
    kind: Literal["deflectometry", "dual_view_weld"]
    line: str | None = None
    cameras: list[str] | None = None


# --------------------------------------------------------------------------- paint


class PartInfo(_Model):
    family: str | None = None
    model: str | None = None
    colour: str | None = None
    cad_id: str | None = None


class Pattern(_Model):
    """Displayed fringe pattern: axis of variation and the known phase shifts."""

    axis: Literal["x", "y"]
    phase_shifts_rad: list[Finite]

    @field_validator("phase_shifts_rad")
    @classmethod
    def _at_least_three(cls, v: list[float]) -> list[float]:
        if len(v) < 3:
            raise ValueError(f"needs at least 3 phase shifts, got {len(v)}")
        return v


class Segment(_Model):
    segment: int
    images: list[RelPath]
    pixel_to_part_mm: Mat2x3


class PaintCapture(_Model):
    """``capture.json`` of a deflectometry capture."""

    schema_: Literal["linesight.capture/1"] = Field(alias="schema")
    kind: Literal["deflectometry"]
    capture_id: str
    part_id: str
    station_id: str
    captured_at: UtcDatetime
    part: PartInfo = PartInfo()
    pattern: Pattern
    segments: Annotated[list[Segment], Field(min_length=1)]

    @model_validator(mode="after")
    def _consistent(self) -> PaintCapture:
        n = len(self.pattern.phase_shifts_rad)
        seen: set[int] = set()
        for seg in self.segments:
            if seg.segment in seen:
                raise ValueError(f"segment {seg.segment} is listed twice")
            seen.add(seg.segment)
            if len(seg.images) != n:
                raise ValueError(
                    f"segment {seg.segment} has {len(seg.images)} images but the pattern "
                    f"has {n} phase shifts; the counts must be equal"
                )
        return self


class SeenIn(_Model):
    segment: int
    centroid_px: Vec2
    bbox_px: Annotated[list[int], Field(min_length=4, max_length=4)]


class PaintTruthDefect(_Model):
    defect_id: str
    type: str | None = None
    part_uv_mm: Vec2
    size_mm: Finite | None = None
    seen_in: list[SeenIn] = []


class PaintLabels(_Model):
    schema_: Literal["linesight.labels/1"] = Field(alias="schema")
    capture_id: str
    defects: list[PaintTruthDefect] = []


# --------------------------------------------------------------------------- weld


class WeldView(_Model):
    camera: str
    image: RelPath


class WeldCapture(_Model):
    """``capture.json`` of a dual-view weld capture."""

    schema_: Literal["linesight.capture/1"] = Field(alias="schema")
    kind: Literal["dual_view_weld"]
    capture_id: str
    part_id: str
    station_id: str
    captured_at: UtcDatetime
    part: PartInfo
    calibration_id: str
    views: Annotated[list[WeldView], Field(min_length=1)]

    @model_validator(mode="after")
    def _consistent(self) -> WeldCapture:
        if not self.part.cad_id:
            raise ValueError("part.cad_id is required for dual_view_weld captures")
        cams = [v.camera for v in self.views]
        if len(set(cams)) != len(cams):
            raise ValueError(f"a camera is listed twice in views: {cams}")
        return self


class CameraCalibration(_Model):
    """One camera: OpenCV pinhole + ``[k1, k2, p1, p2, k3]``; ``X_cam = R @ X_part + t``."""

    image_size: Annotated[list[int], Field(min_length=2, max_length=2)]
    K: Mat3
    dist: Annotated[list[Finite], Field(min_length=5, max_length=5)]
    R: Mat3
    t: Vec3

    @field_validator("image_size")
    @classmethod
    def _positive(cls, v: list[int]) -> list[int]:
        if min(v) <= 0:
            raise ValueError(f"image_size must be positive, got {v}")
        return v


class CameraSigma(_Model):
    f: Finite = 0.0
    c: Finite = 0.0
    rvec: Finite = 0.0
    t_mm: Finite = 0.0


class Uncertainty(_Model):
    pixel_sigma: Finite = 0.5
    camera_sigma: dict[str, CameraSigma] = {}


class Calibration(_Model):
    """``stations/<station>/calibration/<calibration_id>.json``."""

    schema_: Literal["linesight.calibration/1"] = Field(alias="schema")
    calibration_id: str
    station_id: str
    valid_from: UtcDatetime | None = None
    cameras: dict[str, CameraCalibration]
    uncertainty: Uncertainty | None = None


class WeldSeam(_Model):
    seam_id: str
    polyline_mm: Annotated[list[Vec3], Field(min_length=2)]
    width_mm: Finite


class CadInfo(_Model):
    """``stations/<station>/cad/<cad_id>.json``; ``triangle_face`` has one face index per PLY triangle."""

    schema_: Literal["linesight.cad/1"] = Field(alias="schema")
    cad_id: str
    face_names: Annotated[list[str], Field(min_length=1)]
    triangle_face: list[int]
    weld_seams: list[WeldSeam] = []

    @model_validator(mode="after")
    def _face_indices(self) -> CadInfo:
        n = len(self.face_names)
        bad = [i for i in self.triangle_face if not 0 <= i < n]
        if bad:
            raise ValueError(
                f"triangle_face holds {len(bad)} indices outside 0..{n - 1} (e.g. {bad[0]})"
            )
        return self


class WeldTruthDefect(_Model):
    model_config = ConfigDict(extra="ignore", frozen=True, populate_by_name=True)

    defect_id: str
    class_: Literal["scratch", "missing_weld"] = Field(alias="class")
    polyline_mm: Annotated[list[Vec3], Field(min_length=2)]
    cad_faces: list[str] = []


class WeldLabels(_Model):
    schema_: Literal["linesight.labels/1"] = Field(alias="schema")
    capture_id: str
    masks: dict[str, RelPath] = {}
    defects: list[WeldTruthDefect] = []


class DotTarget(_Model):
    """``calibration/<id>/dots/target.json``: a circle grid.

    Extra fields are kept (``target.model_extra``), not dropped: writers put per-image
    information there (e.g. the simulator's ``fixture_poses``) that calibration needs.
    """

    model_config = ConfigDict(extra="allow", frozen=True)

    rows: int
    cols: int
    spacing_mm: Finite
    symmetric: bool = True


def model_schemas() -> dict[str, dict[str, Any]]:
    """JSON Schemas of every archive file, keyed by a file-like name (for ``docs/schemas``)."""
    models: dict[str, type[BaseModel]] = {
        "archive": ArchiveInfo,
        "station": Station,
        "capture-deflectometry": PaintCapture,
        "capture-dual_view_weld": WeldCapture,
        "labels-deflectometry": PaintLabels,
        "labels-dual_view_weld": WeldLabels,
        "calibration": Calibration,
        "cad": CadInfo,
        "dots-target": DotTarget,
    }
    return {name: m.model_json_schema(by_alias=True) for name, m in models.items()}
