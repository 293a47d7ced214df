"""The image side of the model contours: normals, visibility and ∂p/∂x of every point, compiled.

:func:`gaitfit.fit.contour_model.project_contours` projects the contour generator points of all
cameras in one evaluation (:class:`gaitfit.camera.stack.CameraStack`); what it then derives per
point — the image direction of the outward 3D direction, the outward image normal of the
projected polyline, whether the point is seen, and ∂p/∂x = ∂p/∂w·∂w/∂x (5.13) — is a handful of
operations on 2×3 and 3×P matrices per point, which numpy spends most of its time dispatching.
:func:`contour_image_terms` does it in one compiled pass over the points, with the expressions
documented in :func:`gaitfit.fit.contour_model.model_contours` (the normals as np.gradient's
differences, the same thresholds).
"""

from __future__ import annotations

import numpy as np
from numba import njit
from numpy.typing import NDArray

__all__ = ["contour_image_terms"]


@njit(cache=True, error_model="numpy")
def _line_normals(P: NDArray, h: NDArray, nrm: NDArray, ok: NDArray, line: tuple) -> None:
    """Unit normals of the polyline P[line] (n, 2) into nrm[line], signed like h (n, 2); ok: defined.

    The tangent is np.gradient's (central differences inside, one-sided at the ends), the normal
    (−t_y, t_x); undefined (nan, not ok) where its length is not finite or below 1e-9 px, and nan
    where its sign is (h nan).
    """
    k, s, side = line
    n = P.shape[3]
    for i in range(n):
        lo, hi = max(i - 1, 0), min(i + 1, n - 1)
        tx, ty = P[k, s, side, hi, 0] - P[k, s, side, lo, 0], P[k, s, side, hi, 1] - P[k, s, side, lo, 1]
        if hi - lo == 2:
            tx, ty = tx / 2.0, ty / 2.0
        nx, ny = -ty, tx
        ln = np.sqrt(nx * nx + ny * ny)
        good = ln > 1e-9 and np.isfinite(ln)
        ok[k, s, side, i] = good
        if not good:
            nrm[k, s, side, i, 0] = nrm[k, s, side, i, 1] = np.nan
            continue
        nx, ny = nx / ln, ny / ln
        dot = nx * h[i, 0] + ny * h[i, 1]
        if dot < 0.0:
            nx, ny = -nx, -ny
        elif dot != dot:  # nan: no sign
            nx = ny = np.nan
        nrm[k, s, side, i, 0], nrm[k, s, side, i, 1] = nx, ny


@njit(cache=True, error_model="numpy")
def _cone_line(
    dp_dw: NDArray, dw: NDArray, d_axis: NDArray, cols: NDArray, J: NDArray, A: NDArray, line: tuple
) -> None:
    """∂p/∂x of the generator line ``line``: (∂p/∂w·∂w/∂(w_o, w_u))·∂(w_o, w_u)/∂x (5.13), into J.

    With ``cols`` (2,) the radii's columns: ∂p/∂w·∂w/∂(r_o, r_u) added there (4.26–4.29).
    """
    k, s, side = line
    for i in range(dp_dw.shape[3]):
        for r in range(2):
            d0, d1, d2 = dp_dw[k, s, side, i, r, 0], dp_dw[k, s, side, i, r, 1], dp_dw[k, s, side, i, r, 2]
            for m in range(8):
                A[r, m] = (d0 * dw[k, s, side, i, 0, m] + d1 * dw[k, s, side, i, 1, m]) + d2 * dw[
                    k, s, side, i, 2, m
                ]
        for q in range(d_axis.shape[2]):
            acc0 = acc1 = 0.0
            for m in range(6):
                acc0 += A[0, m] * d_axis[s, m, q]
                acc1 += A[1, m] * d_axis[s, m, q]
            J[k, s, side, i, 0, q], J[k, s, side, i, 1, q] = acc0, acc1
        if cols.size:
            for r in range(2):
                J[k, s, side, i, r, cols[0]] += A[r, 6]
                J[k, s, side, i, r, cols[1]] += A[r, 7]


@njit(cache=True, error_model="numpy")
def _template_line(dp_dw: NDArray, t_dp: NDArray, J: NDArray, line: tuple, t: int) -> None:
    """∂p/∂x = ∂p/∂w·∂w/∂x of the template contour ``line`` (template t), into J."""
    k, s, side = line
    for i in range(dp_dw.shape[3]):
        for r in range(2):
            d0, d1, d2 = dp_dw[k, s, side, i, r, 0], dp_dw[k, s, side, i, r, 1], dp_dw[k, s, side, i, r, 2]
            for q in range(t_dp.shape[4]):
                J[k, s, side, i, r, q] = (d0 * t_dp[t, side, i, 0, q] + d1 * t_dp[t, side, i, 1, q]) + (
                    d2 * t_dp[t, side, i, 2, q]
                )


@njit(cache=True, error_model="numpy")
def _line_directions(dp_dw: NDArray, o: NDArray, h: NDArray, line: tuple) -> None:
    """The image direction of the outward direction: h (n, 2) = ∂p/∂w[line] (n, 2, 3) · o (n, 3)."""
    k, s, side = line
    for i in range(dp_dw.shape[3]):
        for r in range(2):
            h[i, r] = (dp_dw[k, s, side, i, r, 0] * o[i, 0] + dp_dw[k, s, side, i, r, 1] * o[i, 1]) + (
                dp_dw[k, s, side, i, r, 2] * o[i, 2]
            )


