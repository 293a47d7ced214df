"""Observation equations as row blocks of the linearised system J·Δx = Δy + v (Calow 2005, ch. 6).

The adjustment (:mod:`gaitfit.estimation.adjustment`) knows nothing about bodies or cameras; every
observation reaches it as a :class:`RowBlock`: the parameter indices it touches, the Jacobian of the
*model* with respect to those parameters, the right-hand side Δy = observed − model, and one
a-priori standard deviation per row. The builders here turn the quantities of ch. 3.2 and ch. 6
(model points and their Jacobians, targets, normals, lengths, linear conditions) into such blocks.
They are pure, vectorised functions; units are those of the observation (metres, pixels).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, DTypeLike, NDArray

from gaitfit.errors import InputError

__all__ = [
    "RowBlock",
    "contour_rows",
    "distance_rows",
    "linear_rows",
    "point2d_row_blocks",
    "point2d_rows",
    "point3d_rows",
    "prior_rows",
]


def _readonly(a: ArrayLike) -> NDArray:
    """A read-only copy of ``a`` (results and row blocks never share mutable arrays)."""
    a = np.array(a, copy=True)
    a.flags.writeable = False
    return a


@dataclass(frozen=True)
class RowBlock:
    """A block of m linearised observation equations touching k parameters.

    Row i reads ``J[i] · Δx[cols] = r[i] + v[i]`` (2.17–2.25, 6.3, 6.7, 6.10) with a-priori
    standard deviation ``sigma[i]``; the adjustment weights it by p_i = σ0²/σ_i² (C.4).

    Parameters
    ----------
    cols : ndarray of int, shape (k,)
        Indices of the parameters (columns of the full design matrix) this block touches;
        non-negative and unique.
    J : ndarray, shape (m, k)
        ∂model/∂x[cols], in observation units per parameter unit.
    r : ndarray, shape (m,)
        Right-hand side Δy = observed − model, in observation units.
    sigma : ndarray, shape (m,)
        A-priori standard deviation of each row, observation units, finite and > 0.
    kind : str
        What the rows are (``"point2d"``, ``"contour"``, ``"distance"`` …); used for statistics.
    group : ndarray of int, shape (m,), or None
        Optional group label per row (e.g. camera index) for per-group statistics.

    Raises
    ------
    InputError
        (a ``ValueError``) if a shape, dtype or value is inconsistent; the message names the field.
    """

    cols: NDArray
    J: NDArray
    r: NDArray
    sigma: NDArray
    kind: str
    group: NDArray | None = None

    def __post_init__(self) -> None:
        cols = _block_cols(self.cols)
        J = np.asarray(self.J, dtype=float)
        r = np.asarray(self.r, dtype=float)
        sigma = np.asarray(self.sigma, dtype=float)
        if r.ndim != 1:
            raise InputError(f"RowBlock.r must be 1-D, got shape {r.shape}")
        m, k = r.shape[0], cols.shape[0]
        if J.shape != (m, k):
            raise InputError(f"RowBlock.J must have shape (m, k) = ({m}, {k}), got {J.shape}")
        if sigma.shape != (m,):
            raise InputError(f"RowBlock.sigma must have shape ({m},), got {sigma.shape}")
        if not (np.isfinite(sigma) & (sigma > 0)).all():
            raise InputError("RowBlock.sigma must be finite and > 0")
        if not isinstance(self.kind, str) or not self.kind:
            raise InputError("RowBlock.kind must be a non-empty string")
        group = None
        if self.group is not None:
            group = np.asarray(self.group)
            if group.shape != (m,) or (m and group.dtype.kind not in "iu"):
                raise InputError(f"RowBlock.group must be an int array of shape ({m},) or None")
            group = group.astype(np.int64)
        object.__setattr__(self, "cols", _readonly(cols))
        object.__setattr__(self, "J", _readonly(J))
        object.__setattr__(self, "r", _readonly(r))
        object.__setattr__(self, "sigma", _readonly(sigma))
        object.__setattr__(self, "group", None if group is None else _readonly(group))

    @classmethod
    def _of_own_arrays(
        cls, cols: NDArray, J: NDArray, r: NDArray, sigma: NDArray, kind: str, group: NDArray | None
    ) -> RowBlock:
        """A block of arrays its builder made, checked and owns alone: made read-only, not copied.

        ``cols`` (k,) intp from :func:`_block_cols`, J (m, k), r and sigma (m,) float with σ finite
        and > 0, group (m,) int64 or None: what ``__post_init__`` would make of them.
        """
        block = object.__new__(cls)
        for name, value in (("cols", cols), ("J", J), ("r", r), ("sigma", sigma), ("group", group)):
            if value is not None:
                value.flags.writeable = False
            object.__setattr__(block, name, value)
        object.__setattr__(block, "kind", kind)
        return block

    @property
    def n_rows(self) -> int:
        """Number of rows m."""
        return int(self.r.shape[0])

    @property
    def col_run(self) -> slice | None:
        """``slice(c0, c0 + k)`` when ``cols`` are c0, c0 + 1, …, c0 + k − 1 (the usual), else None.

        Adding the block into a matrix by slices avoids index arrays (``np.ix_``), the larger
        cost of a small block.
        """
        c = self.cols
        if c.size == 0:
            return None
        c0, k = int(c[0]), c.size
        if int(c[-1]) - c0 != k - 1 or (k > 1 and not bool((c[1:] > c[:-1]).all())):
            return None
        return slice(c0, c0 + k)


# ---------------------------------------------------------------------------------------------
# helpers


def _block_cols(cols: ArrayLike) -> NDArray:
    """A block's columns as a new intp array, checked: 1-D integers, non-negative, no duplicates."""
    c = np.asarray(cols)
    if c.ndim != 1:
        raise InputError(f"RowBlock.cols must be 1-D, got shape {c.shape}")
    if c.size and c.dtype.kind not in "iu":
        raise InputError(f"RowBlock.cols must be integers, got dtype {c.dtype}")
    c = c.astype(np.intp)
    # array methods, not np.any/np.unique: a fit builds thousands of blocks; increasing cols
    # (the usual) have no duplicates without sorting
    if (c < 0).any():
        raise InputError("RowBlock.cols must be non-negative")
    if c.size > 1 and not (c[1:] > c[:-1]).all() and np.unique(c).size != c.size:
        raise InputError("RowBlock.cols must not contain duplicates")
    return c


