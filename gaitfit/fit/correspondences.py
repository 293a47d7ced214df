"""Correspondences of the contour fit: visible model contour points and their mask edges (R5.5, R7.1, R7.6).

At a state x the fitting model's contours (:mod:`gaitfit.fit.contour_model`) are reduced to those
that are silhouette edges of their own shape — the *fitting* model (cones and extruded foot
outlines as triangle meshes, :func:`gaitfit.shape.fitting_mesh.shape_meshes`) is rendered into
every camera; a contour point is kept only if the pixel just inside it belongs to its own shape
in the index buffer (not occluded by the other leg) and the pixel just outside it is background
(a silhouette edge, the only kind a foreground mask shows). The thigh top near the hip, where
pelvis, buttocks and hands merge with the thigh in the silhouette (ch. 10.2 a, b), is left out.
Along the normal n_i of each remaining point the mask edge z_i is searched (ch. 4.2, 7): the
fixed correspondences of one round of the fit (:class:`ContourObservations`), whose distances
a_i = n_iᵀ(z_i − p_i) are the observations of (6.8).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import partial

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gaitfit.camera import Camera
from gaitfit.fit.contour_model import ContourPoints, FittingModel, contours_in_cameras
from gaitfit.fit.contour_settings import ContourFitSettings
from gaitfit.image import search_edges
from gaitfit.render.labels import shape_labels_at
from gaitfit.shape.fitting_mesh import shape_meshes

__all__ = ["ContourObservations", "correspondences", "visible_contour_points"]


@dataclass(frozen=True)
class ContourObservations:
    """Fixed correspondences of one camera for one round of the fit.

    Attributes
    ----------
    index : ndarray of int, shape (m,)
        Indices into the camera's :class:`ContourPoints` of the visible points with an edge.
    targets : ndarray, shape (m, 2)
        Edge points z_i = p_i + a_i·n_i found on the mask (px).
    normals : ndarray, shape (m, 2)
        Normals n_i the distances a_i were measured along (6.8).
    n_points, n_visible : int
        Contour points of the camera, and how many of them were visible.
    """

    index: NDArray
    targets: NDArray
    normals: NDArray
    n_points: int
    n_visible: int


def _of_shapes(shapes: Sequence[str], names: Sequence[str]) -> NDArray:
    """Per shape index, whether the shape is one of ``names`` (a per-point lookup by label)."""
    return np.array([s in names for s in shapes], dtype=bool)


def visible_contour_points(
    contours: ContourPoints,
    labels_at: Callable[[NDArray], NDArray],
    *,
    inside_px: float = 1.5,
    outside_px: float = 1.5,
    require_background_outside: bool = True,
    hip_zone: float = 0.3,
    hip_zone_shapes: Sequence[str] = ("thigh_l", "thigh_r"),
) -> NDArray:
    """Which contour points are silhouette edges of their own shape (R5.5, R7.6).

    A point p_i with outward normal n_i is kept if the nearest pixel at p_i − ``inside_px``·n_i
    (or, when that one is background because the shape is thin there, 1 px further in) belongs
    to its own shape in the label image (not occluded by another shape), if — with
    ``require_background_outside`` — the pixel at p_i + ``outside_px``·n_i is background (a
    foreground mask shows no edge where another limb lies behind or in front), and if it is not
    in the hip zone (u < ``hip_zone`` on the thigh cones, ch. 10.2 a, b).

    Parameters
    ----------
    contours : ContourPoints
    labels_at : callable
        ``labels_at(q)`` → the shape label (−1 background, −2 outside the image) at the nearest
        pixel of each image point q (Q, 2), in one call: :func:`gaitfit.render.labels.
        shape_labels_at` of the fitting model's meshes, or :func:`~gaitfit.render.labels.
        sample_labels` of a label image.
    hip_zone_shapes : sequence of str
        Shapes whose proximal part is left out.

    Returns
    -------
    ndarray of bool, shape (M,)
    """
    p, n = contours.p, contours.normals
    own = contours.label
    M = p.shape[0]
    probes = [p - inside_px * n, p - (inside_px + 1.0) * n]
    if require_background_outside:
        probes.append(p + outside_px * n)
    sampled = labels_at(np.concatenate(probes))
    inner, inner2 = sampled[:M], sampled[M : 2 * M]
    inner = np.where(inner == -1, inner2, inner)
    keep = contours.valid & (inner == own)
    if require_background_outside:
        keep &= sampled[2 * M :] == -1
    if hip_zone > 0:
        hip = _of_shapes(contours.shapes, hip_zone_shapes)[own]
        keep &= ~(hip & (contours.u < hip_zone))
    return keep


def correspondences(
    fitting: FittingModel,
    cameras: Sequence[Camera],
    masks: Sequence[NDArray],
    x: ArrayLike,
    settings: ContourFitSettings,
) -> list[ContourObservations]:
    """Correspondences at state x: contours, visibility, then the search rays on every mask (R7.1).

    The model contours (:func:`gaitfit.fit.contour_model.contours_in_cameras`) of every camera
    are reduced to the visible ones (:func:`visible_contour_points` on the index buffer of
    :func:`gaitfit.shape.fitting_mesh.shape_meshes` rendered at x, or only the hip zone removed
    without ``settings.visibility``); along each remaining normal the mask is searched within
    ±``settings.radius_px`` for an inside → outside transition (:func:`gaitfit.image.
    search_edges`), whose distance is the a_i of (6.8). Sole edges inside the model are dropped
    (``settings.sole_one_sided_px``).

    Parameters
    ----------
    fitting : FittingModel
        Body model, cones, the foot templates to include (none: cones only) and segment lengths.
    cameras : sequence of Camera, length K
    masks : sequence of ndarray, shape (H_k, W_k), bool
    x : array_like, shape (n_dof,)
        State the correspondences are searched from (m, rad).
    settings : ContourFitSettings

    Returns
    -------
    list of ContourObservations
        One per camera.
    """
    x = np.asarray(x, dtype=float)
    model, cones, templates, lengths = fitting.model, fitting.cones, fitting.templates, fitting.lengths
    world, projected = contours_in_cameras(fitting, cameras, x, settings)
    meshes = None
    if settings.visibility:  # the landmarks as the contours have them: no second pass down the skeleton
        ends = (np.stack([world.w_o, world.w_u], axis=1), world.template_ends, world.template_sides)
        meshes = shape_meshes(model, cones, x, lengths, templates=templates, ends=ends)
    out = []
    for cam, mask, cp in zip(cameras, masks, projected, strict=True):
        if meshes is not None:
            keep = visible_contour_points(
                cp, partial(shape_labels_at, cam, meshes), hip_zone=settings.hip_zone
            )
        else:
            keep = cp.valid.copy()
            if settings.hip_zone > 0:
                hip = _of_shapes(cp.shapes, ("thigh_l", "thigh_r"))[cp.label]
                keep &= ~(hip & (cp.u < settings.hip_zone))
        idx = np.flatnonzero(keep)
        if idx.size:
            em = search_edges(
                mask, cp.p[idx], cp.normals[idx], settings.radius_px, settings.step_px, expected="in_to_out"
            )
            found = em.found
            if settings.sole_one_sided_px is not None and templates:
                # a sole edge inside the model only says "the sole reaches at least to here"
                # the templates' points come after the cones' (ContourPoints.shapes)
                sole = (cp.label[idx] >= len(cp.shapes) - len(templates)) & (cp.side[idx] == 1)
                found = found & ~(sole & (em.distance < -settings.sole_one_sided_px))
        else:
            found = np.zeros(0, bool)
            em = None
        sel = idx[found]
        targets = em.targets[found] if em is not None else np.zeros((0, 2))
        out.append(ContourObservations(sel, targets, cp.normals[sel], len(cp), int(idx.size)))
    return out
