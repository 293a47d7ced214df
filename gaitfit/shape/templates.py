"""Contour templates along a segment (ch. 4.2, (4.5)–(4.15)).

A segment runs from p_k (u = 0, e.g. the knee) to p_f (u = 1, e.g. the ankle) (4.5). Each of its
two contours lies at the distance d(u) from the axis point p_m(u), along the unit normal n_a of
the axis (4.6); d(u) is a clamped B-spline with N control points c_i (4.7):

    p_c(u) = (1 − u)·p_k + u·p_f + σ·n_a·Σ b_i(u)·c_i        (4.8)

with σ = +1 for the left contour (side of +n_a) and σ = −1 for the right one. In the image (2D)
n_a = [−a_y, a_x]/|a| with a = p_f − p_k. In the segment plane (3D) a side vector s (world,
e.g. a bone axis) fixes the plane: n_a is the part of s perpendicular to the axis, normalised.

Shape estimation (4.12, 4.14) needs ∂p_c/∂c_i = σ·n_a·b_i(u) (4.11); pose estimation (4.13,
4.15) needs ∂p_c/∂p_k and ∂p_c/∂p_f, given here exactly ((4.9), (4.10) are their leading terms
(1 − u)·I and u·I; the rest comes from the turning of n_a). The search directions of the
search-ray method are built from neighbouring contour points (:func:`search_normals`), so they
follow the shape and are not all parallel (ch. 4.2, fig. 4.5).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "ContourTemplate",
    "TemplateContours",
    "bspline_basis",
    "chained_plane_contours",
    "clamped_knots",
    "observation_rows",
    "search_normals",
]


def clamped_knots(n_control: int, degree: int) -> NDArray:
    """Clamped, uniform knot vector on [0, 1] for ``n_control`` control points, shape (N + k + 1,).

    Raises
    ------
    ValueError
        If ``degree`` is negative or there are fewer than ``degree + 1`` control points.
    """
    if degree < 0 or n_control < degree + 1:
        raise ValueError(f"need at least degree + 1 = {degree + 1} control points, got {n_control}")
    inner = np.linspace(0.0, 1.0, n_control - degree + 1)[1:-1]
    return np.concatenate([np.zeros(degree + 1), inner, np.ones(degree + 1)])


def bspline_basis(u: ArrayLike, knots: ArrayLike, degree: int, derivative: int = 0) -> NDArray:
    """B-spline basis functions b_i(u) (or their u-derivatives) by the Cox–de Boor recursion, shape (n, N).

    These are the derivatives ∂d/∂c_i of (4.7), used in (4.11). The last knot span is closed,
    so b_{N−1}(1) = 1 for a clamped knot vector.

    Parameters
    ----------
    u : array_like, shape (n,)
        Parameters in [knots[0], knots[-1]].
    knots : array_like, shape (N + degree + 1,)
        Non-decreasing knot vector.
    degree : int
        Polynomial degree k.
    derivative : int, default 0
        The order of the u-derivative: b'_i = k/(t_{i+k} − t_i)·b_{i,k−1} − k/(t_{i+k+1} −
        t_{i+1})·b_{i+1,k−1}, recursively; zero beyond the degree.

    Returns
    -------
    ndarray, shape (n, N)
        Rows sum to 1 inside the clamped range (partition of unity); the derivatives' rows to 0.
    """
    t = np.asarray(knots, dtype=float)
    uu = np.asarray(u, dtype=float).reshape(-1)
    n_basis = t.size - degree - 1
    if derivative > 0:
        if degree == 0:
            return np.zeros((uu.size, n_basis))
        lower = bspline_basis(uu, t, degree - 1, derivative - 1)  # (n, N + 1)
        i = np.arange(n_basis)
        with np.errstate(divide="ignore"):
            a = np.where(t[i + degree] > t[i], degree / (t[i + degree] - t[i]), 0.0)
            b = np.where(t[i + degree + 1] > t[i + 1], degree / (t[i + degree + 1] - t[i + 1]), 0.0)
        return a * lower[:, :n_basis] - b * lower[:, 1 : n_basis + 1]
    # degree 0: indicator of [t_i, t_{i+1}); the last non-empty span also takes its right end
    B = ((t[None, :-1] <= uu[:, None]) & (uu[:, None] < t[None, 1:])).astype(float)
    last = np.nonzero(t[:-1] < t[1:])[0][-1]
    B[uu == t[last + 1], last] = 1.0
    for p in range(1, degree + 1):
        nb = t.size - p - 1
        left_den = t[p : p + nb] - t[:nb]
        right_den = t[p + 1 : p + 1 + nb] - t[1 : 1 + nb]
        with np.errstate(divide="ignore", invalid="ignore"):
            left = np.where(left_den > 0, (uu[:, None] - t[None, :nb]) / left_den, 0.0)
            right = np.where(right_den > 0, (t[None, p + 1 : p + 1 + nb] - uu[:, None]) / right_den, 0.0)
        B = left * B[:, :nb] + right * B[:, 1 : nb + 1]
    return B[:, :n_basis]


@lru_cache(maxsize=64)
def _grid_bases(n_control: int, degree: int, n: int) -> tuple[NDArray, NDArray]:
    """The B-spline basis (n, N) and its u-derivative (n, N) on the even grid of n points, read-only.

    For the clamped knot vector of N control points; ``c @ B.T`` is :meth:`ContourTemplate.distance`
    of control points c on the grid.
    """
    t = clamped_knots(n_control, degree)
    uu = _even_u(n)
    out = (bspline_basis(uu, t, degree), bspline_basis(uu, t, degree, derivative=1))
    for a in out:
        a.setflags(write=False)
    return out


def _norm(v: NDArray) -> NDArray:
    """|v| over the last axis: np.linalg.norm(v, axis=-1)'s sums, without its dispatch."""
    return np.sqrt(np.add.reduce(v * v, axis=-1))