def _as_cols(cols: ArrayLike, k: int | None, name: str = "cols") -> NDArray:
    c = np.asarray(cols)
    if c.ndim != 1 or (c.size and not np.issubdtype(c.dtype, np.integer)):
        raise InputError(f"{name} must be a 1-D integer array, got shape {c.shape}, {c.dtype}")
    if k is not None and c.shape[0] != k:
        raise InputError(f"{name} must have length {k} (last axis of the Jacobian), got {c.size}")
    return c.astype(np.intp)


def _per_point(value: ArrayLike, M: int, name: str, dtype: DTypeLike) -> NDArray:
    v = np.asarray(value, dtype=dtype)
    if v.ndim == 0:
        return np.full(M, v, dtype=dtype)
    if v.shape != (M,):
        raise InputError(f"{name} must be a scalar or have shape ({M},), got {v.shape}")
    return v


def _check_points(
    p: ArrayLike, dp_dx: ArrayLike, targets: ArrayLike, dim: int, names: tuple[str, str, str]
) -> tuple[NDArray, NDArray, NDArray]:
    p_a = np.asarray(p, dtype=float)
    if p_a.ndim != 2 or p_a.shape[1] != dim:
        raise InputError(f"{names[0]} must have shape (M, {dim}), got {p_a.shape}")
    M = p_a.shape[0]
    d_a = np.asarray(dp_dx, dtype=float)
    if d_a.ndim != 3 or d_a.shape[:2] != (M, dim):
        raise InputError(f"{names[1]} must have shape ({M}, {dim}, k), got {d_a.shape}")
    t_a = np.asarray(targets, dtype=float)
    if t_a.shape != (M, dim):
        raise InputError(f"targets must have shape ({M}, {dim}), got {t_a.shape}")
    return p_a, d_a, t_a


