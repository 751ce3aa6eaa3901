"""A tiny synthetic dual-view scene for the lifting tests (helpers; fixtures in conftest).

A box "module" (100 x 60 x 40 mm, faces ``top``, ``front``, ...) seen by two pinhole
cameras laid out like the weld station (300 mm away, tilted 15 and 75 degrees towards the
front, looking at the top-front edge), 480 x 360 px with a little lens distortion. Masks
are drawn by projecting 3-D curves on the box and rasterising them with a given width.
"""

from __future__ import annotations

import cv2
import numpy as np
import trimesh

from inspection.weld.camera import Camera, look_at, project_points
from inspection.weld.lifting import CadSurface

BOX = np.array([100.0, 60.0, 40.0])
AIM = np.array([50.0, 5.0, 40.0])
SIZE = (480, 360)
FACE_BY_NORMAL = {
    (0, 0, 1): "top",
    (0, 0, -1): "bottom",
    (0, -1, 0): "front",
    (0, 1, 0): "back",
    (-1, 0, 0): "left",
    (1, 0, 0): "right",
}


def box_surface(seams=()) -> CadSurface:
    """The box as a CadSurface, triangles subdivided so that faces have many triangles."""
    mesh = trimesh.creation.box(extents=BOX)
    mesh.apply_translation(BOX / 2)
    v, f = trimesh.remesh.subdivide_to_size(mesh.vertices, mesh.faces, max_edge=8.0)
    m = trimesh.Trimesh(v, f, process=False)
    names = list(FACE_BY_NORMAL.values())
    tf = [names.index(FACE_BY_NORMAL[tuple(int(round(c)) for c in n)]) for n in m.face_normals]
    return CadSurface(m.vertices, m.faces, tf, names, cad_id="box", seams=seams)


def make_camera(
    name: str, tilt_deg: float, *, dist=(-0.04, 0.02, 0.0, 0.0, 0.0), distance=300.0
) -> Camera:
    tilt = np.deg2rad(tilt_deg)
    center = AIM + distance * np.array([0.0, -np.sin(tilt), np.cos(tilt)])
    R, t = look_at(center, AIM)
    f = 2400.0
    K = np.array([[f, 0.0, SIZE[0] / 2 - 0.5], [0.0, f, SIZE[1] / 2 - 0.5], [0.0, 0.0, 1.0]])
    return Camera(name, K, np.asarray(dist, dtype=float), R, t, SIZE)


def draw_mask(
    camera: Camera, curves, *, width_px: int = 3, surface: CadSurface | None = None
) -> np.ndarray:
    """Class mask of ``curves`` (list of (class value, (k, 3) points)) seen by ``camera``.

    With ``surface``, curve points hidden from the camera are not drawn.
    """
    w, h = camera.image_size
    mask = np.zeros((h, w), np.uint8)
    for value, pts in curves:
        pts = np.asarray(pts, dtype=float)
        seen = np.ones(len(pts), dtype=bool)
        if surface is not None:
            seen = surface.visible_from(pts, camera.center, tolerance_mm=0.05)
        px = project_points(pts, camera)
        for a, b, sa, sb in zip(px[:-1], px[1:], seen[:-1], seen[1:], strict=True):
            if sa and sb:
                cv2.line(
                    mask,
                    tuple(np.round(a).astype(int)),
                    tuple(np.round(b).astype(int)),
                    int(value),
                    width_px,
                )
    return mask


def capsule_mask(
    camera: Camera, surface: CadSurface, a, b, radius_mm: float, *, value: int = 1
) -> np.ndarray:
    """Class mask of a straight defect from ``a`` to ``b`` (mm, on the surface) as the part
    shows it: every pixel whose ray meets the surface within ``radius_mm`` of the segment
    (round caps of that radius *on the part*, foreshortened in the image like the rest)."""
    from inspection.weld.camera import pixel_rays

    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    w, h = camera.image_size
    q = project_points(np.vstack([a, b]), camera)
    pad = 40
    x0, y0 = np.maximum(np.floor(q.min(axis=0)) - pad, 0).astype(int)
    x1, y1 = np.minimum(np.ceil(q.max(axis=0)) + pad, [w - 1, h - 1]).astype(int)
    gx, gy = np.meshgrid(np.arange(x0, x1 + 1, dtype=float), np.arange(y0, y1 + 1, dtype=float))
    px = np.column_stack([gx.ravel(), gy.ravel()])
    o, d = pixel_rays(px, camera)
    hits = surface.cast(o, d)
    X = hits.points_mm
    ab = b - a
    t = np.clip(((X - a) @ ab) / (ab @ ab), 0.0, 1.0)
    dist = np.linalg.norm(X - (a + t[:, None] * ab), axis=1)
    on = hits.hit & (dist <= radius_mm)
    mask = np.zeros((h, w), np.uint8)
    mask[px[on, 1].astype(int), px[on, 0].astype(int)] = value
    return mask