def _normalise(v: NDArray) -> tuple[NDArray, NDArray]:
    n = _norm(v)
    return v / np.where(n > 0, n, 1.0)[..., None], n


def _side_normal(s: NDArray, ah: NDArray) -> tuple[NDArray, NDArray, NDArray]:
    """n_a: the side vector s (..., 3) made perpendicular to the unit axis â and normalised.

    Returns s·â, n_a and |s − (s·â)·â| (:meth:`ContourTemplate.evaluate`, (4.9)).

    Raises
    ------
    ValueError
        A side vector parallel to the axis.
    """
    sa = np.add.reduce(s * ah, axis=-1)
    na, gn = _normalise(s - sa[..., None] * ah)
    if (gn <= 1e-9 * _norm(s)).any():
        raise ValueError("side must not be parallel to the segment axis")
    return sa, na, gn


_EYE = {2: np.eye(2), 3: np.eye(3)}
_SIGMA = np.array([1.0, -1.0])  # left (+n_a), right (−n_a)
for _a in (*_EYE.values(), _SIGMA):
    _a.setflags(write=False)


@lru_cache(maxsize=16)
def _even_u(n: int) -> NDArray:
    """The n axis parameters evenly spaced from 0 to 1 (read-only)."""
    uu = np.linspace(0.0, 1.0, n)
    uu.setflags(write=False)
    return uu


def search_normals(points: ArrayLike, outward: ArrayLike) -> NDArray:
    """Search directions n_s from neighbouring contour points (ch. 4.2, after (4.15)).

    The tangent at point j is the chord p_{j+1} − p_{j−1} (one-sided at the ends); n_s is the
    part of the reference direction ``outward`` perpendicular to it, normalised. In 2D this is
    the contour normal; in 3D it stays in the plane spanned by the tangent and ``outward``.

    Parameters
    ----------
    points : array_like, shape (..., n, D)
        Consecutive contour points (px or m), n ≥ 2.
    outward : array_like, shape (..., D) or (..., n, D)
        A direction pointing away from the segment (e.g. σ·n_a), not parallel to the contour.

    Returns
    -------
    ndarray, shape (..., n, D)
        Unit search directions pointing outwards.

    Raises
    ------
    ValueError
        If ``points`` is not of shape (..., n, D) with n ≥ 2.
    """
    p = np.asarray(points, dtype=float)
    if p.ndim < 2 or p.shape[-2] < 2:
        raise ValueError(f"points must have shape (..., n >= 2, D), got {p.shape}")
    o = np.asarray(outward, dtype=float)
    if o.ndim == p.ndim - 1:
        o = o[..., None, :]
    t = np.empty_like(p)
    t[..., 1:-1, :] = p[..., 2:, :] - p[..., :-2, :]
    t[..., 0, :] = p[..., 1, :] - p[..., 0, :]
    t[..., -1, :] = p[..., -1, :] - p[..., -2, :]
    th, _ = _normalise(t)
    ns = o - np.sum(o * th, axis=-1, keepdims=True) * th
    return _normalise(ns)[0]


