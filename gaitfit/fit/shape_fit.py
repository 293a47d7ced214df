"""The shape fit: segment lengths, cone radii and foot outlines from the contours of several frames (4.12).

The per-frame fit keeps the fitting model's shape fixed. Here the states of F frames and the shape
— the ``free`` segment lengths (∂w/∂L by app. E), the radii [r_o, r_u] of each group of cones
(4.22–4.29) and the upper-contour control points of each group of foot templates (4.11) — are
adjusted in one system of (6.10) rows and floor conditions, each shape parameter with a weak prior
at its start (:func:`contour_fit_shape`). The unknowns are laid out as

    [x_0 … x_{F−1} | free lengths | control points of each template group | r_o, r_u of each radius group]

(:class:`_ShapeUnknowns`). Each frame's Jacobian has the columns [DOFs | all lengths | control
points | the soles' control points (scratch) | radii | a scratch column], of which ``take`` picks
the unknowns.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field, replace
from functools import partial
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gaitfit.camera import Camera
from gaitfit.estimation import AdjustmentResult, RowBlock, adjust, prior_rows
from gaitfit.estimation.normal import normal_block, robust_scale
from gaitfit.fit.contour_model import FittingModel, project_contours, world_shapes
from gaitfit.fit.contour_rows import contour_blocks, floor_contact_rows
from gaitfit.fit.contour_settings import DEFAULT_SETTINGS, ContourFitSettings
from gaitfit.fit.correspondences import ContourObservations, correspondences
from gaitfit.fit.keypoints import _LimitGuard
from gaitfit.shape import Cone, TemplateAttachment

__all__ = ["ShapeFit", "contour_fit_shape"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ShapeFit:
    """Outcome of :func:`contour_fit_shape`.

    Attributes
    ----------
    fitting : FittingModel
        The fitting model with the estimated shape: all segment lengths (the free ones estimated,
        the others as given), the cones with the estimated radii, the templates with the
        estimated control points (also :attr:`lengths`, :attr:`cones`, :attr:`templates`).
    lengths_sd : ndarray, shape (n_lengths,)
        σ̂ of the estimated lengths (m); 0 for the fixed ones.
    radii : dict of str to (float, float)
        Estimated [r_o, r_u] per radius group (m).
    radii_sd : dict of str to (float, float)
        Their σ̂ (m).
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

    fitting: FittingModel
    lengths_sd: NDArray
    radii: dict[str, tuple[float, float]]
    radii_sd: dict[str, tuple[float, float]]
    control_points: dict[str, list[float]]
    control_points_sd: dict[str, list[float]]
    free: tuple[str, ...]
    x: NDArray
    result: AdjustmentResult
    rounds: int
    lengths_jackknife: dict[int, NDArray] = field(default_factory=dict)

    @property
    def lengths(self) -> NDArray:
        """All segment lengths (m), shape (n_lengths,): the free ones estimated."""
        return self.fitting.lengths

    @property
    def cones(self) -> tuple[Cone, ...]:
        """The cones with the estimated radii."""
        return self.fitting.cones

    @property
    def templates(self) -> tuple[TemplateAttachment, ...]:
        """The templates with the estimated control points."""
        return self.fitting.templates


def _check_groups(kind: str, what: str, groups: dict[str, tuple[str, ...]], names: Sequence[str]) -> None:
    """Every member of every group is one of ``names``.

    Raises
    ------
    ValueError
        Naming the group and the member that is not one of ``names``.
    """
    for g, members in groups.items():
        for m in members:
            if m not in names:
                raise ValueError(f"{kind} group {g!r}: no {what} {m!r}; the {what}s are {', '.join(names)}")


