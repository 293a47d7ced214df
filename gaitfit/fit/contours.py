"""Fit the leg model to silhouette contours in every camera (R6.3, R7.1, R7.6, R10.1; ch. 6.4, 10).

The model's contours in camera k are the projected silhouette generator lines of the truncated
cones on thighs and shanks (4.18–4.21, exact tangent points by default) and the two contours of
the foot templates (4.8, R4.5). For a contour point w_i(x) with image point p_i = p^k(w_i(x)) and
outward unit normal n_i the mask edge z_i found along the search ray (ch. 4.2, 7) gives ONE
scalar observation along the normal (6.8)–(6.10)::

    a_i^k = n_iᵀ (z_i^k − p^k(w_i(x)))                                              (6.8)
    e(x) = Σ_k Σ_i (a_i^k)² → min                                                    (6.9)
    n_iᵀ · ∂p^k/∂w · ∂w_i/∂x · Δx = a_i^k,   ∂p/∂x = ∂p/∂w · ∂w/∂x (5.13)            (6.10)

with ∂w_i/∂x from the cone derivatives (4.22)–(4.29) chained with the skeleton's landmark
Jacobian, or from the template derivatives (4.9)–(4.15).

Visibility (R5.5, R7.6): the *fitting* model (cones and extruded foot outlines as triangle meshes)
is rendered into every camera with the current state; a contour point is kept only if the pixel
just inside it belongs to its own shape in the index buffer (not occluded by the other leg) and the
pixel just outside it is background (a silhouette edge, the only kind a foreground mask shows).
The thigh top near the hip, where pelvis, buttocks and hands merge with the thigh in the
silhouette (ch. 10.2 a, b), is left out.

The per-frame fit (:func:`contour_fit_frame`) alternates the correspondence search (fixed edge
points z_i) with a robust Gauss–Newton / Levenberg–Marquardt adjustment (:func:`gaitfit.estimation.
adjust`), re-searching the edges from the new state, until the state no longer changes.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gaitfit.body import BodyModel, bone_jacobians
from gaitfit.body.kinematics import landmark_local
from gaitfit.camera import Camera
from gaitfit.estimation import AdjustmentResult, RowBlock, adjust, contour_rows, prior_rows
from gaitfit.estimation.normal import normal_block, robust_scale
from gaitfit.fit.keypoints import FIT_JOINTS, KeypointFitSettings, _LimitGuard, keypoint_rows
from gaitfit.image import search_edges
from gaitfit.render import render
from gaitfit.shape import Cone, TemplateAttachment, cone_surface_points
from gaitfit.shape.cones import silhouette_arrays
from gaitfit.shape.templates import ContourTemplate

__all__ = [
    "ContourFitInfo",
    "ContourFitSettings",
    "ContourObservations",
    "ContourPoints",
    "ShapeMeshes",
    "ShapeFit",
    "contour_fit_frame",
    "contour_fit_shape",
    "contour_observations",
    "contour_serial_sums",
    "frame_rows",
    "model_contours",
    "serial_variance_factor",
    "shape_label_crop",
    "shape_label_image",
    "shape_meshes",
    "visible_contour_points",
]

log = logging.getLogger(__name__)

_SIDE_NAMES = ("left", "right")


@dataclass(frozen=True)
class ContourPoints:
    """Projected model contour points of one camera and their derivatives.

    The order of the points is fixed by the shapes and ``n_per_line`` (shape by shape, left line
    then right line, u from 0 to 1), so point i means the same model point at every state.

    Attributes
    ----------
    shapes : tuple of str
        Names of the shapes (cones first, then templates); ``label`` indexes this.
    p : ndarray, shape (M, 2)
        Image points (px, x right, y down); nan where the shape has no outline from the camera.
    normals : ndarray, shape (M, 2)
        Outward unit normals in the image: perpendicular to the projected line, pointing away from
        the shape's inside (the projected cone axis / the foot's interior).
    dp_dx : ndarray, shape (M, 2, n_dof)
        ∂p/∂x = ∂p/∂w · ∂w/∂x (5.13) (px/m, px/rad).
    w : ndarray, shape (M, 3)
        World points of the contour generators (m).
    label : ndarray of int, shape (M,)
        Shape index of each point.
    side : ndarray of int, shape (M,)
        0 = left generator / upper foot contour, 1 = right generator / sole.
    u : ndarray, shape (M,)
        Axis parameter (0 at the proximal landmark or heel, 1 at the distal one or toe).
    valid : ndarray of bool, shape (M,)
        Finite point with a well-defined normal (a foot outline seen edge-on is not).
    """

    shapes: tuple[str, ...]
    p: NDArray
    normals: NDArray
    dp_dx: NDArray
    w: NDArray
    label: NDArray
    side: NDArray
    u: NDArray
    valid: NDArray

    def __len__(self) -> int:
        return int(self.p.shape[0])


def _image_normals(p: NDArray, hint: NDArray) -> tuple[NDArray, NDArray]:
    """Unit normals of image polylines, signed towards ``hint``.

    Parameters
    ----------
    p : ndarray, shape (..., n, 2)
        Polylines of n image points each (any leading axes).
    hint : ndarray, shape (..., n, 2)
        Image directions of the outward 3D direction (∂p/∂w · o).

    Returns
    -------
    normals : ndarray, shape (..., n, 2)
    ok : ndarray of bool, shape (..., n)
    """
    t = np.gradient(p, axis=-2) if p.shape[-2] > 1 else np.zeros_like(p)
    nrm = np.stack([-t[..., 1], t[..., 0]], axis=-1)
    ln = np.sqrt(nrm[..., 0] ** 2 + nrm[..., 1] ** 2)
    ok = np.isfinite(ln) & (ln > 1e-9)
    nrm = np.where(ok[..., None], nrm / np.where(ok, ln, 1.0)[..., None], np.nan)
    sign = np.sign(nrm[..., 0] * hint[..., 0] + nrm[..., 1] * hint[..., 1])
    sign = np.where(sign == 0, 1.0, sign)
    return nrm * sign[..., None], ok


@dataclass(frozen=True)
class _WorldShapes:
    """Camera-independent part of the model contours at one state (shared by all cameras)."""

    w_o: NDArray  # (C, 3) cone end-face centres
    w_u: NDArray
    dwo_dx: NDArray  # (C, 3, n_dof)
    dwu_dx: NDArray
    template_points: NDArray  # (T, 2, n, 3)
    template_normals: NDArray  # (T, 2, n, 3)
    template_dp_dx: NDArray  # (T, 2, n, 3, n_dof)


def _bone_jacobians(
    model: BodyModel, x: NDArray, lengths: NDArray, with_lengths: bool = False
) -> dict[str, tuple[NDArray, NDArray]]:
    """T_world_bone (4, 4) of every bone and its derivatives ∂T/∂x_i (n_par, 4, 4), one state.

    :func:`gaitfit.body.bone_jacobians` (3.26, E.1, accumulated once down the tree); with
    ``with_lengths`` the segment lengths follow the DOFs on the derivative axis.
    """
    return bone_jacobians(model, x, lengths, with_lengths=with_lengths)


def _same_template(a: ContourTemplate, b: ContourTemplate) -> bool:
    return a is b or (
        a.degree == b.degree
        and np.array_equal(a.left, b.left)
        and np.array_equal(a.right, b.right)
        and np.array_equal(a.knots, b.knots)
    )


def _world_shapes(
    model: BodyModel,
    cones: Sequence[Cone],
    templates: Sequence[TemplateAttachment],
    x: NDArray,
    lengths: NDArray,
    n: int,
    with_lengths: bool = False,
    control_cols: Sequence[NDArray | None] | None = None,
) -> _WorldShapes:
    """Axis points, template contours and their ∂/∂x at state x, for all shapes at once.

    With ``with_lengths`` the derivatives are with respect to (x, lengths): n_dof + n_lengths
    columns. ``control_cols`` (per template an int array (2, N) or None) adds the derivatives
    with respect to the templates' control points (4.11) in further columns: left and right
    control point j of template t are columns ``base + control_cols[t][0|1, j]`` (base = the
    columns before); templates sharing columns share their control points (4.12, 4.14).

    One pass down the skeleton for the landmarks of all cones and templates (as
    :func:`gaitfit.body.landmark_jacobian`); the foot templates are
    evaluated as :meth:`TemplateAttachment.evaluate` does, batched over templates that share
    the same control points.
    """
    base = len(model.dofs) + (len(model.length_names) if with_lengths else 0)
    extra = 0
    if control_cols is not None:
        extra = 1 + max((int(np.max(c)) for c in control_cols if c is not None), default=-1)
    n_dof = base + extra
    C, T = len(cones), len(templates)
    names = [lm for c in cones for lm in (c.top, c.bottom)]
    names += [lm for tpl in templates for lm in (tpl.start, tpl.end)]
    frames = _bone_jacobians(model, x, lengths, with_lengths) if names else {}
    w_all = np.zeros((len(names), 3))
    dw_all = np.zeros((len(names), 3, n_dof))
    for j, name in enumerate(names):
        bone, local, dlocal = landmark_local(model, name, lengths)
        Tb, dTb = frames[bone]
        w_all[j] = Tb[:3, :3] @ local + Tb[:3, 3]
        dw_all[j, :, :base] = (dTb[:, :3, :3] @ local + dTb[:, :3, 3]).T
        if with_lengths:
            dw_all[j, :, len(model.dofs) : base] += Tb[:3, :3] @ dlocal
    w = w_all[: 2 * C].reshape(C, 2, 3)
    dw = dw_all[: 2 * C].reshape(C, 2, 3, n_dof)
    tp = np.zeros((T, 2, n, 3))
    tn = np.zeros((T, 2, n, 3))
    tj = np.zeros((T, 2, n, 3, n_dof))
    if T:
        pk, pf = w_all[2 * C :: 2], w_all[2 * C + 1 :: 2]  # (T, 3)
        dpk, dpf = dw_all[2 * C :: 2], dw_all[2 * C + 1 :: 2]  # (T, 3, n_dof)
        # the side vector is the difference of two points fixed on the bone
        side = np.zeros((T, 3))
        dside = np.zeros((T, 3, n_dof))
        for t, tpl in enumerate(templates):
            Tb, dTb = frames[tpl.bone]
            side[t] = Tb[:3, :3] @ tpl.side
            dside[t, :, :base] = (dTb[:, :3, :3] @ tpl.side).T
        groups: list[tuple[ContourTemplate, list[int]]] = []
        for t, tpl in enumerate(templates):
            for g in groups:
                if _same_template(g[0], tpl.template):
                    g[1].append(t)
                    break
            else:
                groups.append((tpl.template, [t]))
        for template, idx in groups:
            c = template.evaluate(pk[idx], pf[idx], n, side=side[idx])
            tp[idx], tn[idx] = c.points, c.normals
            tj[idx] = (
                c.dp_dpk @ dpk[idx][:, None, None]
                + c.dp_dpf @ dpf[idx][:, None, None]
                + c.dp_dside @ dside[idx][:, None, None]
            )
            if control_cols is not None:
                for i, t in enumerate(idx):
                    cc = control_cols[t]
                    if cc is None:
                        continue
                    for side_i in (0, 1):
                        tj[t, side_i][..., base + np.asarray(cc[side_i])] += c.dp_dc[i, side_i]
    return _WorldShapes(w[:, 0], w[:, 1], dw[:, 0], dw[:, 1], tp, tn, tj)


def model_contours(
    model: BodyModel,
    cones: Sequence[Cone],
    camera: Camera,
    x: ArrayLike,
    lengths: ArrayLike,
    n_per_line: int = 12,
    *,
    templates: Sequence[TemplateAttachment] = (),
    method: str = "exact",
    min_foreshortening: float = 0.25,
) -> ContourPoints:
    """Model contour points of one camera, their outward normals and ∂p/∂x (4.18–4.29, 5.13).

    For every cone the two generator lines w_l(u), w_r(u) (4.20, 4.21; exact tangent points or
    the source's approximation, see :func:`gaitfit.shape.silhouette_points`) and for every foot
    template its upper contour and sole (4.8) are projected: p = p^k(w) (5.3) and
    ∂p/∂x = ∂p/∂w · ∂w/∂x (5.12, 5.13) with ∂w/∂x from (4.22)–(4.29) chained with the skeleton
    Jacobian (E.2), or (4.9)–(4.15) for templates.

    The image normal of a point is perpendicular to the projected line there (central
    differences of the polyline) and signed like the projection ∂p/∂w·o of the outward 3D
    direction o (cone: w − w_a(u), from the axis to the generator; template: the contour's own
    outward normal). A template seen nearly edge-on has no outline in the image: its points are
    marked invalid when |∂p/∂w·o| is below ``min_foreshortening`` times the image scale |c|/l_z.

    Parameters
    ----------
    model : BodyModel
        The leg model (``load_model("legs_cones")``).
    cones : sequence of Cone
        Cones to draw (:func:`gaitfit.shape.cones_from_model`).
    camera : Camera
    x : array_like, shape (n_dof,)
        State (m, rad).
    lengths : array_like, shape (n_lengths,)
        Segment lengths (m).
    n_per_line : int
        Points per generator line and per template contour (≥ 2).
    templates : sequence of TemplateAttachment
        Foot templates (:func:`gaitfit.shape.templates_from_model`); empty: cones only.
    method : {"exact", "calow"}
        Cone outline method.
    min_foreshortening : float
        See above.

    Returns
    -------
    ContourPoints
        M = 2·n_per_line·(len(cones) + len(templates)) points.
    """
    x = np.asarray(x, dtype=float)
    lengths = np.asarray(lengths, dtype=float)
    n = int(n_per_line)
    if n < 2:
        raise ValueError(f"n_per_line must be ≥ 2, got {n_per_line}")
    world = _world_shapes(model, cones, templates, x, lengths, n)
    return _project_contours(
        world,
        cones,
        templates,
        camera,
        len(model.dofs),
        n,
        method=method,
        min_foreshortening=min_foreshortening,
    )


def _empty_contours(n_dof: int) -> ContourPoints:
    return ContourPoints(
        (), np.zeros((0, 2)), np.zeros((0, 2)), np.zeros((0, 2, n_dof)), np.zeros((0, 3)),
        np.zeros(0, int), np.zeros(0, int), np.zeros(0), np.zeros(0, bool),
    )  # fmt: skip


def _project_contours(
    world: _WorldShapes,
    cones: Sequence[Cone],
    templates: Sequence[TemplateAttachment],
    camera: Camera,
    n_dof: int,
    n: int,
    *,
    method: str = "exact",
    min_foreshortening: float = 0.25,
) -> ContourPoints:
    """The camera-dependent part of :func:`model_contours`."""
    return _project_all(
        world, cones, templates, [camera], n_dof, n, method=method, min_foreshortening=min_foreshortening
    )[0]


def _project_all(
    world: _WorldShapes,
    cones: Sequence[Cone],
    templates: Sequence[TemplateAttachment],
    cameras: Sequence[Camera],
    n_dof: int,
    n: int,
    *,
    method: str = "exact",
    min_foreshortening: float = 0.25,
    radius_cols: Sequence[tuple[int, int]] | None = None,
) -> list[ContourPoints]:
    """:func:`_project_contours` for several cameras, the cone silhouettes of all at once.

    ``radius_cols`` gives, per cone, the columns of ∂p/∂x (of n_dof in all) that its radii r_o,
    r_u are (shape estimation, 4.12 with the radius derivatives of 4.22–4.29); cones sharing
    columns share the radii.
    """
    K, C, T = len(cameras), len(cones), len(templates)
    S = C + T
    if S == 0:
        return [_empty_contours(n_dof) for _ in range(K)]
    if K == 0:
        return []
    names = tuple([c.name for c in cones] + [t.name for t in templates])
    uu = np.linspace(0.0, 1.0, n)
    if C:
        centres = np.stack([np.asarray(cam.position, dtype=float).reshape(3) for cam in cameras])
        ro = np.array([c.r_o for c in cones], dtype=float)
        ru = np.array([c.r_u for c in cones], dtype=float)
        sil = silhouette_arrays(world.w_o, world.w_u, ro, ru, centres[:, None, :], uu, method)
        bad = sil.bad  # (K, C): camera on the axis or inside the cone: no outline
        w_cone = np.stack([sil.w_l, sil.w_r], axis=2)  # (K, C, 2, n, 3)
        dw_all = np.stack([sil.dw_l, sil.dw_r], axis=2)
        dw8 = dw_all[..., 0:6]  # (K, C, 2, n, 3, 6)
        dw_r = dw_all[..., 6:8] if radius_cols is not None else None  # (K, C, 2, n, 3, 2)
        d_axis = np.concatenate([world.dwo_dx, world.dwu_dx], axis=1)  # (C, 6, n_world)
        if d_axis.shape[-1] < n_dof:  # radius columns follow the world parameters
            d_axis = np.concatenate([d_axis, np.zeros((C, 6, n_dof - d_axis.shape[-1]))], axis=-1)
        wa = (1.0 - uu)[:, None] * world.w_o[:, None, :] + uu[:, None] * world.w_u[:, None, :]  # (C, n, 3)
        out_cone = w_cone - wa[None, :, None]
        if bad.any():
            w_cone = np.where(bad[..., None, None, None], np.nan, w_cone)
            out_cone = np.where(bad[..., None, None, None], 0.0, out_cone)
            dw8 = np.where(bad[..., None, None, None, None], 0.0, dw8)
            if dw_r is not None:
                dw_r = np.where(bad[..., None, None, None, None], 0.0, dw_r)
    else:
        bad = np.zeros((K, 0), bool)
    P = np.empty((K, S, 2, n, 2))
    H = np.empty((K, S, 2, n, 2))
    J = np.empty((K, S, 2, n, 2, n_dof))
    Wp = np.empty((K, S, 2, n, 3))
    depth = np.empty((K, S, 2, n))
    for k, cam in enumerate(cameras):
        w = np.concatenate([w_cone[k], world.template_points]) if C else world.template_points
        o = np.concatenate([out_cone[k], world.template_normals]) if C else world.template_normals
        with np.errstate(invalid="ignore"):
            p, dp_dw = cam.project_jacobian(w)  # (S, 2, n, 2), (S, 2, n, 2, 3)
            depth[k] = cam.world_to_camera(w)[..., 2]
        P[k] = p
        H[k] = (dp_dw @ o[..., None])[..., 0]
        Wp[k] = w
        if C:
            J[k, :C] = (dp_dw[:C] @ dw8[k]) @ d_axis[:, None, None]
            if dw_r is not None:
                dp_dr = dp_dw[:C] @ dw_r[k]  # (C, 2, n, 2, 2)
                for c, (i_o, i_u) in enumerate(radius_cols):
                    J[k, c, ..., i_o] += dp_dr[c, ..., 0]
                    J[k, c, ..., i_u] += dp_dr[c, ..., 1]
        if T:
            J[k, C:] = 0.0
            J[k, C:, ..., : world.template_dp_dx.shape[-1]] = dp_dw[C:] @ world.template_dp_dx
    with np.errstate(invalid="ignore"):
        nrm, ok = _image_normals(P, H)  # (K, S, 2, n, ·)
        ok[:, :C] &= depth[:, :C] > 0.0
        if T:
            dt = depth[:, C:]
            cs = np.array([abs(cam.c) for cam in cameras], dtype=float)[:, None, None, None]
            scale = cs / np.where(dt > 0, dt, np.inf)
            hn = np.sqrt(H[:, C:, ..., 0] ** 2 + H[:, C:, ..., 1] ** 2)
            ok[:, C:] &= (hn >= min_foreshortening * scale) & (dt > 0)
    if bad.any():
        b4 = bad[..., None, None]
        ok[:, :C] &= ~b4
        P[:, :C] = np.where(b4[..., None], np.nan, P[:, :C])
        nrm[:, :C] = np.where(b4[..., None], np.nan, nrm[:, :C])
        J[:, :C] = np.where(b4[..., None, None], 0.0, J[:, :C])
    label = np.repeat(np.arange(S), 2 * n)
    side = np.tile(np.repeat([0, 1], n), S)
    u_all = np.tile(uu, 2 * S)
    out = []
    for k in range(K):
        p = P[k].reshape(-1, 2)
        out.append(
            ContourPoints(
                shapes=names,
                p=p,
                normals=nrm[k].reshape(-1, 2),
                dp_dx=J[k].reshape(-1, 2, n_dof),
                w=Wp[k].reshape(-1, 3),
                label=label,
                side=side,
                u=u_all,
                valid=ok[k].reshape(-1) & np.all(np.isfinite(p), axis=1),
            )
        )
    return out


@dataclass(frozen=True)
class ShapeMeshes:
    """Triangle meshes of the fitting model's shapes for one state (for the index buffer).

    Attributes
    ----------
    vertices : ndarray, shape (V, 3)
        World vertices (m).
    faces : ndarray of int, shape (F, 3)
    face_label : ndarray of int, shape (F,)
        Shape index of each face (order of :attr:`ContourPoints.shapes`).
    """

    vertices: NDArray
    faces: NDArray
    face_label: NDArray


def _cone_mesh(
    wo: NDArray, wu: NDArray, r_o: float, r_u: float, n_u: int, n_theta: int
) -> tuple[NDArray, NDArray]:
    """Closed mesh of a truncated cone: mantle grid from :func:`cone_surface_points` plus end caps."""
    pts, _ = cone_surface_points(wo, wu, r_o, r_u, n_u=n_u, n_theta=n_theta)
    verts = np.concatenate([pts.reshape(-1, 3), wo[None], wu[None]])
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
    return verts, np.concatenate([mantle, cap_o, cap_u])


def _foot_mesh(outline: NDArray, half_width: float, lateral: NDArray) -> tuple[NDArray, NDArray]:
    """The closed foot outline (P, 3) extruded by ±half_width along ``lateral``: a prism."""
    P = outline.shape[0]
    verts = np.concatenate([outline + half_width * lateral, outline - half_width * lateral])
    k = np.arange(P)
    kn = (k + 1) % P
    side = np.concatenate([np.stack([k, kn, P + kn], -1), np.stack([k, P + kn, P + k], -1)])
    fan = np.stack([np.zeros(P - 2, int), k[1:-1], k[2:]], -1)  # the outline is star-shaped enough
    return verts, np.concatenate([side, fan, fan[:, ::-1] + P])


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
) -> ShapeMeshes:
    """Triangle meshes of the fitting model's cones and feet at state x (for :func:`render`).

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

    Returns
    -------
    ShapeMeshes
    """
    x = np.asarray(x, dtype=float)
    verts: list[NDArray] = []
    faces: list[NDArray] = []
    labels: list[NDArray] = []
    offset = 0
    for s, cone in enumerate(cones):
        wo, wu = cone.axis_points(model, x, lengths)
        v, f = _cone_mesh(wo, wu, cone.r_o, cone.r_u, n_u, n_theta)
        verts.append(v)
        faces.append(f + offset)
        labels.append(np.full(len(f), s))
        offset += len(v)
    for t, tpl in enumerate(templates):
        c, _ = tpl.evaluate(model, x, lengths, 16)
        outline = np.concatenate([c.points[0], c.points[1][::-1]])
        heel_toe = c.points[0, -1] - c.points[0, 0]
        axis = c.points[1, -1] - c.points[1, 0]
        lateral = np.cross(axis, c.n_a)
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


def shape_label_crop(camera: Camera, meshes: ShapeMeshes) -> tuple[NDArray, tuple[int, int]]:
    """:func:`shape_label_image` inside the box of the projected meshes only, and its origin.

    The fitting model covers a small part of the image; rendering with the camera cropped to
    that box (principal point shifted) gives the same index buffer there at a fraction of the
    cost. Returns the labels (h, w) and the image position (x0, y0) of their first pixel.
    """
    with np.errstate(invalid="ignore", divide="ignore"):
        ok = camera.world_to_camera(meshes.vertices)[:, 2] > 1e-3
        q = camera.project(meshes.vertices[ok])
    q = q[np.all(np.isfinite(q), axis=1)]
    if q.size == 0:
        return np.full((0, 0), -1, dtype=np.int64), (0, 0)
    x0, y0 = (max(int(v), 0) for v in np.floor(q.min(axis=0)) - 2)
    x1, y1 = np.ceil(q.max(axis=0)).astype(int) + 3
    x1, y1 = min(int(x1), camera.width), min(int(y1), camera.height)
    if x1 <= x0 or y1 <= y0:
        return np.full((0, 0), -1, dtype=np.int64), (0, 0)
    crop = replace(camera, width=x1 - x0, height=y1 - y0, h=camera.h - np.array([x0, y0], dtype=float))
    index = np.asarray(render(crop, meshes.vertices, meshes.faces).index)
    out = np.full(index.shape, -1, dtype=np.int64)
    fg = index > 0
    out[fg] = meshes.face_label[index[fg] - 1]
    return out, (x0, y0)


def shape_label_image(camera: Camera, meshes: ShapeMeshes) -> NDArray:
    """Shape label per pixel from the index buffer of the rendered fitting model (ch. 5.3, R5.5).

    Parameters
    ----------
    camera : Camera
    meshes : ShapeMeshes
        From :func:`shape_meshes` at the current state.

    Returns
    -------
    ndarray of int64, shape (height, width)
        Index of the visible shape per pixel (order of :attr:`ContourPoints.shapes`), −1 = background.
    """
    crop, (x0, y0) = shape_label_crop(camera, meshes)
    out = np.full((camera.height, camera.width), -1, dtype=np.int64)
    out[y0 : y0 + crop.shape[0], x0 : x0 + crop.shape[1]] = crop
    return out


def _sample_labels(
    labels: NDArray, q: NDArray, origin: tuple[int, int] = (0, 0), image: tuple[int, int] | None = None
) -> NDArray:
    """Labels at the nearest pixels of image points q (M, 2); −2 outside the image or non-finite.

    ``labels`` may be a crop whose first pixel is at ``origin`` of an image of size ``image``
    (width, height); pixels of the image outside the crop are background (−1).
    """
    H, W = labels.shape
    iw, ih = (W, H) if image is None else image
    out = np.full(q.shape[0], -2, dtype=np.int64)
    ok = np.all(np.isfinite(q), axis=1)
    c = np.rint(np.where(ok[:, None], q, -10)).astype(np.int64)
    ok &= (c[:, 0] >= 0) & (c[:, 0] < iw) & (c[:, 1] >= 0) & (c[:, 1] < ih)
    out[ok] = -1
    cx, cy = c[:, 0] - origin[0], c[:, 1] - origin[1]
    inside = ok & (cx >= 0) & (cx < W) & (cy >= 0) & (cy < H)
    out[inside] = labels[cy[inside], cx[inside]]
    return out


def visible_contour_points(
    contours: ContourPoints,
    labels: NDArray,
    *,
    inside_px: float = 1.5,
    outside_px: float = 1.5,
    require_background_outside: bool = True,
    hip_zone: float = 0.3,
    hip_zone_shapes: Sequence[str] = ("thigh_l", "thigh_r"),
    origin: tuple[int, int] = (0, 0),
    image: tuple[int, int] | None = None,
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
    labels : ndarray of int, shape (H, W)
        Shape label per pixel, −1 = background (the index buffer mapped to shapes).
    hip_zone_shapes : sequence of str
        Shapes whose proximal part is left out.
    origin, image : optional
        ``labels`` is a crop (:func:`shape_label_crop`) at ``origin`` (x0, y0) of an image of
        size ``image`` (width, height).

    Returns
    -------
    ndarray of bool, shape (M,)
    """
    p, n = contours.p, contours.normals
    own = contours.label
    inner = _sample_labels(labels, p - inside_px * n, origin, image)
    inner2 = _sample_labels(labels, p - (inside_px + 1.0) * n, origin, image)
    inner = np.where(inner == -1, inner2, inner)
    keep = contours.valid & (inner == own)
    if require_background_outside:
        keep &= _sample_labels(labels, p + outside_px * n, origin, image) == -1
    if hip_zone > 0:
        hip = np.isin(np.asarray(contours.shapes, dtype=object)[own], list(hip_zone_shapes))
        keep &= ~(hip & (contours.u < hip_zone))
    return keep


@dataclass(frozen=True)
class ContourFitSettings:
    """Settings of the per-frame contour fit.

    Attributes
    ----------
    n_per_line : int
        Points per cone generator line and foot contour.
    sigma_px : float
        A-priori σ of a contour distance a_i (px) (6.10).
    radius_px, step_px : float
        Search-ray half length R and sampling step (px), :func:`gaitfit.image.search_edges`.
    use_feet : bool
        Add the foot templates (R4.5); False reproduces the cones-only model of ch. 10.1.
    method : {"exact", "calow"}
        Cone outline method.
    hip_zone : float
        Thigh points with u below this are left out (ch. 10.2, R7.6); 0 keeps them.
    visibility : bool
        Drop occluded points with the index buffer of the fitting model (R5.5).
    robust : {"huber", "tukey", None}
        Robust re-weighting of the contour rows (R2.6).
    max_rounds : int
        Outer rounds of correspondence search + adjustment.
    max_iterations : int
        Gauss–Newton iterations per adjustment (fixed edge points).
    tol_rad, tol_m : float
        Convergence of the outer loop: largest change of a rotation (rad) and of a translation
        (m) between two rounds …
    converge_sd : float
        … or, if larger, this many standard deviations σ̂ of the DOF.
    max_condition : float
        Singular values of the column-scaled normal matrix below 1/max_condition of the largest
        count as zero; the DOFs of those directions are reported as undetermined (app. B).
    keypoint_weight : float
        Keypoint rows (when keypoints are given) use σ = ``keypoints.sigma_px / √(c·weight)``.
    keypoints : KeypointFitSettings
        Settings of the keypoint rows.
    floor_sd_m : float or None
        σ (m) of the floor condition :func:`floor_contact_rows` (walking: a foot is always on the
        floor); None leaves it out.
    sole_one_sided_px : float or None
        The soles are observed one-sidedly: a sole edge found more than this far *inside* the
        model's sole (a_i < −value) is dropped, an edge outside still pulls. Shadow suppression
        removes shoe pixels near the floor (the sole's lit side reads as shadowed floor), never
        adds them, and removes more at the end of the foot that faces the light: with two-sided
        sole edges the ankle fitted 4.6° too plantarflexed walking away from the light, 1° towards
        it. None: two-sided.
    """

    n_per_line: int = 12
    sigma_px: float = 1.0
    radius_px: float = 10.0
    step_px: float = 0.5
    use_feet: bool = True
    method: str = "exact"
    hip_zone: float = 0.3
    visibility: bool = True
    robust: str | None = "huber"
    max_rounds: int = 8
    max_iterations: int = 3
    tol_rad: float = 3e-3
    tol_m: float = 1e-3
    max_condition: float = 1e4
    keypoint_weight: float = 1.0
    keypoints: KeypointFitSettings = field(default_factory=KeypointFitSettings)
    floor_sd_m: float | None = None
    converge_sd: float = 1.0
    sole_one_sided_px: float | None = 0.0


@dataclass(frozen=True)
class ContourFitInfo:
    """Diagnostics of :func:`contour_fit_frame`.

    Attributes
    ----------
    rounds : int
        Outer rounds (correspondence searches) done.
    iterations : int
        Gauss–Newton iterations summed over the rounds.
    converged : bool
        The state change of the last round was below the tolerance.
    n_points, n_visible, n_found : ndarray of int, shape (K,)
        Per camera in the last round: contour points, visible ones, matched edges.
    residual_rms_px : ndarray, shape (K,)
        RMS of the contour residuals per camera at the solution (px).
    time_s : float
        Wall time of the fit.
    serial_sums : (float, float, int)
        :func:`contour_serial_sums` at the solution (for the trial's serial correlation).
    """

    rounds: int
    iterations: int
    converged: bool
    n_points: NDArray
    n_visible: NDArray
    n_found: NDArray
    residual_rms_px: NDArray
    time_s: float
    serial_sums: tuple[float, float, int] = (0.0, 0.0, 0)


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


def contour_observations(
    model: BodyModel,
    cones: Sequence[Cone],
    cameras: Sequence[Camera],
    masks: Sequence[NDArray],
    x: ArrayLike,
    lengths: ArrayLike,
    settings: ContourFitSettings,
    templates: Sequence[TemplateAttachment] = (),
) -> list[ContourObservations]:
    """Correspondences at state x: contours, visibility, then the search rays on every mask (R7.1).

    The model contours (:func:`model_contours`) of every camera are reduced to the visible ones
    (:func:`visible_contour_points` on the index buffer of :func:`shape_meshes` rendered at x, or
    only the hip zone removed without ``settings.visibility``); along each remaining normal the
    mask is searched within ±``settings.radius_px`` for an inside → outside transition
    (:func:`gaitfit.image.search_edges`), whose distance is the a_i of (6.8). Sole edges inside
    the model are dropped (``settings.sole_one_sided_px``).

    Parameters
    ----------
    cameras : sequence of Camera, length K
    masks : sequence of ndarray, shape (H_k, W_k), bool
    x : array_like, shape (n_dof,)
        State the correspondences are searched from (m, rad).
    lengths : array_like, shape (n_lengths,)
        Segment lengths (m).
    settings : ContourFitSettings
    templates : sequence of TemplateAttachment
        Foot templates to include (empty: cones only).

    Returns
    -------
    list of ContourObservations
        One per camera.
    """
    x = np.asarray(x, dtype=float)
    lengths = np.asarray(lengths, dtype=float)
    _, projected = _shapes_in_cameras(model, cones, templates, cameras, x, lengths, settings)
    meshes = shape_meshes(model, cones, x, lengths, templates=templates) if settings.visibility else None
    out = []
    for cam, mask, cp in zip(cameras, masks, projected, strict=True):
        if meshes is not None:
            labels, origin = shape_label_crop(cam, meshes)
            keep = visible_contour_points(
                cp, labels, hip_zone=settings.hip_zone, origin=origin, image=(cam.width, cam.height)
            )
        else:
            keep = cp.valid.copy()
            if settings.hip_zone > 0:
                hip = np.isin(np.asarray(cp.shapes, dtype=object)[cp.label], ["thigh_l", "thigh_r"])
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


def floor_contact_rows(
    world: _WorldShapes, sigma_m: float, cols: NDArray, take: NDArray | None = None
) -> RowBlock:
    """Walking keeps a foot on the floor: the lowest sole point at z = 0, one row of σ = ``sigma_m``.

    The sole is the second contour of the foot templates (the line heel–toe); its lowest sample
    point w over all templates gives the row z(w) + ∂z/∂x·Δx = 0, a condition like (3.15), in
    metres. ``take`` selects the columns of the world derivatives that ``cols`` name.
    """
    soles = world.template_points[:, 1].reshape(-1, 3)
    j = int(np.argmin(soles[:, 2]))
    J = world.template_dp_dx[:, 1].reshape(-1, 3, world.template_dp_dx.shape[-1])[j, 2]
    if take is not None:
        J = J[take]
    return RowBlock(np.asarray(cols), J[None, :], np.array([-soles[j, 2]]), np.array([sigma_m]), "floor")


def _contour_blocks(
    projected: Sequence[ContourPoints],
    obs: Sequence[ContourObservations],
    sigma_px: float,
    cols: NDArray,
    take: NDArray | None = None,
) -> list[RowBlock]:
    """The (6.10) rows of every camera's fixed correspondences, grouped by camera.

    ``take`` selects the columns of ∂p/∂x that the state columns ``cols`` are (all by default).
    """
    blocks = []
    for k, (cp, o) in enumerate(zip(projected, obs, strict=True)):
        if o.index.size == 0:
            continue
        p = cp.p[o.index]
        J = cp.dp_dx[o.index] if take is None else cp.dp_dx[o.index][..., take]
        ok = np.all(np.isfinite(p), axis=1)
        if ok.any():
            blocks.append(contour_rows(p[ok], J[ok], o.targets[ok], o.normals[ok], sigma_px, cols, group=k))
    return blocks


def _shapes_in_cameras(
    model: BodyModel,
    cones: Sequence[Cone],
    templates: Sequence[TemplateAttachment],
    cameras: Sequence[Camera],
    x: NDArray,
    lengths: NDArray,
    settings: ContourFitSettings,
) -> tuple[_WorldShapes, list[ContourPoints]]:
    """The shapes' contour points in the world at x and projected into every camera, with ∂/∂x."""
    world = _world_shapes(model, cones, templates, x, lengths, settings.n_per_line)
    n_dof = len(model.dofs)
    return world, _project_all(
        world, cones, templates, cameras, n_dof, settings.n_per_line, method=settings.method
    )


def keypoint_rows_settings(settings: ContourFitSettings) -> KeypointFitSettings:
    """The keypoint settings of the contour fit's keypoint rows: σ = σ_px / √``keypoint_weight``."""
    kp = settings.keypoints
    if settings.keypoint_weight == 1.0:
        return kp
    return replace(kp, sigma_px=kp.sigma_px / np.sqrt(settings.keypoint_weight))


def frame_rows(
    model: BodyModel,
    cones: Sequence[Cone],
    cameras: Sequence[Camera],
    x: NDArray,
    lengths: NDArray,
    obs: Sequence[ContourObservations],
    settings: ContourFitSettings,
    templates: Sequence[TemplateAttachment] = (),
    keypoints: tuple[NDArray, NDArray] | None = None,
    joints: Sequence[str] = FIT_JOINTS,
    keypoint_settings: KeypointFitSettings | None = None,
    length_names: Sequence[str] = (),
) -> list[RowBlock]:
    """One frame's rows at state x with fixed correspondences: (6.10) per camera, keypoints, floor.

    The rows of the per-frame fit (:func:`contour_fit_frame`) and, chained through the motion
    model, of the sequence adjustment: contour rows of ``obs`` (σ = ``settings.sigma_px``, group =
    camera), the keypoint rows (6.7) when ``keypoints`` are given (``keypoint_settings``, default
    ``settings.keypoints``) and the floor condition when ``settings.floor_sd_m`` is set and there
    are foot templates. Columns are the n_dof state columns, then one per name in
    ``length_names``: the derivatives with respect to those segment lengths (app. E, through the
    cone axes, the foot templates and the landmarks, as in :func:`contour_fit_shape`).

    Raises
    ------
    ValueError
        A name of ``length_names`` is not one of the model's lengths.
    """
    n_dof = len(model.dofs)
    if not length_names:
        world, projected = _shapes_in_cameras(model, cones, templates, cameras, x, lengths, settings)
        cols, take, length_cols = np.arange(n_dof), None, None
    else:
        unknown = [nm for nm in length_names if nm not in model.length_names]
        if unknown:
            raise ValueError(f"unknown length {unknown[0]!r}; the model has {', '.join(model.length_names)}")
        li = np.array([model.length_index(nm) for nm in length_names], dtype=int)
        world = _world_shapes(model, cones, templates, x, lengths, settings.n_per_line, True)
        n_world = n_dof + len(model.length_names)
        projected = _project_all(
            world, cones, templates, cameras, n_world, settings.n_per_line, method=settings.method
        )
        cols, take = np.arange(n_dof + li.size), np.concatenate([np.arange(n_dof), n_dof + li])
        length_cols = {int(i): n_dof + j for j, i in enumerate(li)}
    blocks = _contour_blocks(projected, obs, settings.sigma_px, cols, take)
    if keypoints is not None:
        kp_settings = keypoint_rows_settings(settings) if keypoint_settings is None else keypoint_settings
        blocks += keypoint_rows(
            model, cameras, x, lengths, keypoints[0], keypoints[1], kp_settings, joints=joints,
            length_cols=length_cols,
        )  # fmt: skip
    if settings.floor_sd_m is not None and templates:
        blocks.append(floor_contact_rows(world, settings.floor_sd_m, cols, take))
    return blocks


def contour_serial_sums(
    model: BodyModel,
    cones: Sequence[Cone],
    cameras: Sequence[Camera],
    x: NDArray,
    lengths: NDArray,
    obs: Sequence[ContourObservations],
    settings: ContourFitSettings,
    templates: Sequence[TemplateAttachment] = (),
) -> tuple[float, float, int]:
    """Lag-one products of the contour residuals of neighbouring points on the same line.

    Returns (Σ e_i·e_{i+1}, Σ (e_i² + e_{i+1}²)/2, pairs) over every pair of consecutive sample
    points of one generator line or foot contour that both have an edge, e = a_i/σ clipped at
    three MAD scales (a wrong edge is not a correlation). Pooled over frames, ρ = Σe_ie_{i+1} /
    Σ(e_i² + e_{i+1}²)/2 is the residuals' serial correlation along the contours: a clothing fold
    or a shape error moves a run of neighbours together, so n rows carry the information of about
    n·(1 − ρ)/(1 + ρ) independent ones and the covariance from the rows is too small by
    (1 + ρ)/(1 − ρ) (the variance of a mean of an AR(1) series).
    """
    _, projected = _shapes_in_cameras(model, cones, templates, cameras, x, lengths, settings)
    idx, res = [], []
    for k, (cp, o) in enumerate(zip(projected, obs, strict=True)):
        if o.index.size < 2:
            continue
        r = np.sum(o.normals * (o.targets - cp.p[o.index]), axis=1) / settings.sigma_px
        ok = np.isfinite(r)
        idx.append(o.index[ok] + k * (len(cp) + settings.n_per_line))  # no pair across cameras
        res.append(r[ok])
    if not idx:
        return 0.0, 0.0, 0
    i, e = np.concatenate(idx), np.concatenate(res)
    mad = 1.4826 * float(np.median(np.abs(e)))
    if mad > 0:
        e = np.clip(e, -3.0 * mad, 3.0 * mad)
    pair = (np.diff(i) == 1) & (i[:-1] // settings.n_per_line == i[1:] // settings.n_per_line)
    a, b = e[:-1][pair], e[1:][pair]
    return float(a @ b), float(0.5 * (a @ a + b @ b)), int(pair.sum())


def serial_variance_factor(sums: Sequence[tuple[float, float, int]]) -> tuple[float, float]:
    """(ρ, (1 + ρ)/(1 − ρ)) from pooled :func:`contour_serial_sums`; ρ clipped to [0, 0.9]."""
    sxy = sum(s[0] for s in sums)
    sxx = sum(s[1] for s in sums)
    rho = float(np.clip(sxy / sxx, 0.0, 0.9)) if sxx > 0 else 0.0
    return rho, (1.0 + rho) / (1.0 - rho)


def _is_rotation(model: BodyModel) -> NDArray:
    return np.array([d.kind == "rotation" for d in model.dofs])


def contour_fit_frame(
    model: BodyModel,
    cones: Sequence[Cone],
    cameras: Sequence[Camera],
    masks: Sequence[NDArray],
    x0: ArrayLike,
    lengths: ArrayLike,
    settings: ContourFitSettings = ContourFitSettings(),
    *,
    templates: Sequence[TemplateAttachment] = (),
    keypoints: tuple[NDArray, NDArray] | None = None,
    joints: Sequence[str] = FIT_JOINTS,
    return_info: bool = False,
) -> tuple[AdjustmentResult, list] | tuple[AdjustmentResult, list, ContourFitInfo]:
    """Fit one frame (12 DOFs, lengths fixed) to the silhouette masks of all cameras (6.8–6.10).

    Outer loop: model contours and their visibility at the current state, edge search along the
    normals on every mask (fixed edge points z_i), then a robust adjustment of the scalar rows
    n_iᵀ·∂p/∂x·Δx = n_iᵀ(z_i − p_i(x)) (6.10, :func:`gaitfit.estimation.contour_rows`,
    σ = ``settings.sigma_px``), the joint limits kept by the keypoint fit's guard. The edges are
    searched again from the new state until the state changes less than the tolerance.

    Parameters
    ----------
    model : BodyModel
    cones : sequence of Cone
    cameras : sequence of Camera, length K
    masks : sequence of ndarray, shape (H_k, W_k), bool
        Foreground masks of the K cameras.
    x0 : array_like, shape (n_dof,)
        Starting values (e.g. the keypoint fit or the previous frame), m and rad.
    lengths : array_like, shape (n_lengths,)
        Segment lengths (m).
    settings : ContourFitSettings
    templates : sequence of TemplateAttachment
        Foot templates; used only with ``settings.use_feet``.
    keypoints : (xy (K, J, 2), confidence (K, J)), optional
        2D keypoints added as rows (6.7) with weight ``settings.keypoint_weight``.
    joints : sequence of str
        Landmark names of the keypoints' axis J.
    return_info : bool
        Also return the :class:`ContourFitInfo` diagnostics.

    Returns
    -------
    result : AdjustmentResult
        The last adjustment (σ̂0, σ̂, rank, condition, undetermined DOFs).
    violations : list of LimitViolation
        Joint limits still pushed beyond by the last step (non-empty means a failed fit, R3.7).
    info : ContourFitInfo
        Only with ``return_info``: rounds, iterations, point counts, residual RMS, time.
    """
    t_start = time.perf_counter()
    if len(masks) != len(cameras):
        raise ValueError(f"{len(cameras)} cameras but {len(masks)} masks")
    lengths = np.asarray(lengths, dtype=float)
    tpls = tuple(templates) if settings.use_feet else ()
    rot = _is_rotation(model)
    tol = np.where(rot, settings.tol_rad, settings.tol_m)
    kp_settings = keypoint_rows_settings(settings)
    x = np.asarray(x0, dtype=float).copy()
    guard = _LimitGuard(model)
    result: AdjustmentResult | None = None
    iterations = 0
    converged = False
    rounds = 0
    obs: list[ContourObservations] = []
    for rounds in range(1, settings.max_rounds + 1):
        obs = contour_observations(model, cones, cameras, masks, x, lengths, settings, tpls)

        def evaluate(z: NDArray, obs: list[ContourObservations] = obs) -> list[RowBlock]:
            return frame_rows(
                model, cones, cameras, z, lengths, obs, settings, tpls, keypoints, joints, kp_settings
            )

        result = adjust(
            evaluate,
            x,
            model.dof_names,
            max_iterations=settings.max_iterations,
            tol=1e-6,  # µm and µrad: the robust weights change step by step (as the keypoint fit)
            robust=settings.robust,
            robust_kinds=("contour", "point2d"),  # the floor condition is not an outlier candidate
            update=guard,
            rank_tol=1.0 / settings.max_condition,
        )
        iterations += result.iterations
        step = np.abs(result.x - x)
        x = np.array(result.x, dtype=float)
        log.debug(
            "round %d: %d iterations, largest change %.3g (%s)",
            rounds,
            result.iterations,
            float(np.max(step / tol)),
            model.dof_names[int(np.argmax(step / tol))],
        )
        # a change below its standard deviation is noise of the correspondences (edges and
        # visibility flip between rounds), not progress
        sd = np.nan_to_num(np.asarray(result.sd), nan=0.0)
        if np.all(step <= np.maximum(tol, settings.converge_sd * sd)):
            converged = True
            break
    assert result is not None
    rms = np.full(len(cameras), np.nan)
    res = np.asarray(result.residuals)
    kinds = np.asarray(result.kinds)
    groups = np.asarray(result.groups)
    for k in range(len(cameras)):
        m = (kinds == "contour") & (groups == k)
        if m.any():
            rms[k] = float(np.sqrt(np.mean(res[m] ** 2)))
    info = ContourFitInfo(
        rounds=rounds,
        iterations=iterations,
        converged=converged,
        n_points=np.array([o.n_points for o in obs]),
        n_visible=np.array([o.n_visible for o in obs]),
        n_found=np.array([o.index.size for o in obs]),
        residual_rms_px=rms,
        time_s=time.perf_counter() - t_start,
        serial_sums=contour_serial_sums(model, cones, cameras, x, lengths, obs, settings, tpls),
    )
    if not converged:
        log.debug("contour fit: state still changing after %d rounds", rounds)
    if return_info:
        return result, guard.last_violations, info
    return result, guard.last_violations


def _leave_one_camera_out(
    blocks: list[RowBlock], u: int, robust: bool, cols: NDArray, li: NDArray, n_lengths: int
) -> dict[int, NDArray]:
    """Per camera: the change of the lengths in one Gauss–Newton step without that camera's rows.

    ``cols`` are the lengths' columns among the ``u`` unknowns of ``blocks``, placed at ``li`` of
    ``n_lengths`` in the result.
    """
    scale = robust_scale(blocks, ("contour",)) if robust else None
    nb = normal_block(blocks, u, scale=scale, robust_kinds=("contour",))
    out: dict[int, NDArray] = {}
    if len(nb.groups) < 3:
        return out
    for k in sorted(nb.groups):
        red = nb.without(k)
        ridge = 1e-9 * max(float(np.max(np.diag(red.N))), 1e-300)
        try:
            step = np.linalg.solve(red.N + ridge * np.eye(u), red.b)
        except np.linalg.LinAlgError:
            continue
        d = np.zeros(n_lengths)
        d[li] = step[cols]
        out[k] = d
    return out


@dataclass(frozen=True)
class ShapeFit:
    """Outcome of :func:`contour_fit_shape`.

    Attributes
    ----------
    lengths : ndarray, shape (n_lengths,)
        All segment lengths (m): the free ones estimated, the others as given.
    lengths_sd : ndarray, shape (n_lengths,)
        σ̂ of the estimated lengths (m); 0 for the fixed ones.
    cones : tuple of Cone
        The cones with the estimated radii.
    radii : dict of str to (float, float)
        Estimated [r_o, r_u] per radius group (m).
    radii_sd : dict of str to (float, float)
        Their σ̂ (m).
    templates : tuple of TemplateAttachment
        The templates with the estimated control points.
    control_points, control_points_sd : dict of str to list of float
        Estimated upper-contour control points per template group (m) and their σ̂.
    free : tuple of str
        Names of the estimated lengths.
    x : ndarray, shape (F, n_dof)
        States of the frames used, adjusted together with the shape.
    result : AdjustmentResult
        The last joint adjustment (parameters ``dof@frame``, the free lengths, ``group.r_o`` …).
    rounds : int
        Correspondence searches done.
    lengths_jackknife : dict of int to ndarray, shape (n_lengths,)
        Per camera k: how the lengths change when the fit goes without camera k (one Gauss–Newton
        step from the solution without its rows); the scatter over k estimates the lengths'
        systematic error, which their σ̂ (independent rows) do not show.
    """

    lengths: NDArray
    lengths_sd: NDArray
    cones: tuple[Cone, ...]
    radii: dict[str, tuple[float, float]]
    radii_sd: dict[str, tuple[float, float]]
    templates: tuple[TemplateAttachment, ...]
    control_points: dict[str, list[float]]
    control_points_sd: dict[str, list[float]]
    free: tuple[str, ...]
    x: NDArray
    result: AdjustmentResult
    rounds: int
    lengths_jackknife: dict[int, NDArray] = field(default_factory=dict)


def contour_fit_shape(
    model: BodyModel,
    cones: Sequence[Cone],
    cameras: Sequence[Camera],
    masks: Sequence[Sequence[NDArray]],
    x0: ArrayLike,
    lengths: ArrayLike,
    settings: ContourFitSettings = ContourFitSettings(),
    *,
    templates: Sequence[TemplateAttachment] = (),
    free: Sequence[str] = ("hip_half_width", "thigh", "shank"),
    radius_groups: dict[str, Sequence[str]] | None = None,
    template_groups: dict[str, Sequence[str]] | None = None,
    prior_sd_rel: float = 0.1,
    radius_prior_sd_rel: float = 0.2,
    control_prior_sd_m: float = 0.01,
    max_rounds: int = 6,
    max_iterations: int = 5,
) -> ShapeFit:
    """Segment lengths and cone radii as common unknowns of several frames fitted together (4.12).

    The per-frame fit keeps lengths and radii fixed. Lengths are only weakly fixed by 2D keypoints
    whose hips sit off the joint centres (OpenPose's hips are 30–50 mm above and lateral of
    them), and radii scaled from body height fit no particular subject; both bias every frame.
    Over frames with the legs apart the contours determine them: the states of F frames, the
    ``free`` lengths (∂w/∂L by app. E), the radii [r_o, r_u] of each group of cones (4.22–4.29;
    cones of a group, e.g. both thighs, share them) and the upper-contour control points of each
    group of templates (4.11) are adjusted in one system of (6.10) rows and floor conditions,
    each shape parameter with a weak prior at its starting value (σ = ``prior_sd_rel`` resp.
    ``radius_prior_sd_rel`` times it). Correspondences are searched again from the new states
    and shape until no shape parameter changes by more than 1 mm or its σ̂, at most ``max_rounds`` times.

    Parameters
    ----------
    masks : sequence of F sequences of K masks
        Foreground masks of the F frames used, per camera.
    x0 : array_like, shape (F, n_dof)
        Starting states of those frames (e.g. per-frame contour fits).
    lengths : array_like, shape (n_lengths,)
        Starting segment lengths (m).
    free : sequence of str
        Lengths to estimate.
    radius_groups : dict of str to sequence of str, optional
        Cone names whose radii are estimated together; default none.
    template_groups : dict of str to sequence of str, optional
        Template names whose upper-contour control points (4.11) are estimated together (4.12,
        4.14), each with a prior σ of ``control_prior_sd_m`` at its start; the sole stays as
        given (it carries the floor condition). Default none.
    max_rounds, max_iterations : int
        Correspondence searches, and Gauss–Newton iterations of the joint system per search.

    Returns
    -------
    ShapeFit

    Raises
    ------
    ValueError
        Mismatched frame counts, an unknown length or cone name.
    """
    X = np.array(x0, dtype=float, ndmin=2)
    F, n_dof = X.shape
    if len(masks) != F:
        raise ValueError(f"{F} starting states but masks of {len(masks)} frames")
    L = np.asarray(lengths, dtype=float).copy()
    unknown = [nm for nm in free if nm not in model.length_names]
    if unknown:
        raise ValueError(f"unknown length {unknown[0]!r}; the model has {', '.join(model.length_names)}")
    groups = {g: tuple(members) for g, members in (radius_groups or {}).items()}
    by_name = {c.name: c for c in cones}
    for g, members in groups.items():
        for m in members:
            if m not in by_name:
                raise ValueError(f"radius group {g!r}: no cone {m!r}; the cones are {', '.join(by_name)}")
    tpls = tuple(templates) if settings.use_feet else ()
    tgroups = {g: tuple(members) for g, members in (template_groups or {}).items()}
    t_by_name = {t.name: t for t in tpls}
    for g, members in tgroups.items():
        for m in members:
            if m not in t_by_name:
                raise ValueError(
                    f"template group {g!r}: no template {m!r}; the templates are {', '.join(t_by_name)}"
                )
    li = np.array([model.length_index(nm) for nm in free], dtype=int)
    nl, ng = li.size, len(groups)
    gnames, tnames = list(groups), list(tgroups)
    group_of = {m: j for j, g in enumerate(gnames) for m in groups[g]}
    tgroup_of = {m: j for j, g in enumerate(tnames) for m in tgroups[g]}
    # estimated control points of a template group: the upper contour (side 0), N of them
    n_ctrl = [t_by_name[tgroups[g][0]].template.n_control for g in tnames]
    c_start = np.concatenate([[0], np.cumsum(n_ctrl)]).astype(int)
    nc = int(c_start[-1])
    fixed_side = nc + np.arange(max(n_ctrl, default=0))  # columns of the sole: derivatives unused
    control_cols = [
        np.stack(
            [c_start[tgroup_of[t.name]] + np.arange(t.template.n_control), fixed_side[: t.template.n_control]]
        )
        if t.name in tgroup_of
        else None
        for t in tpls
    ]
    n_world = n_dof + L.size + nc + max(n_ctrl, default=0)
    # columns of the full per-frame Jacobian: DOFs, all lengths, control points, the sole's
    # (scratch), 2 radii per group, a scratch column
    r_base = n_world
    n_cols = r_base + 2 * ng
    radius_cols = [
        (r_base + 2 * group_of[c.name], r_base + 2 * group_of[c.name] + 1)
        if c.name in group_of
        else (n_cols, n_cols)
        for c in cones
    ]
    take = np.concatenate(
        [np.arange(n_dof), n_dof + li, n_dof + L.size + np.arange(nc), r_base + np.arange(2 * ng)]
    )
    r0 = np.array([[by_name[groups[g][0]].r_o, by_name[groups[g][0]].r_u] for g in gnames]).reshape(-1)
    c0 = np.concatenate([t_by_name[tgroups[g][0]].template.left for g in tnames]) if tnames else np.zeros(0)
    names = [f"{d}@{f}" for f in range(F) for d in model.dof_names] + list(free)
    names += [f"{g}.c{j}" for g, n in zip(tnames, n_ctrl, strict=True) for j in range(n)]
    names += [f"{g}.{r}" for g in gnames for r in ("r_o", "r_u")]
    shape_cols = F * n_dof + np.arange(nl + nc + 2 * ng)
    prior = np.concatenate([L[li], c0, r0])
    prior_sd = np.concatenate(
        [prior_sd_rel * L[li], np.full(nc, control_prior_sd_m), radius_prior_sd_rel * r0]
    )
    guard = _LimitGuard(model, F)
    z = np.concatenate([X.ravel(), prior])
    o_len, o_ctrl, o_rad = F * n_dof, F * n_dof + nl, F * n_dof + nl + nc

    def unpack(v: NDArray) -> tuple[NDArray, list[Cone], list[TemplateAttachment]]:
        Lv = L.copy()
        Lv[li] = v[o_len:o_ctrl]
        r = v[o_rad:].reshape(ng, 2)
        cv = [
            replace(c, r_o=float(r[group_of[c.name], 0]), r_u=float(r[group_of[c.name], 1]))
            if c.name in group_of
            else c
            for c in cones
        ]
        tv = []
        for t in tpls:
            if t.name in tgroup_of:
                j = tgroup_of[t.name]
                left = v[o_ctrl + c_start[j] : o_ctrl + c_start[j + 1]]
                t = replace(t, template=t.template.replace_control_points(left, t.template.right))
            tv.append(t)
        return Lv, cv, tv

    result: AdjustmentResult | None = None
    rounds = 0
    for rounds in range(1, max_rounds + 1):
        Lz, cz, tz = unpack(z)
        obs = [
            contour_observations(
                model, cz, cameras, masks[f], z[f * n_dof : (f + 1) * n_dof], Lz, settings, tz
            )
            for f in range(F)
        ]

        def evaluate(v: NDArray, obs: list[list[ContourObservations]] = obs) -> list[RowBlock]:
            Lv, cv, tv = unpack(v)
            blocks = []
            for f in range(F):
                cols = np.concatenate([f * n_dof + np.arange(n_dof), shape_cols])
                world = _world_shapes(
                    model, cv, tv, v[f * n_dof : (f + 1) * n_dof], Lv, settings.n_per_line, True,
                    control_cols if nc else None,
                )  # fmt: skip
                projected = _project_all(
                    world, cv, tv, cameras, n_cols + 1, settings.n_per_line,
                    method=settings.method, radius_cols=radius_cols,
                )  # fmt: skip
                blocks += _contour_blocks(projected, obs[f], settings.sigma_px, cols, take)
                if settings.floor_sd_m is not None and tv:
                    k = n_dof + nl + nc  # the floor row does not depend on the radii
                    blocks.append(floor_contact_rows(world, settings.floor_sd_m, cols[:k], take[:k]))
            blocks.append(prior_rows(v, prior, prior_sd, shape_cols))
            return blocks

        result = adjust(
            evaluate,
            z,
            names,
            max_iterations=max_iterations,
            tol=1e-6,
            robust=settings.robust,
            robust_kinds=("contour",),
            update=guard,
            rank_tol=1.0 / settings.max_condition,
            sparse=False,
        )
        step = np.abs(np.asarray(result.x) - z)
        z = np.array(result.x, dtype=float)
        log.debug("shape fit round %d: %s", rounds, np.round(z[F * n_dof :], 4))
        # as in the per-frame fit: a change below its σ̂ is the correspondences' noise
        sd_shape = np.nan_to_num(np.asarray(result.sd)[F * n_dof :], nan=0.0)
        if np.all(step[F * n_dof :] <= np.maximum(settings.tol_m, settings.converge_sd * sd_shape)):
            break
    assert result is not None
    Lz, cz, tz = unpack(z)
    cols = F * n_dof + np.arange(nl)
    jackknife = _leave_one_camera_out(evaluate(z), z.size, settings.robust, cols, li, L.size)
    sd = np.asarray(result.sd)[F * n_dof :]
    lengths_sd = np.zeros(L.size)
    lengths_sd[li] = sd[:nl]
    rz = z[o_rad:].reshape(ng, 2)
    rsd = sd[nl + nc :].reshape(ng, 2)
    return ShapeFit(
        lengths=Lz,
        lengths_sd=lengths_sd,
        cones=tuple(cz),
        radii={g: (float(rz[j, 0]), float(rz[j, 1])) for j, g in enumerate(gnames)},
        radii_sd={g: (float(rsd[j, 0]), float(rsd[j, 1])) for j, g in enumerate(gnames)},
        templates=tuple(tz),
        control_points={
            g: z[o_ctrl + c_start[j] : o_ctrl + c_start[j + 1]].tolist() for j, g in enumerate(tnames)
        },
        control_points_sd={
            g: sd[nl + c_start[j] : nl + c_start[j + 1]].tolist() for j, g in enumerate(tnames)
        },
        free=tuple(free),
        x=z[: F * n_dof].reshape(F, n_dof),
        result=result,
        rounds=rounds,
        lengths_jackknife=jackknife,
    )
