"""Per-view alignment of the nominal CAD to the module as each view sees it.

The weld paper (Sec. 3) aligns "the camera frames with the CAD model" from images of the
module. The module in the fixture is not where the nominal CAD puts it: the fixture's
rigid pose error (about 0.25 mm and 0.2 degrees per axis on the simulated station) moves
the real surface by about 0.5 mm along its normal over the weld area, and each busbar sits
a little off its drawing position. A single-view point ray-cast onto the *nominal* CAD
carries that offset along its viewing ray, amplified by ``1 / cos(incidence)``: 2 mm at the
75 degrees at which each camera of the station sees one of the two faces.

Here the CAD is registered to each capture's images (:func:`align_views`): a rigid pose
``H_k`` per view (``X = R Y + t``, ``Y`` on the nominal CAD) and a small offset per part
(busbars, screws) shared by the views, such that each calibrated camera sees the CAD's
contrast edges (part outlines, the housing's silhouette; :mod:`.edges`) where its image
shows them. A ray cast onto the aligned CAD then lands where the camera actually sees the
surface; what remains is the camera's own calibration error, which moves the point with
the camera (a few tenths of a mm) instead of sliding it along a grazing ray.

Why one pose per view: ``H_k = E_k G``, the fixture pose ``G`` (shared) seen through the
camera's calibration error ``E_k`` (its own). A single shared pose would put each view's
points where the *other* view sees the surface, and the difference of the two calibration
errors would again be amplified along a grazing ray. The two poses are estimated jointly:
their prior covariance has the fixture's part in common (:func:`pose_prior`), so the
direction one view cannot see (a face seen square on moves along the view's own rays) is
filled in from the other view, within the calibration's uncertainty.

:class:`CadPose` is a view's result with its covariance; :func:`posed_hits` casts a view's
rays onto the aligned CAD using the nominal CAD's Embree scene (the rays move, not the
mesh); :func:`aligned_ray_cast_covariance` is Eq. (6) for such points.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from scipy.ndimage import gaussian_filter

from inspection.weld.camera import Camera, points_to_camera, rotation_from_rvec, rvec_from_rotation
from inspection.weld.lifting._arrays import as_points
from inspection.weld.lifting.edges import EdgeModel, edge_candidates
from inspection.weld.lifting.projection import projection_jacobians
from inspection.weld.lifting.raycast import CadSurface, RayHits
from inspection.weld.lifting.uncertainty import CalibrationSigma, ray_cast_jacobian

__all__ = [
    "AlignmentSettings",
    "CadPose",
    "ViewAlignment",
    "align_views",
    "aligned_ray_cast_covariance",
    "pose_prior",
    "posed_hits",
    "rvec_module_twist_matrix",
]


def _unskew(S: np.ndarray) -> np.ndarray:
    """The vector of a (near) skew-symmetric 3 x 3 matrix (of its antisymmetric part)."""
    A = 0.5 * (S - S.T)
    return np.array([A[2, 1], A[0, 2], A[1, 0]])


def _skew(v: np.ndarray) -> np.ndarray:
    """Cross-product matrices of the rows of ``v`` ((n, 3) -> (n, 3, 3), (3,) -> (3, 3))."""
    v = np.asarray(v, dtype=np.float64)
    out = np.zeros(v.shape[:-1] + (3, 3))
    out[..., 0, 1], out[..., 0, 2] = -v[..., 2], v[..., 1]
    out[..., 1, 0], out[..., 1, 2] = v[..., 2], -v[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -v[..., 1], v[..., 0]
    return out


# --------------------------------------------------------------------------- the pose
@dataclass(frozen=True, eq=False)
class CadPose:
    """Where one view sees the module relative to the nominal CAD.

    A point ``Y`` of the nominal CAD on part ``b`` is seen at ``X = R Y + t + o_b``
    (module frame, mm): a rigid pose of the whole module and a small offset of each part
    from its drawing position (the main part, the housing, has none). The identity is the
    nominal CAD.

    Attributes
    ----------
    rotation : (3, 3) float64
    translation_mm : (3,) float64
    center_mm : (3,) float64, module frame
        Reference point of ``covariance``: the rigid pose is the twist ``(omega, tau)``
        about it, ``X = center + exp(omega) (Y - center) + tau``, which keeps the rotation
        and translation errors nearly uncorrelated.
    body_offsets_mm : (B, 3) float64
        ``o_b`` of every part (:attr:`CadSurface.triangle_body`), module frame.
    covariance : (6 + 3 B, 6 + 3 B) float64
        Of ``(omega (rad), tau (mm), o_0, ..., o_{B-1} (mm))``.
    n_features : int
        Image measurements the pose rests on.
    """

    rotation: np.ndarray
    translation_mm: np.ndarray
    center_mm: np.ndarray
    body_offsets_mm: np.ndarray
    covariance: np.ndarray
    n_features: int = 0

    def __post_init__(self) -> None:
        R = np.asarray(self.rotation, dtype=np.float64)
        t = np.asarray(self.translation_mm, dtype=np.float64).reshape(-1)
        c = np.asarray(self.center_mm, dtype=np.float64).reshape(-1)
        o = np.asarray(self.body_offsets_mm, dtype=np.float64).reshape(-1, 3)
        S = np.asarray(self.covariance, dtype=np.float64)
        k = 6 + 3 * len(o)
        if R.shape != (3, 3) or t.shape != (3,) or c.shape != (3,) or S.shape != (k, k):
            raise ValueError(
                "CadPose needs rotation (3, 3), translation_mm (3,), center_mm (3,), "
                f"body_offsets_mm (B, 3) and covariance (6 + 3 B, 6 + 3 B) = ({k}, {k}); got "
                f"{R.shape}, {t.shape}, {c.shape}, {o.shape}, {S.shape}"
            )
        if not all(np.all(np.isfinite(a)) for a in (R, t, c, o, S)):
            raise ValueError("CadPose holds non-finite values")
        if np.abs(R @ R.T - np.eye(3)).max() > 1e-6 or np.linalg.det(R) < 0:
            raise ValueError("CadPose.rotation is not a rotation matrix")
        for name, arr in (
            ("rotation", R),
            ("translation_mm", t),
            ("center_mm", c),
            ("body_offsets_mm", o),
            ("covariance", S),
        ):
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    @property
    def n_bodies(self) -> int:
        return len(self.body_offsets_mm)

    def _offsets(self, bodies: Any, n: int) -> np.ndarray:
        if bodies is None:
            return np.zeros((n, 3))
        b = np.asarray(bodies, dtype=np.int64).reshape(-1)
        out = np.zeros((n, 3))
        ok = (b >= 0) & (b < self.n_bodies)
        out[ok] = self.body_offsets_mm[b[ok]]
        return out

    def apply(self, points_mm: Any, bodies: Any | None = None) -> np.ndarray:
        """``R Y + t + o_b`` for CAD points ``Y`` (n, 3) on parts ``bodies`` (n,) int
        (None or -1: no part offset) -> (n, 3) float64."""
        Y = as_points(points_mm, 3, "points_mm")
        return Y @ self.rotation.T + self.translation_mm + self._offsets(bodies, len(Y))

    def camera_in_cad(self, camera: Camera) -> Camera:
        """The camera relative to the rigidly posed CAD: its rays meet the nominal mesh where
        the real camera's rays meet ``R Y + t`` (``X_cam = R_c (R Y + t) + t_c``)."""
        return camera.with_pose(camera.R @ self.rotation, camera.R @ self.translation_mm + camera.t)

    def normal_sigma(self, points_mm: Any, normals: Any, bodies: Any | None = None) -> np.ndarray:
        """1-sigma of the aligned surface's position along its normal at points (n,), mm.

        The offset of a surface point ``X`` on part ``b`` along its normal ``n`` under an
        error of the pose is ``n . (omega x (X - center) + tau + o_b)``: the row
        ``((X - c) x n, n, n at part b)`` against the covariance.
        """
        X = as_points(points_mm, 3, "points_mm")
        nrm = as_points(normals, 3, "normals")
        k = 6 + 3 * self.n_bodies
        a = np.zeros((len(X), k))
        a[:, :3] = np.cross(X - self.center_mm, nrm)
        a[:, 3:6] = nrm
        if bodies is not None:
            b = np.asarray(bodies, dtype=np.int64).reshape(-1)
            for i in np.flatnonzero((b >= 0) & (b < self.n_bodies)):
                a[i, 6 + 3 * b[i] : 9 + 3 * b[i]] = nrm[i]
        return np.sqrt(np.maximum(np.einsum("ni,ij,nj->n", a, self.covariance, a), 0.0))