@dataclass(frozen=True)
class _ShapeUnknowns:
    """Layout of the shape fit's unknowns and columns, and their priors (see the module docstring).

    ``F`` frames of ``n_dof`` DOFs; ``li`` the indices of the ``free`` lengths; ``gnames`` / ``tnames``
    the radius and template groups, ``group_of`` / ``tgroup_of`` a cone's / template's group;
    ``c_start`` where each template group's control points start among the ``nc`` of them;
    ``control_cols``, ``radius_cols``, ``n_cols`` and ``take`` as :func:`world_shapes` and
    :func:`project_contours` take them; ``names``, ``prior``, ``prior_sd`` and ``shape_cols`` of
    the unknowns after the states.
    """

    start: FittingModel
    F: int
    n_dof: int
    free: tuple[str, ...]
    li: NDArray
    gnames: list[str]
    tnames: list[str]
    group_of: dict[str, int]
    tgroup_of: dict[str, int]
    c_start: NDArray
    nc: int
    control_cols: list[NDArray | None]
    n_cols: int
    radius_cols: list[tuple[int, int]]
    take: NDArray
    names: list[str]
    shape_cols: NDArray
    prior: NDArray
    prior_sd: NDArray

    @property
    def nl(self) -> int:
        return int(self.li.size)

    @property
    def o_len(self) -> int:
        return self.F * self.n_dof

    @property
    def o_ctrl(self) -> int:
        return self.F * self.n_dof + self.nl

    @property
    def o_rad(self) -> int:
        return self.F * self.n_dof + self.nl + self.nc

    def unpack(self, v: NDArray) -> FittingModel:
        """The fitting model with the shape of the unknowns ``v``."""
        start = self.start
        Lv = np.array(start.lengths, dtype=float)
        Lv[self.li] = v[self.o_len : self.o_ctrl]
        r = v[self.o_rad :].reshape(len(self.gnames), 2)
        cv = [
            replace(c, r_o=float(r[self.group_of[c.name], 0]), r_u=float(r[self.group_of[c.name], 1]))
            if c.name in self.group_of
            else c
            for c in start.cones
        ]
        tv = []
        for t in start.templates:
            if t.name in self.tgroup_of:
                j = self.tgroup_of[t.name]
                left = v[self.o_ctrl + self.c_start[j] : self.o_ctrl + self.c_start[j + 1]]
                t = replace(t, template=t.template.replace_control_points(left, t.template.right))
            tv.append(t)
        return start.replace(cones=cv, templates=tv, lengths=Lv)


def _shape_unknowns(
    start: FittingModel,
    F: int,
    n_dof: int,
    free: Sequence[str],
    radius_groups: dict[str, Sequence[str]] | None,
    template_groups: dict[str, Sequence[str]] | None,
    prior_sd_rel: float,
    radius_prior_sd_rel: float,
    control_prior_sd_m: float,
) -> _ShapeUnknowns:
    """The layout of :func:`contour_fit_shape`'s unknowns, its arguments checked.

    Raises
    ------
    ValueError
        An unknown length in ``free``, or an unknown cone or template in a group.
    """
    model, L = start.model, start.lengths
    unknown = [nm for nm in free if nm not in model.length_names]
    if unknown:
        raise ValueError(f"unknown length {unknown[0]!r}; the model has {', '.join(model.length_names)}")
    groups = {g: tuple(members) for g, members in (radius_groups or {}).items()}
    by_name = {c.name: c for c in start.cones}
    _check_groups("radius", "cone", groups, list(by_name))
    tgroups = {g: tuple(members) for g, members in (template_groups or {}).items()}
    t_by_name = {t.name: t for t in start.templates}
    _check_groups("template", "template", tgroups, list(t_by_name))
    li = np.array([model.length_index(nm) for nm in free], dtype=int)
    ng = len(groups)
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
        for t in start.templates
    ]
    r_base = n_dof + L.size + nc + max(n_ctrl, default=0)
    n_cols = r_base + 2 * ng
    radius_cols = [
        (r_base + 2 * group_of[c.name], r_base + 2 * group_of[c.name] + 1)
        if c.name in group_of
        else (n_cols, n_cols)
        for c in start.cones
    ]
    take = np.concatenate(
        [np.arange(n_dof), n_dof + li, n_dof + L.size + np.arange(nc), r_base + np.arange(2 * ng)]
    )
    r0 = np.array([[by_name[groups[g][0]].r_o, by_name[groups[g][0]].r_u] for g in gnames]).reshape(-1)
    c0 = np.concatenate([t_by_name[tgroups[g][0]].template.left for g in tnames]) if tnames else np.zeros(0)
    names = [f"{d}@{f}" for f in range(F) for d in model.dof_names] + list(free)
    names += [f"{g}.c{j}" for g, n in zip(tnames, n_ctrl, strict=True) for j in range(n)]
    names += [f"{g}.{r}" for g in gnames for r in ("r_o", "r_u")]
    return _ShapeUnknowns(
        start=start,
        F=F,
        n_dof=n_dof,
        free=tuple(free),
        li=li,
        gnames=gnames,
        tnames=tnames,
        group_of=group_of,
        tgroup_of=tgroup_of,
        c_start=c_start,
        nc=nc,
        control_cols=control_cols,
        n_cols=n_cols,
        radius_cols=radius_cols,
        take=take,
        names=names,
        shape_cols=F * n_dof + np.arange(li.size + nc + 2 * ng),
        prior=np.concatenate([L[li], c0, r0]),
        prior_sd=np.concatenate(
            [prior_sd_rel * L[li], np.full(nc, control_prior_sd_m), radius_prior_sd_rel * r0]
        ),
    )


