"""Plant dashboards: plotly figures from DataFrames, written as a self-contained static site.

Figure functions are pure (DataFrame or dict in, :class:`plotly.graph_objects.Figure`
out) and check their input columns on entry; writing HTML is the one separate step,
:func:`build_site`. See ``docs/dashboards.md``.

=================================  ==================================================
function                           shows
=================================  ==================================================
:func:`spc_chart_figure`           a ``linesight.spc/1`` control chart, flagged points
:func:`pr_table_figure`            a ``ScoreTable.to_frame()`` recall/precision table
:func:`segment_colour_heatmap`     F-measure per segment x part colour
:func:`traceability_trend_figure`  traceability, re-inspection, lineage per day
:func:`processing_time_figure`     processing time per capture against takt
:func:`defect_map_figure`          one part's paint defects on its (u, v) surface
:func:`weld_3d_figure`             CAD mesh with weld defect curves and 95 % tubes
=================================  ==================================================

:func:`dashboard_pages` assembles the standard pages from a :class:`DashboardData`;
:func:`demo_frames` makes one from simulated data; ``python -m dashboards.check``
opens a written site in headless Chromium.
"""

from dashboards.defect_map import defect_map_figure, segment_footprint
from dashboards.demo import demo_frames
from dashboards.html import Page, build_site
from dashboards.pages import DashboardData, WeldScene, dashboard_pages, data_date_range
from dashboards.scores import pr_table_figure, segment_colour_heatmap
from dashboards.spc import spc_chart_figure
from dashboards.trends import processing_time_figure, traceability_trend_figure
from dashboards.weld3d import uncertainty_tube, weld_3d_figure, weld_records_frame

__all__ = [
    "DashboardData",
    "Page",
    "WeldScene",
    "build_site",
    "dashboard_pages",
    "data_date_range",
    "defect_map_figure",
    "demo_frames",
    "pr_table_figure",
    "processing_time_figure",
    "segment_colour_heatmap",
    "segment_footprint",
    "spc_chart_figure",
    "traceability_trend_figure",
    "uncertainty_tube",
    "weld_3d_figure",
    "weld_records_frame",
]
