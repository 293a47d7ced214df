"""Truncated cones on bones and their silhouette generator lines (ch. 4.3, (4.16)–(4.29)).

A truncated cone is given by the centres of its two end faces w_o, w_u (world, m) and their radii
r_o, r_u (m). Seen from a projection centre w_c, its outline in the image is the projection of two
generator lines w_l(u), w_r(u), u = 0 … 1 from w_o to w_u.

Two ways of finding them are offered:

``method="exact"`` (default)
    The true contour generators: the points of the cone surface at which the viewing ray from
    w_c is tangent to the surface, (w − w_c)·n(w) = 0. Their projection is exactly the cone's
    image outline, however close the camera.
``method="calow"``
    The approximation (4.18)–(4.21) of the source, valid when the camera is far away compared to
    the radius: w_{l,r} = w_a(u) ± d_mn·r(u) with d_mn along (w_u − w_o) × (w_a(u) − w_c).

Both return the exact derivatives of the points they compute with respect to w_o, w_u, r_o and
r_u (forward-mode chain rule). The source's (4.22)–(4.25) (∂w/∂w_o ≈ (1 − u)·I, ∂w/∂w_u ≈ u·I)
are the leading term of these, and (4.26)–(4.29) are the radius columns of ``method="calow"``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray

from gaitfit.body import BodyModel, landmark_jacobian, landmark_positions

__all__ = [
    "Cone",
    "ConeSilhouette",
    "cone_silhouettes",
    "cone_surface_points",
    "silhouette_arrays",
    "silhouette_points",
]


@dataclass(frozen=True)
class ConeSilhouette:
    """Silhouette generator points of a truncated cone and their derivatives.

    Attributes
    ----------
    u : ndarray, shape (n,)
        Axis parameter of each point (0 at w_o, 1 at w_u), (4.16).
    w_l, w_r : ndarray, shape (..., n, 3)
        Left and right generator points (world, m), (4.20), (4.21). "Left" is the side of
        +d_mn = (w_u − w_o) × (w_a − w_c) (4.18), (4.19).
    dw_l, dw_r : ndarray, shape (..., n, 3, 8)
        Derivatives with respect to the parameters ``[w_o (3), w_u (3), r_o, r_u]`` (m/m, m/m).
    d_mn : ndarray, shape (..., n, 3)
        Unit vector (4.19), perpendicular to the axis and the viewing ray to the axis point.
    """

    u: NDArray
    w_l: NDArray
    w_r: NDArray
    dw_l: NDArray
    dw_r: NDArray
    d_mn: NDArray

    @property
    def dwl_dwo(self) -> NDArray:
        """∂w_l/∂w_o, shape (..., n, 3, 3) ((4.22) is its approximation (1 − u)·I)."""
        return self.dw_l[..., 0:3]

    @property
    def dwl_dwu(self) -> NDArray:
        """∂w_l/∂w_u, shape (..., n, 3, 3) ((4.23): ≈ u·I)."""
        return self.dw_l[..., 3:6]

    @property
    def dwl_dr(self) -> NDArray:
        """∂w_l/∂(r_o, r_u), shape (..., n, 3, 2) ((4.26), (4.27))."""
        return self.dw_l[..., 6:8]

    @property
    def dwr_dwo(self) -> NDArray:
        """∂w_r/∂w_o, shape (..., n, 3, 3) ((4.24): ≈ (1 − u)·I)."""
        return self.dw_r[..., 0:3]

    @property
    def dwr_dwu(self) -> NDArray:
        """∂w_r/∂w_u, shape (..., n, 3, 3) ((4.25): ≈ u·I)."""
        return self.dw_r[..., 3:6]

    @property
    def dwr_dr(self) -> NDArray:
        """∂w_r/∂(r_o, r_u), shape (..., n, 3, 2) ((4.28), (4.29))."""
        return self.dw_r[..., 6:8]

    def chain(
        self, dwo_dx: ArrayLike, dwu_dx: ArrayLike, dr_dx: ArrayLike | None = None
    ) -> tuple[NDArray, NDArray]:
        """Derivatives of w_l and w_r with respect to parameters x of the axis and radii.

        Parameters
        ----------
        dwo_dx, dwu_dx : array_like, shape (..., 3, k)
            ∂w_o/∂x and ∂w_u/∂x, e.g. landmark Jacobians of the skeleton (E.2).
        dr_dx : array_like, shape (..., 2, k), optional
            ∂(r_o, r_u)/∂x; zero if omitted.

        Returns
        -------
        dwl_dx, dwr_dx : ndarray, shape (..., n, 3, k)
        """
        a = np.asarray(dwo_dx, dtype=float)[..., None, :, :]
        b = np.asarray(dwu_dx, dtype=float)[..., None, :, :]
        out = []
        for d in (self.dw_l, self.dw_r):
            j = d[..., 0:3] @ a + d[..., 3:6] @ b
            if dr_dx is not None:
                j = j + d[..., 6:8] @ np.asarray(dr_dx, dtype=float)[..., None, :, :]
            out.append(j)
        return out[0], out[1]


@dataclass(frozen=True)
class _SilhouetteArrays:
    """Unchecked result of :func:`silhouette_arrays`, with per-cone failure flags (shape batch)."""

    w_l: NDArray
    w_r: NDArray
    dw_l: NDArray
    dw_r: NDArray
    d_mn: NDArray
    zero_axis: NDArray
    on_axis: NDArray
    inside: NDArray

    @property
    def bad(self) -> NDArray:
        """Cones without an outline (any of the failure flags)."""
        return self.zero_axis | self.on_axis | self.inside


@njit(cache=True, error_model="numpy")
def _axis_terms(
    a: NDArray, ro: float, ru: float, ah: NDArray, dL: NDArray, dah: NDArray, dk: NDArray
) -> tuple:
    """The axis: |a|, â, k = (r_u − r_o)/|a| and their derivatives (into ah, dL, dah, dk); returns (L, k)."""
    L = np.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])
    for j in range(3):
        ah[j] = a[j] / L
        dL[j], dL[3 + j] = -ah[j], ah[j]  # ∂a/∂p = [−I, I, 0]
    for j in range(3):
        for p in range(8):
            da = -1.0 if p == j else (1.0 if p == 3 + j else 0.0)
            dah[j, p] = (da - ah[j] * dL[p]) / L
    k = (ru - ro) / L
    for p in range(8):
        dk_raw = -1.0 if p == 6 else (1.0 if p == 7 else 0.0)
        dk[p] = (dk_raw - k * dL[p]) / L
    return L, k


@njit(cache=True, error_model="numpy")
def _ray_frame(
    v: NDArray, ah: NDArray, dah: NDArray, dwa: NDArray,
    ds: NDArray, vp: NDArray, dvp: NDArray, dD: NDArray, e1: NDArray, de1: NDArray, e2: NDArray, de2: NDArray,
) -> tuple:  # fmt: skip
    """The ray's frame and its derivatives (into ds … de2); returns (s, D).

    s = v·â, v_⊥ = v − s·â, D = |v_⊥|, e_1 = −v_⊥/D, d_mn = â × v_⊥/D. The frame does not depend
    on the radii: only the derivatives' first 6 columns are written (their last two are 0).
    """
    s = v[0] * ah[0] + v[1] * ah[1] + v[2] * ah[2]
    for p in range(6):
        ds[p] = (ah[0] * dwa[0, p] + ah[1] * dwa[1, p] + ah[2] * dwa[2, p]) + (
            v[0] * dah[0, p] + v[1] * dah[1, p] + v[2] * dah[2, p]
        )
    for j in range(3):
        vp[j] = v[j] - s * ah[j]
        for p in range(6):
            dvp[j, p] = dwa[j, p] - ah[j] * ds[p] - s * dah[j, p]
    D = np.sqrt(vp[0] * vp[0] + vp[1] * vp[1] + vp[2] * vp[2])
    iD = 1.0 / D
    for p in range(6):
        dD[p] = (vp[0] * dvp[0, p] + vp[1] * dvp[1, p] + vp[2] * dvp[2, p]) * iD
    for j in range(3):
        e1[j] = -vp[j] * iD
        for p in range(6):
            de1[j, p] = (vp[j] * dD[p] * iD - dvp[j, p]) * iD
    e2[0] = (ah[1] * vp[2] - ah[2] * vp[1]) * iD
    e2[1] = (ah[2] * vp[0] - ah[0] * vp[2]) * iD
    e2[2] = (ah[0] * vp[1] - ah[1] * vp[0]) * iD
    for p in range(6):
        d0 = (dah[1, p] * vp[2] - dah[2, p] * vp[1]) + (ah[1] * dvp[2, p] - ah[2] * dvp[1, p])
        d1 = (dah[2, p] * vp[0] - dah[0, p] * vp[2]) + (ah[2] * dvp[0, p] - ah[0] * dvp[2, p])
        d2 = (dah[0, p] * vp[1] - dah[1, p] * vp[0]) + (ah[0] * dvp[1, p] - ah[1] * dvp[0, p])
        de2[0, p] = (d0 - e2[0] * dD[p]) * iD
        de2[1, p] = (d1 - e2[1] * dD[p]) * iD
        de2[2, p] = (d2 - e2[2] * dD[p]) * iD
    return s, D


@njit(cache=True, error_model="numpy")
def _tangent_angle(
    exact: bool, r: float, k: float, s: float, D: float,
    dr: NDArray, dk: NDArray, ds: NDArray, dD: NDArray, dq: NDArray, dsn: NDArray,
) -> tuple:  # fmt: skip
    """The tangent angle: (cos θ, sin θ), cos θ = (r − k·s)/D, derivatives into dq, dsn.

    θ = 90° for the source's approximation (``exact`` False).
    """
    if not exact:
        dq[:] = 0.0
        dsn[:] = 0.0
        return 0.0, 1.0
    iD = 1.0 / D
    q = (r - k * s) * iD
    for p in range(8):
        dq[p] = ((dr[p] - dk[p] * s - k * ds[p]) - q * dD[p]) * iD
    sn = np.sqrt(1.0 - q * q)
    isn = 1.0 / sn
    for p in range(8):
        dsn[p] = -q * dq[p] * isn
    return q, sn


@njit(cache=True, error_model="numpy")
def _silhouette_kernel(
    wo_all: NDArray, wu_all: NDArray, ro_all: NDArray, ru_all: NDArray, c_all: NDArray,
    cone_of: NDArray, centre_of: NDArray, uu: NDArray, exact: bool,
) -> tuple[NDArray, NDArray, NDArray, NDArray, NDArray, NDArray]:  # fmt: skip
    """(4.16)–(4.29) per pair b of B and axis parameter u_i, as :func:`silhouette_arrays` documents.

    Pair b is cone ``cone_of[b]`` of ``wo_all``, ``wu_all`` (·, 3), ``ro_all``, ``ru_all`` (·,)
    seen from centre ``centre_of[b]`` of ``c_all`` (·, 3); ``uu`` (n,). Returns the left and
    right lines together, w (B, 2, n, 3) and dw (B, 2, n, 3, 8), then d_mn (B, n, 3) and the
    failure flags (B,). Derivatives are with respect to p = [w_o, w_u, r_o, r_u] (8 columns):
    ∂a/∂p = [−I, I, 0], ∂w_a/∂p = [(1−u)·I, u·I, 0], ∂r/∂p = [0, 0, 1−u, u].
    """
    wo, wu, ro, ru, c = wo_all[cone_of], wu_all[cone_of], ro_all[cone_of], ru_all[cone_of], c_all[centre_of]
    B, n = cone_of.size, uu.size
    w, d_mn, dw = np.empty((B, 2, n, 3)), np.empty((B, n, 3)), np.empty((B, 2, n, 3, 8))
    zero_axis, on_axis, inside = np.zeros(B, np.bool_), np.zeros(B, np.bool_), np.zeros(B, np.bool_)
    ah, dL, dk, dah = np.empty(3), np.zeros(8), np.empty(8), np.empty((3, 8))
    v, dwa, dr, dq, dsn = np.empty(3), np.zeros((3, 8)), np.zeros(8), np.empty(8), np.empty(8)
    ds, vp, dvp, dD, e1 = np.zeros(8), np.empty(3), np.zeros((3, 8)), np.zeros(8), np.empty(3)
    de1, e2, de2, a = np.zeros((3, 8)), np.empty(3), np.zeros((3, 8)), np.empty(3)
    for b in range(B):
        for j in range(3):
            a[j] = wu[b, j] - wo[b, j]
        L, k = _axis_terms(a, ro[b], ru[b], ah, dL, dah, dk)
        zero_axis[b] = L <= 0
        for i in range(n):
            u = uu[i]
            r = (1.0 - u) * ro[b] + u * ru[b]
            dr[6], dr[7] = 1.0 - u, u
            for j in range(3):
                dwa[j, j], dwa[j, 3 + j] = 1.0 - u, u
                v[j] = ((1.0 - u) * wo[b, j] + u * wu[b, j]) - c[b, j]
            s, D = _ray_frame(v, ah, dah, dwa, ds, vp, dvp, dD, e1, de1, e2, de2)
            on_axis[b] |= D <= 1e-12 * max(L, 1.0)
            q, sn = _tangent_angle(exact, r, k, s, D, dr, dk, ds, dD, dq, dsn)
            inside[b] |= exact and abs(q) >= 1.0
            for j in range(3):
                wa = (1.0 - u) * wo[b, j] + u * wu[b, j]
                radial_l, radial_r = q * e1[j] + sn * e2[j], q * e1[j] - sn * e2[j]
                w[b, 0, i, j], w[b, 1, i, j], d_mn[b, i, j] = wa + r * radial_l, wa + r * radial_r, e2[j]
                for p in range(8):
                    d1 = e1[j] * dq[p] + q * de1[j, p]
                    d2 = e2[j] * dsn[p] + sn * de2[j, p]
                    dw[b, 0, i, j, p] = dwa[j, p] + radial_l * dr[p] + r * (d1 + d2)
                    dw[b, 1, i, j, p] = dwa[j, p] + radial_r * dr[p] + r * (d1 - d2)
        on_axis[b] &= not zero_axis[b]
        inside[b] &= not (zero_axis[b] or on_axis[b])
    return w, dw, d_mn, zero_axis, on_axis, inside


def silhouette_arrays(
    wo: NDArray, wu: NDArray, ro: NDArray, ru: NDArray, c: NDArray, uu: NDArray, method: str
) -> _SilhouetteArrays:
    """The computation of :func:`silhouette_points` for all cones of a batch at once.

    Does not raise for degenerate cones: their outputs are meaningless and flagged instead.
    ``wo``, ``wu``, ``c`` have shape (..., 3) and ``ro``, ``ru`` shape (...), broadcastable.
    One compiled loop (:func:`_silhouette_kernel`) over the batch.
    """
    batch = np.broadcast_shapes(wo.shape[:-1], wu.shape[:-1], c.shape[:-1], ro.shape, ru.shape)
    n = uu.size

    def flat(arr: NDArray, tail: tuple[int, ...]) -> NDArray:
        full = np.broadcast_to(np.asarray(arr, dtype=float), batch + tail)
        return _compiled_arg(full).reshape((-1,) + tail)

    every = np.arange(int(np.prod(batch)), dtype=np.int64)
    out = _silhouette_kernel(
        flat(wo, (3,)), flat(wu, (3,)), flat(ro, ()), flat(ru, ()), flat(c, (3,)), every, every,
        _compiled_arg(uu), method == "exact",
    )  # fmt: skip
    w, dw, d_mn, zero_axis, on_axis, inside = out
    w, dw = w.reshape(batch + (2, n, 3)), dw.reshape(batch + (2, n, 3, 8))
    return _SilhouetteArrays(
        w[..., 0, :, :], w[..., 1, :, :], dw[..., 0, :, :, :], dw[..., 1, :, :, :],
        d_mn.reshape(batch + (n, 3)), zero_axis.reshape(batch), on_axis.reshape(batch), inside.reshape(batch),
    )  # fmt: skip


def _compiled_arg(a: ArrayLike) -> NDArray:
    """``a`` as a writable C-contiguous float array: the one array type the kernel is compiled for.

    (numba compiles a kernel once per combination of its arguments' layouts and read-only flags.)
    """
    a = np.asarray(a, dtype=float)
    return a if a.flags.c_contiguous and a.flags.writeable else np.array(a, order="C")


@lru_cache(maxsize=16)
def _pairs(K: int, C: int) -> tuple[NDArray, NDArray]:
    """Cone and centre index of the K·C pairs, centre by centre."""
    return np.tile(np.arange(C, dtype=np.int64), K), np.repeat(np.arange(K, dtype=np.int64), C)


def cone_silhouettes(
    w_o: NDArray, w_u: NDArray, r_o: NDArray, r_u: NDArray, centres: NDArray, uu: NDArray, method: str
) -> tuple[NDArray, NDArray, NDArray]:
    """The generator lines of C cones seen from K projection centres, both lines together.

    :func:`silhouette_arrays` for every cone and centre without its broadcasting and splitting
    (the same values), for a model's cones in every camera.

    Parameters
    ----------
    w_o, w_u : ndarray, shape (C, 3)
        End-face centres (world, m).
    r_o, r_u : ndarray, shape (C,)
        End-face radii (m).
    centres : ndarray, shape (K, 3)
        Projection centres (world, m).
    uu : ndarray, shape (n,)
        Axis parameters.
    method : {"exact", "calow"}
        As :func:`silhouette_points`; unchecked.

    Returns
    -------
    w : ndarray, shape (K, C, 2, n, 3)
        Left (0) and right (1) generator points.
    dw : ndarray, shape (K, C, 2, n, 3, 8)
        Their derivatives with respect to ``[w_o, w_u, r_o, r_u]``.
    bad : ndarray of bool, shape (K, C)
        No outline from that centre (degenerate axis, centre on the axis or inside the cone);
        the points and derivatives there are meaningless.
    """
    K, C = centres.shape[0], w_o.shape[0]
    cone_of, centre_of = _pairs(K, C)
    c = _compiled_arg
    w, dw, _, zero_axis, on_axis, inside = _silhouette_kernel(
        c(w_o), c(w_u), c(r_o), c(r_u), c(centres), cone_of, centre_of, c(uu), method == "exact"
    )
    n = uu.size
    bad = (zero_axis | on_axis | inside).reshape(K, C)
    return w.reshape(K, C, 2, n, 3), dw.reshape(K, C, 2, n, 3, 8), bad


def silhouette_points(
    w_o: ArrayLike,
    w_u: ArrayLike,
    r_o: ArrayLike,
    r_u: ArrayLike,
    camera_centre: ArrayLike,
    n: int = 16,
    *,
    u: ArrayLike | None = None,
    method: str = "exact",
) -> ConeSilhouette:
    """Silhouette generator points w_l(u), w_r(u) of a truncated cone seen from a centre.

    Implements (4.16)–(4.21) (``method="calow"``) or the exact tangent points (default), and
    their derivatives (4.22)–(4.29), exact for the chosen method.

    With a = w_u − w_o, â = a/|a|, w_a = (1 − u)·w_o + u·w_u (4.16), r = (1 − u)·r_o + u·r_u (4.17),
    v = w_a − w_c = s·â + v_⊥, D = |v_⊥|, e_1 = −v_⊥/D (towards the camera), d_mn = â × v_⊥/D
    (= (4.19)), the surface normal of the cone at angle θ is ρ − k·â with k = (r_u − r_o)/|a|;
    the tangency condition (w − w_c)·n = 0 gives cos θ = (r − k·s)/D and

        w_{l,r} = w_a + r·(cos θ·e_1 ± sin θ·d_mn).

    The approximation of the source sets cos θ = 0, sin θ = 1.

    Parameters
    ----------
    w_o, w_u : array_like, shape (..., 3)
        Centres of the two end faces (world, m).
    r_o, r_u : array_like, shape (...)
        Radii of the end faces (m), ≥ 0.
    camera_centre : array_like, shape (..., 3)
        Projection centre w_c (world, m), e.g. ``camera.position``.
    n : int, default 16
        Number of points, evenly spaced in u from 0 to 1 (ignored if ``u`` is given).
    u : array_like, shape (n,), optional
        Axis parameters of the points.
    method : {"exact", "calow"}
        Exact contour generators or the far-camera approximation (4.18)–(4.21).

    Returns
    -------
    ConeSilhouette
        Points (..., n, 3) and derivatives (..., n, 3, 8) w.r.t. ``[w_o, w_u, r_o, r_u]``.

    Raises
    ------
    ValueError
        For bad shapes, an unknown method, a degenerate axis, a centre on the axis, or (exact
        method) a centre inside the cone, where there is no outline.
    """
    if method not in ("exact", "calow"):
        raise ValueError(f"method must be 'exact' or 'calow', got {method!r}")
    wo = np.asarray(w_o, dtype=float)
    wu = np.asarray(w_u, dtype=float)
    c = np.asarray(camera_centre, dtype=float)
    for name, arr in (("w_o", wo), ("w_u", wu), ("camera_centre", c)):
        if arr.shape[-1:] != (3,):
            raise ValueError(f"{name} must have shape (..., 3), got {arr.shape}")
    ro = np.asarray(r_o, dtype=float)
    ru = np.asarray(r_u, dtype=float)
    if np.any(ro < 0) or np.any(ru < 0):
        raise ValueError("r_o and r_u must be non-negative")
    uu = np.linspace(0.0, 1.0, int(n)) if u is None else np.asarray(u, dtype=float).reshape(-1)
    if uu.size == 0:
        raise ValueError("need at least one axis parameter u")
    out = silhouette_arrays(wo, wu, ro, ru, c, uu, method)
    if np.any(out.zero_axis):
        raise ValueError("w_o and w_u must differ (the cone axis has zero length)")
    if np.any(out.on_axis):
        raise ValueError("camera_centre lies on the cone axis; the silhouette is undefined")
    if np.any(out.inside):
        raise ValueError("camera_centre lies inside the cone; it has no outline from there")
    return ConeSilhouette(u=uu, w_l=out.w_l, w_r=out.w_r, dw_l=out.dw_l, dw_r=out.dw_r, d_mn=out.d_mn)


def cone_surface_points(
    w_o: ArrayLike, w_u: ArrayLike, r_o: float, r_u: float, n_u: int = 20, n_theta: int = 72
) -> tuple[NDArray, NDArray]:
    """Points and outward unit normals of a truncated cone's mantle (for tests and display).

    Parameters
    ----------
    w_o, w_u : array_like, shape (3,)
        End-face centres (m).
    r_o, r_u : float
        End-face radii (m).
    n_u, n_theta : int
        Samples along the axis and around it.

    Returns
    -------
    points, normals : ndarray, shape (n_u, n_theta, 3)
        Surface points (m) and outward normals ρ − k·â, normalised (see :func:`silhouette_points`).
    """
    wo = np.asarray(w_o, dtype=float)
    wu = np.asarray(w_u, dtype=float)
    a = wu - wo
    L = float(np.sqrt(a.dot(a)))  # np.linalg.norm's sum of a vector
    ah = a / L
    helper = (1.0, 0.0, 0.0) if abs(ah[0]) < 0.9 else (0.0, 1.0, 0.0)
    e1 = _cross(ah, helper)
    e1 /= np.sqrt(e1.dot(e1))
    e2 = _cross(ah, e1)
    u, one_u, cos_th, sin_th = _surface_grid(n_u, n_theta)
    rho = cos_th * e1 + sin_th * e2
    r = one_u * r_o + u * r_u
    pts = one_u * wo + u * wu + r * rho
    k = (r_u - r_o) / L
    nrm = rho - k * ah
    nrm = nrm / np.sqrt(np.add.reduce(nrm * nrm, axis=-1, keepdims=True))  # np.linalg.norm's
    return pts, np.broadcast_to(nrm, pts.shape).copy()


def _cross(a: NDArray, b: NDArray | tuple[float, float, float]) -> NDArray:
    """The cross product a × b of two 3-vectors (np.cross's products and differences)."""
    b0, b1, b2 = b[0], b[1], b[2]
    return np.array([a[1] * b2 - a[2] * b1, a[2] * b0 - a[0] * b2, a[0] * b1 - a[1] * b0])


@lru_cache(maxsize=8)
def _surface_grid(n_u: int, n_theta: int) -> tuple[NDArray, NDArray, NDArray, NDArray]:
    """The grid of :func:`cone_surface_points`: u (n_u, 1, 1), 1 − u, cos θ, sin θ (1, n_theta, 1)."""
    u = np.linspace(0.0, 1.0, n_u)[:, None, None]
    th = np.linspace(0.0, 2 * np.pi, n_theta, endpoint=False)[None, :, None]
    out = (u, 1 - u, np.cos(th), np.sin(th))
    for arr in out:
        arr.setflags(write=False)
    return out


@dataclass(frozen=True)
class Cone:
    """A truncated cone attached to a skeleton between two landmarks (ch. 4.3, fig. 4.7).

    Attributes
    ----------
    name : str
        Name of the attachment (usually the bone, ``thigh_l``).
    top, bottom : str
        Landmarks giving the end-face centres w_o (``top``) and w_u (``bottom``).
    r_o, r_u : float
        End-face radii (m).
    """

    name: str
    top: str
    bottom: str
    r_o: float
    r_u: float

    def axis_points(self, model: BodyModel, x: ArrayLike, lengths: ArrayLike) -> tuple[NDArray, NDArray]:
        """World end-face centres w_o, w_u, each shape (..., 3) for states x of shape (..., n_dof)."""
        w = landmark_positions(model, x, lengths, (self.top, self.bottom))
        return w[..., 0, :], w[..., 1, :]

    def silhouette(
        self,
        model: BodyModel,
        x: ArrayLike,
        lengths: ArrayLike,
        camera_centre: ArrayLike,
        n: int = 16,
        *,
        method: str = "exact",
    ) -> tuple[ConeSilhouette, NDArray, NDArray]:
        """Silhouette points for a state and their derivatives with respect to the DOFs.

        Chains (4.22)–(4.25) with the skeleton's landmark Jacobian (E.2):
        ∂w_l/∂x = ∂w_l/∂w_o·∂w_o/∂x + ∂w_l/∂w_u·∂w_u/∂x.

        Parameters
        ----------
        model : BodyModel
        x : array_like, shape (..., n_dof)
            States (m, rad).
        lengths : array_like, shape (n_lengths,)
            Segment lengths (m).
        camera_centre : array_like, shape (3,)
            Projection centre (world, m).
        n : int
            Points along the axis.
        method : {"exact", "calow"}
            See :func:`silhouette_points`.

        Returns
        -------
        silhouette : ConeSilhouette
        dwl_dx, dwr_dx : ndarray, shape (..., n, 3, n_dof)
        """
        lj = landmark_jacobian(model, x, lengths, (self.top, self.bottom))
        sil = silhouette_points(
            lj.w[..., 0, :], lj.w[..., 1, :], self.r_o, self.r_u, camera_centre, n, method=method
        )
        dl, dr = sil.chain(lj.dw_dx[..., 0, :, :], lj.dw_dx[..., 1, :, :])
        return sil, dl, dr
