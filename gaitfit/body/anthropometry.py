"""Segment lengths scaled from body height, and joint-limit checks (ch. 3.5, 3.6).

The fractions of body height H live in each model file's ``[lengths]`` table. The built-in
models use Winter, D. A. (2009) *Biomechanics and Motor Control of Human Movement*, 4th ed.,
fig. 4.1 (segment lengths as fractions of H), and for the hip-joint spacing Calow (2005), ch. 3.5
(L_h = 100 mm for a 1830 mm subject, i.e. 0.0546 H per side).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gaitfit.body.model import BodyModel

__all__ = ["LimitViolation", "clamp_to_limits", "lengths_from_height", "limit_violations"]


def lengths_from_height(model: BodyModel, height_m: float) -> NDArray:
    """Segment lengths (m), ordered as ``model.length_names``, for a subject of ``height_m``.

    Lengths given explicitly (``value``) in the model file are kept as they are.

    Raises
    ------
    ValueError
        ``height_m`` outside 0.5–2.8 m: ``trial.toml`` and the options are checked to that range
        when read, and a height estimated from the images is checked by its caller.
    """
    if not np.isfinite(height_m) or not 0.5 <= height_m <= 2.8:
        raise ValueError(f"height_m must be a body height in metres (0.5–2.8), got {height_m!r}")
    scaled = model.length_fractions * height_m
    return np.where(np.isnan(model.length_values), scaled, model.length_values)


@dataclass(frozen=True)
class LimitViolation:
    """A DOF outside its joint limits (values in m or rad)."""

    dof: str
    value: float
    lower: float
    upper: float
    frame: int | None = None
    kind: str = "rotation"

    def __str__(self) -> str:
        unit = "m"
        value, lower, upper = self.value, self.lower, self.upper
        if self.kind == "rotation":
            unit = "°"
            value, lower, upper = np.degrees([value, lower, upper])
        where = f" in frame {self.frame}" if self.frame is not None else ""
        return f"{self.dof} = {value:.3g}{unit}{where} outside [{lower:.3g}, {upper:.3g}]{unit}"


def limit_violations(model: BodyModel, x: ArrayLike, tol: float = 1e-9) -> list[LimitViolation]:
    """All DOFs of x (shape (n_dof,) or (F, n_dof)) outside the model's joint limits (R3.7)."""
    x = np.asarray(x, dtype=float)
    frames = x.reshape(-1, len(model.dofs))
    bad = (frames < model.lower - tol) | (frames > model.upper + tol)  # all frames at once
    out = []
    for f, i in np.argwhere(bad):  # frame by frame, DOFs in order
        d = model.dofs[i]
        frame = int(f) if x.ndim > 1 else None
        out.append(LimitViolation(d.name, float(frames[f, i]), d.lower, d.upper, frame, d.kind))
    return out


def clamp_to_limits(model: BodyModel, x: ArrayLike) -> NDArray:
    """X with every DOF clipped into its limits (applied after each update, ch. 3.6)."""
    return np.clip(np.asarray(x, dtype=float), model.lower, model.upper)
