"""``linesight calibrate ARCHIVE STATION CALIBRATION_ID``: calibrate a weld station from dots.

Reads the circle-grid images ``stations/<station>/calibration/<id>/dots/`` (archive-v1),
calibrates every camera of the station with :func:`inspection.weld.calibration.calibrate_camera`
(intrinsics, distortion, extrinsics in the module frame from the images taken at the
fixture poses that ``target.json`` lists in ``fixture_poses``, and 1-sigma uncertainties),
and writes ``stations/<station>/calibration/<id>.json`` in archive-v1's format, the
``uncertainty`` block included. See ``docs/calibration.md``.

An existing calibration file is never replaced silently: without ``--force`` the command
refuses; with ``--force`` the previous file is kept next to it as
``<id>.json.<YYYYmmddTHHMMSSZ>.bak`` (a name no reader opens). ``--out FILE`` writes
elsewhere (the same rules apply to ``FILE``).

Exit status: 0 on success, 2 on bad input (no such archive or station, no ``dots`` folder
or ``target.json``, an invalid ``fixture_poses`` entry, a grid found in too few images,
no usable fixture image, an existing output without ``--force``), with one line on stderr
naming the file or option and the problem.
"""

from __future__ import annotations

import json
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import typer

TARGET_TIME_FIELDS = ("valid_from", "captured_at")
ROTATION_TOLERANCE = 1e-6


class CalibrateInputError(Exception):
    """Bad input: the message names the file, field or option and the problem."""


def _iso_utc(value: Any, where: str) -> str:
    """Normalise an ISO 8601 time with a zone to ``YYYY-MM-DDTHH:MM:SSZ``."""
    if isinstance(value, datetime):
        ts = value
    else:
        try:
            ts = datetime.fromisoformat(str(value))
        except ValueError:
            raise CalibrateInputError(
                f"{where}: {value!r} is not an ISO 8601 time (e.g. 2026-11-30T06:00:00Z)"
            ) from None
    if ts.tzinfo is None:
        raise CalibrateInputError(
            f"{where}: {value!r} has no time zone; give UTC, e.g. 2026-11-30T06:00:00Z"
        )
    return ts.astimezone(UTC).strftime("%Y-%m-%dT%H:%M:%SZ")


def _valid_from(
    option: str | None, extra: dict[str, Any], target_name: str, now: datetime
) -> tuple[str, str]:
    """(valid_from, where it came from): the option, else target.json's own time, else now."""
    if option is not None:
        return _iso_utc(option, "--valid-from"), "--valid-from"
    for key in TARGET_TIME_FIELDS:
        if extra.get(key) is not None:
            return _iso_utc(extra[key], f"{target_name}: {key}"), f"target.json {key}"
    return _iso_utc(now, "now"), "the time of this run (no --valid-from, no time in target.json)"


def _fixture_poses(extra: dict[str, Any], target_name: str) -> dict[str, tuple[Any, Any]]:
    """Validated ``fixture_poses``: image name -> (R (3, 3), t (3,)), module frame."""
    import numpy as np

    raw = extra.get("fixture_poses")
    if raw is None:
        raise CalibrateInputError(
            f"{target_name}: has no fixture_poses (image name -> {{'R', 't'}} of the target "
            "in the module frame), so the extrinsics in the module frame cannot be found"
        )
    if not isinstance(raw, dict) or not raw:
        raise CalibrateInputError(
            f"{target_name}: fixture_poses must be a non-empty object, got {raw!r}"
        )
    poses = {}
    for name, pose in raw.items():
        where = f"{target_name}: fixture_poses.{name}"
        if not isinstance(pose, dict) or "R" not in pose or "t" not in pose:
            raise CalibrateInputError(f"{where}: must be an object with 'R' (3x3) and 't' (3)")
        try:
            R = np.array(pose["R"], dtype=np.float64)
            t = np.array(pose["t"], dtype=np.float64)
        except (TypeError, ValueError):
            raise CalibrateInputError(f"{where}: R and t must be numbers") from None
        if R.shape != (3, 3) or t.shape != (3,):
            raise CalibrateInputError(
                f"{where}: R must be 3x3 and t 3 numbers, got {R.shape} and {t.shape}"
            )
        if not (np.all(np.isfinite(R)) and np.all(np.isfinite(t))):
            raise CalibrateInputError(f"{where}: R and t must be finite")
        err = float(np.abs(R @ R.T - np.eye(3)).max())
        if err > ROTATION_TOLERANCE or np.linalg.det(R) < 0:
            raise CalibrateInputError(
                f"{where}.R is not a rotation (|R R^T - I| = {err:.2e}, det = {np.linalg.det(R):.6f})"
            )
        poses[str(name)] = (R, t)
    return poses


