"""The gait phase from the legs' spread in the master camera (Calow 2005, ch. 9.4.3, R9.5 a/b).

Per frame, in the master camera's mask, the spread of every row of the leg region (from 5 to 45 cm
above the floor at the subject's tracked position) — the standard deviation of the row's pixels
about its centroid, the square root of the row variance v(y, t) of (9.4) divided by its mass —
averaged over the rows and converted to metres with the image scale there. This is the legs'
opening: largest at the double supports (about the heel strikes), smallest in single stance. It
runs at *twice* the stride frequency, one cycle per step.

(a) ``band_pass``: a zero-phase FFT band-pass between the slowest and fastest plausible step
frequency, whose maxima (sub-frame, by a parabola) are the key frames with the legs open, which
alternate between the legs. (b) ``gabor_phase``: a complex Gabor filter at the signal's dominant
frequency (9.5–9.8), whose unwrapped phase (9.9, 9.10) divided by 4π counts strides; the
instantaneous frequency gives the cadence. Which leg leads — the half-stride ambiguity — this
signal cannot tell (the near/far-leg test of R7.3/R7.4 can).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gaitfit.camera import Camera

__all__ = ["band_pass", "best_leg_view", "gabor_phase", "key_frames", "leg_spread"]

STEP_HZ = (1.2, 2.6)
"""Plausible step frequencies (Hz): cadence 72–156 steps/min."""


def leg_spread(masks: Iterable[ArrayLike], camera: Camera, path: ArrayLike, low_m: float = 0.05,
               high_m: float = 0.45) -> NDArray:  # fmt: skip
    """The legs' horizontal spread (m) per frame in one camera's masks.

    Parameters
    ----------
    masks : iterable of (H, W) bool, length F
        The camera's foreground masks (a generator will do).
    camera : Camera
    path : array_like, shape (F, 2)
        The subject's floor position per frame (m), e.g. :attr:`HeadTrack.path`.
    low_m, high_m : float
        The leg region: heights above the floor (m).

    Returns
    -------
    ndarray, shape (F,)
        nan where the region is outside the image or empty.
    """
    P = np.asarray(path, dtype=float)
    out = np.full(P.shape[0], np.nan)
    for f, mask in enumerate(masks):
        V = np.asarray(mask, dtype=bool)
        lo, hi = camera.project(np.array([[*P[f], low_m], [*P[f], high_m]]))
        y0, y1 = int(np.floor(min(lo[1], hi[1]))), int(np.ceil(max(lo[1], hi[1])))
        scale = abs(lo[1] - hi[1]) / (high_m - low_m)  # px per m at the subject
        y0, y1 = max(y0, 0), min(y1, V.shape[0] - 1)
        if y1 - y0 < 2 or scale <= 0:
            continue
        rows = V[y0 : y1 + 1]
        m = rows.sum(axis=1)
        ok = m >= 2
        if not ok.any():
            continue
        x = np.arange(V.shape[1], dtype=float)
        s = (rows[ok] * x).sum(axis=1) / m[ok]
        var = (rows[ok] * (x[None, :] - s[:, None]) ** 2).sum(axis=1) / m[ok]
        out[f] = float(np.mean(np.sqrt(var))) / scale
    return out


def _fill(v: NDArray) -> NDArray:
    v = np.asarray(v, dtype=float)
    ok = np.isfinite(v)
    if ok.all() or not ok.any():
        return np.nan_to_num(v)
    idx = np.arange(v.size)
    return np.interp(idx, idx[ok], v[ok])


def band_pass(
    v: ArrayLike, fps: float, band_hz: tuple[float, float] = STEP_HZ, taper_hz: float = 0.3
) -> NDArray:
    """Zero-phase FFT band-pass of a signal (its mean removed; gaps filled linearly first).

    The gain is 1 inside ``band_hz`` and falls to 0 over ``taper_hz`` centred on each edge.
    """
    x = _fill(np.asarray(v, dtype=float))
    x = x - x.mean()
    n = x.size
    pad = int(2 ** np.ceil(np.log2(max(n, 8) * 2)))
    X = np.fft.rfft(np.pad(x, (0, pad - n), mode="reflect" if n > 1 else "constant"))
    f = np.fft.rfftfreq(pad, 1.0 / fps)
    lo, hi = band_hz
    w = np.clip(np.minimum((f - lo) / taper_hz + 0.5, (hi - f) / taper_hz + 0.5), 0.0, 1.0)
    X *= 0.5 - 0.5 * np.cos(np.pi * w)  # raised-cosine edges: less ringing than a brick wall
    return np.fft.irfft(X, pad)[:n]


def key_frames(signal: ArrayLike) -> NDArray:
    """Sub-frame positions of the local maxima of a band-passed signal (parabola through 3 samples)."""
    s = np.asarray(signal, dtype=float)
    i = np.flatnonzero((s[1:-1] > s[:-2]) & (s[1:-1] >= s[2:])) + 1
    a, b, c = s[i - 1], s[i], s[i + 1]
    den = a - 2 * b + c
    with np.errstate(invalid="ignore", divide="ignore"):
        d = np.where(den < 0, 0.5 * (a - c) / den, 0.0)
    return i + np.clip(d, -0.5, 0.5)


def gabor_phase(
    v: ArrayLike, fps: float, band_hz: tuple[float, float] = STEP_HZ, cycles: float = 2.0
) -> tuple[NDArray, float]:
    """Unwrapped phase (rad) of a complex Gabor filter (9.5–9.10) and its centre frequency (Hz).

    The centre frequency is the spectrum's peak within ``band_hz``; the Gaussian envelope has
    σ = ``cycles``/(2 f0) s. For x = cos(2π f0 t) the phase is 2π f0 t: increasing, 0 mod 2π at
    the signal's maxima (the legs open), so θ mod 0.5 = phase/(4π) mod 0.5 up to the offset of the
    legs' widest opening from the heel strike. Within σ/2 of the signal's ends the phase is
    continued along the straight line fitted to the next σ (the reflected padding bends it).

    Raises
    ------
    ValueError
        No frequency of ``band_hz`` below the Nyquist frequency (a frame rate too low for the
        band); :func:`gaitfit.init.auto.automatic_start` raises a MeasurementError with it.
    """
    x = _fill(np.asarray(v, dtype=float))
    x = x - x.mean()
    n = x.size
    pad = int(2 ** np.ceil(np.log2(max(n, 8) * 4)))
    f = np.fft.rfftfreq(pad, 1.0 / fps)
    P = np.abs(np.fft.rfft(x * np.hanning(n), pad))
    band = (f >= band_hz[0]) & (f <= band_hz[1])
    if not band.any():
        raise ValueError(f"no frequency of {band_hz} Hz below the Nyquist frequency {fps / 2} Hz")
    f0 = float(f[band][np.argmax(P[band])])
    sigma = cycles / (2.0 * f0) * fps  # frames
    half = int(np.ceil(3 * sigma))
    t = np.arange(-half, half + 1)
    g = np.exp(-0.5 * (t / sigma) ** 2) * np.exp(2j * np.pi * f0 * t / fps)
    z = np.correlate(np.pad(x, half, mode="reflect"), g, mode="valid")  # Σ x(t + τ)·conj g(τ)
    phase = np.unwrap(np.angle(z))
    # within σ/2 of the ends the reflected padding bends the phase (0.1 cycles at the last frame
    # of a 75-frame trial): continue it there along the straight line of the next σ
    e = int(np.ceil(0.5 * sigma))
    if n >= 2 * e + 2 * max(e, 2):
        t = np.arange(n)
        for ends, fit in ((slice(0, e), slice(e, 3 * e)), (slice(n - e, n), slice(n - 3 * e, n - e))):
            phase[ends] = np.polyval(np.polyfit(t[fit], phase[fit], 1), t[ends])
    return phase, f0


def best_leg_view(spreads: Sequence[ArrayLike]) -> int:
    """The camera whose leg spread (one series per camera, :func:`leg_spread`) varies most.

    The side view sees the legs open and close fully; a view along the walking direction hardly
    at all. The amplitude is the series' standard deviation; a camera with fewer than 4 values
    scores −1.
    """
    score = [float(np.nanstd(v)) if np.isfinite(v).sum() >= 4 else -1.0
             for v in (np.asarray(s, dtype=float) for s in spreads)]  # fmt: skip
    return int(np.argmax(score))