def _pose_from_twist(
    xi: np.ndarray, offsets: np.ndarray, center: np.ndarray, cov: np.ndarray, n_features: int
) -> CadPose:
    R = rotation_from_rvec(xi[:3])
    t = center - R @ center + xi[3:6]
    return CadPose(R, t, center, offsets, cov, n_features)


def posed_hits(surface: CadSurface, pixels: Any, camera: Camera, pose: CadPose) -> RayHits:
    """First hits of a view's pixel rays on the aligned CAD.

    The rays are moved into the rigidly posed CAD's frame (:meth:`CadPose.camera_in_cad`)
    and cast on the nominal mesh (its Embree scene is reused); each hit is moved back and
    then along its ray onto its part's offset surface (``n . o_b / n . d``, exact for a
    locally planar part).

    Parameters
    ----------
    surface : CadSurface
    pixels : (n, 2) float
        Raw pixels of ``camera``.
    camera : Camera
    pose : CadPose

    Returns
    -------
    RayHits
        Module frame: points, normals and incidence on the aligned surface; triangle ids of
        the nominal mesh.
    """
    h = surface.cast_from_camera(pixels, pose.camera_in_cad(camera))
    pts = h.points_mm.copy()
    nrm = h.normals.copy()
    dist = h.distance_mm.copy()
    ok = h.hit
    if ok.any():
        body = surface.triangle_body[h.triangle_ids[ok]]
        nrm[ok] = nrm[ok] @ pose.rotation.T
        X = pts[ok] @ pose.rotation.T + pose.translation_mm
        d = X - camera.center
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        o = pose._offsets(body, len(body))
        nd = np.einsum("ij,ij->i", nrm[ok], d)
        step = np.einsum("ij,ij->i", nrm[ok], o) / np.where(np.abs(nd) > 1e-6, nd, np.inf)
        pts[ok] = X + step[:, None] * d
        dist[ok] = dist[ok] + step
    return RayHits(pts, h.triangle_ids, dist, nrm, h.cos_incidence)


