"""Triangle meshes of the fitting model's shapes: closed truncated cones and extruded foot outlines.

The contour fit's visibility (R5.5, R7.6) and the automatic start's model silhouettes (ch. 9.4)
render these meshes into a camera's index buffer (:mod:`gaitfit.render.labels`): every face
carries the index of its shape (cones first, then foot templates, as the fitting model orders its
contours), so a pixel tells which shape is seen there.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gaitfit.body import BodyModel
from gaitfit.body.kinematics import bone_transforms, landmark_local
from gaitfit.shape.attachments import TemplateAttachment
from gaitfit.shape.cones import Cone, cone_surface_points

__all__ = ["ShapeMeshes", "shape_meshes"]


@dataclass(frozen=True)
class ShapeMeshes:
    """Triangle meshes of the fitting model's shapes for one state (for the index buffer).

    Attributes
    ----------
    vertices : ndarray, shape (V, 3)
        World vertices (m).
    faces : ndarray of int, shape (F, 3)
    face_label : ndarray of int, shape (F,)
        Shape index of each face: the cones in their order, then the templates.
    """

    vertices: NDArray
    faces: NDArray
    face_label: NDArray


@lru_cache(maxsize=8)
def _cone_faces(n_u: int, n_theta: int) -> NDArray:
    """Faces of a closed cone mesh of :func:`_cone_mesh` (mantle grid, then the two end caps)."""
    i = np.arange(n_u - 1)[:, None]
    j = np.arange(n_theta)[None, :]
    jn = (j + 1) % n_theta
    a, b = i * n_theta + j, i * n_theta + jn
    c, d = (i + 1) * n_theta + j, (i + 1) * n_theta + jn
    mantle = np.concatenate([np.stack([a, b, d], -1).reshape(-1, 3), np.stack([a, d, c], -1).reshape(-1, 3)])
    top, bottom = n_u * n_theta, n_u * n_theta + 1
    jj = np.arange(n_theta)
    cap_o = np.stack([np.full(n_theta, top), (jj + 1) % n_theta, jj], -1)
    last = (n_u - 1) * n_theta
    cap_u = np.stack([np.full(n_theta, bottom), last + jj, last + (jj + 1) % n_theta], -1)
    faces = np.concatenate([mantle, cap_o, cap_u])
    faces.setflags(write=False)
    return faces


def _cone_mesh(
    wo: NDArray, wu: NDArray, r_o: float, r_u: float, n_u: int, n_theta: int
) -> tuple[NDArray, NDArray]:
    """Closed mesh of a truncated cone: mantle grid from :func:`cone_surface_points` plus end caps."""
    pts, _ = cone_surface_points(wo, wu, r_o, r_u, n_u=n_u, n_theta=n_theta)
    return np.concatenate([pts.reshape(-1, 3), wo[None], wu[None]]), _cone_faces(n_u, n_theta)


@lru_cache(maxsize=8)
def _foot_faces(P: int) -> NDArray:
    """Faces of the prism of :func:`_foot_mesh` over a closed outline of P points."""
    k = np.arange(P)
    kn = (k + 1) % P
    side = np.concatenate([np.stack([k, kn, P + kn], -1), np.stack([k, P + kn, P + k], -1)])
    fan = np.stack([np.zeros(P - 2, int), k[1:-1], k[2:]], -1)  # the outline is star-shaped enough
    faces = np.concatenate([side, fan, fan[:, ::-1] + P])
    faces.setflags(write=False)
    return faces


def _foot_mesh(outline: NDArray, half_width: float, lateral: NDArray) -> tuple[NDArray, NDArray]:
    """The closed foot outline (P, 3) extruded by ±half_width along ``lateral``: a prism."""
    verts = np.concatenate([outline + half_width * lateral, outline - half_width * lateral])
    return verts, _foot_faces(outline.shape[0])


def _ends(
    model: BodyModel,
    cones: Sequence[Cone],
    templates: Sequence[TemplateAttachment],
    x: ArrayLike,
    lengths: ArrayLike,
) -> tuple[NDArray, NDArray, NDArray]:
    """The cones' end landmarks (C, 2, 3), the templates' (T, 2, 3) and side vectors (T, 3) at x."""
    L = np.asarray(lengths, dtype=float)
    T = bone_transforms(model, np.asarray(x, dtype=float), L)  # one pass down the skeleton for every shape

    def at(name: str) -> NDArray:
        bone, local, _ = landmark_local(model, name, L)
        return T[bone][:3, :3] @ local + T[bone][:3, 3]

    cone_ends = np.array([(at(c.top), at(c.bottom)) for c in cones], dtype=float).reshape(-1, 2, 3)
    template_ends = np.array([(at(t.start), at(t.end)) for t in templates], dtype=float).reshape(-1, 2, 3)
    # the template plane turns with the bone
    sides = np.array([T[t.bone][:3, :3] @ t.side for t in templates], dtype=float).reshape(-1, 3)
    return cone_ends, template_ends, sides


def shape_meshes(
    model: BodyModel,
    cones: Sequence[Cone],
    x: ArrayLike,
    lengths: ArrayLike,
    *,
    templates: Sequence[TemplateAttachment] = (),
    foot_half_width_rel: float = 0.19,
    n_u: int = 8,
    n_theta: int = 24,
    ends: tuple[NDArray, NDArray, NDArray] | None = None,
) -> ShapeMeshes:
    """Triangle meshes of the fitting model's cones and feet at state x (for :func:`gaitfit.render.render`).

    Cones become closed tessellated truncated cones (mantle of :func:`gaitfit.shape.
    cone_surface_points` and two end caps); a foot template's outline (upper contour and sole)
    becomes a prism extruded perpendicular to the template plane by ±``foot_half_width_rel``
    times the heel–toe distance (a foot about 0.38 of its length wide).

    Parameters
    ----------
    x : array_like, shape (n_dof,)
    lengths : array_like, shape (n_lengths,)
    n_u, n_theta : int
        Cone tessellation along and around the axis.
    ends : (cone_ends (C, 2, 3), template_ends (T, 2, 3), template_sides (T, 3)), optional
        The cones' top and bottom landmarks, the templates' start and end landmarks and their
        side vectors turned with their bones, at x, when the caller has them (the contour model,
        :class:`gaitfit.fit.contour_model.WorldShapes`); from the kinematic chain otherwise.

    Returns
    -------
    ShapeMeshes
    """
    cone_ends, template_ends, sides = _ends(model, cones, templates, x, lengths) if ends is None else ends
    verts: list[NDArray] = []
    faces: list[NDArray] = []
    labels: list[NDArray] = []
    offset = 0
    for s, cone in enumerate(cones):
        v, f = _cone_mesh(cone_ends[s][0], cone_ends[s][1], cone.r_o, cone.r_u, n_u, n_theta)
        verts.append(v)
        faces.append(f + offset)
        labels.append(np.full(len(f), s))
        offset += len(v)
    for t, tpl in enumerate(templates):
        points, n_a = tpl.template.plane_points(template_ends[t][0], template_ends[t][1], 16, sides[t])
        outline = np.concatenate([points[0], points[1][::-1]])
        heel_toe = points[0, -1] - points[0, 0]
        axis = points[1, -1] - points[1, 0]
        lateral = np.array(
            [  # np.cross(axis, n_a), without its dispatch
                axis[1] * n_a[2] - axis[2] * n_a[1],
                axis[2] * n_a[0] - axis[0] * n_a[2],
                axis[0] * n_a[1] - axis[1] * n_a[0],
            ]
        )
        ln = np.linalg.norm(lateral)
        lateral = lateral / ln if ln > 0 else np.array([0.0, 1.0, 0.0])
        half = foot_half_width_rel * float(np.linalg.norm(axis if np.linalg.norm(axis) > 0 else heel_toe))
        v, f = _foot_mesh(outline, half, lateral)
        verts.append(v)
        faces.append(f + offset)
        labels.append(np.full(len(f), len(cones) + t))
        offset += len(v)
    if not verts:
        return ShapeMeshes(np.zeros((0, 3)), np.zeros((0, 3), int), np.zeros(0, int))
    return ShapeMeshes(np.concatenate(verts), np.concatenate(faces), np.concatenate(labels))