def _point_rows(
    p: NDArray,
    dp_dx: NDArray,
    targets: NDArray,
    sigma: ArrayLike,
    cols: ArrayLike,
    group: ArrayLike | None,
    kind: str,
) -> RowBlock:
    M, _, k = dp_dx.shape
    c = _as_cols(cols, k)
    return _point_row_blocks(p, dp_dx, targets, sigma, c[None], np.array([0, M]), group, kind)[0]


def _point_row_blocks(
    p: NDArray,
    dp_dx: NDArray,
    targets: NDArray,
    sigma: ArrayLike,
    cols: NDArray,
    bounds: NDArray,
    group: ArrayLike | None,
    kind: str,
) -> list[RowBlock]:
    """One block per run of points (``bounds``, ``cols`` (R, k)): dim rows per point kept."""
    M, dim, k = dp_dx.shape
    s = _per_point(sigma, M, "sigma", float)
    g = None if group is None else _per_point(group, M, "group", np.int64)
    if np.any(np.isnan(s) | (s <= 0)):
        raise InputError("sigma must be > 0 (use inf to skip a point)")
    keep = np.all(np.isfinite(targets), axis=1) & np.isfinite(s)
    if not keep.all():
        targets, p, dp_dx, s = targets[keep], p[keep], dp_dx[keep], s[keep]
        g = None if g is None else g[keep]
        bounds = np.concatenate([[0], np.cumsum(keep)])[bounds]
    r = (targets - p).reshape(-1)
    J = np.array(dp_dx.reshape(-1, k))  # the blocks' own copy
    sig = np.repeat(s, dim)
    grp = None if g is None else np.repeat(g, dim)
    blocks = []
    for i in range(cols.shape[0]):
        lo, hi = dim * int(bounds[i]), dim * int(bounds[i + 1])
        run_group = None if grp is None else grp[lo:hi]
        blocks.append(
            RowBlock._of_own_arrays(_block_cols(cols[i]), J[lo:hi], r[lo:hi], sig[lo:hi], kind, run_group)
        )
    return blocks


# ---------------------------------------------------------------------------------------------
# builders


def point3d_rows(
    w: ArrayLike,
    dw_dx: ArrayLike,
    targets: ArrayLike,
    sigma: ArrayLike,
    cols: ArrayLike,
    group: ArrayLike | None = None,
) -> RowBlock:
    """Rows pulling 3D model points to 3D target points (6.3).

    Implements ∂w_i/∂x · Δx = z_i − w_i(x): three rows per point, ordered x, y, z per point.

    Parameters
    ----------
    w : ndarray, shape (M, 3)
        Model points w_i(x), metres.
    dw_dx : ndarray, shape (M, 3, k)
        ∂w_i/∂x[cols].
    targets : ndarray, shape (M, 3)
        Target points z_i, metres; a point with any nan coordinate is skipped.
    sigma : float or ndarray, shape (M,)
        A-priori σ of each coordinate of a point, metres; ``inf`` skips the point.
    cols : ndarray of int, shape (k,)
        Parameter indices of the last axis of ``dw_dx``.
    group : int or ndarray of int, shape (M,), optional
        Group label of each point.

    Returns
    -------
    RowBlock
        ``kind="point3d"``, 3·M' rows (M' = points kept).
    """
    w_a, d_a, t_a = _check_points(w, dw_dx, targets, 3, ("w", "dw_dx", "targets"))
    return _point_rows(w_a, d_a, t_a, sigma, cols, group, "point3d")


