"""Circle-grid calibration images of the weld station's cameras (archive-v1 ``dots/``).

The target is a flat white plate with black dots on a symmetric grid (``rows`` x ``cols``,
``spacing_mm`` apart): OpenCV's ``cv2.findCirclesGrid`` finds it with its default blob
detector (dark blobs on a light background), ``patternSize = (cols, rows)``.

Target frame: dot ``(r, c)`` (row ``r`` in ``0..rows-1``, column ``c`` in ``0..cols-1``) is at
``X_target = [c * spacing_mm, r * spacing_mm, 0]``, index ``r * cols + c``; the plate's
printed side faces ``-z``. A pose ``(R, t)`` places the target in the module frame:
``X_module = R @ X_target + t``.

Two kinds of images are rendered per camera, with the true camera (distortion included):

* ``<camera>_0 .. <camera>_{n-1}``: the target held at random poses that fill the view
  (for the intrinsics); their poses are truth only;
* fixture images: the target on the station's calibration fixture, at poses known in the
  module frame (for the extrinsics); ``target.json`` gives them in ``fixture_poses``.

Each pixel's ray is intersected with the plate analytically; a dot's edge is anti-aliased
over the pixel's footprint on the plate.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from inspection.simulate.weld_render import Optics, camera_rays, camera_response
from inspection.weld.camera import Camera, project_points, rotation_from_rvec

__all__ = [
    "DotTargetSpec",
    "dot_calibration_set",
    "fixture_target_poses",
    "random_target_pose",
    "render_dots",
    "target_points",
]


@dataclass(frozen=True)
class DotTargetSpec:
    """A symmetric circle grid on a plate (mm)."""

    rows: int = 7
    cols: int = 9
    spacing_mm: float = 10.0
    dot_diameter_mm: float = 5.0
    margin_mm: float = 8.0  # plate border beyond the outer dot centres

    def to_dict(self) -> dict[str, Any]:
        """archive-v1 ``target.json`` fields (plus the documented ``dot_diameter_mm``)."""
        return {
            "rows": self.rows,
            "cols": self.cols,
            "spacing_mm": self.spacing_mm,
            "symmetric": True,
            "dot_diameter_mm": self.dot_diameter_mm,
        }

    @property
    def plate_corners(self) -> np.ndarray:
        """(4, 3) float64 plate corners, target frame."""
        m = self.margin_mm
        x1 = (self.cols - 1) * self.spacing_mm + m
        y1 = (self.rows - 1) * self.spacing_mm + m
        return np.array([[-m, -m, 0.0], [x1, -m, 0.0], [x1, y1, 0.0], [-m, y1, 0.0]])

    @property
    def dot_extent(self) -> np.ndarray:
        """(4, 3) float64 corners of the dots' extent (outer centres + radius + 2 mm)."""
        m = self.dot_diameter_mm / 2 + 2.0
        x1 = (self.cols - 1) * self.spacing_mm + m
        y1 = (self.rows - 1) * self.spacing_mm + m
        return np.array([[-m, -m, 0.0], [x1, -m, 0.0], [x1, y1, 0.0], [-m, y1, 0.0]])

    @property
    def center(self) -> np.ndarray:
        return np.array(
            [(self.cols - 1) * self.spacing_mm / 2, (self.rows - 1) * self.spacing_mm / 2, 0.0]
        )


def target_points(spec: DotTargetSpec) -> np.ndarray:
    """(rows * cols, 3) float64 dot centres in the target frame, row-major (``r * cols + c``)."""
    r, c = np.mgrid[0 : spec.rows, 0 : spec.cols]
    return np.column_stack(
        [c.ravel() * spec.spacing_mm, r.ravel() * spec.spacing_mm, np.zeros(r.size)]
    )


def render_dots(
    camera: Camera,
    spec: DotTargetSpec,
    R: Any,
    t: Any,
    rng: np.random.Generator | None = None,
    *,
    optics: Optics | None = None,
    light_gradient: float = 0.25,
) -> np.ndarray:
    """Raw camera image of the dot target at pose ``X_module = R @ X_target + t``.

    Parameters
    ----------
    camera : Camera
        The true camera (distortion included).
    spec : DotTargetSpec
    R : (3, 3) float
    t : (3,) float, mm
    rng : numpy.random.Generator, optional
        Sensor noise and the lighting gradient's direction.
    optics : Optics, optional
        Default: the station optics without glare.
    light_gradient : float
        Relative brightness change across the plate (uneven lighting).

    Returns
    -------
    (H, W, 3) uint8 RGB
    """
    R = np.asarray(R, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)
    w, h = camera.image_size
    center, dirs = camera_rays(camera)
    normal = R[:, 2]
    denom = dirs @ normal
    lam = ((t - center) @ normal) / np.where(np.abs(denom) < 1e-12, 1e-12, denom)
    X = center + lam[:, None] * dirs
    local = (X - t) @ R  # target-frame coordinates (R.T @ (X - t))
    a, b = local[:, 0], local[:, 1]
    corners = spec.plate_corners
    on_plate = (
        (lam > 0)
        & (a >= corners[0, 0])
        & (a <= corners[1, 0])
        & (b >= corners[0, 1])
        & (b <= corners[2, 1])
    )
    s = spec.spacing_mm
    c = np.clip(np.round(a / s), 0, spec.cols - 1)
    r = np.clip(np.round(b / s), 0, spec.rows - 1)
    dist = np.hypot(a - c * s, b - r * s)
    cos_i = np.clip(np.abs(denom), 0.1, 1.0)
    foot = lam / camera.K[0, 0] / cos_i  # pixel footprint on the plate, mm (upper bound)
    radius = spec.dot_diameter_mm / 2
    dot = np.clip((radius + 0.5 * foot - dist) / np.maximum(foot, 1e-9), 0.0, 1.0)
    g = rng.normal(size=2) if rng is not None else np.array([1.0, 0.0])
    g = g / np.linalg.norm(g)
    ext = np.ptp(corners[:, :2], axis=0)
    shade = 1.0 + light_gradient * (
        ((a - spec.center[0]) * g[0] / ext[0]) + ((b - spec.center[1]) * g[1] / ext[1])
    )
    white, black = 0.75, 0.04
    level = np.where(on_plate, (white * (1 - dot) + black * dot) * shade, 0.015).astype(np.float32)
    img = np.repeat(level.reshape(h, w, 1), 3, axis=2)
    opt = optics if optics is not None else Optics(glare=0.0)
    return camera_response(img, camera, opt, rng)