def aligned_ray_cast_covariance(
    points_mm: Any,
    normals: Any,
    camera: Camera,
    sigma: CalibrationSigma,
    surface_sigma_mm: Any,
) -> np.ndarray:
    """Eq. (6) for points ray-cast onto a CAD aligned to the view's own image.

    The alignment ties the surface to the image, so a calibration error of the camera no
    longer slides the point along the surface (as it does on the nominal CAD,
    :func:`~inspection.weld.lifting.uncertainty.ray_cast_covariance`): the whole scene
    the camera sees, the surface and the defect on it, moves with the camera's error. To
    first order the point then moves as the camera frame does:

    * rotation vector ``r`` (archive-v1: added to the Rodrigues vector with ``t`` held, as
      the calibration's sigma describes it and the simulator draws it): the camera frame
      turns about its own origin, so the point moves by ``dX / dr_k = R^T (dR / dr_k) Y``,
      ``Y`` the point in the module frame (the lever arm is the module origin's distance,
      not the camera's);
    * translation: ``dX / dt = -R^T``;
    * focal lengths: the alignment answers a magnification by a move along the optical
      axis, ``dX / df_x = dX / df_y = R^T (0, 0, z / (2 f))``;
    * principal point: a shift of ``c`` is a rotation about the centre, ``dX / dc_x =
      -R^T (z / f_x, 0, 0)``, likewise ``c_y``.

    The pixel noise of the point itself still slides it on the surface (the ray-cast
    Jacobian's pixel columns), and the alignment's own uncertainty moves it along the ray:
    ``surface_sigma_mm`` along the normal, times ``d / (n . d)``.

    Parameters
    ----------
    points_mm, normals : (n, 3) float
        Hits on the aligned surface and its unit normals, module frame.
    camera : Camera
    sigma : CalibrationSigma
    surface_sigma_mm : float or (n,) float
        1-sigma of the aligned surface's position along its normal
        (:meth:`CadPose.normal_sigma` and what the pose model leaves out).

    Returns
    -------
    (n, 3, 3) float64, mm^2
    """
    X = as_points(points_mm, 3, "points_mm")
    n = len(X)
    if n == 0:
        return np.zeros((0, 3, 3))
    J = ray_cast_jacobian(X, normals, camera)
    d_u = J[:, :, :2]
    g = J[:, :, 12]  # dX / d delta: along the ray, 1 / cos(incidence) long
    Xc = points_to_camera(X, camera)
    RT = camera.R.T
    z = Xc[:, 2]
    fx, fy = camera.K[0, 0], camera.K[1, 1]
    cols = np.zeros((n, 3, 10))
    _, dR = cv2.Rodrigues(rvec_from_rotation(camera.R))  # (3, 9): d vec(R) / d r_k, rows k
    for k in range(3):
        cols[:, :, k] = X @ (RT @ dR[k].reshape(3, 3)).T
    cols[:, :, 3:6] = -RT
    cols[:, :, 6] = (z / (2.0 * fx))[:, None] * RT[:, 2]
    cols[:, :, 7] = (z / (2.0 * fy))[:, None] * RT[:, 2]
    cols[:, :, 8] = -(z / fx)[:, None] * RT[:, 0]
    cols[:, :, 9] = -(z / fy)[:, None] * RT[:, 1]
    var = sigma.camera(camera.name).variances()
    s_surf = np.broadcast_to(np.asarray(surface_sigma_mm, dtype=np.float64), (n,))
    C = sigma.pixel_sigma**2 * np.einsum("nak,nbk->nab", d_u, d_u)
    C += np.einsum("nap,p,nbp->nab", cols, var, cols)
    C += (s_surf**2)[:, None, None] * g[:, :, None] * g[:, None, :]
    return C


