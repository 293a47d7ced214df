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

from gaitfit.body import BodyModel
from gaitfit.body.kinematics import LandmarkChain, landmark_chain
from gaitfit.camera import Camera
from gaitfit.camera.stack import CameraStack, camera_stack
from gaitfit.fit.contour_image import contour_image_terms
from gaitfit.shape import Cone, TemplateAttachment
from gaitfit.shape.cones import cone_silhouettes
from gaitfit.shape.templates import ContourTemplate, chained_plane_contours

if TYPE_CHECKING:
    from gaitfit.fit.contour_settings import ContourFitSettings

#: A template point is seen where |∂p/∂w·o| ≥ this times the image scale |c|/l_z (model_contours).
_MIN_FORESHORTENING = 0.25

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
    template_ends : ndarray, shape (T, 2, 3)
        The templates' start and end landmarks (m).
    template_sides : ndarray, shape (T, 3)
        The templates' side vectors, turned with their bones.
    """

    w_o: NDArray
    w_u: NDArray
    dwo_dx: NDArray
    dwu_dx: NDArray
    template_points: NDArray
    template_normals: NDArray
    template_dp_dx: NDArray
    template_ends: NDArray
    template_sides: NDArray


@dataclass(frozen=True, eq=False)
class _ModelPlan:
    """What the contours of a fitting model need at every state, built once per model object.

    The kinematic chain of the cones' end-face landmarks and the templates' end points (in that
    order: top, bottom per cone, then start, end per template) with the templates' side vectors
    as bone-fixed directions (:func:`gaitfit.body.kinematics.landmark_chain`), the cone radii,
    the shape names and the templates' profiles.
    """

    chain: LandmarkChain
    templates: tuple[ContourTemplate, ...]
    r_o: NDArray  # (C,)
    r_u: NDArray
    shapes: tuple[str, ...]
    profiles: dict[int, tuple[NDArray, NDArray]]  # per n: d(u), d'(u) of all templates (T, 2, n)

    def template_profiles(self, n: int) -> tuple[NDArray, NDArray]:
        hit = self.profiles.get(n)
        if hit is None:
            grids = [t.profiles(n) for t in self.templates]
            hit = self.profiles[n] = (
                np.array([g[0] for g in grids]).reshape(-1, 2, n),
                np.array([g[1] for g in grids]).reshape(-1, 2, n),
            )
        return hit


_PLANS: dict[int, tuple[FittingModel, _ModelPlan]] = {}


def _model_plan(fitting: FittingModel) -> _ModelPlan:
    """The :class:`_ModelPlan` of this fitting model object (immutable), kept for a few models."""
    found = _PLANS.get(id(fitting))
    if found is not None and found[0] is fitting:
        return found[1]
    names = [lm for c in fitting.cones for lm in (c.top, c.bottom)]
    names += [lm for tpl in fitting.templates for lm in (tpl.start, tpl.end)]
    chain = landmark_chain(fitting.model, names, [(tpl.bone, tpl.side) for tpl in fitting.templates])
    plan = _ModelPlan(
        chain,
        tuple(tpl.template for tpl in fitting.templates),
        np.array([c.r_o for c in fitting.cones], dtype=float),
        np.array([c.r_u for c in fitting.cones], dtype=float),
        fitting.shapes,
        {},
    )
    if len(_PLANS) >= 16:
        _PLANS.clear()
    _PLANS[id(fitting)] = (fitting, plan)
    return plan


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

    One pass down the skeleton for the landmarks of all cones and templates and the templates'
    side vectors (:class:`gaitfit.body.kinematics.LandmarkChain`, the derivatives of
    :func:`gaitfit.body.landmark_jacobian`); the foot templates are evaluated as
    :meth:`TemplateAttachment.evaluate` does, all at once with the derivatives chained
    (:func:`gaitfit.shape.templates.chained_plane_contours`).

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

    Raises
    ------
    ValueError
        If ``x`` is not one value per DOF, or a template's end points coincide or its side vector
        is parallel to its axis.
    """
    model, C, T = fitting.model, len(fitting.cones), len(fitting.templates)
    n_x = len(model.dofs)
    base = n_x + (len(model.length_names) if with_lengths else 0)
    extra = 0
    if control_cols is not None:
        extra = 1 + max((int(np.max(c)) for c in control_cols if c is not None), default=-1)
    n_cols = base + extra
    plan = _model_plan(fitting)
    lm, dirs = plan.chain.jacobians(x, fitting.lengths)
    dw = _columns(lm.dw_dx, lm.dw_dlengths if with_lengths else None, extra)
    w_o, w_u, dwo, dwu = lm.w[0 : 2 * C : 2], lm.w[1 : 2 * C : 2], dw[0 : 2 * C : 2], dw[1 : 2 * C : 2]
    if not T:
        empty = np.zeros((0, 2, n, 3))
        none = np.zeros((0, 2, 3)), np.zeros((0, 3))
        return WorldShapes(w_o, w_u, dwo, dwu, empty, empty, np.zeros((0, 2, n, 3, n_cols)), *none)
    uu = _point_layout(C + T, n)[3]
    d, dd = plan.template_profiles(n)
    ds = _columns(dirs.ds_dx, dirs.ds_dlengths if with_lengths else None, extra)
    tp, tn, na, tj = chained_plane_contours(
        uu, d, dd, lm.w[2 * C :: 2], lm.w[2 * C + 1 :: 2], dirs.s, dw[2 * C :: 2], dw[2 * C + 1 :: 2], ds
    )
    if control_cols is not None:
        sigma = np.array([1.0, -1.0])[:, None, None, None]
        for t, cc in enumerate(control_cols):
            if cc is None:
                continue
            dp_dc = (sigma * na[t][None, None, :, None]) * plan.templates[t].profiles(n)[2][None, :, None, :]
            for side_i in (0, 1):
                tj[t, side_i][..., base + np.asarray(cc[side_i])] += dp_dc[side_i]
    ends = np.stack([lm.w[2 * C :: 2], lm.w[2 * C + 1 :: 2]], axis=1)
    return WorldShapes(w_o, w_u, dwo, dwu, tp, tn, tj, ends, np.asarray(dirs.s))


