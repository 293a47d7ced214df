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

The warnings (:meth:`ViewCoverage.warnings`): the frames whose feet fewer than two cameras see;
and, when a DOF's σ̂ (RMS over the frames) exceeds the accuracy a gait analysis needs
(:data:`ACCURACY_BOUNDS`), which DOFs, with the causes the views show (fewer than three cameras,
the feet out of view, the subject small in the images) or, where they show none, that the cause
is to be looked for in the overlays. The σ̂ are what decides, not the rig's figures alone: eight
cameras with a small subject can still be accurate, and the σ̂ (camera jackknife included) know.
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

__all__ = [
    "ACCURACY_BOUNDS",
    "SMALL_SUBJECT_PX",
    "ViewCoverage",
    "accuracy_over_bounds",
    "view_coverage",
]

#: Median image height (px) of the subject below which it is named as a cause of wide σ̂. On the
#: bench rigs (docs/rigs.md): at 150–180 px with four cameras (the UU rig) the ankle comes out
#: 3–4° RMSE; eight cameras at 115–170 px reach 1.8–2.5°; ≥ 250 px 1.1–1.8°.
SMALL_SUBJECT_PX = 200.0
#: The accuracy a gait analysis needs (issue 17; deg, and mm for the pelvis position): σ̂ above
#: these are reported in ``fit.json`` ``warnings`` with the causes the views show.
ACCURACY_BOUNDS = {"hip_flex": 2.5, "knee_flex": 2.5, "hip_add": 2.5, "ankle_flex": 3.0, "pelvis_t": 20.0}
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

    def feet_warning(self) -> str | None:
        """The frames whose feet fewer than two cameras see, when they are ≥ 10 % of the fitted ones."""
        n = self.frames.size
        few = self.frames[self.feet_in_view.sum(axis=1) < 2]
        if n == 0 or few.size < max(1, FEW_FEET_SHARE * n):
            return None
        shares = ", ".join(
            f"{c} {100 * self.feet_in_view[:, k].mean():.0f} %" for k, c in enumerate(self.cameras)
        )
        return (
            f"feet in view of fewer than two cameras in {few.size} of {n} frames ({frame_ranges(few)}): "
            f"the ankle angles and foot events there rest on one view and the motion model "
            f"(share of frames each camera sees both feet: {shares})"
        )

    def causes(self) -> list[str]:
        """What in the views limits the accuracy, one phrase each (empty when nothing found)."""
        out: list[str] = []
        if len(self.cameras) < 3:
            out.append(f"{len(self.cameras)} camera{'s' if len(self.cameras) != 1 else ''} only")
        n = self.frames.size
        few = int((self.feet_in_view.sum(axis=1) < 2).sum())
        if n and few >= max(1, FEW_FEET_SHARE * n):
            out.append(f"the feet in view of fewer than two cameras in {few} of {n} frames")
        med = _median(self.subject_px)
        if med is not None and med < SMALL_SUBJECT_PX:
            medians = ((c, _median(self.subject_px[:, k])) for k, c in enumerate(self.cameras))
            per = ", ".join(f"{c} {m:.0f}" for c, m in medians if m is not None)
            out.append(
                f"the subject small in the images, {med:.0f} px tall (median; {per}; under "
                f"{SMALL_SUBJECT_PX:.0f} px a foot spans a few tens of px)"
            )
        return out

    def warnings(self, model: BodyModel, sd: NDArray) -> list[str]:
        """fit.json ``warnings`` of the views: the feet out of view, and σ̂ over the accuracy bounds.

        Parameters
        ----------
        model : BodyModel
        sd : ndarray, shape (F, n_dof)
            The results' σ̂ (rad, m), NaN where a frame has no fit.
        """
        out = [w for w in (self.feet_warning(),) if w is not None]
        over = accuracy_over_bounds(model, sd)
        if over:
            causes = self.causes()
            why = (
                "; likely causes: " + "; ".join(causes)
                if causes
                else "; no cause in the views (the cameras see the subject large enough, the feet in two "
                "or more): look at the overlays for the segmentation and the background"
            )
            listed = ", ".join(f"{name} {value}" for name, value in over.items())
            out.append(
                f"σ̂ above what a gait analysis needs: {listed} (RMS over the frames; bounds: hip and knee "
                f"flexion, hip adduction 2.5°, ankle 3°, pelvis position 20 mm){why}"
            )
        return out


def accuracy_over_bounds(model: BodyModel, sd: NDArray) -> dict[str, str]:
    """The DOFs whose RMS σ̂ exceeds :data:`ACCURACY_BOUNDS`, with that σ̂ ("3.4°", "24 mm")."""
    sd = np.asarray(sd, dtype=float)
    out: dict[str, str] = {}
    for i, d in enumerate(model.dofs):
        bound = next((b for prefix, b in ACCURACY_BOUNDS.items() if d.name.startswith(prefix)), None)
        col = sd[:, i][np.isfinite(sd[:, i])]
        if bound is None or col.size == 0:
            continue
        rms = float(np.sqrt(np.mean(col**2)))
        if d.kind == "rotation" and np.degrees(rms) > bound:
            out[d.name] = f"{np.degrees(rms):.1f}°"
        elif d.kind == "translation" and 1000.0 * rms > bound:
            out[d.name] = f"{1000.0 * rms:.0f} mm"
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