# --------------------------------------------------------------------------- estimation
@dataclass(frozen=True)
class AlignmentSettings:
    """Parameters of :func:`align_views` (pixel values at the full 2592-pixel width; the
    caller scales them with the image).

    Attributes
    ----------
    fixture_sigma_mm, fixture_sigma_deg : float
        Fixture repeatability: 1-sigma of each translation and rotation component of the
        module's pose, about the module frame's origin.
    part_sigma_mm : float
        1-sigma of each component of a part's offset from its drawing position on the
        main part (busbar placement and standoff).
    search_px : float
        How far the first search looks for each edge (covers a 4-sigma fixture error).
    windows_px : tuple of float
        Search half-windows of the Gauss-Newton passes, coarse to fine.
    independent_px : float
        Edge length over which edge points share their localisation error: the data term
        counts one point per this length (points lie ``spacing_px`` apart).
    spacing_px : float
        Spacing of the predicted edge points.
    min_sigma_px : float
        Floor of the edge localisation sigma.
    min_inliers : int
        A view with fewer agreeing edge points is not aligned.
    min_inlier_share : float
        Nor one where fewer than this share of its measured points agree.
    max_mahalanobis : float
        A view whose pose lies farther than this many prior sigmas from the nominal CAD is
        not aligned (implausible for the fixture: a wrong registration).
    """

    fixture_sigma_mm: float = 0.25
    fixture_sigma_deg: float = 0.2
    part_sigma_mm: float = 0.12
    search_px: float = 48.0
    windows_px: tuple[float, ...] = (10.0, 5.0, 3.0)
    independent_px: float = 40.0
    spacing_px: float = 6.0
    min_sigma_px: float = 0.3
    min_inliers: int = 150
    min_inlier_share: float = 0.35
    max_mahalanobis: float = 6.0

    def scaled(self, scale: float) -> AlignmentSettings:
        """Pixel values for an image ``scale`` times the full width.

        Windows are kept at least 3 px wide and the first search at least 12 px: a step
        edge blurred over a pixel or two cannot be located in a narrower profile.
        """
        from dataclasses import replace

        return replace(
            self,
            search_px=max(self.search_px * scale, 12.0),
            windows_px=tuple(max(w * scale, 3.0) for w in self.windows_px),
            independent_px=max(self.independent_px * scale, 3.0 * self.spacing_px * scale),
            spacing_px=self.spacing_px * scale,
            min_sigma_px=self.min_sigma_px * scale,
        )


