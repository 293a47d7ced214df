"""Fourier series of the gait cycle (Calow 2005, ch. 8, eq. 8.1–8.9, 8.24; fig. 8.6, 8.7).

A cyclic state component is a Fourier series of the gait phase θ (in cycles):
x(θ) = c_0 + Σ_k a_k cos(2πkθ) + b_k sin(2πkθ) (8.24; the source's a_0/2 is c_0 here). For a
sequence, x_t = B(θ_t)·c with one row B(θ_t) = [1, cos 2πθ_t, sin 2πθ_t, …, cos 2πKθ_t,
sin 2πKθ_t] per frame (8.1, 8.2, 8.5–8.7). With θ_t = t/T (8.23) a given sequence is fitted by
linear least squares (8.8, 8.9); the period T by a full search over the cost (fig. 8.6) and the
number of harmonics K by the approximation error against K (fig. 8.7), chosen by the Bayesian
information criterion so that a harmonic must pay for its two coefficients.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gaitfit.errors import InputError

__all__ = [
    "FourierFit",
    "basis",
    "basis_derivative",
    "choose_harmonics",
    "fit_series",
    "period_search",
]


def _check_k(K: int) -> int:
    if not isinstance(K, (int, np.integer)) or K < 0:
        raise InputError(f"K (harmonics) must be an int ≥ 0, got {K!r}")
    return int(K)


def _series(theta: ArrayLike, x: ArrayLike) -> tuple[NDArray, NDArray, NDArray]:
    """θ (F,), x as (F, n), and the frames with a finite θ and a finite value in every series."""
    th = np.asarray(theta, dtype=float).reshape(-1)
    X = np.asarray(x, dtype=float)
    if X.ndim == 1:
        X = X[:, None]
    if X.ndim != 2 or X.shape[0] != th.size:
        raise InputError(f"x must have shape ({th.size},) or ({th.size}, n), got {np.shape(x)}")
    return th, X, np.all(np.isfinite(X), axis=1) & np.isfinite(th)


def basis(theta: ArrayLike, K: int) -> NDArray:
    """The rows B(θ) of the Fourier model (8.2, 8.24).

    Parameters
    ----------
    theta : array_like, shape (F,)
        Gait phase in cycles (any real number; 1 is one stride).
    K : int
        Harmonics.

    Returns
    -------
    ndarray, shape (F, 2K + 1)
        [1, cos 2πθ, sin 2πθ, …, cos 2πKθ, sin 2πKθ] per θ.
    """
    K = _check_k(K)
    th = np.asarray(theta, dtype=float).reshape(-1)
    k = np.arange(1, K + 1)
    arg = 2.0 * np.pi * th[:, None] * k[None, :]
    out = np.empty((th.size, 2 * K + 1))
    out[:, 0] = 1.0
    out[:, 1::2] = np.cos(arg)
    out[:, 2::2] = np.sin(arg)
    return out


def basis_derivative(theta: ArrayLike, K: int) -> NDArray:
    """∂B/∂θ (F, 2K + 1): the analytic form of the numeric derivative (8.27)."""
    K = _check_k(K)
    th = np.asarray(theta, dtype=float).reshape(-1)
    k = np.arange(1, K + 1)
    w = 2.0 * np.pi * k[None, :]
    arg = w * th[:, None]
    out = np.zeros((th.size, 2 * K + 1))
    out[:, 1::2] = -w * np.sin(arg)
    out[:, 2::2] = w * np.cos(arg)
    return out


@dataclass(frozen=True)
class FourierFit:
    """A Fourier model fitted to a sequence (8.8, 8.9).

    Attributes
    ----------
    K : int
        Harmonics.
    coefficients : ndarray, shape (n, 2K + 1)
        c of every series (the columns of the fitted x).
    covariance : ndarray, shape (n, 2K + 1, 2K + 1)
        σ̂²·(BᵀB)⁻¹ of every series' coefficients, σ̂ from its residuals.
    rms : ndarray, shape (n,)
        RMS of the residuals x_t − B(θ_t)·c per series.
    n_frames : int
        Frames used (rows with a finite value in every series).
    """

    K: int
    coefficients: NDArray
    covariance: NDArray
    rms: NDArray
    n_frames: int

    def evaluate(self, theta: ArrayLike) -> NDArray:
        """x(θ) (F, n) of every series."""
        return basis(theta, self.K) @ self.coefficients.T


def fit_series(theta: ArrayLike, x: ArrayLike, K: int) -> FourierFit:
    """Least-squares Fourier coefficients of given sequences at known phases (8.8, 8.9).

    Parameters
    ----------
    theta : array_like, shape (F,)
        Gait phase of every frame (cycles), e.g. t/T (8.23).
    x : array_like, shape (F,) or (F, n)
        Values of n series; a frame with a nan in any series is left out.
    K : int
        Harmonics.

    Returns
    -------
    FourierFit

    Raises
    ------
    InputError
        Shapes disagree, or fewer frames than 2K + 1 coefficients, or the phases do not spread
        over the cycle enough to determine them (rank defect of B).

    Examples
    --------
    >>> import numpy as np
    >>> th = np.arange(20) / 10.0
    >>> fit = fit_series(th, 1.0 + np.cos(2 * np.pi * th), 2)
    >>> np.round(fit.coefficients, 6).tolist()
    [[1.0, 1.0, 0.0, 0.0, 0.0]]
    """
    K = _check_k(K)
    th, X, ok = _series(theta, x)
    u = 2 * K + 1
    if ok.sum() < u:
        raise InputError(
            f"{int(ok.sum())} frames with values cannot determine {u} Fourier coefficients (K={K})"
        )
    B = basis(th[ok], K)
    Q, R = np.linalg.qr(B)
    d = np.abs(np.diag(R))
    if d.min() <= 1e-9 * d.max():
        raise InputError(
            f"the phases of the {int(ok.sum())} frames do not determine K={K} harmonics (rank defect)"
        )
    C = np.linalg.solve(R, Q.T @ X[ok])  # (u, n)
    res = X[ok] - B @ C
    dof = int(ok.sum()) - u
    s2 = np.sum(res**2, axis=0) / dof if dof > 0 else np.full(X.shape[1], np.nan)
    Rinv = np.linalg.inv(R)
    q = Rinv @ Rinv.T
    return FourierFit(
        K=K,
        coefficients=C.T.copy(),
        covariance=s2[:, None, None] * q[None],
        rms=np.sqrt(np.mean(res**2, axis=0)),
        n_frames=int(ok.sum()),
    )


def _rss(theta: NDArray, X: NDArray, K: int) -> float:
    B = basis(theta, K)
    C, *_ = np.linalg.lstsq(B, X, rcond=None)
    return float(np.sum((X - B @ C) ** 2))


def period_search(time_s: ArrayLike, x: ArrayLike, K: int, periods_s: ArrayLike) -> tuple[float, NDArray]:
    """Full search over the period T (fig. 8.6): the residual cost of (8.8) at θ_t = t/T for each T.

    The series are scaled by their standard deviations first so that a joint with a large range
    does not decide alone. The best T is refined by a parabola through the smallest cost and its
    neighbours.

    Parameters
    ----------
    time_s : array_like, shape (F,)
        Frame times (s).
    x : array_like, shape (F, n)
        Per-frame values of the cyclic series (nan frames are left out).
    K : int
        Harmonics of the search.
    periods_s : array_like, shape (P,)
        Candidate periods (s), increasing and evenly spaced.

    Returns
    -------
    period_s : float
        The period of least cost.
    cost : ndarray, shape (P,)
        Residual sum of squares (scaled) at every candidate.

    Raises
    ------
    InputError
        Bad shapes, fewer than three candidates, or too few frames.
    """
    K = _check_k(K)
    t = np.asarray(time_s, dtype=float).reshape(-1)
    X = np.asarray(x, dtype=float)
    if X.ndim == 1:
        X = X[:, None]
    P = np.asarray(periods_s, dtype=float).reshape(-1)
    if X.shape[0] != t.size:
        raise InputError(f"x must have {t.size} rows (one per frame), got {X.shape[0]}")
    if P.size < 3 or np.any(P <= 0) or np.any(np.diff(P) <= 0):
        raise InputError("periods_s must hold at least 3 increasing periods > 0")
    ok = np.all(np.isfinite(X), axis=1) & np.isfinite(t)
    if ok.sum() < 2 * K + 2:
        raise InputError(f"{int(ok.sum())} frames with values are too few for a period search with K={K}")
    t, X = t[ok], X[ok]
    sd = X.std(axis=0)
    X = (X - X.mean(axis=0)) / np.where(sd > 0, sd, 1.0)
    cost = np.array([_rss(t / T, X, K) for T in P])
    i = int(np.argmin(cost))
    best = float(P[i])
    if 0 < i < P.size - 1:
        c0, c1, c2 = cost[i - 1], cost[i], cost[i + 1]
        den = c0 - 2.0 * c1 + c2
        if den > 0:
            best = float(P[i] + 0.5 * (c0 - c2) / den * (P[1] - P[0]))
    return best, cost


def choose_harmonics(theta: ArrayLike, x: ArrayLike, k_max: int) -> tuple[int, NDArray]:
    """The number of harmonics K by the Bayesian information criterion over the approximation error.

    BIC(K) = N·ln(RSS_K/N) + (2K + 1)·n·ln N summed over the n series (the curve of fig. 8.7 with
    a price per coefficient). K beyond ``k_max``, or leaving fewer than 5 residual degrees of
    freedom (too few to judge the fit), is not tried.

    Returns
    -------
    K : int
    bic : ndarray, shape (k_max + 1,)
        BIC per K (inf where not determined).
    """
    k_max = _check_k(k_max)
    th, X, ok = _series(theta, x)
    th, X = th[ok], X[ok]
    N, n = X.shape
    bic = np.full(k_max + 1, np.inf)
    for K in range(k_max + 1):
        if N < 2 * K + 1 + 5:
            break
        B = basis(th, K)
        C, _, rank, _ = np.linalg.lstsq(B, X, rcond=None)
        if rank < 2 * K + 1:
            break
        rss = np.maximum(np.sum((X - B @ C) ** 2, axis=0), 1e-300)
        bic[K] = float(np.sum(N * np.log(rss / N)) + (2 * K + 1) * n * np.log(N))
    if not np.isfinite(bic).any():
        raise InputError(f"{N} frames are too few to choose the number of harmonics")
    return int(np.argmin(bic)), bic