def point2d_rows(
    p: ArrayLike,
    dp_dx: ArrayLike,
    targets: ArrayLike,
    sigma: ArrayLike,
    cols: ArrayLike,
    group: ArrayLike | None = None,
) -> RowBlock:
    """Rows pulling projected model points to 2D image targets (6.7).

    Implements ∂p^k/∂x · Δx = z_i^k − p^k(w_i(x)): two rows (image x, y) per point.

    Parameters
    ----------
    p : ndarray, shape (M, 2)
        Projected model points, pixels.
    dp_dx : ndarray, shape (M, 2, k)
        ∂p/∂x[cols], pixels per parameter unit (e.g. composed by (6.5)).
    targets : ndarray, shape (M, 2)
        Image targets z_i^k, pixels; a point with a nan coordinate is skipped (not detected).
    sigma : float or ndarray, shape (M,)
        A-priori σ of each image coordinate, pixels; ``inf`` skips the point.
    cols : ndarray of int, shape (k,)
        Parameter indices of the last axis of ``dp_dx``.
    group : int or ndarray of int, shape (M,), optional
        Group label (camera index) of each point.

    Returns
    -------
    RowBlock
        ``kind="point2d"``, 2·M' rows.
    """
    p_a, d_a, t_a = _check_points(p, dp_dx, targets, 2, ("p", "dp_dx", "targets"))
    return _point_rows(p_a, d_a, t_a, sigma, cols, group, "point2d")


def point2d_row_blocks(
    p: ArrayLike,
    dp_dx: ArrayLike,
    targets: ArrayLike,
    sigma: ArrayLike,
    cols: ArrayLike,
    bounds: ArrayLike,
    group: ArrayLike | None = None,
) -> list[RowBlock]:
    """:func:`point2d_rows` of runs of consecutive points, each run over parameters of its own.

    Run i is the points ``bounds[i]`` … ``bounds[i + 1] − 1`` with the parameter indices
    ``cols[i]``; the blocks are those :func:`point2d_rows` gives run by run, the same numbers, for
    the cost of one call's checks (the keypoint trial adjustment builds one block per frame, at
    every evaluation).

    Parameters
    ----------
    p, dp_dx, targets, sigma, group
        As :func:`point2d_rows`, for all M points.
    cols : ndarray of int, shape (R, k)
        Parameter indices of the last axis of ``dp_dx``, per run.
    bounds : ndarray of int, shape (R + 1,)
        Where the runs begin and end: non-decreasing, from 0 to M.

    Returns
    -------
    list of RowBlock
        One ``kind="point2d"`` block per run (2·M' rows of its M' points kept).
    """
    p_a, d_a, t_a = _check_points(p, dp_dx, targets, 2, ("p", "dp_dx", "targets"))
    M, _, k = d_a.shape
    c = np.asarray(cols)
    b = np.asarray(bounds)
    if c.ndim != 2 or c.shape[1] != k:
        raise InputError(f"cols must have shape (runs, {k}), got {c.shape}")
    if b.shape != (c.shape[0] + 1,) or b[0] != 0 or b[-1] != M or bool((np.diff(b) < 0).any()):
        raise InputError(f"bounds must rise from 0 to {M} in {c.shape[0] + 1} values, got {b.tolist()}")
    return _point_row_blocks(p_a, d_a, t_a, sigma, c, b, group, "point2d")