def _backup_path(path: Path, now: datetime) -> Path:
    stamp = now.astimezone(UTC).strftime("%Y%m%dT%H%M%SZ")
    candidate = path.with_name(f"{path.name}.{stamp}.bak")
    k = 1
    while candidate.exists():
        candidate = path.with_name(f"{path.name}.{stamp}-{k}.bak")
        k += 1
    return candidate


def calibrate_station(
    archive_root: Path,
    station_id: str,
    calibration_id: str,
    *,
    valid_from: str | None = None,
    out: Path | None = None,
    force: bool = False,
    fix_k3: bool = False,
    pixel_sigma: float = 0.5,
    now: datetime | None = None,
) -> dict[str, Any]:
    """Calibrate a station's cameras from its dot images and write the calibration file.

    Parameters
    ----------
    archive_root : Path
    station_id, calibration_id : str
    valid_from : str, optional
        ISO 8601 with a zone; default ``target.json``'s ``valid_from`` or ``captured_at``,
        else ``now``.
    out : Path, optional
        Write here instead of ``stations/<station>/calibration/<id>.json``.
    force : bool
        Replace an existing file, keeping it as ``<name>.<stamp>.bak``.
    fix_k3 : bool
        Hold ``k3`` at 0.
    pixel_sigma : float
        Written to ``uncertainty.pixel_sigma``: the 1-sigma (px) with which defect pixels
        (mask skeletons) are localised, which the 3-D lifting propagates. The dot-centre
        residual is reported as ``dot_rms_px``; it is far smaller and not a defect-pixel
        sigma. Default 0.5 px (archive-v1's example).
    now : datetime, optional
        The time of this run (tests pass one); default the current UTC time.

    Returns
    -------
    dict
        The report that ``--json`` prints.

    Raises
    ------
    CalibrateInputError
        Any bad input, with a message naming the file or option.
    """
    import numpy as np

    from inspection.io.archive import Archive, ArchiveError, CaptureInputError
    from inspection.io.models import Calibration
    from inspection.io.writer import write_bytes_atomic, write_json
    from inspection.weld.calibration import (
        CalibrationError,
        CircleGrid,
        calibrate_camera,
        detect_views,
        pooled_pixel_sigma,
        station_calibration_dict,
    )

    now = datetime.now(UTC).replace(microsecond=0) if now is None else now
    if valid_from is not None:
        _iso_utc(valid_from, "--valid-from")  # fail before the slow part
    try:
        archive = Archive(archive_root)
    except ArchiveError as exc:
        raise CalibrateInputError(str(exc)) from None
    if station_id not in archive.stations:
        reason = archive.station_problems.get(
            station_id, f"stations/{station_id}/station.json: is missing (no such station)"
        )
        raise CalibrateInputError(reason)
    station = archive.stations[station_id]
    if station.kind != "dual_view_weld":
        raise CalibrateInputError(
            f"stations/{station_id}/station.json: kind is {station.kind!r}; only dual_view_weld "
            "stations are calibrated from dots"
        )
    rel = f"stations/{station_id}/calibration/{calibration_id}"
    target_path = Path(out) if out is not None else archive.root / f"{rel}.json"
    if target_path.exists() and not force:
        raise CalibrateInputError(
            f"{target_path}: already exists; pass --force to replace it (the old file is kept "
            "as a .bak next to it) or --out FILE to write elsewhere"
        )
    if target_path.is_dir():
        raise CalibrateInputError(f"{target_path}: is a folder, not a calibration file")

    try:
        target, images = archive.dots(station_id, calibration_id)
        paths = archive.dot_image_paths(station_id, calibration_id)
    except (CaptureInputError, ArchiveError) as exc:
        raise CalibrateInputError(str(exc)) from None
    target_name = f"{rel}/dots/target.json"
    extra = dict(target.model_extra or {})
    diameter = extra.get("dot_diameter_mm")
    if diameter is not None and (
        isinstance(diameter, bool) or not isinstance(diameter, int | float)
    ):
        raise CalibrateInputError(
            f"{target_name}: dot_diameter_mm must be a number, got {diameter!r}"
        )
    try:
        grid = CircleGrid(target.rows, target.cols, target.spacing_mm, target.symmetric, diameter)
    except ValueError as exc:
        raise CalibrateInputError(f"{target_name}: {exc}") from None
    fixture = _fixture_poses(extra, target_name)
    stamp, stamp_source = _valid_from(valid_from, extra, target_name, now)

    cameras = list(station.cameras) if station.cameras else sorted(images)
    missing = [c for c in cameras if not images.get(c)]
    if missing:
        raise CalibrateInputError(
            f"{rel}/dots: no images of camera(s) {', '.join(missing)} (expected <camera>_<k>.png "
            f"for every camera of station.json: {', '.join(cameras)})"
        )
    unknown = sorted(set(images) - set(cameras))
    if unknown:
        raise CalibrateInputError(
            f"{rel}/dots: images of camera(s) {', '.join(unknown)}, which station.json does not "
            f"list (its cameras: {', '.join(cameras)})"
        )
    all_names = {p.stem for c in cameras for p in paths[c]}
    notes = [
        f"{target_name}: fixture_poses names {n}, which has no image in dots/"
        for n in sorted(set(fixture) - all_names)
    ]

    results = []
    for cam in cameras:
        names = [p.stem for p in paths[cam]]
        detections = detect_views(images[cam], names, grid)
        try:
            results.append(calibrate_camera(cam, detections, grid, fixture, fix_k3=fix_k3))
        except CalibrationError as exc:
            raise CalibrateInputError(f"{rel}/dots: {exc}") from None

    doc = station_calibration_dict(
        results,
        pixel_sigma=pixel_sigma,
        calibration_id=calibration_id,
        station_id=station_id,
        valid_from=stamp,
    )
    Calibration.model_validate(doc)  # the archive-v1 model; a failure here is a bug
    backup = None
    if target_path.exists():
        backup = _backup_path(target_path, now)
        write_bytes_atomic(backup, target_path.read_bytes())
    write_json(target_path, doc)
    if out is None:  # read it back the way every consumer will
        Archive(archive.root).calibration(station_id, calibration_id)
    return {
        "archive": str(archive.root),
        "station_id": station_id,
        "calibration_id": calibration_id,
        "written": str(target_path),
        "backup": str(backup) if backup else None,
        "valid_from": stamp,
        "valid_from_source": stamp_source,
        "fix_k3": fix_k3,
        "pixel_sigma": doc["uncertainty"]["pixel_sigma"],
        "dot_rms_px": pooled_pixel_sigma(results),
        "cameras": [r.to_json() for r in results],
        "warnings": notes + [f"camera {r.camera.name}: {w}" for r in results for w in r.warnings],
        "rms_px": {r.camera.name: r.rms_px for r in results},
        "max_fixture_spread_mm": float(np.max([r.fixture_spread_mm for r in results])),
    }


