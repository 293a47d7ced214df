"""Search rays: find the silhouette edge along each model contour normal (Calow 2005, ch. 4.2, 6.4, 7).

The search-ray method [BI98] starts at a projected model contour point p_i and samples the image
along the contour normal n_i inside a search interval ±R. On the original grey image the largest
gradient of the 1D profile would be taken, but the edges left and right of a leg cannot be told apart
that way (ch. 7). Sampling the *foreground mask* instead, every edge has a sign: walking along the
outward normal n_i (from the model's inside to its outside) the matching silhouette edge goes from
foreground to background. The edge on the far side of a neighbouring limb goes the other way and is
rejected, even when it is nearer.

The distance found is the observation of the contour equation (6.8)–(6.10) / (6.13)::

    a_i^k = n_iᵀ (z_i^k − p^k(w_i(x)))                                   (6.8)
    e(x) = Σ_k Σ_i (a_i^k)² → min                                         (6.9)
    n_iᵀ · ∂p^k/∂l · T_0k⁻¹ · ∂w_i/∂x · Δx = n_iᵀ (z_i^k − p^k(w_i(x))) = a_i^k   (6.10)

so ``EdgeMatches.targets`` (z_i = p_i + a_i·n_i) and the caller's σ of a_i feed
:func:`gaitfit.estimation.contour_rows` directly.

Image points follow ``docs/conventions.md``: (x right, y down) in pixels with pixel centres at integer
coordinates, so the mask value of pixel ``mask[r, c]`` sits at the point (c, r).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray

from gaitfit.errors import InputError

__all__ = ["EdgeMatches", "search_edges"]

_EXPECTED = {"in_to_out": 1, "out_to_in": -1, "either": 0}
_CHOOSE = {"nearest": 0, "strongest": 1}


@dataclass(frozen=True)
class EdgeMatches:
    """Result of :func:`search_edges` for M model contour points.

    Attributes
    ----------
    distance : ndarray, shape (M,), float64
        Signed distance a_i along the (unit) normal from the model point to the matched edge, pixels
        (positive = outwards). ``nan`` where no edge of the expected sign lies within ±radius.
    targets : ndarray, shape (M, 2), float64
        Image edge points z_i = p_i + a_i·n_i, pixels (x right, y down); ``nan`` rows where not found.
    found : ndarray, shape (M,), bool
        True where an edge was matched.
    strength : ndarray, shape (M,), float64
        Contrast at the matched crossing: the drop of the sampled mask per pixel along the ray (for a
        straight binary edge along the pixel grid |n·e|, e its normal, so 1 for a perpendicular ray)
        or, when a gradient was given, the gradient magnitude / |n·∇I| sampled there. ``nan`` where
        not found.
    n_candidates : ndarray, shape (M,), int64
        Number of transitions of the expected sign on the ray; more than one means the match is
        ambiguous (e.g. two legs both within the search interval).
    """

    distance: NDArray[np.float64]
    targets: NDArray[np.float64]
    found: NDArray[np.bool_]
    strength: NDArray[np.float64]
    n_candidates: NDArray[np.int64]

    def __len__(self) -> int:
        return int(self.distance.shape[0])


@njit(cache=True, error_model="numpy")
def _bilinear(img, x, y):  # noqa: ANN001, ANN202
    """Bilinear sample of the 2-D ``img`` at (x, y); samples outside the image count as 0."""
    H = img.shape[0]
    W = img.shape[1]
    if not (x > -1.0 and y > -1.0 and x < W and y < H):  # also False for nan
        return 0.0
    x0 = int(x + 1.0) - 1  # floor, valid for x > -1
    y0 = int(y + 1.0) - 1
    fx = x - x0
    fy = y - y0
    if x0 >= 0 and y0 >= 0 and x0 + 1 < W and y0 + 1 < H:  # fast path: all four neighbours inside
        v00 = float(img[y0, x0])
        v01 = float(img[y0, x0 + 1])
        v10 = float(img[y0 + 1, x0])
        v11 = float(img[y0 + 1, x0 + 1])
        top = v00 + fx * (v01 - v00)
        bot = v10 + fx * (v11 - v10)
        return top + fy * (bot - top)
    acc = 0.0
    for dy in range(2):
        yy = y0 + dy
        if yy < 0 or yy >= H:
            continue
        wy = fy if dy == 1 else 1.0 - fy
        for dx in range(2):
            xx = x0 + dx
            if xx < 0 or xx >= W:
                continue
            wx = fx if dx == 1 else 1.0 - fx
            val = float(img[yy, xx])
            acc += wx * wy * val
    return acc


@njit(cache=True, error_model="numpy")
def _search_kernel(mask, px, py, nx, ny, t, sign, choose, gx_img, gy_img, gmode, dist, strength, ncand):  # noqa: ANN001, ANN202
    M = px.shape[0]
    K = t.shape[0]
    step = t[1] - t[0]
    for i in range(M):
        dist[i] = np.nan
        strength[i] = np.nan
        ncand[i] = 0
        x0 = px[i]
        y0 = py[i]
        ux = nx[i]
        uy = ny[i]
        if not (np.isfinite(x0) and np.isfinite(y0) and np.isfinite(ux) and np.isfinite(uy)):
            continue
        best_key = np.inf
        g_prev = _bilinear(mask, x0 + t[0] * ux, y0 + t[0] * uy) - 0.5
        for k in range(1, K):
            g = _bilinear(mask, x0 + t[k] * ux, y0 + t[k] * uy) - 0.5
            hit = False
            if sign >= 0 and g_prev > 0.0 and g <= 0.0:
                hit = True
            elif sign <= 0 and g_prev <= 0.0 and g > 0.0:
                hit = True
            if hit:
                ncand[i] += 1
                tc = t[k - 1] + step * g_prev / (g_prev - g)
                s = abs(g_prev - g) / step
                if gmode == 1:
                    s = _bilinear(gx_img, x0 + tc * ux, y0 + tc * uy)
                elif gmode == 2:
                    gx = _bilinear(gx_img, x0 + tc * ux, y0 + tc * uy)
                    gy = _bilinear(gy_img, x0 + tc * ux, y0 + tc * uy)
                    s = abs(ux * gx + uy * gy)
                key = abs(tc) if choose == 0 else -s
                if key < best_key:
                    best_key = key
                    dist[i] = tc
                    strength[i] = s
            g_prev = g


def _as_points(a: ArrayLike, name: str) -> NDArray[np.float64]:
    try:
        arr = np.asarray(a, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name}: expected a numeric array of shape (M, 2), got {a!r}") from exc
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise InputError(f"{name}: expected shape (M, 2), got {arr.shape}")
    return arr


def _as_mask(mask: ArrayLike) -> NDArray:
    """The mask as a contiguous (H, W) array the kernel samples: uint8 0/1 (bool, integer) or float."""
    m = np.asarray(mask)
    if m.ndim != 2 or m.shape[0] == 0 or m.shape[1] == 0:
        raise InputError(f"mask: expected a non-empty 2-D array (H, W), got shape {m.shape}")
    if m.dtype == np.bool_:
        m = np.ascontiguousarray(m).view(np.uint8)
    elif np.issubdtype(m.dtype, np.integer):
        m = (m != 0).view(np.uint8)
    elif not np.issubdtype(m.dtype, np.floating):
        raise InputError(f"mask: expected a bool, integer or float array, got dtype {m.dtype}")
    return np.ascontiguousarray(m)


def _points_and_normals(points: ArrayLike, normals: ArrayLike) -> tuple[NDArray, NDArray]:
    """Points p_i (M, 2) px and the normals n_i (M, 2) scaled to unit length."""
    p = _as_points(points, "points")
    n = _as_points(normals, "normals")
    if n.shape[0] != p.shape[0]:
        raise InputError(f"normals: expected {p.shape[0]} rows like points, got {n.shape[0]}")
    norm = np.hypot(n[:, 0], n[:, 1])
    if np.any(norm == 0.0):
        raise InputError(f"normals: zero-length normal in row {int(np.flatnonzero(norm == 0.0)[0])}")
    return p, n / norm[:, None]


def _gradient_images(gradient: ArrayLike | None, shape: tuple[int, int]) -> tuple[NDArray, NDArray, int]:
    """The kernel's gradient inputs (gx, gy, mode): mode 0 none, 1 a magnitude, 2 the components."""
    if gradient is None:
        none = np.zeros((1, 1), dtype=np.float64)
        return none, none, 0
    H, W = shape
    g = np.asarray(gradient)
    if not (np.issubdtype(g.dtype, np.floating) or np.issubdtype(g.dtype, np.integer)):
        raise InputError(f"gradient: expected a numeric array, got dtype {g.dtype}")
    if g.dtype not in (np.float32, np.float64):
        g = g.astype(np.float64)
    if g.shape == (H, W):
        magnitude = np.ascontiguousarray(g)
        return magnitude, magnitude, 1
    if g.shape == (H, W, 2):
        gx_img = np.ascontiguousarray(g[:, :, 0])
        gy_img = np.ascontiguousarray(g[:, :, 1]).astype(gx_img.dtype, copy=False)
        return gx_img, gy_img, 2
    raise InputError(f"gradient: expected shape ({H}, {W}) or ({H}, {W}, 2), got {g.shape}")