@dataclass(frozen=True, eq=False)
class ViewAlignment:
    """The outcome of aligning one view.

    Attributes
    ----------
    pose : CadPose or None
        None when the view was not aligned (it keeps the nominal CAD).
    n_edges : int
        Predicted edge points.
    n_inliers : int
        Edge points the pose agrees with (robust weight above one half).
    residual_px : float
        Robust spread of the residuals.
    reason : str
        Why the view was not aligned ("" when it was).
    """

    pose: CadPose | None
    n_edges: int
    n_inliers: int
    residual_px: float
    reason: str = ""


def rvec_module_twist_matrix(camera: Camera) -> np.ndarray:
    """How an error of the camera's Rodrigues vector turns the module (3, 3).

    With ``t`` held, an error ``delta`` of ``rvec`` turns the camera frame about its
    origin, which the camera sees as the module turned about the module frame's origin
    by ``omega = W delta``: ``omega = R^T a``, ``a = vee(dR/dr_k R^T) delta``.
    """
    _, dR = cv2.Rodrigues(rvec_from_rotation(camera.R))
    R = camera.R
    return R.T @ np.column_stack([_unskew(dR[k].reshape(3, 3) @ R.T) for k in range(3)])


def pose_prior(
    cameras: Mapping[str, Camera],
    center_mm: Any,
    n_bodies: int,
    main_body: int,
    sigma: CalibrationSigma,
    settings: AlignmentSettings,
) -> np.ndarray:
    """Joint prior covariance of the views' poses and the parts' offsets.

    Unknowns, in order: the twist ``(omega, tau)`` about ``center_mm`` of each camera in
    ``sorted(cameras)``, then the offset of each part (the main part's is held at zero by
    a tiny variance). A view's pose is ``H_k = E_k G``: the fixture pose ``G`` (each
    translation component ``fixture_sigma_mm``, each rotation ``fixture_sigma_deg``, about
    the module frame's origin) common to all views, and the camera's calibration error
    ``E_k`` its own: ``t_mm`` per translation component and ``rvec`` per Rodrigues
    component, which (``t`` held) turns the camera frame about its origin and so the module
    about the module frame's origin, mapped through the Rodrigues Jacobian.

    Returns
    -------
    (6 V + 3 B, 6 V + 3 B) float64
    """
    c = np.asarray(center_mm, dtype=np.float64).reshape(3)
    names = sorted(cameras)
    V = len(names)

    def about(point: np.ndarray) -> np.ndarray:
        # twist (omega, tau_p) about ``point`` -> about c: tau_c = tau_p + omega x (c - p)
        A = np.eye(6)
        A[3:, :3] = -_skew(c - point)
        return A

    s_w = np.deg2rad(settings.fixture_sigma_deg)
    A0 = about(np.zeros(3))
    P_fix = A0 @ np.diag([s_w**2] * 3 + [settings.fixture_sigma_mm**2] * 3) @ A0.T
    k = 6 * V + 3 * n_bodies
    P = np.zeros((k, k))
    for i in range(V):
        for j in range(V):
            P[6 * i : 6 * i + 6, 6 * j : 6 * j + 6] = P_fix
    for i, name in enumerate(names):
        cs = sigma.camera(name)
        W = rvec_module_twist_matrix(cameras[name])
        E = np.zeros((6, 6))
        E[:3, :3] = cs.rvec**2 * W @ W.T
        E[3:, 3:] = cs.t_mm**2 * np.eye(3)
        P[6 * i : 6 * i + 6, 6 * i : 6 * i + 6] += A0 @ E @ A0.T
    for b in range(n_bodies):
        var = 1e-8 if b == main_body else settings.part_sigma_mm**2
        P[6 * V + 3 * b : 6 * V + 3 * b + 3, 6 * V + 3 * b : 6 * V + 3 * b + 3] = var * np.eye(3)
    return P