def _print_report(report: dict[str, Any]) -> None:
    from rich.console import Console
    from rich.table import Table

    console = Console(soft_wrap=True, highlight=False)
    for cam in report["cameras"]:
        views = cam["views"]
        used = [v["name"] for v in views if v["status"] == "used"]
        console.print(
            f"[bold]camera {cam['camera']}[/] ({cam['image_size'][0]}x{cam['image_size'][1]}): "
            f"reprojection RMS {cam['rms_px']:.4f} px, {len(used)} of {len(views)} views used",
            markup=True,
        )
        for v in views:
            if v["status"] != "used":
                console.print(f"  {v['name']} {v['status']}: {v['reason']}", markup=False)
        s = cam["sigma"]
        K = cam["K"]
        table = Table(show_edge=False, pad_edge=False)
        for col in ("parameter", "value", "1-sigma", "unit"):
            table.add_column(col, justify="left" if col in ("parameter", "unit") else "right")
        rows = [
            ("fx", K[0][0], s["fx"], "px"),
            ("fy", K[1][1], s["fy"], "px"),
            ("cx", K[0][2], s["cx"], "px"),
            ("cy", K[1][2], s["cy"], "px"),
        ]
        rows += [
            (k, v, sd, "")
            for k, v, sd in zip(("k1", "k2", "p1", "p2", "k3"), cam["dist"], s["dist"], strict=True)
        ]
        from inspection.weld.camera import rvec_from_rotation

        rvec = rvec_from_rotation(cam["R"])
        rows += [(f"rvec[{i}]", rvec[i], s["rvec"][i], "rad") for i in range(3)]
        rows += [(f"t[{i}]", cam["t"][i], s["t_mm"][i], "mm") for i in range(3)]
        rows += [(f"centre[{i}]", cam["center_mm"][i], s["center_mm"][i], "mm") for i in range(3)]
        for name, value, sd, unit in rows:
            table.add_row(name, f"{value:.6g}", f"{sd:.3g}", unit)
        console.print(table)
        if any(v["fixture"] and v["status"] == "used" for v in views):
            console.print(
                f"  fixture images agree within {cam['fixture_spread_deg']:.4f} deg, "
                f"{cam['fixture_spread_mm']:.3f} mm",
                markup=False,
            )
    for w in report["warnings"]:
        console.print(f"[yellow]warning:[/] {w}", markup=True)
    console.print(
        f"pixel_sigma {report['pixel_sigma']:.4f} px; valid_from {report['valid_from']} "
        f"(from {report['valid_from_source']})",
        markup=False,
    )
    if report["backup"]:
        console.print(f"kept the previous calibration as {report['backup']}", markup=False)
    console.print(f"wrote {report['written']}", markup=False)