def _inside(camera: Camera, pts: np.ndarray, margin: float) -> bool:
    px = project_points(pts, camera)
    w, h = camera.image_size
    return bool(
        np.all(np.isfinite(px))
        and np.all(px[:, 0] >= margin * w)
        and np.all(px[:, 0] <= (1 - margin) * w - 1)
        and np.all(px[:, 1] >= margin * h)
        and np.all(px[:, 1] <= (1 - margin) * h - 1)
    )


def random_target_pose(
    rng: np.random.Generator,
    camera: Camera,
    spec: DotTargetSpec,
    *,
    distance_mm: tuple[float, float] = (285.0, 330.0),
    tilt_deg: float = 25.0,
    max_tries: int = 200,
) -> tuple[np.ndarray, np.ndarray]:
    """A random target pose in front of ``camera`` with the whole plate in view.

    Returns ``(R, t)`` with ``X_module = R @ X_target + t``.
    """
    for _ in range(max_tries):
        tilt = rotation_from_rvec(
            [
                np.deg2rad(rng.uniform(-tilt_deg, tilt_deg)),
                np.deg2rad(rng.uniform(-tilt_deg, tilt_deg)),
                np.deg2rad(rng.uniform(-10, 10)),
            ]
        )
        R_cam = tilt  # target axes in the camera frame (target z away from the camera)
        depth = rng.uniform(*distance_mm)
        offset = np.array([rng.uniform(-8, 8), rng.uniform(-6, 6), depth])
        t_cam = offset - R_cam @ spec.center
        # camera frame -> module frame
        R = camera.R.T @ R_cam
        t = camera.R.T @ (t_cam - camera.t)
        if _inside(camera, spec.dot_extent @ R.T + t, 0.02):
            return R, t
    raise RuntimeError(f"camera {camera.name!r}: found no target pose with the whole plate in view")


def fixture_target_poses(
    aim_mm: Any, spec: DotTargetSpec
) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """The calibration fixture's two known target poses in the module frame.

    The fixture holds the plate facing the bisector of the two optical axes (45 degrees
    between the top and front faces) at the point both cameras aim at (pose ``A``), and
    turned by 5 degrees about its normal and shifted 3 mm along ``x`` (pose ``B``). Both
    cameras see both poses.
    """
    aim = np.asarray(aim_mm, dtype=np.float64)
    c45 = np.sqrt(0.5)
    x_t = np.array([1.0, 0.0, 0.0])
    z_t = np.array([0.0, c45, -c45])  # away from the cameras
    y_t = np.cross(z_t, x_t)
    R_a = np.column_stack([x_t, y_t, z_t])
    out = {}
    for key, angle, shift in (("A", 0.0, 0.0), ("B", 5.0, 3.0)):
        spin = rotation_from_rvec(np.deg2rad(angle) * z_t)
        R = spin @ R_a
        centre = aim + np.array([shift, 0.0, 0.0])
        out[key] = (R, centre - R @ spec.center)
    return out


def dot_calibration_set(
    rng: np.random.Generator,
    cameras: dict[str, Camera],
    aim_mm: Any,
    *,
    spec: DotTargetSpec | None = None,
    n_intrinsic: int = 6,
) -> tuple[dict[str, np.ndarray], dict[str, dict[str, Any]], dict[str, dict[str, Any]]]:
    """All dot images of a station.

    Parameters
    ----------
    rng : numpy.random.Generator
    cameras : dict of str to Camera
        True cameras.
    aim_mm : (3,) float
        Where the cameras aim (the fixture holds the target there).
    spec : DotTargetSpec, optional
    n_intrinsic : int
        Random poses per camera.

    Returns
    -------
    images : dict of image name (``<camera>_<k>``) to (H, W, 3) uint8
    fixture_poses : dict of image name to {"R", "t"}
        The known fixture poses (module frame) of the fixture images: ``target.json``.
    true_poses : dict of image name to {"R", "t"}
        Every image's true pose (module frame), intrinsic ones included: truth only.
    """
    spec = DotTargetSpec() if spec is None else spec
    fixtures = fixture_target_poses(aim_mm, spec)
    images: dict[str, np.ndarray] = {}
    fixture_out: dict[str, dict[str, Any]] = {}
    truth: dict[str, dict[str, Any]] = {}
    for name, cam in cameras.items():
        poses = [random_target_pose(rng, cam, spec) for _ in range(n_intrinsic)]
        keys = [f"{name}_{k}" for k in range(n_intrinsic)]
        for j, (_, pose) in enumerate(sorted(fixtures.items())):
            poses.append(pose)
            keys.append(f"{name}_{n_intrinsic + j}")
            fixture_out[keys[-1]] = {"R": pose[0].tolist(), "t": pose[1].tolist()}
        for key, (R, t) in zip(keys, poses, strict=True):
            images[key] = render_dots(cam, spec, R, t, rng)
            truth[key] = {"R": R.tolist(), "t": t.tolist()}
    return images, fixture_out, truth