def _tukey(r: np.ndarray, c: float) -> np.ndarray:
    u = np.clip(np.abs(r) / max(c, 1e-12), 0.0, 1.0)
    return (1.0 - u**2) ** 2


def _vote_shift(
    offsets: np.ndarray, strength: np.ndarray, normals: np.ndarray, reach: float
) -> np.ndarray:
    """The image shift (2,) most edge candidates agree with (a Hough vote over shifts).

    A candidate at offset ``s`` along normal ``m`` is consistent with every shift ``u``
    with ``m . u = s``: a line in shift space. Each point spreads one vote over its
    candidates (by strength) along their lines; the peak of the lightly smoothed
    accumulator is the shift.
    """
    bin_px = max(reach / 48.0, 0.25)
    nb = int(np.ceil(reach / bin_px))
    size = 2 * nb + 1
    acc = np.zeros((size, size))
    t = np.arange(-nb, nb + 1) * bin_px
    perp = np.column_stack([-normals[:, 1], normals[:, 0]])
    tot = strength.sum(axis=1, keepdims=True)
    w = np.divide(strength, tot, out=np.zeros_like(strength), where=tot > 0)
    for k in range(offsets.shape[1]):
        ok = np.isfinite(offsets[:, k]) & (w[:, k] > 0)
        if not ok.any():
            continue
        u = (offsets[ok, k, None] * normals[ok])[:, None, :] + t[None, :, None] * perp[ok][
            :, None, :
        ]
        ij = np.rint(u * (1.0 / bin_px)).astype(np.int64) + nb
        inside = np.all((ij >= 0) & (ij < size), axis=2)
        ww = np.broadcast_to(w[ok, k, None], inside.shape)[inside]
        flat = ij[..., 1][inside] * size + ij[..., 0][inside]
        acc += np.bincount(flat, weights=ww, minlength=size * size).reshape(size, size)
    acc = gaussian_filter(acc, 1.0)
    iy, ix = np.unravel_index(int(np.argmax(acc)), acc.shape)
    return np.array([(ix - nb) * bin_px, (iy - nb) * bin_px])


