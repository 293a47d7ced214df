"""What the cameras saw of the fitted subject, and the warnings a rig's views call for.

The accuracy a rig allows follows mostly from two things (docs/rigs.md, the error budget): how
many pixels the subject covers and whether the feet are in view. Both are computed here from the
fitted motion and the cameras, so that ``fit.json`` and the report can say *why* a trial's
figures are worse than the default rig's, rather than leaving the user to guess:

- **the subject's size in the images**: per camera and frame the image height (px) of a vertical
  segment from the floor to the subject's height at the pelvis — at 5 m with a wide lens a 1.75 m
  subject is about 170 px tall, a foot 25 px long;
- **the feet in view**: per camera and frame whether all four sole points (heels and toes) lie in
  front of the camera and inside the image. A frame whose feet fewer than two cameras see has no
  triangulating view of the ankle: the ankle angles and the foot's events rest on one view and on
  the motion model there.

Occlusion by the other leg is not counted (it changes within a stride and the fit's per-camera
residuals show it); leaving the picture is.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gaitfit.body import BodyModel, landmark_positions
from gaitfit.camera import Camera
from gaitfit.init.auto import frame_ranges

__all__ = ["SMALL_SUBJECT_PX", "ViewCoverage", "view_coverage"]

#: Median image height (px) of the subject below which the report warns. Measured on the bench
#: rigs (docs/rigs.md): at 170 px (the UU rig) the ankle comes out 2.3–4.6° RMSE, at ≥ 250 px
#: (the default rig, the generated rigs at 800×600 and more) 1.1–1.8°.
SMALL_SUBJECT_PX = 200.0
#: Share of the fitted frames with the feet in fewer than two cameras from which the report warns.
FEW_FEET_SHARE = 0.1
_FEET = ("heel_l", "toe_l", "heel_r", "toe_r")


@dataclass(frozen=True)
class ViewCoverage:
    """Per camera and frame: the subject's image height and whether the feet are in view.

    Attributes
    ----------
    cameras : tuple of str
    frames : ndarray, shape (F,), int
        The fitted frames.
    subject_px : ndarray, shape (F, K), float
        Image height (px) of the subject standing at the frame's pelvis position; NaN where that
        segment is not in front of the camera.
    feet_in_view : ndarray, shape (F, K), bool
        All four sole points in front of the camera and inside its image.
    """

    cameras: tuple[str, ...]
    frames: NDArray
    subject_px: NDArray
    feet_in_view: NDArray

    def summary(self) -> dict[str, Any]:
        """fit.json ``views``.

        Per camera the median subject height and the share of frames with the feet in view; the
        frames whose feet fewer than two cameras see.
        """
        few = self.frames[self.feet_in_view.sum(axis=1) < 2]
        return {
            "subject_px_median": _median(self.subject_px),
            "per_camera": {
                c: {
                    "subject_px_median": _median(self.subject_px[:, k]),
                    "feet_in_view_share": (
                        round(float(self.feet_in_view[:, k].mean()), 3) if self.frames.size else None
                    ),
                }
                for k, c in enumerate(self.cameras)
            },
            "frames_feet_in_fewer_than_two_cameras": [int(f) for f in few],
        }

    def warnings(self) -> list[str]:
        """What in the views limits the accuracy, one sentence per cause (empty when nothing does)."""
        out: list[str] = []
        n = self.frames.size
        if n == 0:
            return out
        few = self.frames[self.feet_in_view.sum(axis=1) < 2]
        if few.size >= max(1, FEW_FEET_SHARE * n):
            shares = ", ".join(
                f"{c} {100 * self.feet_in_view[:, k].mean():.0f} %" for k, c in enumerate(self.cameras)
            )
            out.append(
                f"feet in view of fewer than two cameras in {few.size} of {n} frames ({frame_ranges(few)}): "
                f"the ankle angles and foot events there rest on one view and the motion model "
                f"(share of frames each camera sees both feet: {shares})"
            )
        med = _median(self.subject_px)
        if med is not None and med < SMALL_SUBJECT_PX:
            medians = ((c, _median(self.subject_px[:, k])) for k, c in enumerate(self.cameras))
            per = ", ".join(f"{c} {m:.0f}" for c, m in medians if m is not None)
            out.append(
                f"the subject is small in the images: {med:.0f} px tall (median; {per}), under "
                f"{SMALL_SUBJECT_PX:.0f} px a foot spans a few tens of px and the ankle angles lose "
                f"accuracy (on such rigs 2–5° RMSE, docs/rigs.md); cameras nearer the walkway or "
                f"more pixels help"
            )
        return out


def _median(a: NDArray) -> float | None:
    ok = np.isfinite(a)
    return round(float(np.median(a[ok])), 1) if ok.any() else None


def view_coverage(
    model: BodyModel,
    cameras: Sequence[Camera],
    x: NDArray,
    lengths: NDArray,
    height_m: float,
) -> ViewCoverage:
    """The views of the fitted motion ``x`` (F, n_dof); frames with NaN states are left out.

    Parameters
    ----------
    model : BodyModel
        A model with the landmarks ``pelvis heel_l toe_l heel_r toe_r`` (the ``legs`` model).
    cameras : sequence of Camera
    x : ndarray, shape (F, n_dof)
    lengths : ndarray, shape (n_lengths,), m
    height_m : float
        The subject's height (m).
    """
    x = np.asarray(x, dtype=float)
    frames = np.flatnonzero(np.all(np.isfinite(x), axis=1))
    P = landmark_positions(model, x[frames], lengths, ("pelvis", *_FEET))  # (F, 5, 3)
    base = P[:, 0].copy()
    base[:, 2] = 0.0
    top = base + [0.0, 0.0, height_m]
    size = np.full((frames.size, len(cameras)), np.nan)
    feet = np.zeros((frames.size, len(cameras)), bool)
    for k, cam in enumerate(cameras):
        front = cam.in_front(base) & cam.in_front(top)
        span = np.linalg.norm(cam.project(top) - cam.project(base), axis=-1)
        size[front, k] = span[front]
        q = cam.project(P[:, 1:])
        inside = (q[..., 0] >= 0) & (q[..., 0] < cam.width) & (q[..., 1] >= 0) & (q[..., 1] < cam.height)
        feet[:, k] = np.all(inside & cam.in_front(P[:, 1:]), axis=1)
    return ViewCoverage(tuple(c.name for c in cameras), frames, size, feet)
