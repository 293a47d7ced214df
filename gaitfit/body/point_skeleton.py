"""The simple 13-point skeleton of Calow (2005), ch. 3.2 — an alternative model with known limits.

Thirteen joint points w_1 … w_13 are stored directly in the state x (39 world coordinates, metres,
ordered ``head_x head_y head_z shoulder_l_x …``); 18 distance observations (3.11) keep the
proportions, weak "air friction" rows (3.12) keep the system solvable, point targets (3.14) move
the model, and optional conditions keep the trunk upright: equal heights of the shoulders and of
the hips (3.15) and the shoulder centre above the hip centre (3.16–3.22).

The model shows the limits the source describes: without the upright conditions the trunk can
take any orientation (fig. 3.4); joint-angle limits cannot be written as observation rows, so a
knee may bend backwards; and the rotation of a segment about its own axis is undefined.

Body frame of the neutral pose: x forward (walking direction), y to the left, z up, the origin on
the floor between the feet (R3.1). Segment lengths scale with body height H: shoulder width
0.259H, upper arm 0.186H, forearm 0.146H (the wrist is the "hand" point; the hand segment itself,
0.108H, is not modelled), thigh 0.245H, shank 0.246H, shoulder height 0.818H, hip-joint height
0.530H (Winter 2009, *Biomechanics and Motor Control of Human Movement*, 4th ed., fig. 4.1), head
top at 1.0H; hip-joint separation 0.109H (Calow 2005, ch. 3.5: L_h = 100 mm per side for a
1830 mm subject). The head point sits 0.02H in front of the frontal plane so the trunk pyramid
(head, shoulders, hips with both diagonals) is not flat: a flat pyramid would have an
infinitesimal flex out of its plane.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gaitfit.errors import InputError
from gaitfit.estimation import (
    AdjustmentResult,
    RowBlock,
    adjust,
    distance_rows,
    linear_rows,
    point3d_rows,
    prior_rows,
)

__all__ = [
    "POINTS",
    "SEGMENTS",
    "STATE_NAMES",
    "current_lengths",
    "fit",
    "included_angle",
    "neutral_pose",
    "points_of",
    "rows",
    "segment_lengths",
]

POINTS: tuple[str, ...] = (
    "head",
    "shoulder_l", "shoulder_r",
    "elbow_l", "elbow_r",
    "hand_l", "hand_r",
    "hip_l", "hip_r",
    "knee_l", "knee_r",
    "ankle_l", "ankle_r",
)  # fmt: skip

SEGMENTS: tuple[tuple[str, str], ...] = (
    # limbs
    ("shoulder_l", "elbow_l"), ("elbow_l", "hand_l"),
    ("shoulder_r", "elbow_r"), ("elbow_r", "hand_r"),
    ("hip_l", "knee_l"), ("knee_l", "ankle_l"),
    ("hip_r", "knee_r"), ("knee_r", "ankle_r"),
    # trunk pyramid: apex near the head, base shoulders–hips, both diagonals (ch. 3.2)
    ("head", "shoulder_l"), ("head", "shoulder_r"), ("head", "hip_l"), ("head", "hip_r"),
    ("shoulder_l", "shoulder_r"), ("hip_l", "hip_r"),
    ("shoulder_l", "hip_l"), ("shoulder_r", "hip_r"),
    ("shoulder_l", "hip_r"), ("shoulder_r", "hip_l"),
)  # fmt: skip

STATE_NAMES: tuple[str, ...] = tuple(f"{p}_{c}" for p in POINTS for c in "xyz")

_INDEX = {p: i for i, p in enumerate(POINTS)}
_SEG_I = np.array([_INDEX[a] for a, _ in SEGMENTS])
_SEG_J = np.array([_INDEX[b] for _, b in SEGMENTS])
_COLS = np.arange(3 * len(POINTS)).reshape(len(POINTS), 3)

# neutral pose as fractions of body height: (x, y, z) per point
_NEUTRAL_FRACTIONS = {
    "head": (0.02, 0.0, 1.0),
    "shoulder_l": (0.0, 0.259 / 2, 0.818),
    "elbow_l": (0.0, 0.259 / 2, 0.818 - 0.186),
    "hand_l": (0.0, 0.259 / 2, 0.818 - 0.186 - 0.146),
    "hip_l": (0.0, 0.109 / 2, 0.530),
    "knee_l": (0.0, 0.109 / 2, 0.530 - 0.245),
    "ankle_l": (0.0, 0.109 / 2, 0.530 - 0.245 - 0.246),
}


def _check_height(height_m: float) -> float:
    h = float(height_m)
    if not np.isfinite(h) or not 0.5 <= h <= 2.8:
        raise InputError(f"height_m must be a body height in metres (0.5–2.8), got {height_m!r}")
    return h


def neutral_pose(height_m: float = 1.75, origin: ArrayLike = (0.0, 0.0, 0.0)) -> NDArray:
    """Upright standing pose, arms hanging, facing +x.

    Parameters
    ----------
    height_m : float, default 1.75
        Body height H, metres.
    origin : array_like, shape (3,)
        World position of the floor point between the feet, metres.

    Returns
    -------
    ndarray, shape (39,)
        State vector x (point coordinates, metres, ordered as :data:`STATE_NAMES`).
    """
    h = _check_height(height_m)
    o = np.asarray(origin, dtype=float)
    if o.shape != (3,):
        raise InputError(f"origin must have shape (3,), got {o.shape}")
    pts = np.empty((len(POINTS), 3))
    for name, i in _INDEX.items():
        if name in _NEUTRAL_FRACTIONS:
            pts[i] = _NEUTRAL_FRACTIONS[name]
        else:  # right side mirrors the left
            fx, fy, fz = _NEUTRAL_FRACTIONS[name[:-1] + "l"]
            pts[i] = (fx, -fy, fz)
    return (pts * h + o).reshape(-1)


def points_of(x: ArrayLike) -> NDArray:
    """Reshape a state vector into its 13 points.

    Parameters
    ----------
    x : ndarray, shape (39,)
        State vector.

    Returns
    -------
    ndarray, shape (13, 3)
        Points in the order of :data:`POINTS`, metres.
    """
    xa = np.asarray(x, dtype=float)
    if xa.shape != (3 * len(POINTS),):
        raise InputError(f"x must have shape ({3 * len(POINTS)},), got {xa.shape}")
    return xa.reshape(len(POINTS), 3)


def current_lengths(x: ArrayLike) -> NDArray:
    """Compute the lengths |w_j − w_i| (3.2) of the 18 segments (m, in :data:`SEGMENTS` order)."""
    p = points_of(x)
    return np.linalg.norm(p[_SEG_J] - p[_SEG_I], axis=1)


def segment_lengths(height_m: float = 1.75) -> NDArray:
    """Nominal lengths s_0 of the 18 segments for body height ``height_m``.

    Returns
    -------
    ndarray, shape (18,)
        Metres, ordered as :data:`SEGMENTS` (the distances of the neutral pose).
    """
    return current_lengths(neutral_pose(height_m))


def included_angle(x: ArrayLike, a: str, vertex: str, b: str) -> float:
    """Smallest angle between the segments vertex→a and vertex→b, radians (ch. 3.2).

    The only angle the point model offers; it carries no sign, so flexion cannot be told from
    hyperextension without further geometry.
    """
    p = points_of(x)
    try:
        u = p[_INDEX[a]] - p[_INDEX[vertex]]
        v = p[_INDEX[b]] - p[_INDEX[vertex]]
    except KeyError as err:
        raise InputError(f"unknown point name {err.args[0]!r}; expected one of {POINTS}") from None
    c = float(u @ v / (np.linalg.norm(u) * np.linalg.norm(v)))
    return float(np.arccos(np.clip(c, -1.0, 1.0)))


def _target_array(targets: Mapping[str, ArrayLike] | None) -> NDArray:
    out = np.full((len(POINTS), 3), np.nan)
    if targets is None:
        return out
    for name, z in targets.items():
        if name not in _INDEX:
            raise InputError(f"targets: unknown point name {name!r}; expected one of {POINTS}")
        za = np.asarray(z, dtype=float)
        if za.shape != (3,):
            raise InputError(f"targets[{name!r}] must have shape (3,), got {za.shape}")
        out[_INDEX[name]] = za
    return out


def rows(
    x: ArrayLike,
    targets: Mapping[str, ArrayLike] | None = None,
    *,
    lengths: ArrayLike | None = None,
    height_m: float = 1.75,
    mu: float = 0.01,
    upright: bool = True,
    sigma_distance_m: float = 0.001,
    sigma_target_m: float = 0.01,
    sigma_upright_m: float = 0.001,
) -> list[RowBlock]:
    """Observation rows of the point skeleton linearised at ``x`` (3.11–3.22).

    Parameters
    ----------
    x : ndarray, shape (39,)
        Current state (point coordinates, metres).
    targets : mapping of str to array_like (3,), optional
        Target positions z of some points (3.14), metres; points without a target are free.
    lengths : array_like, shape (18,), optional
        Nominal segment lengths s_0; default :func:`segment_lengths` (``height_m``).
    height_m : float, default 1.75
        Body height used when ``lengths`` is not given.
    mu : float, default 0.01
        Air-friction factor of (3.12). The source's row μ·Δx = 0 of unit weight equals the row
        Δx = 0 with σ = σ0/μ; σ0 is ``sigma_distance_m`` here. ``mu=0`` leaves friction out.
    upright : bool, default True
        Add the upright-trunk conditions (3.15) and (3.22).
    sigma_distance_m, sigma_target_m, sigma_upright_m : float
        A-priori σ of the distance rows, the target coordinates and the upright conditions, metres.

    Returns
    -------
    list of RowBlock
        Kinds ``"distance"``, ``"friction"``, ``"point3d"``, ``"equal_height"``, ``"upright"``.
    """
    xa = np.asarray(x, dtype=float)
    p = points_of(xa)
    s0 = segment_lengths(height_m) if lengths is None else np.asarray(lengths, dtype=float)
    if s0.shape != (len(SEGMENTS),) or not np.all(s0 > 0):
        raise InputError(f"lengths must be {len(SEGMENTS)} positive lengths, got shape {s0.shape}")
    if not mu >= 0:
        raise InputError(f"mu must be ≥ 0, got {mu!r}")
    out = [distance_rows(p[_SEG_I], p[_SEG_J], s0, _COLS[_SEG_I], _COLS[_SEG_J], sigma_distance_m)]
    if mu > 0:
        # (3.12): friction relative to the current state, right-hand side 0
        out.append(prior_rows(xa, xa, sigma_distance_m / mu, np.arange(xa.size), "friction"))
    z = _target_array(targets)
    have = np.flatnonzero(np.all(np.isfinite(z), axis=1))
    if have.size:
        cols = _COLS[have].reshape(-1)
        dw_dx = np.zeros((have.size, 3, cols.size))
        for k in range(have.size):
            dw_dx[k, :, 3 * k : 3 * k + 3] = np.eye(3)
        out.append(point3d_rows(p[have], dw_dx, z[have], sigma_target_m, cols))
    if upright:
        i = _INDEX
        # (3.15): z_j − z_i = 0 for the shoulders and for the hips
        for a, b in (("shoulder_l", "shoulder_r"), ("hip_l", "hip_r")):
            cols = np.array([_COLS[i[a], 2], _COLS[i[b], 2]])
            out.append(linear_rows([[-1.0, 1.0]], cols, 0.0, xa, sigma_upright_m, "equal_height"))
        # (3.22): mean shoulder x, y minus mean hip x, y = 0
        quad = [i["shoulder_l"], i["shoulder_r"], i["hip_l"], i["hip_r"]]
        cols = _COLS[quad][:, :2].reshape(-1)  # ls_x ls_y rs_x rs_y lh_x lh_y rh_x rh_y
        half = np.array([0.5, 0.5, -0.5, -0.5])
        a_mat = np.zeros((2, 8))
        a_mat[0, 0::2] = half
        a_mat[1, 1::2] = half
        out.append(linear_rows(a_mat, cols, 0.0, xa, sigma_upright_m, "upright"))
    return out


def fit(
    targets: Mapping[str, ArrayLike],
    x0: ArrayLike | None = None,
    *,
    lengths: ArrayLike | None = None,
    height_m: float = 1.75,
    mu: float = 0.01,
    upright: bool = True,
    sigma_distance_m: float = 0.001,
    sigma_target_m: float = 0.01,
    sigma_upright_m: float = 0.001,
    damping: Literal["lm"] | None = "lm",
    max_iterations: int = 500,
    tol: float = 1e-10,
) -> AdjustmentResult:
    """Move the point skeleton to 3D targets by adjustment (3.11–3.14, 3.13 updates).

    Parameters
    ----------
    targets : mapping of str to array_like (3,)
        Target positions of some of the points, metres.
    x0 : ndarray, shape (39,), optional
        Starting state; default the neutral pose of ``height_m``.
    lengths, height_m, mu, upright, sigma_distance_m, sigma_target_m, sigma_upright_m
        As in :func:`rows`.
    damping : {"lm", None}, default "lm"
        As in :func:`gaitfit.estimation.adjust`. ``None`` follows the source literally: plain
        Gauss–Newton steps (3.13) damped only by the air-friction rows, which act as a fixed
        Levenberg–Marquardt term (3.12, footnote 3). Neither is always better: a large rotation
        of the point model is a curved valley in point coordinates, along which the monotone LM
        crawls while the friction-damped iteration overshoots and corrects; with the upright
        conditions, on the other hand, the undamped iteration can oscillate where LM converges.
    max_iterations : int, default 500
        Maximum number of iterations. With few targets, directions held only by the friction
        converge slowly (Δx shrinks geometrically), hence the large default.
    tol : float, default 1e-10
        Convergence tolerance of :func:`gaitfit.estimation.adjust`.

    Returns
    -------
    AdjustmentResult
        Parameters named as :data:`STATE_NAMES`; residuals of kind ``"distance"`` are the length
        errors in metres. The friction rows count as observations (their residual is zero by
        construction), so redundancy is n − 39 including them and σ̂0 is an underestimate.
    """
    start = neutral_pose(height_m) if x0 is None else np.asarray(x0, dtype=float)
    points_of(start)
    _target_array(targets)

    def evaluate(x: NDArray) -> list[RowBlock]:
        return rows(
            x,
            targets,
            lengths=lengths,
            height_m=height_m,
            mu=mu,
            upright=upright,
            sigma_distance_m=sigma_distance_m,
            sigma_target_m=sigma_target_m,
            sigma_upright_m=sigma_upright_m,
        )

    return adjust(evaluate, start, STATE_NAMES, damping=damping, max_iterations=max_iterations, tol=tol)