def calibrate(
    archive: Path = typer.Argument(..., help="The archive folder (the one holding archive.json)."),
    station: str = typer.Argument(..., help="Station id of a dual_view_weld station."),
    calibration_id: str = typer.Argument(..., help="Calibration id: reads calibration/<id>/dots/."),
    valid_from: str = typer.Option(
        None,
        "--valid-from",
        help="ISO 8601 UTC time the calibration holds from; default target.json's valid_from "
        "or captured_at, else now.",
    ),
    out: Path = typer.Option(None, "--out", help="Write the calibration file here instead."),
    force: bool = typer.Option(
        False, "--force", help="Replace an existing calibration file (the old one is kept as .bak)."
    ),
    fix_k3: bool = typer.Option(False, "--fix-k3", help="Hold the distortion coefficient k3 at 0."),
    pixel_sigma: float = typer.Option(
        0.5,
        "--pixel-sigma",
        min=0.0,
        help="1-sigma (px) of defect-pixel localisation written to uncertainty.pixel_sigma "
        "(the dot residual is reported separately).",
    ),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON report instead of tables."),
) -> None:
    """Calibrate a weld station's cameras from circle-grid images; write <id>.json.

    Exits 0 on success, 2 on bad input.
    """
    try:
        report = calibrate_station(
            archive,
            station,
            calibration_id,
            valid_from=valid_from,
            out=out,
            force=force,
            fix_k3=fix_k3,
            pixel_sigma=pixel_sigma,
        )
    except CalibrateInputError as exc:
        if as_json:
            typer.echo(json.dumps({"ok": False, "error": str(exc)}))
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None
    if as_json:
        typer.echo(json.dumps({"ok": True, **report}, indent=1))
    else:
        _print_report(report)


def register(app: typer.Typer, simulate_app: typer.Typer) -> None:
    app.command("calibrate")(calibrate)