def align_views(
    grays: Mapping[str, np.ndarray],
    cameras: Mapping[str, Camera],
    edges: Mapping[str, EdgeModel],
    surface: CadSurface,
    sigma: CalibrationSigma,
    settings: AlignmentSettings | None = None,
) -> dict[str, ViewAlignment]:
    """Register the CAD to each view's image: a pose per view, part offsets shared.

    Model-based edge registration (the moving-edges scheme of model-based tracking):

    1. in each view, every predicted edge point (:func:`~inspection.weld.lifting.edges.predict_edges`)
       looks for edge candidates along its normal within ``search_px``, and a vote over
       image shifts gives the common displacement (a fixture error moves the whole part by
       tens of pixels, more than the gaps between some edges);
    2. Gauss-Newton on all unknowns at once (each view's twist about the edge points'
       centroid, each part's offset), with the joint prior of :func:`pose_prior` as a
       Gaussian penalty: each point measures the strongest edge of its polarity within the
       pass's window around its current projection, the residual is the distance along
       its normal, and Tukey's biweight (scale from the median absolute residual, per view)
       discards the points that caught another edge (seams, defects, shadows).

    The covariance is the posterior ``(sum J^T W J / sigma^2 + P^-1)^-1`` with the data
    term scaled by ``spacing_px / independent_px`` (neighbouring edge points share their
    localisation error). A view is left unaligned (``pose`` None, the nominal CAD) when too
    few of its edges agree or its pose is implausibly far from the nominal one; the other
    views are then solved again without it.

    Parameters
    ----------
    grays : mapping of camera name to (H, W) float32
        :func:`~inspection.weld.lifting.edges.gray_image` of each view to align.
    cameras : mapping of camera name to Camera
        Calibrated cameras of every view (views without an image take part through the
        prior only and are not returned).
    edges : mapping of camera name to EdgeModel
        The CAD's predicted edges in each camera with an image.
    surface : CadSurface
    sigma : CalibrationSigma
    settings : AlignmentSettings, optional
        Pixel values already scaled to the images.

    Returns
    -------
    dict of camera name to ViewAlignment
        One per view in ``grays``.
    """
    st = AlignmentSettings() if settings is None else settings
    names = sorted(cameras)
    todo = [n for n in names if n in grays]
    out: dict[str, ViewAlignment] = {}
    if not todo:
        return out
    body_of = surface.triangle_body
    n_bodies = int(body_of.max()) + 1
    areas = np.bincount(body_of, weights=surface.mesh.area_faces, minlength=n_bodies)
    main = int(np.argmax(areas))
    pts_all = [edges[n].points_mm for n in todo if len(edges[n])]
    if not pts_all:
        return {n: ViewAlignment(None, 0, 0, np.nan, "no CAD edges in view") for n in todo}
    center = np.vstack(pts_all).mean(axis=0)
    P = pose_prior(cameras, center, n_bodies, main, sigma, st)
    P_inv = np.linalg.inv(P)
    active = list(todo)
    for _ in range(len(todo)):
        res = _solve(grays, cameras, edges, active, names, center, n_bodies, P, P_inv, st)
        bad = [n for n in active if res[n].reason]
        for n in bad:
            out[n] = res[n]
        active = [n for n in active if n not in bad]
        if not bad or not active:
            for n in active:
                out[n] = res[n]
            break
    for n in todo:
        out.setdefault(n, ViewAlignment(None, len(edges[n]), 0, np.nan, "not aligned"))
    return out


