"""3-D lifting of weld defects: per-view masks to CAD-anchored defect curves (weld paper, Sec. 3).

Stages, one module each: :mod:`.skeleton` (mask clean-up, centreline chains),
:mod:`.roi` (weld-centred region of interest), :mod:`.raycast` (Eq. 2 rays onto the CAD
mesh), :mod:`.projection` (Eq. 1 with Jacobians), :mod:`.correspondence` (cross-view
partners through the CAD), :mod:`.triangulation` (Eq. 5), :mod:`.uncertainty` (Eq. 6 and
curve bounds), :mod:`.edges` and :mod:`.alignment` (the CAD registered to each view's
image), :mod:`.station` (each camera's calibration error from many captures),
:mod:`.anchoring` (re-anchoring single-view points), :mod:`.fusion`
(one polyline per defect), :mod:`.baseline` (the paper's per-view baseline) and
:mod:`.pipeline` (:func:`lift_defects`). Everything is pure: arrays and cameras in,
arrays and dataclasses out.
"""

from inspection.weld.lifting.alignment import AlignmentSettings, CadPose, ViewAlignment
from inspection.weld.lifting.pipeline import (
    LIFTING_METHODS,
    LiftedDefect,
    LiftingSettings,
    RayCastLifter,
    SingleViewLifter,
    ViewInput,
    align_images,
    aligned_views,
    extract_chains,
    lift_defects,
)
from inspection.weld.lifting.raycast import CadSurface, RayHits, cast_rays
from inspection.weld.lifting.roi import Roi, weld_roi
from inspection.weld.lifting.skeleton import (
    CLASS_IDS,
    PixelChain,
    SkeletonSettings,
    clean_mask,
    mask_chains,
)
from inspection.weld.lifting.station import (
    StationOffset,
    corrected_calibration,
    estimate_station_offsets,
)
from inspection.weld.lifting.triangulation import triangulate_points, triangulation_angle
from inspection.weld.lifting.uncertainty import CalibrationSigma, CameraSigma

__all__ = [
    "AlignmentSettings",
    "CLASS_IDS",
    "CadPose",
    "LIFTING_METHODS",
    "CadSurface",
    "CalibrationSigma",
    "CameraSigma",
    "LiftedDefect",
    "LiftingSettings",
    "PixelChain",
    "RayCastLifter",
    "RayHits",
    "Roi",
    "SingleViewLifter",
    "SkeletonSettings",
    "StationOffset",
    "ViewAlignment",
    "ViewInput",
    "align_images",
    "aligned_views",
    "cast_rays",
    "clean_mask",
    "corrected_calibration",
    "estimate_station_offsets",
    "extract_chains",
    "lift_defects",
    "mask_chains",
    "triangulate_points",
    "triangulation_angle",
    "weld_roi",
]
