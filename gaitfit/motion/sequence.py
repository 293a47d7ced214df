"""Adjustment of a whole sequence with the Fourier motion model (Calow 2005, ch. 8.1–8.3).

Unknowns v (:class:`SequenceLayout`):

* the Fourier coefficients c of every *cyclic* DOF (8.1–8.7); with ``symmetric`` pairs the right
  side shares the left side's coefficients half a cycle later (R8.3, fig. 8.5);
* one value per frame of every *sequence-variable* DOF (pelvis tx, ty, rz, hip adduction in the
  source's experiment, ch. 8.1.1);
* the timing: one gait phase θ_t per frame (8.25–8.27) with the frame ``fixed_frame`` held at its
  starting value (ch. 8.3: θ and the coefficients' phase are otherwise one and the same
  unknown), or a period T with θ_t = θ_ref + (t − t_ref)/T (8.16–8.20), or nothing (θ given);
* optionally ``shared`` parameters common to all frames (segment lengths): global unknowns p
  appended to v, each frame's observations then depend on (x_t, p), held by weak priors.

Frame t's state is x_t = x(v) with the small Jacobian M_t = ∂x_t/∂v[cols_t] (the product
[A_t·B_t] of (8.14) is A_t·M_t, with ∂x/∂θ analytic, the exact form of 8.27; with shared
parameters the frame's state is (x_t, p) and M_t maps p one to one). The caller's
``evaluate`` linearises its observations of every frame at (x_t, p) and returns their normal
equations (:func:`gaitfit.estimation.normal.normal_block`); :func:`sequence_adjust` adds
Σ_t M_tᵀN_tM_t, the conditions — the weighted second difference of θ (8.28–8.30) and, optional and
weak, of every sequence-variable DOF — and takes damped Gauss–Newton steps (B.12). The covariance
of v gives σ of every DOF at every frame, σ²_x = M_t·K_v·M_tᵀ (the correct form of 8.15, with the
phase's own uncertainty included).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg as sla
from numpy.typing import ArrayLike, NDArray

from gaitfit.errors import InputError
from gaitfit.estimation.normal import NormalBlock, jackknife_sd
from gaitfit.estimation.arrow import ArrowSystem, band_inverse_blocks
from gaitfit.motion.fourier import basis, basis_derivative

__all__ = ["CameraJackknife", "SequenceLayout", "SequenceResult", "camera_jackknife", "sequence_adjust"]

log = logging.getLogger(__name__)

TIMINGS = ("phase", "period", "fixed")


@dataclass(frozen=True)
class SequenceLayout:
    """Which DOF is cyclic or sequence-variable, how many harmonics, and what the timing is.

    Parameters
    ----------
    dof_names : sequence of str
        The state's DOFs (n_dof).
    cyclic : sequence of str
        DOFs represented by Fourier series; all others are sequence-variable.
    K : int
        Harmonics of every cyclic DOF.
    theta0 : array_like, shape (F,)
        Starting gait phase of every frame (cycles); the fixed frame keeps its value.
    timing : {"phase", "period", "fixed"}
        θ_t per frame, one period T, or θ fixed at ``theta0``.
    fps : float
        Frame rate (Hz), for the period (s) and the conditions' units (per s²).
    symmetric : sequence of (str, str)
        (left, right) cyclic DOF pairs sharing coefficients; x_right(θ) = x_left(θ + ½) (R8.3).
    fixed_frame : int, optional
        Frame whose θ is held (default the middle frame).
    aperiodic : bool
        Every cyclic DOF gets a per-frame correction δ_t as well, x_t = B(θ_t)·c + δ_t, held small
        by the condition δ_t = 0 (ch. 8.2.1: periodic and aperiodic part in one adjustment).
    shared : sequence of str
        Parameters common to all frames (e.g. segment lengths ``thigh``, ``shank``), global unknowns
        after all others in v. A frame's state seen by the observations is then (x_t, p): n_dof +
        n_shared columns (:meth:`frame_states`).
    """

    dof_names: tuple[str, ...]
    cyclic: tuple[str, ...]
    K: int
    theta0: NDArray
    timing: str = "phase"
    fps: float = 25.0
    symmetric: tuple[tuple[str, str], ...] = ()
    fixed_frame: int | None = None
    aperiodic: bool = False
    shared: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        names = tuple(self.dof_names)
        cyc = tuple(self.cyclic)
        if len(set(cyc)) != len(cyc):
            raise InputError(f"cyclic DOFs must be unique, got {', '.join(cyc)}")
        unknown = [c for c in cyc if c not in names]
        if unknown:
            raise InputError(f"cyclic DOF {unknown[0]!r} is not one of {', '.join(names)}")
        if not isinstance(self.K, (int, np.integer)) or self.K < 0:
            raise InputError(f"K (harmonics) must be an int ≥ 0, got {self.K!r}")
        if self.timing not in TIMINGS:
            raise InputError(f"timing must be one of {', '.join(TIMINGS)}, got {self.timing!r}")
        th = np.array(self.theta0, dtype=float)
        if th.ndim != 1:
            raise InputError(f"theta0 must be 1-D (one phase per frame), got shape {th.shape}")
        if th.size < 3 or not np.all(np.isfinite(th)):
            raise InputError("theta0 must hold a finite phase for each of at least 3 frames")
        if not self.fps > 0:
            raise InputError(f"fps must be > 0, got {self.fps}")
        sym = tuple((str(a), str(b)) for a, b in self.symmetric)
        seen: set[str] = set()
        for a, b in sym:
            if a not in cyc or b not in cyc:
                raise InputError(f"symmetric pair ({a}, {b}): both must be cyclic DOFs")
            if a == b or a in seen or b in seen:
                raise InputError(
                    f"symmetric pair ({a}, {b}): each DOF may appear in one pair, as left or right"
                )
            seen.update((a, b))
        fixed = th.size // 2 if self.fixed_frame is None else int(self.fixed_frame)
        if not 0 <= fixed < th.size:
            raise InputError(f"fixed_frame must be in [0, {th.size}), got {fixed}")
        shared = tuple(str(nm) for nm in self.shared)
        if len(set(shared)) != len(shared) or set(shared) & set(names):
            raise InputError(f"shared parameters must be unique and not DOFs, got {', '.join(shared)}")
        th.setflags(write=False)
        object.__setattr__(self, "shared", shared)
        object.__setattr__(self, "dof_names", names)
        object.__setattr__(self, "cyclic", cyc)
        object.__setattr__(self, "K", int(self.K))
        object.__setattr__(self, "theta0", th)
        object.__setattr__(self, "symmetric", sym)
        object.__setattr__(self, "fixed_frame", fixed)

    # --- sizes and names -----------------------------------------------------------------------

    @property
    def n_frames(self) -> int:
        """Frames F."""
        return int(self.theta0.size)

    @property
    def n_dof(self) -> int:
        """DOFs of the state."""
        return len(self.dof_names)

    @property
    def n_shared(self) -> int:
        """Parameters common to all frames (appended to v and to every frame's state)."""
        return len(self.shared)

    @property
    def n_state(self) -> int:
        """Columns of a frame's state seen by the observations: n_dof + n_shared."""
        return self.n_dof + self.n_shared

    @property
    def n_basis(self) -> int:
        """Coefficients per series, 2K + 1."""
        return 2 * self.K + 1

    @property
    def cyclic_index(self) -> NDArray:
        """DOF indices of the cyclic DOFs."""
        return np.array([self.dof_names.index(c) for c in self.cyclic], dtype=np.intp)

    @property
    def variable_index(self) -> NDArray:
        """DOF indices of the sequence-variable DOFs."""
        return np.array([i for i, n in enumerate(self.dof_names) if n not in self.cyclic], dtype=np.intp)

    @property
    def per_frame_index(self) -> NDArray:
        """DOF indices with a per-frame unknown: the sequence-variable DOFs, then the corrections."""
        if not self.aperiodic:
            return self.variable_index
        return np.concatenate([self.variable_index, self.cyclic_index])

    @property
    def blocks(self) -> tuple[str, ...]:
        """The cyclic DOFs that own coefficients (the right side of a symmetric pair does not)."""
        shared = {b for _, b in self.symmetric}
        return tuple(c for c in self.cyclic if c not in shared)

    def block_of(self, dof: str) -> tuple[int, float]:
        """(coefficient block, phase shift in cycles) of a cyclic DOF."""
        for a, b in self.symmetric:
            if dof == b:
                return self.blocks.index(a), 0.5
        return self.blocks.index(dof), 0.0

    @property
    def n_coef(self) -> int:
        """Fourier coefficients in v."""
        return len(self.blocks) * self.n_basis

    @property
    def n_variable(self) -> int:
        """Per-frame unknowns in v: sequence-variable values and aperiodic corrections."""
        return int(self.per_frame_index.size) * self.n_frames

    @property
    def n_timing(self) -> int:
        """Timing unknowns in v (θ_t or T)."""
        return {"phase": self.n_frames - 1, "period": 1, "fixed": 0}[self.timing]

    @property
    def u(self) -> int:
        """Number of unknowns."""
        return self.n_coef + self.n_variable + self.n_timing + self.n_shared

    @property
    def shared_slice(self) -> slice:
        """The shared parameters' indices in v (the last n_shared)."""
        return slice(self.u - self.n_shared, self.u)

    @property
    def _period_col(self) -> int:
        """Index of T in v (period timing)."""
        return self.n_coef + self.n_variable

    @property
    def names(self) -> tuple[str, ...]:
        """A name per unknown: ``c[hip_flex_l].b2``, ``pelvis_tx@12``, ``theta@12``, ``period_s``."""
        coef = ["c0"] + [f"{ab}{k}" for k in range(1, self.K + 1) for ab in ("a", "b")]
        out = [f"c[{d}].{c}" for d in self.blocks for c in coef]
        var = [self.dof_names[i] for i in self.variable_index]
        var += [f"d[{d}]" for d in self.cyclic] if self.aperiodic else []
        out += [f"{d}@{t}" for t in range(self.n_frames) for d in var]
        if self.timing == "phase":
            out += [f"theta@{t}" for t in range(self.n_frames) if t != self.fixed_frame]
        elif self.timing == "period":
            out.append("period_s")
        out += list(self.shared)
        return tuple(out)

    def frame_of_unknown(self, j: int) -> int | None:
        """The frame a per-frame unknown belongs to (None for coefficients and the period)."""
        if j < self.n_coef:
            return None
        j -= self.n_coef
        nv = int(self.per_frame_index.size)
        if j < self.n_variable:
            return j // nv
        j -= self.n_variable
        if self.timing == "phase" and j < self.n_timing:
            return j if j < self.fixed_frame else j + 1
        return None

    # --- packing -------------------------------------------------------------------------------

    def _theta_cols(self) -> NDArray:
        """Column of θ_t per frame (−1 for the fixed frame), phase timing only."""
        cols = np.full(self.n_frames, -1, np.intp)
        free = np.flatnonzero(np.arange(self.n_frames) != self.fixed_frame)
        cols[free] = self.n_coef + self.n_variable + np.arange(free.size)
        return cols

    def pack(
        self,
        coefficients: ArrayLike,
        variable: ArrayLike,
        timing: ArrayLike | float | None = None,
        corrections: ArrayLike | None = None,
        shared: ArrayLike | None = None,
    ) -> NDArray:
        """The unknowns v from coefficients (blocks, 2K+1), per-frame values (F, n_var) and the timing.

        ``timing`` is θ (F,) for phase timing (the fixed frame's entry is ignored), T (s) for
        period timing, None for fixed timing. ``corrections`` (F, n_cyclic) are the aperiodic
        parts δ_t (zero by default; only with ``aperiodic``). ``shared`` (n_shared,) are the
        values of the shared parameters (required when there are any).
        """
        C = np.asarray(coefficients, dtype=float)
        if C.shape != (len(self.blocks), self.n_basis):
            raise InputError(
                f"coefficients must have shape ({len(self.blocks)}, {self.n_basis}), got {C.shape}"
            )
        V = np.asarray(variable, dtype=float)
        if V.shape != (self.n_frames, self.variable_index.size):
            raise InputError(
                f"variable must have shape ({self.n_frames}, {self.variable_index.size}), got {V.shape}"
            )
        if self.aperiodic:
            D = np.zeros((self.n_frames, self.cyclic_index.size)) if corrections is None else corrections
            D = np.asarray(D, dtype=float)
            if D.shape != (self.n_frames, self.cyclic_index.size):
                raise InputError(
                    f"corrections must have shape ({self.n_frames}, {self.cyclic_index.size}), got {D.shape}"
                )
            V = np.concatenate([V, D], axis=1)
        elif corrections is not None:
            raise InputError("corrections need an aperiodic layout")
        parts = [C.ravel(), V.ravel()]
        if self.timing == "phase":
            th = np.asarray(timing, dtype=float).reshape(-1)
            if th.size != self.n_frames:
                raise InputError(f"timing must hold θ of {self.n_frames} frames, got {th.size}")
            parts.append(np.delete(th, self.fixed_frame))
        elif self.timing == "period":
            try:
                period = float(timing)  # type: ignore[arg-type]
            except (TypeError, ValueError):
                period = math.nan
            if not period > 0:
                raise InputError(f"timing must be a period > 0 (s), got {timing!r}")
            parts.append(np.array([period]))
        if self.n_shared:
            p = np.asarray(shared if shared is not None else np.full(self.n_shared, np.nan), dtype=float)
            if p.shape != (self.n_shared,) or not np.all(np.isfinite(p)):
                raise InputError(f"shared must hold {self.n_shared} finite values, got {shared!r}")
            parts.append(p)
        elif shared is not None and np.size(shared):
            raise InputError("shared values need a layout with shared parameters")
        return np.concatenate(parts)

    def coefficients(self, v: ArrayLike) -> NDArray:
        """Fourier coefficients (blocks, 2K+1) in v."""
        return np.asarray(v, dtype=float)[: self.n_coef].reshape(len(self.blocks), self.n_basis)

    def period_s(self, v: ArrayLike) -> float:
        """The period (s): the unknown T, or the mean slope of θ_t."""
        v = np.asarray(v, dtype=float)
        if self.timing == "period":
            return float(v[self._period_col])
        th = self.theta(v)
        t = np.arange(self.n_frames) / self.fps
        slope = np.polyfit(t, th, 1)[0]
        return float(1.0 / slope) if slope > 0 else math.nan

    def theta(self, v: ArrayLike) -> NDArray:
        """Gait phase θ_t (F,) of every frame (cycles)."""
        v = np.asarray(v, dtype=float)
        if self.timing == "phase":
            th = self.theta0.copy()
            cols = self._theta_cols()
            free = cols >= 0
            th[free] = v[cols[free]]
            return th
        if self.timing == "period":
            t = np.arange(self.n_frames) - self.fixed_frame
            return self.theta0[self.fixed_frame] + t / (self.fps * v[self._period_col])
        return self.theta0.copy()

    def states(self, v: ArrayLike) -> NDArray:
        """x_t (F, n_dof) of every frame."""
        v = np.asarray(v, dtype=float)
        th = self.theta(v)
        C = self.coefficients(v)
        X = np.zeros((self.n_frames, self.n_dof))
        for i, d in zip(self.cyclic_index, self.cyclic, strict=True):
            blk, shift = self.block_of(d)
            X[:, i] = basis(th + shift, self.K) @ C[blk]
        pf = self.per_frame_index
        P = v[self.n_coef : self.n_coef + self.n_variable].reshape(self.n_frames, pf.size)
        nv = self.variable_index.size
        X[:, pf[:nv]] = P[:, :nv]
        X[:, pf[nv:]] += P[:, nv:]
        return X

    def shared_values(self, v: ArrayLike) -> NDArray:
        """The shared parameters p (n_shared,) in v."""
        return np.asarray(v, dtype=float)[self.shared_slice].copy()

    def frame_states(self, v: ArrayLike) -> NDArray:
        """(x_t, p) (F, n_state) of every frame: the state the observations see."""
        X = self.states(v)
        if not self.n_shared:
            return X
        return np.concatenate([X, np.tile(self.shared_values(v), (self.n_frames, 1))], axis=1)

    def corrections(self, v: ArrayLike) -> NDArray:
        """Aperiodic corrections δ_t (F, n_cyclic); zeros without ``aperiodic``."""
        if not self.aperiodic:
            return np.zeros((self.n_frames, self.cyclic_index.size))
        v = np.asarray(v, dtype=float)
        P = v[self.n_coef : self.n_coef + self.n_variable].reshape(self.n_frames, self.per_frame_index.size)
        return P[:, self.variable_index.size :].copy()

    def frame_map(self, v: ArrayLike, t: int) -> tuple[NDArray, NDArray]:
        """Columns cols_t of v that frame t's state depends on and M_t = ∂(x_t, p)/∂v[cols_t] (n_state, len).

        One frame of :meth:`maps`, with the solver's columns translated back to v.
        """
        Mg, Ml = self.maps(v)
        loc = self.local_index()[t]
        own = loc >= 0
        cols = np.concatenate([self.global_index(), loc[own]]).astype(np.intp)
        return cols, np.concatenate([Mg[t], Ml[t][:, own]], axis=1)

    # --- structure for the solver ------------------------------------------------------------

    @property
    def frame_size(self) -> int:
        """L: unknowns per frame in the solver's order (per-frame values, then θ_t with phase timing)."""
        return int(self.per_frame_index.size) + (1 if self.timing == "phase" else 0)

    def global_index(self) -> NDArray:
        """Indices in v of the global unknowns: the coefficients, T with period timing, the shared."""
        idx = np.arange(self.n_coef)
        if self.timing == "period":
            idx = np.append(idx, self._period_col)
        return np.concatenate([idx, np.arange(self.u - self.n_shared, self.u)]).astype(np.intp)

    def local_index(self) -> NDArray:
        """(F, L) indices in v of every frame's unknowns; −1 for the fixed frame's θ slot."""
        F, npf = self.n_frames, self.per_frame_index.size
        out = np.full((F, self.frame_size), -1, np.intp)
        out[:, :npf] = self.n_coef + np.arange(F)[:, None] * npf + np.arange(npf)[None, :]
        if self.timing == "phase":
            out[:, npf] = self._theta_cols()
        return out

    def maps(self, v: ArrayLike) -> tuple[NDArray, NDArray]:
        """∂(x_t, p)/∂v of all frames split into global (F, n_state, g) and own (F, n_state, L) columns.

        In the solver's order (:meth:`global_index`, :meth:`local_index`); the fixed frame's θ
        column is zero. ∂x/∂θ is analytic (the exact form of 8.27); the shared parameters p are
        the last rows, the identity of their (last) global columns.
        """
        v = np.asarray(v, dtype=float)
        F, nb = self.n_frames, self.n_basis
        th = self.theta(v)
        C = self.coefficients(v)
        g = self.global_index().size
        Mg = np.zeros((F, self.n_state, g))
        Ml = np.zeros((F, self.n_state, self.frame_size))
        pf = self.per_frame_index
        for i, d in zip(self.cyclic_index, self.cyclic, strict=True):
            blk, shift = self.block_of(d)
            Mg[:, i, blk * nb : (blk + 1) * nb] = basis(th + shift, self.K)
            dx_dth = basis_derivative(th + shift, self.K) @ C[blk]
            if self.timing == "phase":
                Ml[:, i, -1] = dx_dth
            elif self.timing == "period":
                Mg[:, i, self.n_coef] = (
                    dx_dth * -(np.arange(F) - self.fixed_frame) / (self.fps * v[self._period_col] ** 2)
                )
        if self.timing == "phase":
            Ml[self.fixed_frame, :, -1] = 0.0
        Ml[:, pf, np.arange(pf.size)] = 1.0
        if self.n_shared:
            j = np.arange(self.n_shared)
            Mg[:, self.n_dof + j, g - self.n_shared + j] = 1.0
        return Mg, Ml

    # --- conditions ----------------------------------------------------------------------------

    def _condition_terms(
        self,
        v: NDArray,
        phase_sd: float | None,
        variable_sd: ArrayLike | None,
        aperiodic_sd: ArrayLike | None,
    ) -> list[tuple[str, int, NDArray, float]]:
        """(kind, local slot, values (F,), σ): "diff2" second differences and "zero" priors."""
        F = self.n_frames
        npf = self.per_frame_index.size
        nv = self.variable_index.size
        vals = v[self.n_coef : self.n_coef + self.n_variable].reshape(F, npf)
        terms: list[tuple[str, int, NDArray, float]] = []
        if F >= 3 and self.timing == "phase" and phase_sd is not None:
            terms.append(("diff2", npf, self.theta(v), float(phase_sd) / self.fps**2))
        if F >= 3 and variable_sd is not None:
            sd = np.asarray(variable_sd, dtype=float)
            if sd.ndim > 1 or sd.size not in (1, nv):
                raise InputError(f"variable_sd must be a scalar or hold {nv} values, got shape {sd.shape}")
            sd = np.broadcast_to(sd, (nv,))
            terms += [("diff2", j, vals[:, j], float(sd[j]) / self.fps**2) for j in range(nv)]
        if self.aperiodic:
            if aperiodic_sd is None:
                raise InputError("an aperiodic layout needs aperiodic_sd (σ of the corrections)")
            sd = np.asarray(aperiodic_sd, dtype=float)
            if sd.ndim > 1 or sd.size not in (1, npf - nv):
                raise InputError(
                    f"aperiodic_sd must be a scalar or hold {npf - nv} values, got shape {sd.shape}"
                )
            sd = np.broadcast_to(sd, (npf - nv,))
            terms += [("zero", nv + j, vals[:, nv + j], float(sd[j])) for j in range(npf - nv)]
        return terms

    def _condition_entries(
        self,
        v: NDArray,
        phase_sd: float | None,
        variable_sd: ArrayLike | None,
        aperiodic_sd: ArrayLike | None,
    ) -> tuple[NDArray, NDArray, NDArray, NDArray, NDArray, float, int]:
        """Conditions as normal-matrix entries: (fi, fj, slot, value), rhs, cost, rows.

        Entry (fi, fj, slot, value) means N[(fi, slot), (fj, slot)] += value (both orders for fi ≠ fj
        are implied); rhs (F, L) is added to n.
        """
        F, L = self.n_frames, self.frame_size
        rhs = np.zeros((F, L))
        fi, fj, sl, val = [], [], [], []
        cost, rows = 0.0, 0
        stencil = np.array([1.0, -2.0, 1.0])
        t = np.arange(1, F - 1)
        for kind, j, x, sigma in self._condition_terms(v, phase_sd, variable_sd, aperiodic_sd):
            w = 1.0 / sigma**2
            if kind == "zero":
                fi.append(np.arange(F))
                fj.append(np.arange(F))
                sl.append(np.full(F, j))
                val.append(np.full(F, w))
                rhs[:, j] -= w * x
                cost += w * float(x @ x)
                rows += F
                continue
            r = -(x[t - 1] - 2.0 * x[t] + x[t + 1])
            cost += w * float(r @ r)
            rows += t.size
            for a in range(3):
                np.add.at(rhs[:, j], t - 1 + a, w * stencil[a] * r)
                for c in range(a + 1):
                    fi.append(t - 1 + a)
                    fj.append(t - 1 + c)
                    sl.append(np.full(t.size, j))
                    val.append(np.full(t.size, w * stencil[a] * stencil[c]))
        cat = lambda z, dt: np.concatenate(z).astype(dt) if z else np.zeros(0, dt)  # noqa: E731
        return cat(fi, np.intp), cat(fj, np.intp), cat(sl, np.intp), cat(val, float), rhs, cost, rows

    def condition_normals(
        self,
        v: ArrayLike,
        phase_sd: float | None,
        variable_sd: ArrayLike | None,
        aperiodic_sd: ArrayLike | None = None,
    ) -> tuple[NDArray, NDArray, float, int]:
        """Normal equations of the conditions over all of v (dense): (N, b, vᵀPv, rows).

        θ_{t+1} − 2θ_t + θ_{t−1} = 0 with σ = ``phase_sd``/fps² (8.28–8.30; ``phase_sd`` in
        cycles/s²), the same second difference of every sequence-variable DOF with σ =
        ``variable_sd[j]``/fps² (units/s²) when given, and δ_t = 0 with σ = ``aperiodic_sd[j]``
        (units of cyclic DOF j) for the aperiodic corrections. The fixed frame's θ is a constant.
        """
        v = np.asarray(v, dtype=float)
        fi, fj, sl, val, rhs, cost, rows = self._condition_entries(v, phase_sd, variable_sd, aperiodic_sd)
        loc = self.local_index()
        N = np.zeros((self.u, self.u))
        b = np.zeros(self.u)
        ci, cj = loc[fi, sl], loc[fj, sl]
        ok = (ci >= 0) & (cj >= 0)
        np.add.at(N, (ci[ok], cj[ok]), val[ok])
        off = ok & (ci != cj)
        np.add.at(N, (cj[off], ci[off]), val[off])
        m = loc >= 0
        np.add.at(b, loc[m], rhs[m])
        return N, b, cost, rows


@dataclass(frozen=True)
class SequenceResult:
    """Outcome of :func:`sequence_adjust`.

    Attributes
    ----------
    v : ndarray, shape (u,)
        The unknowns.
    x, sd : ndarray, shape (F, n_dof)
        State and σ̂ of every DOF at every frame (σ²_x = M_t·K_v·M_tᵀ).
    theta, theta_sd : ndarray, shape (F,)
        Gait phase (cycles) and its σ̂ (0 for the fixed frame).
    period_s, period_sd : float
        The period (s) — the unknown T or the mean slope of θ — and its σ̂.
    coefficients : ndarray, shape (blocks, 2K+1)
    sigma0 : float
        σ̂0 = sqrt(Σw·e² / redundancy) over observations and conditions.
    redundancy, n_observations : int
    iterations : int
    status : {"converged", "max_iterations", "rank_defect"}
    undetermined : tuple of str
        Unknowns with a component in the null space (named as in :attr:`SequenceLayout.names`).
    cost : float
    frame_blocks : list of NormalBlock or None
        The last linearisation of every frame.
    shared, shared_sd : ndarray, shape (n_shared,)
        The shared parameters (:attr:`SequenceLayout.shared`) and their σ̂ (nan if undetermined).
    """

    v: NDArray
    x: NDArray
    sd: NDArray
    theta: NDArray
    theta_sd: NDArray
    period_s: float
    period_sd: float
    coefficients: NDArray
    sigma0: float
    redundancy: int
    n_observations: int
    iterations: int
    status: str
    undetermined: tuple[str, ...]
    cost: float
    frame_blocks: list
    shared: NDArray = field(default_factory=lambda: np.zeros(0))
    shared_sd: NDArray = field(default_factory=lambda: np.zeros(0))


SharedPrior = tuple[NDArray, NDArray] | None


def _shared_prior(layout: SequenceLayout, prior: tuple[ArrayLike, ArrayLike] | None) -> SharedPrior:
    """The prior (values, σ) of the shared parameters, checked; None without any."""
    if prior is None or layout.n_shared == 0:
        return None
    mean = np.asarray(prior[0], dtype=float).reshape(-1)
    sd = np.broadcast_to(np.asarray(prior[1], dtype=float), mean.shape)
    if mean.shape != (layout.n_shared,) or not np.all(np.isfinite(mean)):
        raise InputError(f"shared_prior: expected {layout.n_shared} finite values, got {prior[0]!r}")
    if not np.all(sd > 0):
        raise InputError(f"shared_prior: every σ must be > 0, got {prior[1]!r}")
    return mean, np.array(sd)


def _system(
    layout: SequenceLayout,
    v: NDArray,
    frames: Sequence[NormalBlock | None],
    conditions: tuple[float | None, ArrayLike | None, ArrayLike | None],
    prior: SharedPrior = None,
) -> tuple[ArrowSystem, float, float, int]:
    """The structured normal equations at v: Σ_t M_tᵀN_tM_t plus the conditions; cost, Σwe², rows.

    ``prior`` (values, σ) adds the rows p = values of the shared parameters to the global block.
    """
    F, L, n = layout.n_frames, layout.frame_size, layout.n_state
    Mg, Ml = layout.maps(v)
    Nt = np.zeros((F, n, n))
    bt = np.zeros((F, n))
    cost = wss = 0.0
    rows = 0
    for t, nb in enumerate(frames):
        if nb is not None:
            Nt[t], bt[t] = nb.N, nb.b
            cost += nb.cost
            wss += nb.wss
            rows += nb.n_rows
    loc = layout.local_index()
    system = ArrowSystem.zeros(Mg.shape[2], F, L, (loc < 0).reshape(-1))
    NMl = Nt @ Ml
    MgT, MlT = Mg.transpose(0, 2, 1), Ml.transpose(0, 2, 1)
    system.add_frame_blocks(
        (MgT @ (Nt @ Mg)).sum(axis=0),
        MgT @ NMl,
        MlT @ NMl,
        (MgT @ bt[:, :, None]).sum(axis=0)[:, 0],
        (MlT @ bt[:, :, None])[:, :, 0],
    )
    fi, fj, sl, val, rhs, c_cost, c_rows = layout._condition_entries(v, *conditions)
    system.add_band(fi * L + sl, fj * L + sl, val)
    system.bl += rhs.reshape(-1)
    if prior is not None:
        g = Mg.shape[2]
        j = np.arange(g - layout.n_shared, g)
        w = 1.0 / prior[1] ** 2
        r = prior[0] - layout.shared_values(v)
        system.A[j, j] += w
        system.bg[j] += w * r
        c_cost += float(w @ r**2)
        c_rows += layout.n_shared
    system.finish()
    return system, cost + c_cost, wss + c_cost, rows + c_rows


def _to_v(layout: SequenceLayout, dg: NDArray, dl: NDArray) -> NDArray:
    dv = np.zeros(layout.u)
    dv[layout.global_index()] = dg
    loc = layout.local_index().reshape(-1)
    m = loc >= 0
    dv[loc[m]] = dl[m]
    return dv


def sequence_adjust(
    layout: SequenceLayout,
    v0: ArrayLike,
    evaluate: Callable[[NDArray], Sequence[NormalBlock | None]],
    *,
    phase_sd: float | None = 0.05,
    variable_sd: ArrayLike | None = None,
    aperiodic_sd: ArrayLike | None = None,
    max_iterations: int = 10,
    tol_x: ArrayLike = 1e-4,
    tol_theta: float = 1e-4,
    mu0: float = 1e-3,
    rank_tol: float = 1e-10,
    frames0: Sequence[NormalBlock | None] | None = None,
    shared_prior: tuple[ArrayLike, ArrayLike] | None = None,
    tol_shared: ArrayLike = 1e-4,
) -> SequenceResult:
    """Damped Gauss–Newton adjustment of all frames with the motion model (8.14, B.12).

    Parameters
    ----------
    layout : SequenceLayout
    v0 : array_like, shape (u,)
        Starting unknowns (:meth:`SequenceLayout.pack`).
    evaluate : callable
        ``evaluate(X (F, n_state)) -> [NormalBlock | None per frame]``: each frame's observations
        linearised at its state (x_t, p) (:meth:`SequenceLayout.frame_states`; None: no
        observations), normal equations over the n_state columns. It must be a fixed function of
        X while this runs (fixed correspondences and robust scale).
    phase_sd : float or None
        σ of θ's second difference (cycles/s², 8.28–8.30); None: no condition.
    variable_sd : array_like, optional
        σ of the second difference of each sequence-variable DOF (units/s²); None: none.
    aperiodic_sd : array_like, optional
        σ of the condition δ_t = 0 of each cyclic DOF's correction (its units); required with an
        aperiodic layout.
    max_iterations : int
    tol_x : array_like, shape (n_dof,) or scalar
        Converged when no state moves more than this in a step (units of each DOF) …
    tol_theta : float
        … and no θ_t more than this (cycles).
    mu0 : float
        Initial Marquardt damping (relative to the scaled normal matrix's unit diagonal).
    rank_tol : float
        Relative threshold of the rank test at the solution: a scaled Cholesky pivot² of a frame's
        unknown, or an eigenvalue of the Schur complement of the global ones, below it.
    frames0 : sequence of NormalBlock or None, optional
        ``evaluate(frame_states(v0))`` when the caller already has it.
    shared_prior : (array_like, array_like), optional
        Values and σ of a weak prior on each shared parameter (rows of the global block); without
        it the observations alone must determine them.
    tol_shared : array_like
        Converged only when no shared parameter moves more than this either (its units).

    Returns
    -------
    SequenceResult

    Notes
    -----
    The normal matrix is solved in its arrowhead structure (:mod:`gaitfit.estimation.arrow`): time
    and memory grow linearly with the number of frames.
    """
    v = np.array(v0, dtype=float)
    if v.shape != (layout.u,):
        raise InputError(f"v0 must have shape ({layout.u},), got {v.shape}")
    tol = np.broadcast_to(np.asarray(tol_x, dtype=float), (layout.n_dof,))
    conditions = (phase_sd, variable_sd, aperiodic_sd)
    prior = _shared_prior(layout, shared_prior)
    tol_p = np.broadcast_to(np.asarray(tol_shared, dtype=float), (layout.n_shared,))
    frames = list(evaluate(layout.frame_states(v)) if frames0 is None else frames0)
    if len(frames) != layout.n_frames:
        raise InputError(f"evaluate returned {len(frames)} frames, expected {layout.n_frames}")
    mu = mu0
    status = "max_iterations"
    iterations = 0
    system, cost, wss, rows = _system(layout, v, frames, conditions, prior)
    while iterations < max_iterations:
        iterations += 1
        accepted = False
        while mu <= 1e12:
            try:
                dv = _to_v(layout, *system.solve(mu))
            except (np.linalg.LinAlgError, ValueError):  # not positive definite, or not finite
                mu *= 10.0
                continue
            v_try = v + dv
            frames_try = list(evaluate(layout.frame_states(v_try)))
            sys_t, cost_t, wss_t, rows_t = _system(layout, v_try, frames_try, conditions, prior)
            if math.isfinite(cost_t) and cost_t <= cost:
                accepted = True
                mu = max(mu / 10.0, 1e-12)
                break
            mu *= 10.0
        if not accepted:
            status = "converged"  # no damped step lowers the cost: a minimum
            break
        dx = np.abs(layout.states(v_try) - layout.states(v))
        dth = np.abs(layout.theta(v_try) - layout.theta(v))
        dp = np.abs(layout.shared_values(v_try) - layout.shared_values(v))
        v, frames = v_try, frames_try
        system, cost, wss, rows = sys_t, cost_t, wss_t, rows_t
        log.debug(
            "sequence step %d: cost %.6g, largest change beyond tol_x %.3g",
            iterations,
            cost,
            np.max(dx - tol),
        )
        if np.all(dx <= tol) and np.all(dth <= tol_theta) and np.all(dp <= tol_p):
            status = "converged"
            break
    return _analyse(layout, v, system, cost, wss, rows, frames, iterations, status, rank_tol)


def _analyse(
    layout: SequenceLayout, v: NDArray, system: ArrowSystem, cost: float, wss: float, rows: int,
    frames: list, iterations: int, status: str, rank_tol: float,
) -> SequenceResult:  # fmt: skip
    """Rank, σ̂0 and the covariance of every frame's state at the solution (undamped)."""
    F, L = layout.n_frames, layout.frame_size
    As, Bs, Dbs, sg, sl = system.scaled(0.0)
    try:
        c = sla.cholesky_banded(Dbs, lower=True) if sl.size else np.zeros((1, 0))
    except np.linalg.LinAlgError:  # a frame's unknowns are exactly undetermined: regularise to find them
        reg = Dbs.copy()
        reg[0] += 0.01 * rank_tol
        c = sla.cholesky_banded(reg, lower=True)
    names = layout.names
    loc = layout.local_index().reshape(-1)
    small_local = (c[0] ** 2 <= rank_tol) & ~system.dummy
    W = sla.cho_solve_banded((c, True), Bs.T) if sl.size else np.zeros((0, sg.size))
    S = As - Bs @ W
    S = 0.5 * (S + S.T)
    w, V = np.linalg.eigh(S)
    keep = w > rank_tol * max(float(w[-1]) if w.size else 0.0, 1e-300)
    Qgg = (V[:, keep] / w[keep]) @ V[:, keep].T
    null_g = V[:, ~keep]
    gi = layout.global_index()
    undetermined = [names[gi[j]] for j in np.flatnonzero(np.sqrt(np.sum(null_g**2, axis=1)) > 0.1)]
    undetermined += [names[loc[j]] for j in np.flatnonzero(small_local)]
    if undetermined:
        status = "rank_defect"
        log.warning("sequence adjustment: rank defect, undetermined %s", ", ".join(undetermined[:10]))
    rank = int(keep.sum()) + int((~system.dummy).sum() - small_local.sum())
    redundancy = rows - rank
    sigma0 = math.sqrt(wss / redundancy) if redundancy > 0 else math.nan
    s2 = (sigma0 if math.isfinite(sigma0) else 1.0) ** 2
    # covariance blocks (scaled), then unscaled: Q_gg, Q_lg = −W·Q_gg, Q_ll,tt = (D⁻¹)_tt + W_t·Q_gg·W_tᵀ
    Zb = band_inverse_blocks(c, L) if L else np.zeros((F, 0, 0))
    Wt = W.reshape(F, L, sg.size)
    Qlg = -(Wt @ Qgg)  # (F, L, g)
    Qll = Zb - Qlg @ Wt.transpose(0, 2, 1)
    slt = sl.reshape(F, L)
    Qgg_u = Qgg / np.outer(sg, sg)
    Qlg_u = Qlg / (slt[:, :, None] * sg[None, None, :])
    Qll_u = Qll / (slt[:, :, None] * slt[:, None, :])
    Mg, Ml = layout.maps(v)
    var = (
        ((Mg @ Qgg_u) * Mg).sum(axis=-1)
        + 2.0 * ((Mg @ Qlg_u.transpose(0, 2, 1)) * Ml).sum(axis=-1)
        + ((Ml @ Qll_u) * Ml).sum(axis=-1)
    )
    sd = np.sqrt(np.maximum(var[:, : layout.n_dof] * s2, 0.0))
    ns = layout.n_shared
    shared_sd = np.sqrt(np.maximum(np.diag(Qgg_u)[sg.size - ns :] * s2, 0.0)) if ns else np.zeros(0)
    bad_frames = sorted({int(j) // L for j in np.flatnonzero(small_local)})
    sd[bad_frames] = np.nan
    if null_g.shape[1]:
        # an undetermined direction of the coefficients (or T) reaches the frames' own unknowns
        # through −D⁻¹Bᵀ: no σ for a DOF whose state moves along it
        g_null = null_g / sg[:, None]
        l_null = (-(W @ null_g) / sl[:, None]).reshape(F, L, -1)
        moves = np.abs(Mg @ g_null[None] + Ml @ l_null)  # (F, n_state, d)
        scale = np.max(moves) if moves.size else 0.0
        moving = np.any(moves > 1e-6 * scale, axis=-1)
        sd[moving[:, : layout.n_dof]] = np.nan
        shared_sd[np.any(moving[:, layout.n_dof :], axis=0)] = np.nan
    theta_sd = np.zeros(F)
    period_sd = math.nan
    if layout.timing == "phase":
        theta_sd = np.sqrt(np.maximum(Qll_u[:, -1, -1] * s2, 0.0))
        theta_sd[layout.fixed_frame] = 0.0
        # T = 1/slope of the regression line of θ on t: σ by propagation through the slope
        t_s = np.arange(F) / layout.fps
        gvec = np.zeros((F, L))
        gvec[:, -1] = (t_s - t_s.mean()) / np.sum((t_s - t_s.mean()) ** 2)
        h = gvec.reshape(-1) / sl
        h[system.dummy] = 0.0
        Wh = W.T @ h
        slope_var = float(h @ sla.cho_solve_banded((c, True), h) + Wh @ Qgg @ Wh) * s2  # never L = 0 here
        period_s = layout.period_s(v)
        period_sd = period_s**2 * math.sqrt(max(slope_var, 0.0))
    elif layout.timing == "period":
        period_s = float(v[layout._period_col])
        period_sd = math.sqrt(max(float(Qgg_u[layout.n_coef, layout.n_coef]) * s2, 0.0))
        theta_sd = np.abs((np.arange(F) - layout.fixed_frame) / (layout.fps * period_s**2)) * period_sd
    else:
        period_s = layout.period_s(v)
    return SequenceResult(
        v=v, x=layout.states(v), sd=sd, theta=layout.theta(v), theta_sd=theta_sd, period_s=period_s,
        period_sd=period_sd, coefficients=layout.coefficients(v), sigma0=sigma0, redundancy=int(redundancy),
        n_observations=int(rows), iterations=iterations, status=status, undetermined=tuple(undetermined),
        cost=float(cost), frame_blocks=frames, shared=layout.shared_values(v), shared_sd=shared_sd,
    )  # fmt: skip


@dataclass(frozen=True)
class CameraJackknife:
    """How much the solution moves when one camera is left out, camera by camera.

    Attributes
    ----------
    sd : ndarray, shape (F, n_dof)
        Jackknife σ of every DOF at every frame: sqrt((K−1)/K · Σ_k (x_(−k) − x̄)²).
    shared_sd : ndarray, shape (n_shared,)
        The same of the shared parameters.
    cameras : tuple of int
        The cameras (row groups) left out in turn.
    skipped : tuple of int
        Cameras without which the equations are singular (the others cannot do without them).
    deltas : dict of int to ndarray, shape (F, n_dof)
        x_(−k) − x of every camera k left out.
    """

    sd: NDArray
    shared_sd: NDArray
    cameras: tuple[int, ...]
    skipped: tuple[int, ...]
    deltas: dict[int, NDArray] = field(default_factory=dict)

    def with_shifts(self, shifts: dict[int, NDArray]) -> CameraJackknife:
        """The jackknife with ``shifts[k]`` (F, n_dof) added to camera k's solution; σ recomputed.

        E.g. what the segment lengths, estimated without camera k in the shape fit, do to the states.
        """
        D = {k: d + shifts.get(k, 0.0) for k, d in self.deltas.items()}
        sd = jackknife_sd(np.stack(list(D.values())))
        return CameraJackknife(sd, self.shared_sd, self.cameras, self.skipped, D)


def camera_jackknife(
    layout: SequenceLayout,
    result: SequenceResult,
    *,
    phase_sd: float | None = 0.05,
    variable_sd: ArrayLike | None = None,
    aperiodic_sd: ArrayLike | None = None,
    shared_prior: tuple[ArrayLike, ArrayLike] | None = None,
    mu: float = 1e-9,
) -> CameraJackknife | None:
    """The jackknife over cameras of a sequence adjustment (an estimate of its systematic error).

    Each camera's rows are left out in turn and the adjustment takes one Gauss–Newton step from the
    solution without them (the normal equations of every frame minus that camera's share,
    :meth:`NormalBlock.without`; the conditions and priors unchanged). Errors common to all frames
    that differ between views — a segment shape the cone does not fit, a shoe lost in one view's
    mask, a camera's calibration — move the solution when their camera goes: the scatter of the K
    solutions estimates them, where the σ̂ of the rows (which assume independent errors) cannot.

    Returns
    -------
    CameraJackknife or None
        None with fewer than three cameras (two solutions do not make a scatter).
    """
    frames = result.frame_blocks
    cameras = sorted({g for nb in frames if nb is not None for g in nb.groups})
    if len(cameras) < 3:
        return None
    conditions = (phase_sd, variable_sd, aperiodic_sd)
    prior = _shared_prior(layout, shared_prior)
    xs, ps, used, skipped = [], [], [], []
    for k in cameras:
        reduced = [None if nb is None else nb.without(k) for nb in frames]
        system = _system(layout, result.v, reduced, conditions, prior)[0]
        try:
            dv = _to_v(layout, *system.solve(mu))
        except (np.linalg.LinAlgError, ValueError):
            skipped.append(k)
            continue
        v = result.v + dv
        xs.append(layout.states(v))
        ps.append(layout.shared_values(v))
        used.append(k)
    if len(used) < 3:
        return None
    X, P = np.stack(xs)[:, :, : layout.n_dof], np.stack(ps)
    sd, shared_sd = jackknife_sd(X), jackknife_sd(P)
    x = result.x[:, : layout.n_dof]
    deltas = {k: X[i] - x for i, k in enumerate(used)}
    return CameraJackknife(sd, shared_sd, tuple(used), tuple(skipped), deltas)
