"""HTML report of one trial or several overlaid: plots, overlays, 3D animation (R11.2, R11.3, R11.6).

``write_report(["results"])`` writes ``results/report.html``; ``docs/report.md`` describes the
sections. The figure builders return plotly figures, so a notebook can show them on their own.
"""

from gaitfit.report.animation import animation_figure, camera_outline
from gaitfit.report.data import ANGLE_DOFS, DOFS, Events, TrialResults, load_results
from gaitfit.report.figures import angles_figure, cycles_figure, timeline_figure
from gaitfit.report.html import (
    SECTION_IDS,
    Section,
    build_sections,
    normal_speed_class,
    render_html,
    render_report,
    write_report,
)
from gaitfit.report.style import LEFT, RIGHT, band_polygon, split_polygon

__all__ = [
    "ANGLE_DOFS",
    "DOFS",
    "LEFT",
    "RIGHT",
    "SECTION_IDS",
    "Events",
    "Section",
    "TrialResults",
    "angles_figure",
    "animation_figure",
    "band_polygon",
    "build_sections",
    "camera_outline",
    "cycles_figure",
    "load_results",
    "normal_speed_class",
    "render_html",
    "render_report",
    "split_polygon",
    "timeline_figure",
    "write_report",
]