def observation_rows(normals: ArrayLike, jacobian: ArrayLike) -> NDArray:
    """Rows n_sᵀ·∂p_c/∂θ of the search-ray observation equations (4.14), (4.15).

    Parameters
    ----------
    normals : array_like, shape (..., D)
        Search directions n_s,j.
    jacobian : array_like, shape (..., D, k)
        ∂p_c/∂θ of the contour points for the k unknowns θ.

    Returns
    -------
    ndarray, shape (..., k)
        One row per contour point; the right-hand side is the distance a_j found along n_s,j.
    """
    return np.einsum("...d,...dk->...k", np.asarray(normals, dtype=float), np.asarray(jacobian, dtype=float))


@dataclass(frozen=True)
class TemplateContours:
    """The two contours of a template for one or more segment positions.

    Side 0 is the left contour (σ = +1, along +n_a), side 1 the right one (σ = −1).

    Attributes
    ----------
    u : ndarray, shape (n,)
        Axis parameters (0 at p_k, 1 at p_f).
    points : ndarray, shape (..., 2, n, D)
        Contour points p_c (4.8), in the units of p_k, p_f.
    normals : ndarray, shape (..., 2, n, D)
        Outward unit normals of the contours (analytic, from d'(u)).
    n_a : ndarray, shape (..., D)
        Unit normal of the axis (left side).
    dp_dc : ndarray, shape (..., 2, n, D, N)
        ∂p_c/∂c_i of each side w.r.t. that side's control points (4.11).
    dp_dpk, dp_dpf : ndarray, shape (..., 2, n, D, D)
        ∂p_c/∂p_k, ∂p_c/∂p_f (exact; (4.9), (4.10) are (1 − u)·I and u·I).
    dp_dside : ndarray, shape (..., 2, n, 3, 3) or None
        ∂p_c/∂s for templates in the segment plane (3D); None in 2D.
    """

    u: NDArray
    points: NDArray
    normals: NDArray
    n_a: NDArray
    dp_dc: NDArray
    dp_dpk: NDArray
    dp_dpf: NDArray
    dp_dside: NDArray | None = None

    def search_normals(self) -> NDArray:
        """Search directions from neighbouring contour points, shape (..., 2, n, D)."""
        sigma = np.array([1.0, -1.0])[:, None]
        outward = sigma * self.n_a[..., None, :]  # (..., 2, D)
        return search_normals(self.points, outward)