def _columns(d_x: NDArray, d_lengths: NDArray | None, extra: int) -> NDArray:
    """Derivatives (..., 3, n_dof) with the lengths' columns (or none) and ``extra`` zero columns."""
    if d_lengths is None and not extra:
        return d_x
    parts = [d_x] if d_lengths is None else [d_x, d_lengths]
    if extra:
        parts.append(np.zeros(d_x.shape[:-1] + (extra,)))
    return np.concatenate(parts, axis=-1)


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
    min_foreshortening: float = _MIN_FORESHORTENING,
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


def _cone_terms(
    world: WorldShapes, plan: _ModelPlan, stack: CameraStack, uu: NDArray, method: str, W: NDArray
) -> tuple[NDArray, NDArray, NDArray, NDArray, NDArray, NDArray]:
    """The cones' generator lines of all cameras into W[:, :C] (nan where a camera sees no outline).

    Returns what :func:`gaitfit.fit.contour_image.contour_image_terms` takes of the cones.
    """
    C = plan.r_o.size
    w_o, w_u = np.ascontiguousarray(world.w_o), np.ascontiguousarray(world.w_u)
    w_cone, dw, bad = cone_silhouettes(w_o, w_u, plan.r_o, plan.r_u, stack.position, uu, method)
    W[:, :C] = w_cone
    if bad.any():  # camera on the axis or inside the cone: no outline
        W[:, :C][bad] = np.nan
    d_axis = np.concatenate([world.dwo_dx, world.dwu_dx], axis=1)  # (C, 6, n_world)
    return w_o, w_u, uu, dw, d_axis, bad


def project_contours(
    world: WorldShapes,
    fitting: FittingModel,
    cameras: Sequence[Camera],
    n_dof: int,
    n: int,
    *,
    method: str = "exact",
    min_foreshortening: float = _MIN_FORESHORTENING,
    radius_cols: Sequence[tuple[int, int]] | None = None,
) -> list[ContourPoints]:
    """The camera-dependent part of :func:`model_contours`, the cone silhouettes of all cameras at once.

    All cameras' points are projected in one evaluation (:class:`gaitfit.camera.stack.CameraStack`,
    each camera its own cone generators).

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
    return _contours(world, fitting, cameras, n_dof, n, method, min_foreshortening, radius_cols, False)


def _contours(
    world: WorldShapes,
    fitting: FittingModel,
    cameras: Sequence[Camera],
    n_dof: int,
    n: int,
    method: str,
    min_foreshortening: float,
    radius_cols: Sequence[tuple[int, int]] | None,
    read_only: bool,
) -> list[ContourPoints]:
    """:func:`project_contours`, its arrays read-only if asked (the memo's)."""
    K, C, T = len(cameras), len(fitting.cones), len(fitting.templates)
    S = C + T
    if S == 0:
        return [_read_only(_empty_contours(n_dof)) if read_only else _empty_contours(n_dof) for _ in range(K)]
    if K == 0:
        return []
    plan, stack = _model_plan(fitting), camera_stack(cameras)
    label, side, u_all, uu = _point_layout(S, n)
    W = np.empty((K, S, 2, n, 3))
    if C:
        cones = _cone_terms(world, plan, stack, uu, method, W)
    else:
        e = np.zeros((0, 3))
        cones = (e, e, uu, np.zeros((K, 0, 2, n, 3, 8)), np.zeros((0, 6, 0)), np.zeros((K, 0), bool))
    W[:, C:] = world.template_points
    P, dp_dw, lz = stack.project_jacobian_each(W)  # (K, S, 2, n, 2), (…, 2, 3), (K, S, 2, n)
    rc = np.zeros((0, 2), np.int64) if radius_cols is None else np.array(radius_cols, np.int64).reshape(C, 2)
    J, nrm, ok = contour_image_terms(
        P, dp_dw, lz, W, cones, (world.template_normals, world.template_dp_dx), rc, np.abs(stack.c),
        min_foreshortening, n_dof,
    )  # fmt: skip
    if read_only:  # the cameras' views inherit it
        for a in (P, nrm, J, W, ok):
            a.setflags(write=False)
    M = 2 * n * S
    p_k, n_k, J_k = P.reshape(K, M, 2), nrm.reshape(K, M, 2), J.reshape(K, M, 2, n_dof)
    w_k, ok_k = W.reshape(K, M, 3), ok.reshape(K, M)
    return [
        ContourPoints(plan.shapes, p_k[k], n_k[k], J_k[k], w_k[k], label, side, u_all, ok_k[k])
        for k in range(K)
    ]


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
    projected = _contours(
        world, fitting, cameras, n_cols, n, settings.method, _MIN_FORESHORTENING, None, True
    )
    value = (_read_only(world), projected)
    _MEMO.put(inputs, key, value)
    return value
