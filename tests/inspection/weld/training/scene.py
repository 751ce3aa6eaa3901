"""A tiny two-camera scene for the training-data tests (helpers; fixtures in conftest).

A box "module" (100 x 60 x 40 mm, top face at z = 40) with a wall (x 40..60, y 10..12,
z 40..46) standing on its top face, seen by two 160 x 120 px pinhole cameras laid out like
the weld station (300 mm away, tilted 15 and 55 degrees towards the front). From the
oblique "edge" camera the wall hides the top face behind it (y 12..20.6), most of which the "top"
camera sees (it loses only y 12..13.6). One weld seam runs across the top face at y = 8.
"""

from __future__ import annotations

import numpy as np
import trimesh

from inspection.weld.camera import Camera, look_at
from inspection.weld.lifting.raycast import CadSeam, CadSurface

BOX = np.array([100.0, 60.0, 40.0])
WALL = (np.array([40.0, 10.0, 40.0]), np.array([60.0, 12.0, 46.0]))
AIM = np.array([50.0, 8.0, 40.0])
SIZE = (160, 120)
SEAM = np.array([[38.0 + s, 8.0, 40.0] for s in np.arange(0.0, 24.0 + 1e-9, 0.5)])


def _box(lo: np.ndarray, hi: np.ndarray) -> trimesh.Trimesh:
    mesh = trimesh.creation.box(extents=hi - lo)
    mesh.apply_translation((lo + hi) / 2)
    v, f = trimesh.remesh.subdivide_to_size(mesh.vertices, mesh.faces, max_edge=6.0)
    return trimesh.Trimesh(v, f, process=False)


def scene_surface(*, wall: bool = True) -> CadSurface:
    """The box (and wall) as a CadSurface; faces ``housing`` and ``wall``."""
    parts = [_box(np.zeros(3), BOX)] + ([_box(*WALL)] if wall else [])
    verts, faces, tf, offset = [], [], [], 0
    for k, m in enumerate(parts):
        verts.append(m.vertices)
        faces.append(m.faces + offset)
        tf.append(np.full(len(m.faces), k))
        offset += len(m.vertices)
    return CadSurface(
        np.vstack(verts),
        np.vstack(faces),
        np.concatenate(tf),
        ["housing", "wall"],
        cad_id="scene",
        seams=[CadSeam("S1", SEAM, 2.5)],
    )


def make_camera(name: str, tilt_deg: float, *, dist=(-0.05, 0.02, 0.0, 0.0, 0.0)) -> Camera:
    tilt = np.deg2rad(tilt_deg)
    center = AIM + 300.0 * np.array([0.0, -np.sin(tilt), np.cos(tilt)])
    R, t = look_at(center, AIM)
    K = np.array(
        [[800.0, 0.0, SIZE[0] / 2 - 0.5], [0.0, 800.0, SIZE[1] / 2 - 0.5], [0.0, 0.0, 1.0]]
    )
    return Camera(name, K, np.asarray(dist, dtype=float), R, t, SIZE)