@dataclass(frozen=True)
class ContourTemplate:
    """A contour template: two B-spline distance profiles d(u) along a segment (4.5)–(4.8).

    Parameters
    ----------
    left, right : array_like, shape (N,)
        Control points c_i of the left (+n_a) and right (−n_a) contours, in the units of the
        points the template is evaluated at (px in the image, m in the segment plane).
    degree : int, default 3
        B-spline degree k (lowered to N − 1 for fewer than k + 1 control points).

    Raises
    ------
    ValueError
        If the sides have different numbers of control points or fewer than 2, a control point
        is not finite, or the degree is below 1 (model files are checked when read:
        :func:`gaitfit.shape.templates_from_model`).
    """

    left: NDArray
    right: NDArray
    degree: int = 3
    knots: NDArray = field(init=False, repr=False)
    _grids: dict = field(init=False, repr=False, compare=False, default_factory=dict)

    def __post_init__(self) -> None:
        cl = np.array(self.left, dtype=float).reshape(-1)
        cr = np.array(self.right, dtype=float).reshape(-1)
        if cl.shape != cr.shape or cl.size < 2:
            raise ValueError(
                f"left and right must have the same number (>= 2) of control points, got {cl.size}, {cr.size}"
            )
        if not (np.all(np.isfinite(cl)) and np.all(np.isfinite(cr))):
            raise ValueError("control points must be finite")
        k = min(int(self.degree), cl.size - 1)
        if k < 1:
            raise ValueError(f"degree must be >= 1, got {self.degree}")
        t = clamped_knots(cl.size, k)
        for a in (cl, cr, t):
            a.setflags(write=False)
        object.__setattr__(self, "left", cl)
        object.__setattr__(self, "right", cr)
        object.__setattr__(self, "degree", k)
        object.__setattr__(self, "knots", t)

    @property
    def n_control(self) -> int:
        """Number of control points N per contour."""
        return int(self.left.size)

    def control_points(self) -> NDArray:
        """Control points of both sides, shape (2, N): row 0 left, row 1 right."""
        return np.stack([self.left, self.right])

    def replace_control_points(self, left: ArrayLike, right: ArrayLike) -> ContourTemplate:
        """A copy with new control points (after a shape estimation (4.12), (4.14))."""
        return ContourTemplate(np.asarray(left, dtype=float), np.asarray(right, dtype=float), self.degree)

    def basis(self, u: ArrayLike) -> NDArray:
        """B-spline basis b_i(u) = ∂d/∂c_i, shape (n, N) (4.7), (4.11)."""
        return bspline_basis(u, self.knots, self.degree)

    def distance(self, u: ArrayLike, derivative: int = 0) -> NDArray:
        """d(u) (4.7) of both contours (or its ``derivative``-th u-derivative), shape (2, n).

        u is clipped to [0, 1]: d is linear in the control points, d = B(u)·c (:func:`bspline_basis`).
        """
        uu = np.clip(np.asarray(u, dtype=float).reshape(-1), 0.0, 1.0)
        return np.stack([self.left, self.right]) @ bspline_basis(uu, self.knots, self.degree, derivative).T

    def _on_grid(self, uu: NDArray) -> tuple[NDArray, NDArray, NDArray]:
        """d(u) (2, n), d'(u) (2, n) and the basis (n, N) on the even grid of n points, cached.

        d and d' are linear in the control points (4.7): the grid's basis values and u-derivatives
        are shared by every template of the same N and degree (:func:`_grid_bases`), so a template
        with new control points (each step of the shape fit) costs two small products.
        """
        hit = self._grids.get(uu.size)
        if hit is None:
            B, dB = _grid_bases(self.n_control, self.degree, uu.size)
            c = np.stack([self.left, self.right])  # (2, N)
            hit = (c @ B.T, c @ dB.T, B)
            for a in hit[:2]:
                a.setflags(write=False)
            self._grids[uu.size] = hit
        return hit

    def profiles(self, n: int) -> tuple[NDArray, NDArray, NDArray]:
        """d(u), d'(u) (2, n) of both contours and the basis (n, N) at n points evenly spaced in u.

        What :meth:`evaluate` uses for ``n`` points (read-only, computed once per n).
        """
        hit = self._grids.get(int(n))
        return hit if hit is not None else self._on_grid(_even_u(int(n)))

    def evaluate(
        self,
        p_k: ArrayLike,
        p_f: ArrayLike,
        n: int = 20,
        *,
        u: ArrayLike | None = None,
        side: ArrayLike | None = None,
    ) -> TemplateContours:
        """Contour points, normals and derivatives for segment end points p_k, p_f.

        Implements (4.5)–(4.11) and the exact pose derivatives of (4.9), (4.10).

        Parameters
        ----------
        p_k, p_f : array_like, shape (..., D)
            End points of the segment (u = 0 and u = 1); D = 2 (image, px) or 3 (m).
        n : int, default 20
            Number of points per contour, evenly spaced in u (ignored if ``u`` is given).
        u : array_like, shape (n,), optional
            Axis parameters in [0, 1].
        side : array_like, shape (..., 3), optional
            For D = 3 (required): a direction in the template plane, not parallel to the axis;
            n_a is its part perpendicular to the axis, normalised.

        Returns
        -------
        TemplateContours

        Raises
        ------
        ValueError
            For bad shapes, coincident end points, a missing or axis-parallel side vector.
        """
        pk = np.asarray(p_k, dtype=float)
        pf = np.asarray(p_f, dtype=float)
        D = pk.shape[-1] if pk.ndim else 0
        if D not in (2, 3) or pf.shape[-1:] != (D,):
            raise ValueError(f"p_k and p_f must have shape (..., 2) or (..., 3), got {pk.shape}, {pf.shape}")
        uu = _even_u(int(n)) if u is None else np.asarray(u, dtype=float).reshape(-1)
        if u is not None and ((uu < 0) | (uu > 1)).any():
            raise ValueError("u must lie in [0, 1]")
        batch = np.broadcast_shapes(pk.shape[:-1], pf.shape[:-1])
        a = pf - pk
        ah, L = _normalise(np.broadcast_to(a, batch + (D,)))
        if (L <= 0).any():
            raise ValueError("p_k and p_f must differ")
        eye = _EYE[D]
        P = eye - ah[..., :, None] * ah[..., None, :]
        da_hat = P / L[..., None, None]  # ∂â/∂a
        dside = None
        if D == 2:
            if side is not None:
                raise ValueError("side is only used for templates in 3D")
            R = np.array([[0.0, -1.0], [1.0, 0.0]])
            na = ah @ R.T
            dna_da = R @ da_hat
        else:
            if side is None:
                raise ValueError("side is required for templates in 3D (the template plane)")
            s = np.broadcast_to(np.asarray(side, dtype=float), batch + (3,))
            sa, na, gn = _side_normal(s, ah)
            Pn = (eye - na[..., :, None] * na[..., None, :]) / gn[..., None, None]
            dg_dah = -sa[..., None, None] * eye - ah[..., :, None] * s[..., None, :]
            dna_da = Pn @ dg_dah @ da_hat
            dside = Pn @ P

        d, dd, B = (
            self._on_grid(uu) if u is None else (self.distance(uu), self.distance(uu, 1), self.basis(uu))
        )
        sigma = _SIGMA
        one_u = (1.0 - uu)[:, None]
        pm = one_u * pk[..., None, :] + uu[:, None] * pf[..., None, :]  # (..., n, D)
        sd = sigma[:, None] * d  # (2, n)
        points = pm[..., None, :, :] + sd[..., None] * na[..., None, None, :]  # (..., 2, n, D)
        # outward normal: perpendicular to the tangent a + σ·d'·n_a, in the plane of â and n_a
        nrm = sigma[:, None, None] * L[..., None, None, None] * na[..., None, None, :]
        nrm = nrm - dd[..., None] * ah[..., None, None, :]
        normals = _normalise(nrm)[0]
        dp_dc = (sigma[:, None, None, None] * na[..., None, None, :, None]) * B[None, :, None, :]
        turn = sd[..., None, None] * dna_da[..., None, None, :, :]  # ∂(σ d n_a)/∂a
        dp_dpk = (1.0 - uu)[:, None, None] * eye - turn
        dp_dpf = uu[:, None, None] * eye + turn
        dp_dside = None if dside is None else sd[..., None, None] * dside[..., None, None, :, :]
        return TemplateContours(
            u=uu.copy(),
            points=points,
            normals=normals,
            n_a=na,
            dp_dc=np.broadcast_to(dp_dc, batch + (2, uu.size, D, self.n_control)),
            dp_dpk=np.broadcast_to(dp_dpk, batch + (2, uu.size, D, D)),
            dp_dpf=np.broadcast_to(dp_dpf, batch + (2, uu.size, D, D)),
            dp_dside=dp_dside,
        )

    def plane_points(self, p_k: NDArray, p_f: NDArray, n: int, side: NDArray) -> tuple[NDArray, NDArray]:
        """The contour points (2, n, 3) and n_a (3,) of :meth:`evaluate` in 3D, without derivatives.

        For one segment (end points and side vector of shape (3,)), the same expressions as
        :meth:`evaluate` (so the same numbers), for what needs the outline only (the fitting
        meshes of the visibility test).

        Raises
        ------
        ValueError
            Coincident end points, or a side vector parallel to the axis (as :meth:`evaluate`).
        """
        pk, pf, s = (np.asarray(v, dtype=float) for v in (p_k, p_f, side))
        ah, L = _normalise(pf - pk)
        if L <= 0:
            raise ValueError("p_k and p_f must differ")
        na = _side_normal(s, ah)[1]
        uu = _even_u(int(n))
        d = self._on_grid(uu)[0]
        pm = (1.0 - uu)[:, None] * pk[None, :] + uu[:, None] * pf[None, :]
        return pm[None, :, :] + (_SIGMA[:, None] * d)[..., None] * na[None, None, :], na

    def local_points(self, length: float, n: int = 20) -> NDArray:
        """Contour points in the segment plane's own 2D frame, shape (2, n, 2).

        Coordinates (along the axis from p_k, towards n_a), in the units of ``length`` and the
        control points.
        """
        uu = np.linspace(0.0, 1.0, int(n))
        d = self.distance(uu) * np.array([1.0, -1.0])[:, None]
        return np.stack([np.broadcast_to(uu * length, d.shape), d], axis=-1)