def contour_rows(
    p: ArrayLike,
    dp_dx: ArrayLike,
    targets: ArrayLike,
    normals: ArrayLike,
    sigma: ArrayLike,
    cols: ArrayLike,
    group: ArrayLike | None = None,
) -> RowBlock:
    """One scalar row per contour point, measured along the contour normal (6.8–6.10).

    Implements n_iᵀ·∂p/∂x·Δx = n_iᵀ(z_i − p_i) = a_i. An edge only measures distance across
    itself, so the model stays free along the edge (aperture problem, ch. 6.4).

    Parameters
    ----------
    p : ndarray, shape (M, 2)
        Projected model contour points, pixels.
    dp_dx : ndarray, shape (M, 2, k)
        ∂p/∂x[cols].
    targets : ndarray, shape (M, 2)
        Image edge points found along the normals, pixels; nan rows are skipped (no edge found).
    normals : ndarray, shape (M, 2)
        Contour normals n_i; normalised to unit length here (a zero normal is an error).
    sigma : float or ndarray, shape (M,)
        A-priori σ of the distance a_i, pixels; ``inf`` skips the point.
    cols : ndarray of int, shape (k,)
        Parameter indices of the last axis of ``dp_dx``.
    group : int or ndarray of int, shape (M,), optional
        Group label (camera index) of each point.

    Returns
    -------
    RowBlock
        ``kind="contour"``, one row per point kept.
    """
    p_a, d_a, t_a = _check_points(p, dp_dx, targets, 2, ("p", "dp_dx", "targets"))
    n_a = np.asarray(normals, dtype=float)
    if n_a.shape != p_a.shape:
        raise InputError(f"normals must have shape {p_a.shape}, got {n_a.shape}")
    length = np.sqrt(np.add.reduce(n_a * n_a, axis=1))  # np.linalg.norm's value, without its dispatch
    if not (np.isfinite(length) & (length > 0)).all():
        raise InputError("normals must be finite and non-zero")
    n_a = n_a / length[:, None]
    M, _, k = d_a.shape
    c = _as_cols(cols, k)
    s = _per_point(sigma, M, "sigma", float)
    g = None if group is None else _per_point(group, M, "group", np.int64)
    if (np.isnan(s) | (s <= 0)).any():
        raise InputError("sigma must be > 0 (use inf to skip a point)")
    keep = np.isfinite(t_a).all(axis=1) & np.isfinite(s)
    r = np.einsum("mi,mi->m", n_a[keep], t_a[keep] - p_a[keep])
    J = np.einsum("mi,mik->mk", n_a[keep], d_a[keep])
    return RowBlock(c, J, r, s[keep], "contour", None if g is None else g[keep])


def distance_rows(
    wi: ArrayLike,
    wj: ArrayLike,
    s0: ArrayLike,
    cols_i: ArrayLike,
    cols_j: ArrayLike,
    sigma: ArrayLike,
) -> RowBlock:
    """Distance observations between pairs of points stored as coordinates in the state (3.11).

    With s = |w_j − w_i| and e = (w_j − w_i)/s = (a, b, c) (3.4–3.9) the row is
    a·Δx_j + b·Δy_j + c·Δz_j − a·Δx_i − b·Δy_i − c·Δz_i = s_0 − s (3.11).

    Parameters
    ----------
    wi, wj : ndarray, shape (M, 3)
        End points of the M distances, metres (coincident points are an error: no direction).
    s0 : float or ndarray, shape (M,)
        Nominal lengths, metres.
    cols_i, cols_j : ndarray of int, shape (M, 3)
        State indices of the x, y, z coordinates of w_i and w_j.
    sigma : float or ndarray, shape (M,)
        A-priori σ of each length, metres.

    Returns
    -------
    RowBlock
        ``kind="distance"``, M rows over the union of the touched columns.
    """
    wi_a = np.asarray(wi, dtype=float)
    wj_a = np.asarray(wj, dtype=float)
    if wi_a.ndim != 2 or wi_a.shape[1] != 3:
        raise InputError(f"wi must have shape (M, 3), got {wi_a.shape}")
    M = wi_a.shape[0]
    if wj_a.shape != (M, 3):
        raise InputError(f"wj must have shape ({M}, 3), got {wj_a.shape}")
    s0_a = _per_point(s0, M, "s0", float)
    sig = _per_point(sigma, M, "sigma", float)
    ci = np.asarray(cols_i)
    cj = np.asarray(cols_j)
    for name, c in (("cols_i", ci), ("cols_j", cj)):
        if c.shape != (M, 3) or (c.size and not np.issubdtype(c.dtype, np.integer)):
            raise InputError(f"{name} must be an int array of shape ({M}, 3), got {c.shape}")
    d = wj_a - wi_a
    s = np.linalg.norm(d, axis=1)
    if np.any(s == 0):
        raise InputError("wi and wj must not coincide (the distance has no direction)")
    e = d / s[:, None]
    union, inverse = np.unique(np.concatenate([ci.ravel(), cj.ravel()]), return_inverse=True)
    inv_i = inverse[: 3 * M].reshape(M, 3)
    inv_j = inverse[3 * M :].reshape(M, 3)
    J = np.zeros((M, union.size))
    rows = np.repeat(np.arange(M), 3).reshape(M, 3)
    np.add.at(J, (rows, inv_j), e)
    np.add.at(J, (rows, inv_i), -e)
    return RowBlock(union.astype(np.intp), J, s0_a - s, sig, "distance")