@njit(cache=True, error_model="numpy")
def _kernel(
    P: NDArray, dp_dw: NDArray, lz: NDArray, W: NDArray, w_o: NDArray, w_u: NDArray, uu: NDArray,
    t_normals: NDArray, t_dp: NDArray, dw_cone: NDArray, d_axis: NDArray, radius_cols: NDArray,
    cs: NDArray, bad: NDArray, min_foreshortening: float, n_dof: int,
) -> tuple[NDArray, NDArray, NDArray]:  # fmt: skip
    """:func:`contour_image_terms` (its arguments and results, unchecked)."""
    K, S, _, n = P.shape[:4]
    C = dw_cone.shape[1]
    J, nrm = np.zeros((K, S, 2, n, 2, n_dof)), np.empty((K, S, 2, n, 2))
    ok = np.zeros((K, S, 2, n), np.bool_)
    o, h, A = np.empty((n, 3)), np.empty((n, 2)), np.empty((2, 8))
    no_cols = np.zeros(0, np.int64)
    for k in range(K):
        for s in range(S):
            if s < C and bad[k, s]:  # no outline: no points, normals or derivatives
                nrm[k, s] = np.nan
                continue
            for side in range(2):
                line = (k, s, side)
                for i in range(n):
                    for j in range(3):  # cones: from the axis point to the generator
                        o[i, j] = (
                            W[k, s, side, i, j] - ((1.0 - uu[i]) * w_o[s, j] + uu[i] * w_u[s, j])
                            if s < C
                            else t_normals[s - C, side, i, j]
                        )
                if s < C:
                    cols = radius_cols[s] if radius_cols.shape[0] else no_cols
                    _cone_line(dp_dw, dw_cone, d_axis, cols, J, A, line)
                else:
                    _template_line(dp_dw, t_dp, J, line, s - C)
                _line_directions(dp_dw, o, h, line)
                _line_normals(P, h, nrm, ok, line)
                for i in range(n):
                    z = lz[k, s, side, i]
                    seen = (
                        ok[k, s, side, i]
                        and np.isfinite(P[k, s, side, i, 0])
                        and np.isfinite(P[k, s, side, i, 1])
                    )
                    if s >= C:  # a template seen nearly edge-on has no outline
                        scale = cs[k] / z if z > 0 else 0.0
                        seen = seen and np.sqrt(h[i, 0] ** 2 + h[i, 1] ** 2) >= min_foreshortening * scale
                    ok[k, s, side, i] = seen and z > 0.0
    return J, nrm, ok


def _c_array(a: NDArray, dtype: type = float) -> NDArray:
    """``a`` as a writable C-contiguous array (one compiled signature for every caller's arrays)."""
    if a.flags.c_contiguous and a.flags.writeable and a.dtype == dtype:
        return a
    return np.array(a, dtype=dtype, order="C")


def contour_image_terms(
    P: NDArray,
    dp_dw: NDArray,
    lz: NDArray,
    W: NDArray,
    cones: tuple[NDArray, NDArray, NDArray, NDArray, NDArray, NDArray],
    templates: tuple[NDArray, NDArray],
    radius_cols: NDArray,
    cs: NDArray,
    min_foreshortening: float,
    n_dof: int,
) -> tuple[NDArray, NDArray, NDArray]:
    """Image normals, visibility and ∂p/∂x of the contour points of K cameras (5.13).

    Points are laid out (K, S, 2, n): camera, shape (C cones, then T templates), line (left /
    upper, right / sole), axis parameter.

    Parameters
    ----------
    P, dp_dw, lz : ndarray, shapes (K, S, 2, n, 2), (K, S, 2, n, 2, 3), (K, S, 2, n)
        Projections (px; nan where a cone has no outline), ∂p/∂w (px/m) and depths l_z (m).
    W : ndarray, shape (K, S, 2, n, 3)
        The world points (m).
    cones : tuple of ndarray
        (w_o, w_u (C, 3), uu (n,), dw (K, C, 2, n, 3, 8), d_axis (C, 6, P), bad (K, C)): the cones'
        end-face centres, the axis parameters, ∂w/∂(w_o, w_u, r_o, r_u) of the generator points,
        ∂(w_o, w_u)/∂x in the first P ≤ n_dof columns, and the cones without an outline.
    templates : tuple of ndarray
        (normals (T, 2, n, 3), dp_dx (T, 2, n, 3, P_t)): the contours' outward normals and
        ∂w/∂x in the first P_t ≤ n_dof columns.
    radius_cols : ndarray of int, shape (C, 2) or (0, 2)
        The columns of each cone's radii r_o, r_u (shared columns add up), or none.
    cs : ndarray, shape (K,)
        |c| of every camera (px).
    min_foreshortening : float
        A template point is seen where |∂p/∂w·o| ≥ this times |c|/l_z.
    n_dof : int
        Columns of ∂p/∂x.

    Returns
    -------
    dp_dx : ndarray, shape (K, S, 2, n, 2, n_dof)
        ∂p/∂x (0 where a cone has no outline).
    normals : ndarray, shape (K, S, 2, n, 2)
        Outward unit image normals: perpendicular to the projected line, signed like ∂p/∂w·o
        with o from the axis point to the generator (cones) or the contour's normal (templates);
        nan where undefined.
    valid : ndarray of bool, shape (K, S, 2, n)
        A finite point in front of the camera with a normal (templates: and not seen edge-on).
    """
    w_o, w_u, uu, dw, d_axis, bad = cones
    t_normals, t_dp = templates
    return _kernel(
        _c_array(P), _c_array(dp_dw), _c_array(lz), _c_array(W), _c_array(w_o), _c_array(w_u),
        _c_array(uu), _c_array(t_normals), _c_array(t_dp), _c_array(dw), _c_array(d_axis),
        _c_array(radius_cols, np.int64), _c_array(cs), _c_array(bad, np.bool_),
        float(min_foreshortening), int(n_dof),
    )  # fmt: skip
