"""Starting values from the images alone (Calow 2005, ch. 9): head track, trajectory, heading.

:mod:`~gaitfit.init.head` finds the subject's head in every camera's foreground mask (row mass and
centroid, 9.1–9.2, refined by zero-mean normalised cross-correlation with a head template, 9.3)
and tells whether a camera image shows a person at all; :mod:`~gaitfit.init.trajectory`
triangulates the heads, smooths the path on the floor, and derives the heading, the side-view
master camera and the body height. See docs/initialisation.md.
"""

from gaitfit.init.head import HeadObservation, coarse_head, find_head, head_template, row_profile
from gaitfit.init.trajectory import HeadTrack, track_head

__all__ = [
    "HeadObservation",
    "HeadTrack",
    "coarse_head",
    "find_head",
    "head_template",
    "row_profile",
    "track_head",
]