@njit(cache=True, error_model="numpy")
def _mat3(A: NDArray, B: NDArray, out: NDArray) -> None:
    """The product A (3, 3) @ B (3, q) into out (3, q)."""
    for i in range(3):
        for j in range(B.shape[1]):
            out[i, j] = (A[i, 0] * B[0, j] + A[i, 1] * B[1, j]) + A[i, 2] * B[2, j]


@njit(cache=True, error_model="numpy")
def _axis_normal(a: NDArray, s: NDArray, na: NDArray, dna_da: NDArray, dna_ds: NDArray) -> tuple:
    """n_a of the axis a and side vector s with ∂n_a/∂a, ∂n_a/∂s (into the arrays); returns (|a|, â, status).

    status 1: a = 0; 2: s parallel to a (the expressions of :meth:`ContourTemplate.evaluate`).
    """
    L = np.sqrt((a[0] * a[0] + a[1] * a[1]) + a[2] * a[2])
    ah = np.empty(3)
    for i in range(3):
        ah[i] = a[i] / L
    sa = (s[0] * ah[0] + s[1] * ah[1]) + s[2] * ah[2]
    g = np.empty(3)
    for i in range(3):
        g[i] = s[i] - sa * ah[i]
    gn = np.sqrt((g[0] * g[0] + g[1] * g[1]) + g[2] * g[2])
    sn = np.sqrt((s[0] * s[0] + s[1] * s[1]) + s[2] * s[2])
    status = 1 if L <= 0 else (2 if gn <= 1e-9 * sn else 0)  # nan: no status, as np.any(L <= 0)
    P, Pn, dg, T = np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3))
    for i in range(3):
        na[i] = g[i] / gn
    for i in range(3):
        for j in range(3):
            eye = 1.0 if i == j else 0.0
            P[i, j] = eye - ah[i] * ah[j]
            Pn[i, j] = (eye - na[i] * na[j]) / gn
            dg[i, j] = -sa * eye - ah[i] * s[j]
    _mat3(Pn, dg, T)  # ∂n_a/∂â, times ∂â/∂a = P/|a|
    _mat3(Pn, P, dna_ds)
    for i in range(3):
        for j in range(3):
            P[i, j] = P[i, j] / L
    _mat3(T, P, dna_da)
    return L, ah, status


