"""The unknowns of a sequence adjustment with the Fourier motion model (Calow 2005, ch. 8.1–8.3).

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

Frame t's state is x_t = x(v) with the small Jacobian M_t = ∂x_t/∂v[cols_t] (:meth:`SequenceLayout.maps`;
∂x/∂θ analytic, the exact form of 8.27; with shared parameters the frame's state is (x_t, p) and
M_t maps p one to one). The layout also orders v for the arrowhead solver (global and per-frame
unknowns, :mod:`gaitfit.estimation.arrow`) and gives the conditions' normal equations: the weighted
second difference of θ (8.28–8.30) and, optional and weak, of every sequence-variable DOF, and the
aperiodic corrections' δ_t = 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gaitfit.errors import InputError
from gaitfit.motion.fourier import basis, basis_derivative

__all__ = ["TIMINGS", "SequenceLayout"]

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
    def _fixed(self) -> int:
        """``fixed_frame`` as the int it is after ``__post_init__`` (which puts None to the middle frame)."""
        assert self.fixed_frame is not None
        return self.fixed_frame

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
            out += [f"theta@{t}" for t in range(self.n_frames) if t != self._fixed]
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
            return j if j < self._fixed else j + 1
        return None

    # --- packing -------------------------------------------------------------------------------

    def _theta_cols(self) -> NDArray:
        """Column of θ_t per frame (−1 for the fixed frame), phase timing only."""
        cols = np.full(self.n_frames, -1, np.intp)
        free = np.flatnonzero(np.arange(self.n_frames) != self._fixed)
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
            parts.append(np.delete(th, self._fixed))
        elif self.timing == "period":
            try:
                period = float(timing)  # type: ignore[arg-type]  # any ArrayLike: what float() refuses is caught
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
            t = np.arange(self.n_frames) - self._fixed
            return self.theta0[self._fixed] + t / (self.fps * v[self._period_col])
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
                    dx_dth * -(np.arange(F) - self._fixed) / (self.fps * v[self._period_col] ** 2)
                )
        if self.timing == "phase":
            Ml[self._fixed, :, -1] = 0.0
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
