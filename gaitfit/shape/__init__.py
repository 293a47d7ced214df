"""Shape models of the body (ch. 4): contour templates, truncated cones, skinned triangle meshes.

- :mod:`~gaitfit.shape.templates` — 2D contour templates along a segment (4.5)–(4.15);
- :mod:`~gaitfit.shape.cones` — truncated cones and their silhouette generators (4.16)–(4.29);
- :mod:`~gaitfit.shape.mesh` — triangle meshes with skeletal deformation (4.30)–(4.32);
- :mod:`~gaitfit.shape.body_mesh` — a whole clothed body mesh for the ``full_body`` model;
- :mod:`~gaitfit.shape.attachments` — the ``[shapes]`` table of model files.
"""

from gaitfit.shape.attachments import TemplateAttachment, cones_from_model, templates_from_model
from gaitfit.shape.body_mesh import Clothing, body_mesh, rest_state
from gaitfit.shape.cones import Cone, ConeSilhouette, cone_surface_points, silhouette_points
from gaitfit.shape.mesh import SkinnedMesh, face_normals, mesh_edges
from gaitfit.shape.templates import (
    ContourTemplate,
    TemplateContours,
    bspline_basis,
    clamped_knots,
    observation_rows,
    search_normals,
)

__all__ = [
    "Clothing",
    "Cone",
    "ConeSilhouette",
    "ContourTemplate",
    "SkinnedMesh",
    "TemplateAttachment",
    "TemplateContours",
    "body_mesh",
    "bspline_basis",
    "clamped_knots",
    "cone_surface_points",
    "cones_from_model",
    "face_normals",
    "mesh_edges",
    "observation_rows",
    "rest_state",
    "search_normals",
    "silhouette_points",
    "templates_from_model",
]
