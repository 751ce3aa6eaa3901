"""Training data for the weld segmentation network (weld paper, Sec. 3-4): pure arrays in,
arrays and tensors out; reading archives happens in :mod:`linesight.training`.

Stages, one module each:

- :mod:`.rectify` -- the rectified weld ROI of a camera (:class:`RectifiedRoi`): crops of
  raw frames, the window's pinhole camera, and the map back to raw pixels;
- :mod:`.geometry` -- CAD hits of every window pixel, CAD depth targets, and the cross-view
  correspondence grid with mutual visibility (Eq. 4's projected prediction and V);
- :mod:`.synthetic` -- CAD-anchored synthetic defects (B-spline scratches on the mesh,
  missing stretches of seams), rasterised consistently into both views, appearance from
  the patch GAN or its procedural fallback;
- :mod:`.balance` -- how many synthetic captures reach the defective-share target;
- :mod:`.samples` -- raw arrays of one capture to training views at the processing scale;
- :mod:`.batches` -- paired, defect-biased crops of both views as
  :class:`inspection.weld.nn.SegmentationBatch`.
"""

from inspection.weld.training.balance import (
    DEFAULT_DEFECTIVE_SHARE,
    choose_hosts,
    synthetic_capture_count,
)
from inspection.weld.training.batches import (
    PairGeometry,
    TrainingSample,
    TrainingView,
    crop_pair,
    epoch_batches,
)
from inspection.weld.training.geometry import (
    CrossViewCorrespondence,
    WindowHits,
    cad_depth_target,
    cast_window,
    scaled_shape,
    seam_proximity,
    view_correspondence,
    window_pixel_centres,
)
from inspection.weld.training.rectify import DEFAULT_ROI_MARGIN_MM, RectifiedRoi, rectified_roi
from inspection.weld.training.samples import WindowArrays, rectify_view, scale_view
from inspection.weld.training.synthetic import (
    CLASS_IDS,
    SyntheticDefect,
    SyntheticSettings,
    defect_direction_px,
    defect_footprint,
    paint_synthetic_defects,
    sample_missing_weld,
    sample_scratch,
    sample_synthetic_defects,
    seam_start_triangles,
    window_start_triangles,
)

__all__ = [
    "CLASS_IDS",
    "DEFAULT_DEFECTIVE_SHARE",
    "DEFAULT_ROI_MARGIN_MM",
    "CrossViewCorrespondence",
    "PairGeometry",
    "RectifiedRoi",
    "SyntheticDefect",
    "SyntheticSettings",
    "TrainingSample",
    "TrainingView",
    "WindowArrays",
    "WindowHits",
    "cad_depth_target",
    "cast_window",
    "choose_hosts",
    "crop_pair",
    "defect_direction_px",
    "defect_footprint",
    "epoch_batches",
    "paint_synthetic_defects",
    "rectified_roi",
    "rectify_view",
    "sample_missing_weld",
    "sample_scratch",
    "sample_synthetic_defects",
    "scale_view",
    "scaled_shape",
    "seam_proximity",
    "seam_start_triangles",
    "window_start_triangles",
    "synthetic_capture_count",
    "view_correspondence",
    "window_pixel_centres",
]
