"""Export files of a results folder (DESIGN §5): ``trial.c3d``, ``.trc``, ``.mot`` and ``trial.bvh``.

Every file is written atomically (temporary file in the folder, then rename); all inputs are
checked before the first file is written. What each file holds is described in
``docs/exports.md``. Frames whose fit failed (nan rows) become gaps in the c3d (residual −1) and
empty cells in the trc; the mot leaves them out (OpenSim's legacy ``Storage`` reader stops at the
first NaN; the ``time`` column tells which frames are there). BVH cannot hold gaps, so there the
DOFs are interpolated linearly over gaps and held constant before the first and after the last
fitted frame: readers of the BVH see a continuous animation, the other files say which frames were
measured.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gaitfit.body import BodyModel
from gaitfit.errors import InputError
from gaitfit.io.bvh import _layout, write_bvh
from gaitfit.io.c3d import pig_angles, write_results_c3d
from gaitfit.io.opensim import write_joints_trc, write_mot

__all__ = ["EXPORT_FILES", "fill_gaps", "write_exports"]

#: Names of the files :func:`write_exports` writes, in that order.
EXPORT_FILES = ("trial.c3d", "trial.trc", "trial.mot", "trial.bvh")


def fill_gaps(x: ArrayLike) -> NDArray[np.float64]:
    """Fill nan values per column: linear interpolation inside, nearest value at the ends.

    Parameters
    ----------
    x : array_like, shape (F, n)
        Values per frame (any unit); nan = missing.

    Returns
    -------
    ndarray, shape (F, n)
        A copy without nan; a column without any finite value is filled with 0.

    Examples
    --------
    >>> fill_gaps([[np.nan], [1.0], [np.nan], [3.0], [np.nan]]).ravel().tolist()
    [1.0, 1.0, 2.0, 3.0, 3.0]
    """
    a = np.array(x, dtype=np.float64)
    if a.ndim != 2:
        raise InputError(f"x: expected shape (F, n), got {a.shape}")
    frames = np.arange(a.shape[0])
    for k in range(a.shape[1]):
        ok = np.isfinite(a[:, k])
        if not ok.any():
            a[:, k] = 0.0
        elif not ok.all():
            a[:, k] = np.interp(frames, frames[ok], a[ok, k])
    return a


def write_exports(
    folder: str | os.PathLike[str],
    *,
    model: BodyModel,
    lengths: ArrayLike,
    fps: float,
    frames: ArrayLike,
    x: ArrayLike,
    joints: ArrayLike,
    joint_names: Sequence[str],
    events: Sequence[tuple[str, str, float, float]] = (),
) -> list[Path]:
    """Write ``trial.c3d``, ``trial.trc``, ``trial.mot`` and ``trial.bvh`` into a results folder.

    - ``trial.c3d``: joint centres (mm, Z-up world), Plug-in-Gait-like angle channels from
      :func:`gaitfit.io.c3d.pig_angles` (deg), gait events (``EVENT`` group).
    - ``trial.trc``: joint centres, OpenSim Y-up axes ``(y, z, x)_world``, metres.
    - ``trial.mot``: every DOF under its own name, rotations in degrees, translations in metres;
      only frames without nan.
    - ``trial.bvh``: the fitted skeleton, Y up, centimetres (:func:`gaitfit.io.bvh.write_bvh`);
      failed frames filled by :func:`fill_gaps`.

    Parameters
    ----------
    folder : str or os.PathLike
        The results folder; must exist.
    model : BodyModel
        The fitted model (``legs``).
    lengths : array_like, shape (n_lengths,)
        Segment lengths in metres, ordered as ``model.length_names``.
    fps : float
        Frame rate (Hz).
    frames : array_like of int, shape (F,)
        Our 0-based frame numbers (DESIGN §3), strictly increasing. Missing numbers in between
        are exported as failed frames (nan), so the files are evenly sampled from ``frames[0]``.
    x : array_like, shape (F, n_dof)
        States in SI units (m, rad); a nan row is a frame whose fit failed.
    joints : array_like, shape (F, J, 3)
        Joint centres in metres, Z-up world frame; nan where missing.
    joint_names : sequence of str, length J
        Names of the joints (``JOINT_NAMES`` of :mod:`gaitfit.io.results`).
    events : sequence of (side, event, frame, time_s)
        Gait events (``events.csv``), frames in the numbering of ``frames``.

    Returns
    -------
    list of pathlib.Path
        The files written, in the order of :data:`EXPORT_FILES`.

    Raises
    ------
    InputError
        If the inputs are inconsistent, every frame failed, the folder does not exist, or the
        model cannot be written as BVH; nothing is written then.
    """
    out = Path(folder)
    if not out.is_dir():
        raise InputError(f"{out}: results folder does not exist")
    if not (math.isfinite(fps) and fps > 0):
        raise InputError(f"fps: must be positive, got {fps}")
    fr = np.asarray(frames)
    if fr.ndim != 1 or fr.size == 0 or not np.issubdtype(fr.dtype, np.integer):
        raise InputError(f"frames: expected non-empty integers of shape (F,), got {fr.dtype} {fr.shape}")
    if fr[0] < 0 or np.any(np.diff(fr) <= 0):
        raise InputError("frames: must be non-negative and strictly increasing")
    n_dof = len(model.dofs)
    X = np.asarray(x, dtype=np.float64)
    if X.shape != (fr.size, n_dof):
        raise InputError(f"x: expected shape ({fr.size}, {n_dof}), got {X.shape}")
    J = np.asarray(joints, dtype=np.float64)
    names = [str(n) for n in joint_names]
    if J.shape != (fr.size, len(names), 3):
        raise InputError(f"joints: expected shape ({fr.size}, {len(names)}, 3), got {J.shape}")
    L = np.asarray(lengths, dtype=np.float64)
    if L.shape != (len(model.length_names),) or not np.all(np.isfinite(L)):
        raise InputError(f"lengths: expected {len(model.length_names)} finite values, got {L.shape}")
    if not np.isfinite(X).any(axis=1).any():
        raise InputError("x: every frame is nan (no fitted frame); nothing to export")
    _layout(model)  # refuse a model BVH cannot express before any file is written

    # evenly sampled from the first frame: frames absent from `frames` become nan rows
    first = int(fr[0])
    n = int(fr[-1]) - first + 1
    rows = fr - first
    x_all = np.full((n, n_dof), np.nan)
    x_all[rows] = X
    j_all = np.full((n, len(names), 3), np.nan)
    j_all[rows] = J
    time_s = (first + np.arange(n)) / fps

    x_file = x_all * model.to_file  # degrees and metres (DESIGN §3: files for people)
    columns = {name: x_file[:, i] for i, name in enumerate(model.dof_names)}
    angles = pig_angles(model, columns)
    complete = np.all(np.isfinite(x_file), axis=1)
    x_bvh = fill_gaps(x_all)

    paths = [
        write_results_c3d(
            out / "trial.c3d",
            fps=fps,
            first_frame=first,
            joints={name: j_all[:, k] for k, name in enumerate(names)},
            angles=angles,
            events=events,
        ),
        write_joints_trc(out / "trial.trc", j_all, names, fps, first_frame=first),
        write_mot(
            out / "trial.mot",
            time_s[complete],
            {k: v[complete] for k, v in columns.items()},
            in_degrees=True,
            name="gaitfit",
        ),
        write_bvh(out / "trial.bvh", model, L, x_bvh, fps),
    ]
    return paths