def _ray_offsets(radius: float, step: float) -> NDArray[np.float64]:
    """Sample positions t along a ray, spacing R / ceil(R / step) so that 0 and ±R are samples."""
    n_half = math.ceil(radius / step - 1e-9)
    return np.arange(-n_half, n_half + 1, dtype=np.float64) * (radius / n_half)


def search_edges(
    mask: ArrayLike,
    points: ArrayLike,
    normals: ArrayLike,
    radius_px: float = 15.0,
    step_px: float = 0.5,
    *,
    expected: Literal["in_to_out", "out_to_in", "either"] = "in_to_out",
    gradient: ArrayLike | None = None,
    choose: Literal["nearest", "strongest"] = "nearest",
) -> EdgeMatches:
    """Search the silhouette edge along each model normal (search rays, ch. 4.2 and 7).

    Each ray i samples the bilinearly interpolated mask f at p_i + t·n_i for t in [−R, R] with spacing
    ≤ ``step_px``. An edge is a crossing of the level f = 0.5 between two consecutive samples; its
    position is found to sub-pixel accuracy by linear interpolation of the profile,
    t_c = t_{k−1} + Δt·(f_{k−1} − ½)/(f_{k−1} − f_k). With ``expected="in_to_out"`` only crossings
    from foreground (f > ½) to background (f ≤ ½) along +n_i count: this is the sign that separates the
    front and the back edge of a limb (ch. 7). The result a_i = t_c is the observation of (6.8)–(6.10),
    a_i^k = n_iᵀ(z_i^k − p^k(w_i(x))), and z_i = p_i + a_i·n_i the target point of
    :func:`gaitfit.estimation.contour_rows`; its σ (about 0.5–1 px for a clean mask) is the caller's.

    Parameters
    ----------
    mask : array_like, shape (H, W), bool, integer or float
        Foreground mask. Bool and integer masks: non-zero = subject (0/1 and 0/255 both work). Float
        masks are used as they are (a soft or anti-aliased mask in [0, 1]); the edge is their ½ level.
    points : array_like, shape (M, 2)
        Projected model contour points p_i, pixels (x right, y down, pixel centres at integers).
        Rows with non-finite entries are skipped (not found).
    normals : array_like, shape (M, 2)
        Outward contour normals n_i, pointing from the model's inside to its outside. They are
        normalised to unit length here; a zero normal is an error, a non-finite one skips the row.
    radius_px : float
        Half length R of the search interval, pixels (> 0).
    step_px : float
        Largest spacing of the samples along the ray, pixels (0 < step ≤ R). The spacing actually used
        is R / ceil(R / step_px), so that t = 0 and t = ±R are samples. With step ≤ 0.5 the crossing of
        a straight binary edge is exact (the bilinear ramp is 1 px wide, so both samples lie on it).
    expected : {"in_to_out", "out_to_in", "either"}
        Sign of the transition along +n_i: foreground→background (the silhouette edge for an outward
        normal), the reverse, or both.
    gradient : array_like, shape (H, W) or (H, W, 2), optional
        Image gradient used for ``strength``: a magnitude image (sampled at the crossing) or the
        components (∂I/∂x, ∂I/∂y) (then strength = |n_i·∇I|). Without it strength is the mask contrast
        |f_{k−1} − f_k| / Δt per pixel.
    choose : {"nearest", "strongest"}
        Which crossing to take when several of the expected sign lie on the ray: the one nearest to the
        model point (smallest |a_i|, the default; ties go to the inward one) or the one with the largest
        strength (ties go to the first along +n_i).

    Returns
    -------
    EdgeMatches
        ``distance`` (M,), ``targets`` (M, 2), ``found`` (M,), ``strength`` (M,) and
        ``n_candidates`` (M,).

    Raises
    ------
    InputError
        (a ``ValueError``) on bad shapes, dtypes or parameters; the message names the argument.

    Notes
    -----
    Samples outside the image count as background (the mask is padded with zeros before bilinear
    interpolation), so a foreground region touching the border has an in→out edge half a pixel beyond
    the last pixel centre, i.e. at x = −0.5, x = W − 0.5, y = −0.5 or y = H − 0.5.

    The search is one compiled loop over the rays (numba); 2 000 rays with R = 15 px take well below a
    millisecond.
    """
    m = _as_mask(mask)
    p, n = _points_and_normals(points, normals)
    radius = float(radius_px)
    step = float(step_px)
    if not (np.isfinite(radius) and radius > 0.0):
        raise InputError(f"radius_px: expected a finite value > 0, got {radius_px!r}")
    if not (np.isfinite(step) and 0.0 < step <= radius):
        raise InputError(f"step_px: expected 0 < step_px <= radius_px ({radius}), got {step_px!r}")
    if expected not in _EXPECTED:
        raise InputError(f"expected: one of {sorted(_EXPECTED)}, got {expected!r}")
    if choose not in _CHOOSE:
        raise InputError(f"choose: one of {sorted(_CHOOSE)}, got {choose!r}")
    gx_img, gy_img, gmode = _gradient_images(gradient, m.shape)
    t = _ray_offsets(radius, step)

    M = p.shape[0]
    dist = np.empty(M, dtype=np.float64)
    strength = np.empty(M, dtype=np.float64)
    ncand = np.empty(M, dtype=np.int64)
    _search_kernel(
        m,
        np.ascontiguousarray(p[:, 0]),
        np.ascontiguousarray(p[:, 1]),
        np.ascontiguousarray(n[:, 0]),
        np.ascontiguousarray(n[:, 1]),
        t,
        _EXPECTED[expected],
        _CHOOSE[choose],
        gx_img,
        gy_img,
        gmode,
        dist,
        strength,
        ncand,
    )
    found = np.isfinite(dist)
    targets = p + dist[:, None] * n
    return EdgeMatches(distance=dist, targets=targets, found=found, strength=strength, n_candidates=ncand)