#: Maps a function of one task over tasks, in order: ``map`` (here) or an executor's ``map``.
TaskMap = Callable[[Callable[[tuple], Any], Sequence[tuple]], Iterable[Any]]


def shape_frame_search(task: tuple) -> list[ContourObservations]:
    """One frame's correspondences (:func:`correspondences`).

    ``task`` is (fitting, cameras, masks, x, settings), picklable as :func:`shape_frame_rows`'s.
    """
    return correspondences(*task)


def shape_frame_rows(task: tuple) -> list[RowBlock]:
    """One frame's rows of the joint system: (6.10) and the floor at the unknowns ``v``.

    ``task`` is (u, cameras, obs, settings, v, f, fitting): the unknowns' layout, the cameras, the
    frame's correspondences, the settings, all unknowns, the frame's index and the fitting model
    with the shape of ``v`` (``u.unpack(v)``, the same for every frame) — picklable, so that the
    frames can be evaluated in worker processes.
    """
    u, cameras, obs, settings, v, f, fitting = task
    n_dof = u.n_dof
    cols = np.concatenate([f * n_dof + np.arange(n_dof), u.shape_cols])
    world = world_shapes(
        fitting, v[f * n_dof : (f + 1) * n_dof], settings.n_per_line, True, u.control_cols if u.nc else None
    )
    projected = project_contours(
        world, fitting, cameras, u.n_cols + 1, settings.n_per_line,
        method=settings.method, radius_cols=u.radius_cols,
    )  # fmt: skip
    blocks = contour_blocks(projected, obs, settings.sigma_px, cols, u.take)
    if settings.floor_sd_m is not None and fitting.templates:
        k = n_dof + u.nl + u.nc  # the floor row does not depend on the radii
        blocks.append(floor_contact_rows(world, settings.floor_sd_m, cols[:k], u.take[:k]))
    return blocks


def _shape_rows(
    u: _ShapeUnknowns,
    cameras: Sequence[Camera],
    obs: list[list[ContourObservations]],
    settings: ContourFitSettings,
    task_map: TaskMap,
    v: NDArray,
) -> list[RowBlock]:
    """The joint system's rows at the unknowns ``v``: every frame's (:func:`shape_frame_rows`), the priors."""
    fitting = u.unpack(v)  # once: the frames share the shape
    tasks = [(u, tuple(cameras), obs[f], settings, v, f, fitting) for f in range(u.F)]
    blocks = [b for frame in task_map(shape_frame_rows, tasks) for b in frame]
    blocks.append(prior_rows(v, u.prior, u.prior_sd, u.shape_cols))
    return blocks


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


