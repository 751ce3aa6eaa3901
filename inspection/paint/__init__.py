"""Paint (deflectometry) inspection core: phase-shifted segment images in, defects out.

Pure functions on arrays, one per stage of the paint paper's pipeline
(``shared/seeds/001_...``), and two entry points for the batch runner:

* :func:`inspect_segment` - one segment's N images -> :class:`SegmentResult`,
* :func:`merge_part_defects` - a part's segment detections -> :class:`PartDefect` list,

plus :func:`overlay_detections` for people. See ``docs/paint.md``.
"""

from inspection.paint.config import PaintConfig
from inspection.paint.merge import PartDefect, merge_part_defects, pixel_to_part
from inspection.paint.overlay import overlay_detections
from inspection.paint.phase import (
    FringeFit,
    fit_fringe_model,
    fringe_modulation,
    phase_derivative,
    phase_shift_weights,
    unwrap_phase,
    wrapped_phase,
    wrapped_phase_seven_step,
)
from inspection.paint.segment import SegmentDefect, SegmentMaps, SegmentResult, inspect_segment

__all__ = [
    "PaintConfig",
    "SegmentDefect",
    "SegmentMaps",
    "SegmentResult",
    "inspect_segment",
    "PartDefect",
    "merge_part_defects",
    "pixel_to_part",
    "overlay_detections",
    "FringeFit",
    "fit_fringe_model",
    "fringe_modulation",
    "phase_derivative",
    "phase_shift_weights",
    "unwrap_phase",
    "wrapped_phase",
    "wrapped_phase_seven_step",
]