@njit(cache=True, error_model="numpy")
def _plane_kernel(
    uu: NDArray, d: NDArray, dd: NDArray, pk: NDArray, pf: NDArray, side: NDArray,
    dpk: NDArray, dpf: NDArray, dside: NDArray,
) -> tuple[NDArray, NDArray, NDArray, NDArray, NDArray]:  # fmt: skip
    """:func:`chained_plane_contours` per template, and each template's status (:func:`_axis_normal`)."""
    T, n, Q = d.shape[0], uu.size, dpk.shape[2]
    points, normals = np.empty((T, 2, n, 3)), np.empty((T, 2, n, 3))
    na, dp_dx, status = np.empty((T, 3)), np.empty((T, 2, n, 3, Q)), np.zeros(T, np.int64)
    dna_da, dna_ds, da, dna_dx, ds_part = (
        np.empty((3, 3)),
        np.empty((3, 3)),
        np.empty((3, Q)),
        np.empty((3, Q)),
        np.empty((3, Q)),
    )
    nrm = np.empty(3)
    for t in range(T):
        L, ah, status[t] = _axis_normal(pf[t] - pk[t], side[t], na[t], dna_da, dna_ds)
        for i in range(3):
            for q in range(Q):
                da[i, q] = dpf[t, i, q] - dpk[t, i, q]
        _mat3(dna_da, da, dna_dx)
        _mat3(dna_ds, dside[t], ds_part)
        dna_dx += ds_part
        for c in range(2):
            sigma = 1.0 if c == 0 else -1.0
            for i in range(n):
                u, sd = uu[i], d[t, c, i] * sigma
                for j in range(3):
                    pm = (1.0 - u) * pk[t, j] + u * pf[t, j]
                    points[t, c, i, j] = pm + sd * na[t, j]
                    nrm[j] = sigma * L * na[t, j] - dd[t, c, i] * ah[j]
                    for q in range(Q):
                        dm = (1.0 - u) * dpk[t, j, q] + u * dpf[t, j, q]
                        dp_dx[t, c, i, j, q] = dm + sd * dna_dx[j, q]
                nn = np.sqrt((nrm[0] * nrm[0] + nrm[1] * nrm[1]) + nrm[2] * nrm[2])
                for j in range(3):
                    normals[t, c, i, j] = nrm[j] / (nn if nn > 0 else 1.0)
    return points, normals, na, dp_dx, status