def edge_curve(step: float = 0.1) -> np.ndarray:
    """A curve over the top-front edge: 12 mm on the top towards the front, 10 mm down the front."""
    top = np.array([[46.0 + 0.1 * s, 12.0 - s, BOX[2]] for s in np.arange(0.0, 12.0 + 1e-9, step)])
    front = np.array(
        [[47.2 + 0.1 * s, 0.0, BOX[2] - s] for s in np.arange(step, 10.0 + 1e-9, step)]
    )
    return np.vstack([top, front])


# --------------------------------------------------------------------------- alignment scene
#: A busbar (its own part) lying on the box's top, near the front edge both cameras look at.
BUSBAR_LO = np.array([30.0, 3.0, BOX[2]])
BUSBAR_HI = np.array([70.0, 14.0, BOX[2] + 2.0])


def module_surface(busbar_hi: np.ndarray = BUSBAR_HI) -> CadSurface:
    """The box with a busbar on its top: two parts (:attr:`CadSurface.triangle_body`);
    ``busbar_hi`` its far corner (a taller busbar with a larger z)."""
    box = trimesh.creation.box(extents=BOX)
    box.apply_translation(BOX / 2)
    hi = np.asarray(busbar_hi, dtype=float)
    bar = trimesh.creation.box(extents=hi - BUSBAR_LO)
    bar.apply_translation((BUSBAR_LO + hi) / 2)
    parts = []
    for mesh in (box, bar):
        v, f = trimesh.remesh.subdivide_to_size(mesh.vertices, mesh.faces, max_edge=8.0)
        parts.append(trimesh.Trimesh(v, f, process=False))
    m = trimesh.util.concatenate(parts)
    names = list(FACE_BY_NORMAL.values()) + ["busbar"]
    n_box = len(parts[0].faces)
    tf = [
        names.index(FACE_BY_NORMAL[tuple(int(round(c)) for c in n)])
        if i < n_box
        else len(names) - 1
        for i, n in enumerate(m.face_normals)
    ]
    return CadSurface(m.vertices, m.faces, tf, names, cad_id="module")


def moved_surface(
    surface: CadSurface, R: np.ndarray, t: np.ndarray, bar_offset=(0, 0, 0)
) -> CadSurface:
    """``surface`` as built: every vertex at ``R Y + t``, the busbar's also ``+ bar_offset``."""
    body = surface.triangle_body
    on_bar = np.zeros(len(surface.vertices), dtype=bool)
    on_bar[surface.faces[body == 1].ravel()] = True
    V = surface.vertices @ np.asarray(R).T + np.asarray(t, dtype=float)
    V[on_bar] += np.asarray(bar_offset, dtype=float)
    return CadSurface(V, surface.faces, surface.triangle_face, surface.face_names, cad_id="built")


def render_view(surface: CadSurface, camera: Camera, *, seed: int = 0) -> np.ndarray:
    """A raw RGB uint8 image of ``surface``: each part its own albedo, each face shaded by its
    normal, a dark background, slightly blurred, with sensor noise."""
    from inspection.weld.camera import pixel_rays

    w, h = camera.image_size
    gx, gy = np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float))
    px = np.column_stack([gx.ravel(), gy.ravel()])
    o, d = pixel_rays(px, camera)
    tri = np.asarray(surface.intersector.intersects_first(o, d), dtype=np.int64)
    grey = np.full(len(px), 0.06)
    hit = tri >= 0
    albedo = np.array([0.35, 0.85])[surface.triangle_body[tri[hit]]]
    light = np.array([0.2, -0.5, 0.85])
    shade = 0.45 + 0.55 * np.abs(surface.face_normals[tri[hit]] @ (light / np.linalg.norm(light)))
    grey[hit] = albedo * shade
    img = cv2.GaussianBlur(grey.reshape(h, w).astype(np.float32), (0, 0), 0.8)
    img += np.random.default_rng(seed).normal(0.0, 0.01, img.shape).astype(np.float32)
    u8 = np.clip(np.rint(img * 255.0), 0, 255).astype(np.uint8)
    return np.repeat(u8[:, :, None], 3, axis=2)