def linear_rows(
    coeffs: ArrayLike,
    cols: ArrayLike,
    values: ArrayLike,
    x: ArrayLike,
    sigma: ArrayLike,
    kind: str = "condition",
) -> RowBlock:
    """Linear conditions a·x[cols] = value as observation rows (3.15, 3.22).

    Implements a·Δx = value − a·x, e.g. equal heights of the shoulders (3.15:
    a = [−1 on z_i, +1 on z_j], value 0) or shoulder centre over hip centre (3.22).

    Parameters
    ----------
    coeffs : ndarray, shape (m, k)
        Coefficients a of each condition.
    cols : ndarray of int, shape (k,)
        State indices the coefficients refer to.
    values : float or ndarray, shape (m,)
        Required values of a·x.
    x : ndarray, shape (u,)
        Current full state vector.
    sigma : float or ndarray, shape (m,)
        How strictly each condition holds, in the unit of a·x.
    kind : str, default "condition"
        Label of the rows.

    Returns
    -------
    RowBlock
        m rows with J = a and r = value − a·x[cols].
    """
    a = np.asarray(coeffs, dtype=float)
    if a.ndim != 2:
        raise InputError(f"coeffs must have shape (m, k), got {a.shape}")
    m, k = a.shape
    c = _as_cols(cols, k)
    x_a = np.asarray(x, dtype=float)
    if x_a.ndim != 1 or (c.size and c.max() >= x_a.shape[0]):
        raise InputError(f"x must be a 1-D state vector covering cols, got shape {x_a.shape}")
    v = _per_point(values, m, "values", float)
    sig = _per_point(sigma, m, "sigma", float)
    return RowBlock(c, a, v - a @ x_a[c], sig, kind)


def prior_rows(
    x: ArrayLike,
    x_prior: ArrayLike,
    sigma: ArrayLike,
    cols: ArrayLike,
    kind: str = "prior",
) -> RowBlock:
    """Direct observations of parameters: weak priors and 'air friction' (3.12).

    Implements Δx[cols] = x_prior − x[cols]. With ``x_prior = x[cols]`` (the current state) the
    right-hand side is zero and the rows act as the air friction of (3.12): a row μ·Δx = 0 of unit
    weight equals Δx = 0 with σ = σ0/μ.

    Parameters
    ----------
    x : ndarray, shape (u,)
        Current full state vector.
    x_prior : float or ndarray, shape (k,)
        Prior values of x[cols].
    sigma : float or ndarray, shape (k,)
        Prior σ, in the unit of each parameter.
    cols : ndarray of int, shape (k,)
        State indices observed.
    kind : str, default "prior"
        Label of the rows.

    Returns
    -------
    RowBlock
        k rows with J = I.
    """
    c = _as_cols(cols, None)
    k = c.shape[0]
    x_a = np.asarray(x, dtype=float)
    if x_a.ndim != 1 or (k and c.max() >= x_a.shape[0]):
        raise InputError(f"x must be a 1-D state vector covering cols, got shape {x_a.shape}")
    xp = _per_point(x_prior, k, "x_prior", float)
    sig = _per_point(sigma, k, "sigma", float)
    return RowBlock(c, np.eye(k), xp - x_a[c], sig, kind)