def _compiled_arg(a: ArrayLike) -> NDArray:
    """``a`` as a writable C-contiguous float array: the one array type the kernel is compiled for.

    (numba compiles a kernel once per combination of its arguments' layouts and read-only flags.)
    """
    a = np.asarray(a, dtype=float)
    return a if a.flags.c_contiguous and a.flags.writeable else np.array(a, order="C")


def chained_plane_contours(
    uu: NDArray,
    d: NDArray,
    dd: NDArray,
    p_k: NDArray,
    p_f: NDArray,
    side: NDArray,
    dpk_dx: NDArray,
    dpf_dx: NDArray,
    dside_dx: NDArray,
) -> tuple[NDArray, NDArray, NDArray, NDArray]:
    """Contours of T templates in their segment planes (3D) and ∂p_c/∂x, chained to parameters x.

    The points and normals of :meth:`ContourTemplate.evaluate` (3D, the same expressions) for
    templates of any control points, given their profiles (:meth:`ContourTemplate.profiles`), and
    ∂p_c/∂x = ∂p_c/∂p_k·∂p_k/∂x + ∂p_c/∂p_f·∂p_f/∂x + ∂p_c/∂s·∂s/∂x (4.15 with E.2) without
    forming the per-point 3×3 blocks: ∂p_c/∂x = (1 − u)·∂p_k/∂x + u·∂p_f/∂x + σ·d·∂n_a/∂x with
    ∂n_a/∂x = ∂n_a/∂a·(∂p_f/∂x − ∂p_k/∂x) + ∂n_a/∂s·∂s/∂x ((4.9), (4.10) and the turning of n_a).

    Parameters
    ----------
    uu : ndarray, shape (n,)
        Axis parameters of the profiles.
    d, dd : ndarray, shape (T, 2, n)
        d(u) and d'(u) of each template's left and right contour.
    p_k, p_f, side : ndarray, shape (T, 3)
        Segment end points (m) and side vectors (a direction in the template plane).
    dpk_dx, dpf_dx, dside_dx : ndarray, shape (T, 3, P)
        Their derivatives with respect to the P parameters.

    Returns
    -------
    points, normals : ndarray, shape (T, 2, n, 3)
        Contour points (m) and outward unit normals.
    n_a : ndarray, shape (T, 3)
        Unit normal of each axis (left side).
    dp_dx : ndarray, shape (T, 2, n, 3, P)

    Raises
    ------
    ValueError
        For coincident end points or a side vector parallel to the axis.
    """
    points, normals, na, dp_dx, status = _plane_kernel(
        *(_compiled_arg(v) for v in (uu, d, dd, p_k, p_f, side, dpk_dx, dpf_dx, dside_dx))
    )
    if (status == 1).any():
        raise ValueError("p_k and p_f must differ")
    if (status == 2).any():
        raise ValueError("side must not be parallel to the segment axis")
    return points, normals, na, dp_dx