def _shape_fit(
    u: _ShapeUnknowns, z: NDArray, result: AdjustmentResult, rounds: int, jackknife: dict[int, NDArray]
) -> ShapeFit:
    """The :class:`ShapeFit` of the solution ``z`` (states, then the shape unknowns)."""
    n = u.F * u.n_dof
    sd = np.asarray(result.sd)[n:]
    lengths_sd = np.zeros(u.start.lengths.size)
    lengths_sd[u.li] = sd[: u.nl]
    ng = len(u.gnames)
    rz = z[u.o_rad :].reshape(ng, 2)
    rsd = sd[u.nl + u.nc :].reshape(ng, 2)
    return ShapeFit(
        fitting=u.unpack(z),
        lengths_sd=lengths_sd,
        radii={g: (float(rz[j, 0]), float(rz[j, 1])) for j, g in enumerate(u.gnames)},
        radii_sd={g: (float(rsd[j, 0]), float(rsd[j, 1])) for j, g in enumerate(u.gnames)},
        control_points={
            g: z[u.o_ctrl + u.c_start[j] : u.o_ctrl + u.c_start[j + 1]].tolist()
            for j, g in enumerate(u.tnames)
        },
        control_points_sd={
            g: sd[u.nl + u.c_start[j] : u.nl + u.c_start[j + 1]].tolist() for j, g in enumerate(u.tnames)
        },
        free=u.free,
        x=z[:n].reshape(u.F, u.n_dof),
        result=result,
        rounds=rounds,
        lengths_jackknife=jackknife,
    )


def contour_fit_shape(
    fitting: FittingModel,
    cameras: Sequence[Camera],
    masks: Sequence[Sequence[NDArray]],
    x0: ArrayLike,
    settings: ContourFitSettings = DEFAULT_SETTINGS,
    *,
    free: Sequence[str] = ("hip_half_width", "thigh", "shank"),
    radius_groups: dict[str, Sequence[str]] | None = None,
    template_groups: dict[str, Sequence[str]] | None = None,
    prior_sd_rel: float = 0.1,
    radius_prior_sd_rel: float = 0.2,
    control_prior_sd_m: float = 0.01,
    max_rounds: int = 6,
    max_iterations: int = 5,
    task_map: TaskMap = map,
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
    fitting : FittingModel
        The starting fitting model: body model, cones, foot templates (used only with
        ``settings.use_feet``) and segment lengths (m).
    cameras : sequence of Camera, length K
    masks : sequence of F sequences of K masks
        Foreground masks of the F frames used, per camera.
    x0 : array_like, shape (F, n_dof)
        Starting states of those frames (e.g. per-frame contour fits).
    settings : ContourFitSettings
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
    task_map : callable, default ``map``
        Evaluates the frames' correspondences and rows (:func:`shape_frame_search`,
        :func:`shape_frame_rows` over tasks, in order); an executor's ``map`` evaluates them in its
        workers. The result does not depend on it.

    Returns
    -------
    ShapeFit

    Raises
    ------
    ValueError
        Mismatched frame counts, an unknown length or cone or template name (the pipeline's
        groups are fixed; a programming error).
    """
    X = np.array(x0, dtype=float, ndmin=2)
    F, n_dof = X.shape
    if len(masks) != F:
        raise ValueError(f"{F} starting states but masks of {len(masks)} frames")
    start = fitting.with_feet(settings.use_feet)
    u = _shape_unknowns(
        start, F, n_dof, free, radius_groups, template_groups, prior_sd_rel, radius_prior_sd_rel,
        control_prior_sd_m,
    )  # fmt: skip
    guard = _LimitGuard(fitting.model, F)
    z = np.concatenate([X.ravel(), u.prior])
    result: AdjustmentResult | None = None
    obs: list[list[ContourObservations]] = []
    rounds = 0
    for rounds in range(1, max_rounds + 1):
        fz = u.unpack(z)
        searches = [
            (fz, tuple(cameras), masks[f], z[f * n_dof : (f + 1) * n_dof], settings) for f in range(F)
        ]
        obs = list(task_map(shape_frame_search, searches))
        result = adjust(
            partial(_shape_rows, u, cameras, obs, settings, task_map),
            z,
            u.names,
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
    cols = F * n_dof + np.arange(u.nl)
    rows = _shape_rows(u, cameras, obs, settings, task_map, z)
    jackknife = _leave_one_camera_out(rows, z.size, bool(settings.robust), cols, u.li, start.lengths.size)
    return _shape_fit(u, z, result, rounds, jackknife)