def _solve(
    grays: Mapping[str, np.ndarray],
    cameras: Mapping[str, Camera],
    edges: Mapping[str, EdgeModel],
    active: list[str],
    names: list[str],
    center: np.ndarray,
    n_bodies: int,
    P: np.ndarray,
    P_inv: np.ndarray,
    st: AlignmentSettings,
) -> dict[str, ViewAlignment]:
    V = len(names)
    k = 6 * V + 3 * n_bodies
    z = np.zeros(k)
    info_scale = st.spacing_px / max(st.independent_px, st.spacing_px)
    res: dict[str, ViewAlignment] = {}
    shifts = {}
    for n in active:
        em = edges[n]
        if len(em) < st.min_inliers:
            res[n] = ViewAlignment(None, len(em), 0, np.nan, f"{len(em)} predicted edge points")
            continue
        off, strength = edge_candidates(
            grays[n],
            em.pixels,
            em.normals_px,
            half_window_px=st.search_px,
            step_px=1.0,  # the vote's bins are a pixel wide; the passes refine
            max_candidates=3,
        )
        if np.count_nonzero(np.isfinite(off[:, 0])) < st.min_inliers:
            res[n] = ViewAlignment(None, len(em), 0, np.nan, "too few CAD edges seen in the image")
            continue
        shifts[n] = _vote_shift(off, strength, em.normals_px, st.search_px)
    use = [n for n in active if n in shifts]
    if not use:
        return res
    weights: dict[str, np.ndarray] = {}
    sig: dict[str, float] = {}
    H = P_inv
    for it, win in enumerate(st.windows_px):
        rows: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        for n in use:
            i = names.index(n)
            em = edges[n]
            xi = z[6 * i : 6 * i + 6]
            o = z[6 * V :].reshape(n_bodies, 3)[em.body]
            X = center + (em.points_mm - center) @ rotation_from_rvec(xi[:3]).T + xi[3:] + o
            px, J, _ = projection_jacobians(X, cameras[n])
            shift = shifts[n] if it == 0 else np.zeros(2)
            s_meas, _ = edge_candidates(grays[n], px + shift, em.normals_px, half_window_px=win)
            s = s_meas[:, 0] + em.normals_px @ shift
            ok = np.isfinite(s)
            mJ = np.einsum("ni,nij->nj", em.normals_px, J)  # (n, 3): d residual / d X
            a = np.zeros((len(X), k))
            a[:, 6 * i : 6 * i + 3] = np.einsum("nj,njk->nk", mJ, -_skew(X - center))
            a[:, 6 * i + 3 : 6 * i + 6] = mJ
            cols = 6 * V + 3 * em.body[:, None] + np.arange(3)[None, :]
            np.put_along_axis(a, cols, mJ, axis=1)
            rows[n] = (a[ok], s[ok], np.flatnonzero(ok))
        w = {n: np.ones(len(rows[n][1])) for n in use}
        for irls in range(3):
            Hd = P_inv.copy()
            g = -P_inv @ z
            for n in use:
                a, s, _ = rows[n]
                if n not in sig or irls == 0:
                    sig[n] = max(
                        1.4826 * float(np.median(np.abs(s - np.median(s)))), st.min_sigma_px
                    )
                fa = a * (info_scale * w[n] / sig[n] ** 2)[:, None]
                Hd += fa.T @ a
                g += fa.T @ s
            d = np.linalg.solve(Hd, g)
            for n in use:
                a, s, _ = rows[n]
                r = s - a @ d
                sig[n] = max(1.4826 * float(np.median(np.abs(r))), st.min_sigma_px)
                w[n] = _tukey(r, 4.685 * sig[n])
        z = z + d
        H = Hd
        weights = w
    cov = np.linalg.inv(H)
    for n in use:
        i = names.index(n)
        xi = z[6 * i : 6 * i + 6]
        sel = np.r_[np.arange(6 * i, 6 * i + 6), np.arange(6 * V, k)]
        n_in = int(np.count_nonzero(weights[n] > 0.5))
        maha = float(np.sqrt(xi @ np.linalg.solve(P[6 * i : 6 * i + 6, 6 * i : 6 * i + 6], xi)))
        reason = ""
        if n_in < st.min_inliers or n_in < st.min_inlier_share * len(weights[n]):
            reason = f"{n_in} of {len(weights[n])} CAD edge points agree with the pose"
        elif maha > st.max_mahalanobis:
            reason = f"pose {maha:.1f} prior sigmas from the nominal CAD"
        pose = None
        if not reason:
            pose = _pose_from_twist(
                xi, z[6 * V :].reshape(n_bodies, 3), center, cov[np.ix_(sel, sel)], n_in
            )
        res[n] = ViewAlignment(pose, len(edges[n]), n_in, float(sig[n]), reason)
    return res
