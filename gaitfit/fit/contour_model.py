"""The fitting model's contours in the cameras and their Jacobians (4.8–4.29, 5.12, 5.13).

The *fitting model* (:class:`FittingModel`) is the leg model with its shapes: truncated cones on
thighs and shanks and foot contour templates, at given segment lengths. Its contours in camera k
are the projected silhouette generator lines of the cones (4.18–4.21, exact tangent points by
default) and the two contours of the foot templates (4.8, R4.5), each point p_i = p^k(w_i(x))
with its outward image normal n_i and ∂p/∂x = ∂p/∂w · ∂w_i/∂x (5.13): ∂w_i/∂x from the cone
derivatives (4.22)–(4.29) chained with the skeleton's landmark Jacobian, or from the template
derivatives (4.9)–(4.15).

The work is cut in two: :func:`world_shapes` (the camera-independent part: cone axes, template
contours and their derivatives at one state, optionally with respect to the segment lengths and
the templates' control points) and :func:`project_contours` (every camera at once, optionally
with the cone radii's columns). :func:`model_contours` is both for one camera.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from dataclasses import replace as _replace
from functools import lru_cache
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gaitfit.body import BodyModel, bone_jacobians
from gaitfit.body.kinematics import landmark_local
from gaitfit.camera import Camera
from gaitfit.shape import Cone, TemplateAttachment
from gaitfit.shape.cones import silhouette_arrays
from gaitfit.shape.templates import ContourTemplate

if TYPE_CHECKING:
    from gaitfit.fit.contour_settings import ContourFitSettings

__all__ = [
    "ContourPoints",
    "FittingModel",
    "WorldShapes",
    "contours_in_cameras",
    "model_contours",
    "project_contours",
    "world_shapes",
]


@dataclass(frozen=True, eq=False)
class FittingModel:
    """The fitting model of the contour fit: body model, its shapes and its segment lengths.

    What the per-frame fit, the rows of the sequence adjustment and the shape fit share; the shape
    fit returns a new one (:attr:`gaitfit.fit.shape_fit.ShapeFit.fitting`).

    Attributes
    ----------
    model : BodyModel
        The leg model (``load_model("legs_cones")``).
    cones : tuple of Cone
        Cones on the segments (:func:`gaitfit.shape.cones_from_model`).
    templates : tuple of TemplateAttachment
        Foot templates (:func:`gaitfit.shape.templates_from_model`); empty: cones only.
    lengths : ndarray, shape (n_lengths,)
        Segment lengths (m), read-only, in the order of ``model.length_names``.

    Raises
    ------
    ValueError
        ``lengths`` not one per segment length of ``model``.
    """

    model: BodyModel
    cones: tuple[Cone, ...]
    templates: tuple[TemplateAttachment, ...]
    lengths: NDArray

    def __post_init__(self) -> None:
        lengths = np.array(self.lengths, dtype=float)
        n = len(self.model.length_names)
        if lengths.shape != (n,):
            raise ValueError(f"FittingModel.lengths must have shape ({n},), got {lengths.shape}")
        lengths.setflags(write=False)
        object.__setattr__(self, "cones", tuple(self.cones))
        object.__setattr__(self, "templates", tuple(self.templates))
        object.__setattr__(self, "lengths", lengths)

    @property
    def n_dof(self) -> int:
        """Number of DOFs of the state x."""
        return len(self.model.dofs)

    @property
    def shapes(self) -> tuple[str, ...]:
        """Shape names: cones first, then templates (the order of :attr:`ContourPoints.shapes`)."""
        return tuple([c.name for c in self.cones] + [t.name for t in self.templates])

    def replace(self, **changes: Any) -> FittingModel:
        """A copy with ``changes`` (``cones=…``, ``templates=…``, ``lengths=…``)."""
        return _replace(self, **changes)

    def with_feet(self, use_feet: bool) -> FittingModel:
        """The same model, or without its foot templates (``ContourFitSettings.use_feet`` False)."""
        return self if use_feet or not self.templates else self.replace(templates=())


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
    t = np.zeros_like(p)
    if p.shape[-2] > 1:  # np.gradient's differences (central inside, one-sided at the ends)
        t[..., 1:-1, :] = (p[..., 2:, :] - p[..., :-2, :]) / 2.0
        t[..., 0, :] = p[..., 1, :] - p[..., 0, :]
        t[..., -1, :] = p[..., -1, :] - p[..., -2, :]
    nrm = np.stack([-t[..., 1], t[..., 0]], axis=-1)
    ln = np.sqrt(nrm[..., 0] ** 2 + nrm[..., 1] ** 2)
    ok = np.isfinite(ln) & (ln > 1e-9)
    nrm = np.where(ok[..., None], nrm / np.where(ok, ln, 1.0)[..., None], np.nan)
    sign = np.sign(nrm[..., 0] * hint[..., 0] + nrm[..., 1] * hint[..., 1])
    sign = np.where(sign == 0, 1.0, sign)
    return nrm * sign[..., None], ok


@dataclass(frozen=True)
class WorldShapes:
    """Camera-independent part of the model contours at one state (shared by all cameras).

    Attributes
    ----------
    w_o, w_u : ndarray, shape (C, 3)
        Centres of the cones' end faces (m), proximal and distal.
    dwo_dx, dwu_dx : ndarray, shape (C, 3, n_par)
        Their derivatives (m per unit of each parameter).
    template_points, template_normals : ndarray, shape (T, 2, n, 3)
        World points (m) and outward unit normals of each template's upper contour and sole.
    template_dp_dx : ndarray, shape (T, 2, n, 3, n_par)
        Derivatives of the template points.
    """

    w_o: NDArray
    w_u: NDArray
    dwo_dx: NDArray
    dwu_dx: NDArray
    template_points: NDArray
    template_normals: NDArray
    template_dp_dx: NDArray


def _same_template(a: ContourTemplate, b: ContourTemplate) -> bool:
    return a is b or (
        a.degree == b.degree
        and np.array_equal(a.left, b.left)
        and np.array_equal(a.right, b.right)
        and np.array_equal(a.knots, b.knots)
    )


def world_shapes(
    fitting: FittingModel,
    x: NDArray,
    n: int,
    with_lengths: bool = False,
    control_cols: Sequence[NDArray | None] | None = None,
) -> WorldShapes:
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

    Parameters
    ----------
    fitting : FittingModel
    x : ndarray, shape (n_dof,)
        State (m, rad).
    n : int
        Points per template contour.
    with_lengths : bool
        Derivatives also with respect to the segment lengths.
    control_cols : sequence of (int array (2, N) or None), optional
        See above.

    Returns
    -------
    WorldShapes
    """
    model, cones, templates, lengths = fitting.model, fitting.cones, fitting.templates, fitting.lengths
    base = len(model.dofs) + (len(model.length_names) if with_lengths else 0)
    extra = 0
    if control_cols is not None:
        extra = 1 + max((int(np.max(c)) for c in control_cols if c is not None), default=-1)
    n_dof = base + extra
    C, T = len(cones), len(templates)
    names = [lm for c in cones for lm in (c.top, c.bottom)]
    names += [lm for tpl in templates for lm in (tpl.start, tpl.end)]
    frames = bone_jacobians(model, x, lengths, with_lengths=with_lengths) if names else {}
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
            assert c.dp_dside is not None  # given a side, a template in 3D gives ∂p/∂s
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
    return WorldShapes(w[:, 0], w[:, 1], dw[:, 0], dw[:, 1], tp, tn, tj)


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

    Raises
    ------
    ValueError
        If ``n_per_line`` is below 2.
    """
    x = np.asarray(x, dtype=float)
    n = int(n_per_line)
    if n < 2:
        raise ValueError(f"n_per_line must be ≥ 2, got {n_per_line}")
    fitting = FittingModel(model, tuple(cones), tuple(templates), np.asarray(lengths))
    world = world_shapes(fitting, x, n)
    return project_contours(
        world, fitting, [camera], len(model.dofs), n, method=method, min_foreshortening=min_foreshortening
    )[0]


def _empty_contours(n_dof: int) -> ContourPoints:
    return ContourPoints(
        (), np.zeros((0, 2)), np.zeros((0, 2)), np.zeros((0, 2, n_dof)), np.zeros((0, 3)),
        np.zeros(0, int), np.zeros(0, int), np.zeros(0), np.zeros(0, bool),
    )  # fmt: skip


@dataclass(frozen=True)
class _ConeGenerators:
    """The cones' silhouette generator lines seen from every camera (4.20, 4.21), with derivatives.

    ``w`` (K, C, 2, n, 3): world points of the left and right line (nan where camera k sees no
    outline of cone c, ``bad`` (K, C): on the axis or inside the cone); ``outward``: from the axis
    to the generator (0 there); ``dw_daxis`` (K, C, 2, n, 3, 6): ∂w/∂(w_o, w_u); ``dw_dr``
    (…, 3, 2): ∂w/∂(r_o, r_u), only with radius columns; ``d_axis`` (C, 6, n_dof):
    ∂(w_o, w_u)/∂x, padded with zero columns for the radii.
    """

    w: NDArray
    outward: NDArray
    dw_daxis: NDArray
    dw_dr: NDArray | None
    d_axis: NDArray
    bad: NDArray


def _cone_generators(
    world: WorldShapes,
    cones: Sequence[Cone],
    cameras: Sequence[Camera],
    uu: NDArray,
    method: str,
    n_dof: int,
    with_radii: bool,
) -> _ConeGenerators:
    """The generator lines of all cones from all cameras at once (:func:`silhouette_arrays`)."""
    C = len(cones)
    centres = np.stack([np.asarray(cam.position, dtype=float).reshape(3) for cam in cameras])
    ro = np.array([c.r_o for c in cones], dtype=float)
    ru = np.array([c.r_u for c in cones], dtype=float)
    sil = silhouette_arrays(world.w_o, world.w_u, ro, ru, centres[:, None, :], uu, method)
    bad = sil.bad  # (K, C): camera on the axis or inside the cone: no outline
    w_cone = np.stack([sil.w_l, sil.w_r], axis=2)  # (K, C, 2, n, 3)
    dw_all = np.stack([sil.dw_l, sil.dw_r], axis=2)
    dw8 = dw_all[..., 0:6]  # (K, C, 2, n, 3, 6)
    dw_r = dw_all[..., 6:8] if with_radii else None  # (K, C, 2, n, 3, 2)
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
    return _ConeGenerators(w_cone, out_cone, dw8, dw_r, d_axis, bad)


@lru_cache(maxsize=16)
def _point_layout(S: int, n: int) -> tuple[NDArray, NDArray, NDArray, NDArray]:
    """Shape index, side and axis parameter of the 2·n·S contour points, and the n axis parameters.

    The same at every state (read-only, shared by every :class:`ContourPoints` of that layout).
    """
    uu = np.linspace(0.0, 1.0, n)
    out = (np.repeat(np.arange(S), 2 * n), np.tile(np.repeat([0, 1], n), S), np.tile(uu, 2 * S), uu)
    for a in out:
        a.setflags(write=False)
    return out


def project_contours(
    world: WorldShapes,
    fitting: FittingModel,
    cameras: Sequence[Camera],
    n_dof: int,
    n: int,
    *,
    method: str = "exact",
    min_foreshortening: float = 0.25,
    radius_cols: Sequence[tuple[int, int]] | None = None,
) -> list[ContourPoints]:
    """The camera-dependent part of :func:`model_contours`, the cone silhouettes of all cameras at once.

    Parameters
    ----------
    world : WorldShapes
        :func:`world_shapes` of ``fitting`` at the state.
    fitting : FittingModel
        The shapes (cone radii, template names); its lengths are not used.
    cameras : sequence of Camera, length K
    n_dof : int
        Columns of ∂p/∂x: those of ``world`` (DOFs, lengths, control points) and any radius columns.
    n : int
        Points per generator line and template contour, as in ``world``.
    method, min_foreshortening
        As :func:`model_contours`.
    radius_cols : sequence of (int, int), optional
        Per cone, the columns of ∂p/∂x that its radii r_o, r_u are (shape estimation, 4.12 with
        the radius derivatives of 4.22–4.29); cones sharing columns share the radii.

    Returns
    -------
    list of ContourPoints
        One per camera.
    """
    cones, templates = fitting.cones, fitting.templates
    K, C, T = len(cameras), len(cones), len(templates)
    S = C + T
    if S == 0:
        return [_empty_contours(n_dof) for _ in range(K)]
    if K == 0:
        return []
    names = fitting.shapes
    uu = _point_layout(S, n)[3]
    if C:
        g = _cone_generators(world, cones, cameras, uu, method, n_dof, radius_cols is not None)
        bad = g.bad
    else:
        g, bad = None, np.zeros((K, 0), bool)
    P = np.empty((K, S, 2, n, 2))
    H = np.empty((K, S, 2, n, 2))
    J = np.empty((K, S, 2, n, 2, n_dof))
    Wp = np.empty((K, S, 2, n, 3))
    depth = np.empty((K, S, 2, n))
    for k, cam in enumerate(cameras):
        w, o = world.template_points, world.template_normals
        if g is not None:
            w, o = np.concatenate([g.w[k], w]), np.concatenate([g.outward[k], o])
        with np.errstate(invalid="ignore"):
            p, dp_dw = cam.project_jacobian(w)  # (S, 2, n, 2), (S, 2, n, 2, 3)
            depth[k] = cam.world_to_camera(w)[..., 2]
        P[k] = p
        H[k] = (dp_dw @ o[..., None])[..., 0]
        Wp[k] = w
        if g is not None:
            J[k, :C] = (dp_dw[:C] @ g.dw_daxis[k]) @ g.d_axis[:, None, None]
            if g.dw_dr is not None and radius_cols is not None:
                dp_dr = dp_dw[:C] @ g.dw_dr[k]  # (C, 2, n, 2, 2)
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
    label, side, u_all, _ = _point_layout(S, n)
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


class _ContourMemo:
    """The last few :func:`contours_in_cameras` results, by the identity of their inputs and x's bytes.

    A frame's fit asks for the contours at the same state several times: the correspondence
    search at x, the first linearisation of the round's adjustment at x, the serial sums at the
    solution, the next round's search at the solution. The results are read-only and the
    inputs immutable (a frozen :class:`FittingModel`, cameras, settings), so the same call gives
    the same arrays; a small memo spares recomputing them.
    """

    def __init__(self, size: int = 4) -> None:
        self.size = size
        self.entries: list[tuple[tuple, tuple, tuple[WorldShapes, list[ContourPoints]]]] = []

    def get(self, inputs: tuple, key: tuple) -> tuple[WorldShapes, list[ContourPoints]] | None:
        for i, (held, k, value) in enumerate(self.entries):
            same = len(held) == len(inputs) and all(a is b for a, b in zip(held, inputs, strict=True))
            if k == key and same:
                if i:
                    self.entries.insert(0, self.entries.pop(i))
                return value
        return None

    def put(self, inputs: tuple, key: tuple, value: tuple[WorldShapes, list[ContourPoints]]) -> None:
        self.entries.insert(0, (inputs, key, value))
        del self.entries[self.size :]


_MEMO = _ContourMemo()


def _read_only(value: Any) -> Any:
    """The dataclass ``value`` with every array field made read-only (it is shared by the memo)."""
    for name in value.__dataclass_fields__:
        field_value = getattr(value, name)
        if isinstance(field_value, np.ndarray):
            field_value.setflags(write=False)
    return value


def contours_in_cameras(
    fitting: FittingModel,
    cameras: Sequence[Camera],
    x: NDArray,
    settings: ContourFitSettings,
    with_lengths: bool = False,
) -> tuple[WorldShapes, list[ContourPoints]]:
    """The shapes' contour points in the world at x and projected into every camera, with ∂/∂x.

    Sampled and outlined as ``settings`` says (``n_per_line``, ``method``); the derivatives are
    with respect to the n_dof DOFs, and with ``with_lengths`` also to the model's segment lengths
    (n_dof + n_lengths columns). The arrays returned are read-only: the last few results are
    kept and returned again for the same inputs (:class:`_ContourMemo`).
    """
    x = np.asarray(x, dtype=float)
    inputs = (fitting, *cameras)
    key = (x.tobytes(), settings.n_per_line, settings.method, with_lengths)
    found = _MEMO.get(inputs, key)
    if found is not None:
        return found
    n = settings.n_per_line
    world = world_shapes(fitting, x, n, with_lengths)
    n_cols = len(fitting.model.dofs) + (len(fitting.model.length_names) if with_lengths else 0)
    projected = project_contours(world, fitting, cameras, n_cols, n, method=settings.method)
    value = (_read_only(world), [_read_only(cp) for cp in projected])
    _MEMO.put(inputs, key, value)
    return value
