"""The rows of the contour fit: (6.10) per contour point, the floor condition, and their serial correlation.

For a contour point w_i(x) with image point p_i = p^k(w_i(x)), outward unit normal n_i and the
mask edge z_i found along the search ray (:mod:`gaitfit.fit.correspondences`), ONE scalar
observation along the normal (6.8)–(6.10)::

    a_i^k = n_iᵀ (z_i^k − p^k(w_i(x)))                                              (6.8)
    e(x) = Σ_k Σ_i (a_i^k)² → min                                                    (6.9)
    n_iᵀ · ∂p^k/∂w · ∂w_i/∂x · Δx = a_i^k,   ∂p/∂x = ∂p/∂w · ∂w/∂x (5.13)            (6.10)

:func:`frame_rows` gives one frame's rows (contours, keypoints, floor) at fixed correspondences,
over the DOFs and optionally segment lengths: the rows of the per-frame fit and, chained through
the motion model, of the sequence adjustment. :func:`contour_serial_sums` and
:func:`serial_variance_factor` measure how far the residuals of neighbouring points are correlated.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numba import njit
from numpy.typing import NDArray

from gaitfit.camera import Camera
from gaitfit.errors import InputError
from gaitfit.estimation import RowBlock
from gaitfit.estimation.robust import median
from gaitfit.fit.contour_model import (
    ContourPoints,
    FittingModel,
    WorldShapes,
    contours_in_cameras,
)
from gaitfit.fit.contour_settings import ContourFitSettings, keypoint_rows_settings
from gaitfit.fit.correspondences import ContourObservations
from gaitfit.fit.keypoints import FIT_JOINTS, KeypointFitSettings, keypoint_rows

__all__ = [
    "contour_blocks",
    "contour_serial_sums",
    "floor_contact_rows",
    "frame_rows",
    "serial_variance_factor",
]


def floor_contact_rows(
    world: WorldShapes, sigma_m: float, cols: NDArray, take: NDArray | None = None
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


_BAD_NORMAL, _BAD_INDEX = 1, 2  # what _camera_rows stopped at


@njit(cache=True, nogil=True)
def _camera_rows(p, dp_dx, index, targets, normals, take, group, J, r, g, start):  # noqa: D417
    """Write one camera's (6.10) rows into J, r, g from row ``start``; (rows end, any finite, stop).

    Row of correspondence j (point i = index[j], p_i finite, z_j finite): with n̂ = n_j/|n_j|,
    r = n̂ᵀ(z_j − p_i) and J[c] = n̂ᵀ·∂p_i/∂x[take[c]], summed as
    :func:`gaitfit.estimation.contour_rows`'s einsum does (0 + n̂ₓaₓ + n̂ᵧaᵧ, so a zero is +0), so
    the rows are bit-equal to it. ``stop`` is 0, or ``_BAD_NORMAL`` when a normal of a finite point
    is not finite and non-zero, ``_BAD_INDEX`` when an index lies outside the points (negative
    ones count from the end, as numpy's).
    """
    m = start
    finite = False
    n_points = p.shape[0]
    for j in range(index.shape[0]):
        i = index[j]
        if i < 0:
            i += n_points
        if i < 0 or i >= n_points:
            return m, finite, _BAD_INDEX
        px = p[i, 0]
        py = p[i, 1]
        if not (np.isfinite(px) and np.isfinite(py)):
            continue
        finite = True
        nx = normals[j, 0]
        ny = normals[j, 1]
        length = np.sqrt(nx * nx + ny * ny)
        if not (np.isfinite(length) and length > 0.0):
            return m, finite, _BAD_NORMAL
        tx = targets[j, 0]
        ty = targets[j, 1]
        if not (np.isfinite(tx) and np.isfinite(ty)):
            continue
        nx = nx / length
        ny = ny / length
        r[m] = (0.0 + nx * (tx - px)) + ny * (ty - py)
        for c in range(take.shape[0]):
            J[m, c] = (0.0 + nx * dp_dx[i, 0, take[c]]) + ny * dp_dx[i, 1, take[c]]
        g[m] = group
        m += 1
    return m, finite, 0


def contour_blocks(
    projected: Sequence[ContourPoints],
    obs: Sequence[ContourObservations],
    sigma_px: float,
    cols: NDArray,
    take: NDArray | None = None,
) -> list[RowBlock]:
    """The (6.10) rows of every camera's fixed correspondences: one block, the camera as each row's group.

    Camera by camera in order, the points of a camera in the order of its correspondences (a
    point whose model contour has no outline at this state is left out); the rows of
    :func:`gaitfit.estimation.contour_rows` of those points, in one compiled pass (a frame's rows
    are built some twenty times a fit). ``take`` selects the columns of ∂p/∂x that the state
    columns ``cols`` are (all by default). Empty when no camera has a correspondence.

    Raises
    ------
    InputError
        A normal of a point with an outline is not finite and non-zero, or ``sigma_px`` is not
        > 0 (both only when there are such points, as :func:`~gaitfit.estimation.contour_rows`).
    IndexError
        A correspondence or ``take`` names a point or column that is not there.
    ValueError
        Not one set of correspondences per camera.
    """
    pairs = list(zip(projected, obs, strict=True))
    total = sum(o.index.size for o in obs)
    if total == 0:
        return []
    n_par = projected[0].dp_dx.shape[-1]
    cols_taken = np.arange(n_par) if take is None else np.asarray(take, dtype=np.intp)
    if cols_taken.size and (cols_taken.min() < -n_par or cols_taken.max() >= n_par):
        raise IndexError(f"take: a column outside the {n_par} of the derivatives")
    cols_taken = cols_taken % n_par if cols_taken.size else cols_taken
    J = np.empty((total, cols_taken.size))
    r, g = np.empty(total), np.empty(total, np.int64)
    m, finite = 0, False
    as_float = np.ascontiguousarray  # the float64 arithmetic of contour_rows, whatever came in
    for k, (cp, o) in enumerate(pairs):
        if o.index.size == 0:
            continue
        m, seen, stop = _camera_rows(
            as_float(cp.p, float), as_float(cp.dp_dx, float), o.index, as_float(o.targets, float),
            as_float(o.normals, float), cols_taken, k, J, r, g, m,
        )  # fmt: skip
        if stop == _BAD_NORMAL:
            raise InputError("normals must be finite and non-zero")
        if stop == _BAD_INDEX:
            raise IndexError(f"camera {k}: a correspondence index outside its {len(cp)} contour points")
        finite |= seen
    if not finite:
        return []
    if not sigma_px > 0:
        raise InputError("sigma must be > 0 (use inf to skip a point)")
    if not np.isfinite(sigma_px):
        m = 0  # σ = inf skips every point
    return [RowBlock(np.asarray(cols), J[:m], r[:m], np.full(m, float(sigma_px)), "contour", g[:m])]


def frame_rows(
    fitting: FittingModel,
    cameras: Sequence[Camera],
    x: NDArray,
    obs: Sequence[ContourObservations],
    settings: ContourFitSettings,
    keypoints: tuple[NDArray, NDArray] | None = None,
    joints: Sequence[str] = FIT_JOINTS,
    keypoint_settings: KeypointFitSettings | None = None,
    length_names: Sequence[str] = (),
) -> list[RowBlock]:
    """One frame's rows at state x with fixed correspondences: (6.10) per camera, keypoints, floor.

    The rows of the per-frame fit (:func:`gaitfit.fit.contour_frame.contour_fit_frame`) and,
    chained through the motion model, of the sequence adjustment: contour rows of ``obs``
    (σ = ``settings.sigma_px``, group = camera), the keypoint rows (6.7) when ``keypoints`` are
    given (``keypoint_settings``, default ``settings.keypoints``) and the floor condition when
    ``settings.floor_sd_m`` is set and ``fitting`` has foot templates. Columns are the n_dof
    state columns, then one per name in ``length_names``: the derivatives with respect to those
    segment lengths (app. E, through the cone axes, the foot templates and the landmarks, as in
    :func:`gaitfit.fit.shape_fit.contour_fit_shape`).

    Raises
    ------
    ValueError
        A name of ``length_names`` is not one of the model's lengths.
    """
    model, templates, lengths = fitting.model, fitting.templates, fitting.lengths
    n_dof = len(model.dofs)
    if not length_names:
        world, projected = contours_in_cameras(fitting, cameras, x, settings)
        cols, take, length_cols = np.arange(n_dof), None, None
    else:
        unknown = [nm for nm in length_names if nm not in model.length_names]
        if unknown:
            raise ValueError(f"unknown length {unknown[0]!r}; the model has {', '.join(model.length_names)}")
        li = np.array([model.length_index(nm) for nm in length_names], dtype=int)
        world, projected = contours_in_cameras(fitting, cameras, x, settings, with_lengths=True)
        cols, take = np.arange(n_dof + li.size), np.concatenate([np.arange(n_dof), n_dof + li])
        length_cols = {int(i): n_dof + j for j, i in enumerate(li)}
    blocks = contour_blocks(projected, obs, settings.sigma_px, cols, take)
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
    fitting: FittingModel,
    cameras: Sequence[Camera],
    x: NDArray,
    obs: Sequence[ContourObservations],
    settings: ContourFitSettings,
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
    _, projected = contours_in_cameras(fitting, cameras, x, settings)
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
    mad = 1.4826 * median(np.abs(e))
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
