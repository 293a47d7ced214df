"""Blinking-LED point detection (Calow 2005, app. G, (G.2); R12.2).

The LED is on in the even frames of the sequence and off in the odd ones. For every position the
LED holds, the band-pass sum over that position's frames

    F(x, y) = Σ_t g(t, x, y)·(−1)^t          (G.2, t the global frame index)

cancels everything that does not blink with the LED (the room, a slowly moving helper). The LED
is the pixel of largest |F|; its position is refined to sub-pixel precision by the centroid of
F·sign over the spot (the connected pixels above half the peak, so wide and saturated spots too)
with a 2 px margin, after subtracting the margin's level. The sign of F at the LED is
+ for a camera that sees the LED on in even frames and − for one running a frame late (or early):
:func:`sync_check` compares the cameras.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

__all__ = [
    "LedDetections",
    "LedPosition",
    "SyncReport",
    "band_pass_sum",
    "detect_led",
    "locate_led",
    "sync_check",
]

log = logging.getLogger(__name__)

#: Peak |F| over the robust noise level of F needed to accept a detection.
MIN_SNR = 8.0
#: A second peak (outside the first one's 7×7 neighbourhood) above this fraction of the first
#: makes the detection ambiguous (a reflection, a second light) and it is rejected.
MAX_SECOND_PEAK = 0.5
#: Mean on–off grey-level difference at the peak needed to accept a detection.
MIN_CONTRAST = 10.0
_HALF_WINDOW = 2
_MIN_SPREAD = 0.15  # the two neighbours of the peak in each direction, as a fraction of the peak


@dataclass(frozen=True)
class LedPosition:
    """One position of the LED: its name and the frames it stands still (inclusive)."""

    name: str
    first_frame: int
    last_frame: int


@dataclass(frozen=True, eq=False)
class LedDetections:
    """The LED found in one camera's sequence, one entry per position.

    Attributes
    ----------
    camera : str
        Camera id.
    xy_px : ndarray, shape (N, 2)
        Sub-pixel LED position; nan where it was not seen.
    snr : ndarray, shape (N,)
        Peak |F| over the robust noise level of F.
    sign : ndarray of int, shape (N,)
        Sign of F at the peak (+1 LED on in even frames, −1 in odd frames), 0 where not seen.
    reason : tuple of str
        Why a position was not seen ("" where it was).
    """

    camera: str
    xy_px: NDArray
    snr: NDArray
    sign: NDArray
    reason: tuple[str, ...]

    @property
    def seen(self) -> NDArray:
        """Positions where the LED was found, shape (N,) bool."""
        return np.isfinite(self.xy_px[:, 0])


def band_pass_sum(frames: Iterable[tuple[int, NDArray]]) -> NDArray:
    """F = Σ_t g(t)·(−1)^t of (G.2) over grey images.

    Parameters
    ----------
    frames : iterable of (int, ndarray (H, W) or (H, W, 3))
        Global frame index t and the image; an odd number of frames is cut to an even one
        (dropping the last), so that the static scene cancels exactly.

    Returns
    -------
    ndarray, shape (H, W), float64

    Raises
    ------
    ValueError
        Fewer than two frames (a programming error: the LED flow checks the sequence's length).
    """
    items = list(frames)
    if len(items) % 2:
        items = items[:-1]
    if not items:
        raise ValueError("band_pass_sum needs at least two frames")
    return sum((_signed(t, image) for t, image in items), np.zeros(items[0][1].shape[:2]))


def _signed(t: int, image: NDArray) -> NDArray:
    """The grey image times (−1)^t, float64."""
    g = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY) if image.ndim == 3 else image
    return g.astype(np.float64) if t % 2 == 0 else -g.astype(np.float64)


def locate_led(F: NDArray, n_frames: int | None = None) -> tuple[NDArray, float, int, str]:
    """The LED in a band-pass image: sub-pixel position, SNR, sign and why it was rejected.

    The peak is accepted when it stands out from the noise of F (``MIN_SNR`` times
    max(1.4826·MAD(F), sqrt(n)·1 grey level) — video codecs make F exactly 0 over flat areas, so
    the MAD alone can be 0), when the LED's mean on–off contrast at the peak, |F|/(n/2), is at
    least ``MIN_CONTRAST`` grey levels (codec artefacts of a blinking light elsewhere are a few
    levels), when no second peak of more than ``MAX_SECOND_PEAK`` of it exists, and when it is
    not at the image edge (a spot cut by the edge has a biased centroid).

    Parameters
    ----------
    F : ndarray, shape (H, W)
        Band-pass sum (G.2).
    n_frames : int, optional
        Number of frames summed (for the contrast and the noise floor).

    Returns
    -------
    xy_px : ndarray, shape (2,)
        Position (x right, y down, origin at the top-left pixel centre); nan when rejected.
    snr : float
        Peak |F| over the noise level.
    sign : int
        Sign of F at the peak (0 when rejected).
    reason : str
        "" when accepted, else the reason (too weak, ambiguous, at the edge).
    """
    A = np.abs(F)
    med = float(np.median(F))
    noise = max(1.4826 * float(np.median(np.abs(F - med))), np.sqrt(n_frames) if n_frames else 1e-9)
    iy, ix = np.unravel_index(int(np.argmax(A)), A.shape)
    peak = float(A[iy, ix])
    snr = peak / noise
    nan2 = np.full(2, np.nan)
    if snr < MIN_SNR:
        return nan2, snr, 0, f"too weak (peak {snr:.1f}× noise, need {MIN_SNR:g}×)"
    if n_frames and peak / (n_frames / 2) < MIN_CONTRAST:
        return nan2, snr, 0, (f"too weak (on–off contrast {peak / (n_frames / 2):.1f} grey levels, "
                              f"need {MIN_CONTRAST:g})")  # fmt: skip
    sign = 1 if F[iy, ix] > 0 else -1
    # the spot: the connected pixels of the same sign above half the peak (wide or saturated
    # spots included), with a margin for the centroid
    blob = (sign * F >= 0.5 * peak).astype(np.uint8)
    _, labels = cv2.connectedComponents(blob, connectivity=8)
    spot = labels == labels[iy, ix]
    ys, xs = np.nonzero(spot)
    h = _HALF_WINDOW
    y0, y1, x0, x1 = ys.min() - h, ys.max() + h + 1, xs.min() - h, xs.max() + h + 1
    if y0 < 0 or x0 < 0 or y1 > F.shape[0] or x1 > F.shape[1]:
        return nan2, snr, 0, f"at the image edge ({ix}, {iy})"
    win = sign * F[y0:y1, x0:x1]
    # a light is round: it spreads into the rows above and below as into the columns beside it
    # (a codec's artefact is often one row or one column)
    cy, cx = iy - y0, ix - x0
    vertical, horizontal = win[cy - 1, cx] + win[cy + 1, cx], win[cy, cx - 1] + win[cy, cx + 1]
    if min(vertical, horizontal) < _MIN_SPREAD * peak:
        return nan2, snr, 0, f"not a spot (a line at ({ix}, {iy}): a codec artefact?)"
    around = A.copy()
    around[y0:y1, x0:x1] = 0.0
    second = float(around.max())
    if second > MAX_SECOND_PEAK * peak:
        y2, x2 = np.unravel_index(int(np.argmax(around)), A.shape)
        return nan2, snr, 0, f"ambiguous (a second peak at ({x2}, {y2}) of {second / peak:.0%})"
    ring = np.concatenate([win[0], win[-1], win[1:-1, 0], win[1:-1, -1]])
    w = np.clip(win - np.median(ring), 0.0, None)
    yy, xx = np.mgrid[y0:y1, x0:x1]
    total = float(w.sum())
    xy = np.array([float((w * xx).sum()) / total, float((w * yy).sum()) / total])
    return xy, snr, sign, ""


def detect_led(
    camera: str,
    frames: Iterable[NDArray],
    positions: Sequence[LedPosition],
    progress: Callable[[int], None] | None = None,
) -> LedDetections:
    """Find the LED at each position in one camera's sequence, in one pass over the frames.

    Parameters
    ----------
    camera : str
        Camera id (for messages).
    frames : iterable of ndarray
        The sequence's images in order from frame 0 (RGB or grey, uint8).
    positions : sequence of LedPosition
        Frame ranges; they must not overlap.
    progress : callable, optional
        Called with 1 after every frame.

    Returns
    -------
    LedDetections
    """
    N = len(positions)
    xy = np.full((N, 2), np.nan)
    snr = np.zeros(N)
    sign = np.zeros(N, int)
    reason = ["not in the video"] * N
    owner: dict[int, int] = {}
    for k, pos in enumerate(positions):
        for t in range(pos.first_frame, pos.last_frame + 1):
            owner[t] = k
    last = max((p.last_frame for p in positions), default=-1)
    acc: dict[int, NDArray] = {}
    count: dict[int, int] = {}
    for t, image in enumerate(frames):
        if progress is not None:
            progress(1)
        if t > last:
            break
        i = owner.get(t)
        if i is None:
            continue
        pos = positions[i]
        # an odd-length range drops its last frame, so that the static scene cancels
        if (pos.last_frame - pos.first_frame) % 2 or t != pos.last_frame:
            g = _signed(t, image)
            acc[i] = acc[i] + g if i in acc else g
            count[i] = count.get(i, 0) + 1
        if t == pos.last_frame:
            if count.get(i, 0) >= 2:
                xy[i], snr[i], sign[i], reason[i] = locate_led(acc.pop(i), count[i])
            else:
                reason[i] = "fewer than two frames"
    return LedDetections(camera, xy, snr, sign, tuple(reason))


@dataclass(frozen=True)
class SyncReport:
    """The synchronisation check of app. G: the sign of F per camera.

    Attributes
    ----------
    sign : dict of str to int
        Majority sign of F over the positions each camera sees (+1, −1; 0 when it sees none).
    agreement : dict of str to float
        Fraction of its positions with the majority sign.
    reference : int
        The sign of most cameras (+1: the LED is on in even frames, as specified).
    delayed : tuple of str
        Cameras whose sign differs from the reference: they run one frame late (or early).
    """

    sign: dict[str, int]
    agreement: dict[str, float]
    reference: int
    delayed: tuple[str, ...]


def sync_check(detections: Mapping[str, LedDetections]) -> SyncReport:
    """Compare the sign of F between cameras (app. G): a differing sign is a one-frame offset."""
    sign, agree = {}, {}
    for cam, d in detections.items():
        s = d.sign[d.seen]
        if not s.size:
            sign[cam], agree[cam] = 0, 0.0
            continue
        major = 1 if (s > 0).sum() >= (s < 0).sum() else -1
        sign[cam], agree[cam] = major, float((s == major).mean())
    votes = [s for s in sign.values() if s]
    plus = sum(1 for s in votes if s > 0)
    reference = 1 if plus * 2 >= len(votes) else -1
    delayed = tuple(c for c, s in sign.items() if s and s != reference)
    for cam in delayed:  # gaitfit calibrate warns with the report's wording
        log.debug("%s: the sign of F differs from the other cameras'", cam)
    return SyncReport(sign, agree, reference, delayed)
