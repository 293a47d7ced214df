"""The subject's head in one camera's foreground mask (Calow 2005, ch. 9.2, 9.1–9.3).

Per image row y the mass m(y) = Σ_x V(x, y) and centroid s(y) = Σ_x V(x, y)·x / m(y) of the mask V
(9.1, 9.2). Scanning down from the top, the head is the first window of H rows in which at least
90 % of the rows have a mass above a threshold; its coarse position is the mean of the rows'
centroids at the window's middle row. The absence of such a window says the image shows no person.
H is not known in pixels before the subject's size is: it is taken as a fraction of the
silhouette's height in the same image (the head is ≈ 0.12 of the body height from the top of the
head to the chin), and the threshold as a fraction of H (a head is about 0.7 H wide).

Block matching (9.3) follows: the zero-mean normalised cross-correlation of a head template — a
filled ellipse 0.75 H wide and H high above a neck, on an empty surround — with the mask in a
window around it (OpenCV's ``TM_CCOEFF_NORMED`` is exactly 9.3); its peak, interpolated to
sub-pixel by a parabola in x and in y, can replace the coarse position (``refine``), and its
value says how head-like the window is.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["HeadObservation", "coarse_head", "find_head", "head_template", "people_in_mask", "row_profile"]

HEAD_FRACTION = 0.12
"""Head height (top of the head to the chin) as a fraction of the silhouette's height."""
MIN_PERSON_ROWS = 32
"""A silhouette lower than this (px), or than :data:`MIN_PERSON_FRACTION` of the image, is no person."""
MIN_PERSON_FRACTION = 0.08


@dataclass(frozen=True)
class HeadObservation:
    """The head in one image.

    ``present``: a head-like window was found; ``xy`` (2,) the head centre (px, nan when absent);
    ``top`` (2,) the top of the head (px: the silhouette's first row at the head's column);
    ``rows``: the head height H used (px); ``score``: the correlation peak (−1…1; nan without
    refinement).
    """

    present: bool
    xy: NDArray
    top: NDArray
    rows: int
    score: float


_ABSENT = HeadObservation(False, np.full(2, np.nan), np.full(2, np.nan), 0, float("nan"))


def row_profile(mask: ArrayLike) -> tuple[NDArray, NDArray]:
    """Mass m(y) (9.1) and centroid s(y) (9.2) of every row of a mask (H, W); s is nan where m = 0."""
    V = np.asarray(mask, dtype=bool)
    m = V.sum(axis=1).astype(float)
    x = np.arange(V.shape[1], dtype=float)
    with np.errstate(invalid="ignore", divide="ignore"):
        s = (V * x).sum(axis=1) / m
    return m, np.where(m > 0, s, np.nan)


def coarse_head(
    mask: ArrayLike, head_rows: int | None = None, *, fraction: float = 0.9, min_width: float = 0.3
) -> HeadObservation:
    """The first window of ``head_rows`` rows from the top with ≥ ``fraction`` of rows massive enough.

    Parameters
    ----------
    mask : array_like, shape (H, W), bool
        Foreground mask of one camera image.
    head_rows : int, optional
        Head height H in rows; default :data:`HEAD_FRACTION` of the silhouette's height (≥ 4).
    fraction : float
        Share of the window's rows whose mass must exceed the threshold (the source's 90 %).
    min_width : float
        Threshold on m(y) as a fraction of H.

    Returns
    -------
    HeadObservation
        ``score`` nan; absent when no window qualifies, the silhouette is lower than
        :data:`MIN_PERSON_ROWS` px or :data:`MIN_PERSON_FRACTION` of the image, or it touches the
        image's top edge, or the head's rows touch a side edge (the head cut off).
    """
    V = np.asarray(mask, dtype=bool)
    m, s = row_profile(V)
    rows = np.flatnonzero(m > 0)
    if rows.size < 4:
        return _ABSENT
    height = rows[-1] - rows[0] + 1
    if height < max(MIN_PERSON_ROWS, MIN_PERSON_FRACTION * V.shape[0]):  # noise, or a person's edge
        return _ABSENT
    if rows[0] == 0:  # the silhouette reaches the top of the image: the head is cut off
        return _ABSENT
    H = int(head_rows) if head_rows is not None else max(4, int(round(HEAD_FRACTION * height)))
    ok = (m >= min_width * H).astype(int)
    if ok.size < H:
        return _ABSENT
    count = np.convolve(ok, np.ones(H, int), mode="valid")  # count[y0] = rows ok in [y0, y0 + H)
    good = np.flatnonzero(count >= fraction * H)
    if good.size == 0:
        return _ABSENT
    y0 = int(good[0])
    win = slice(y0, y0 + H)
    if V[win, 0].any() or V[win, -1].any():  # the head is cut by a side of the image
        return _ABSENT
    x = float(np.nanmean(np.where(ok[win] > 0, s[win], np.nan)))
    top_y = float(rows[rows <= y0 + H][0]) if np.any(rows <= y0 + H) else float(y0)
    return HeadObservation(True, np.array([x, y0 + 0.5 * (H - 1)]), np.array([x, top_y]), H, float("nan"))


def head_template(head_rows: int) -> NDArray:
    """The generic head template (1.5 H × 2 H, float32).

    Empty (0) with a filled (1) ellipse 0.75 H × H, the head, whose centre is the frame's centre,
    above a neck 0.4 H wide down to the bottom edge: without the neck the mass below the chin
    pulls the match down.
    """
    H = int(head_rows)
    w, h = int(round(1.5 * H)) | 1, (2 * H) | 1
    t = np.zeros((h, w), np.float32)
    cx, cy = w // 2, h // 2
    cv2.rectangle(t, (cx - int(round(0.2 * H)), cy), (cx + int(round(0.2 * H)), h - 1), 1.0, -1)
    cv2.ellipse(t, (cx, cy), (max(1, int(round(0.375 * H))), max(1, H // 2)), 0, 0, 360, 1.0, -1)
    return t


def _parabola(a: float, b: float, c: float) -> float:
    """Offset of the vertex of the parabola through (−1, a), (0, b), (1, c), clipped to ±0.5."""
    den = a - 2 * b + c
    return float(np.clip(0.5 * (a - c) / den, -0.5, 0.5)) if den < 0 else 0.0


def find_head(
    mask: ArrayLike, head_rows: int | None = None, *, refine: bool = False, search: float = 0.5
) -> HeadObservation:
    """:func:`coarse_head` with the correlation (9.3) of :func:`head_template` around it.

    ``score`` is the correlation peak within ±``search``·H px: how head-like the window is. With
    ``refine`` the position moves to the sub-pixel peak (the source's block matching). Measured on
    synthetic trials (60 frames, 4 cameras, 640×480, our segmentation) the coarse position is
    the better one — median 0.3–0.5 px from the projected true head centre against 0.7–2.4 px
    refined, because the correlation is pulled by the neck and by the face's side of the head —
    so it is not the default.
    """
    V = np.asarray(mask, dtype=bool)
    coarse = coarse_head(V, head_rows)
    if not coarse.present:
        return coarse
    H = coarse.rows
    t = head_template(H)
    th, tw = t.shape
    r = max(1, int(round(search * H)))
    cx, cy = (int(round(v)) for v in coarse.xy)
    x0, y0 = cx - tw // 2 - r, cy - th // 2 - r
    pad = th + tw + 2 * r
    padded = np.pad(V.astype(np.float32), pad)  # the template may reach over the image border
    win = padded[y0 + pad : y0 + pad + th + 2 * r, x0 + pad : x0 + pad + tw + 2 * r]
    k = np.nan_to_num(cv2.matchTemplate(win, t, cv2.TM_CCOEFF_NORMED), nan=-1.0)  # (2r+1, 2r+1): 9.3
    j, i = np.unravel_index(int(np.argmax(k)), k.shape)
    score = float(k[j, i])
    if not refine or score <= 0:
        return HeadObservation(True, coarse.xy, coarse.top, H, score)
    dx = _parabola(k[j, i - 1], k[j, i], k[j, i + 1]) if 0 < i < k.shape[1] - 1 else 0.0
    dy = _parabola(k[j - 1, i], k[j, i], k[j + 1, i]) if 0 < j < k.shape[0] - 1 else 0.0
    xy = np.array([x0 + i + dx + tw // 2, y0 + j + dy + th // 2], dtype=float)
    col = int(np.clip(round(xy[0]), 0, V.shape[1] - 1))
    rows = np.flatnonzero(V[:, col])
    top = np.array([xy[0], float(rows[0]) if rows.size else coarse.top[1]])
    return HeadObservation(True, xy, top, H, score)


def people_in_mask(mask: ArrayLike, *, min_height: float = 0.6, min_area: float = 0.3) -> int:
    """How many person-sized blobs a foreground mask holds (before the segmenter keeps one).

    The connected components (8-neighbourhood, after a 3 px opening) as tall as ``min_height``
    and as large as ``min_area`` times the largest one, and themselves at least
    :data:`MIN_PERSON_ROWS` px high, are counted: a second walker is, a detached hand or
    shadow is not.
    """
    V = np.asarray(mask, dtype=bool).view(np.uint8)
    opened = cv2.morphologyEx(V, cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
    n, _, stats, _ = cv2.connectedComponentsWithStats(opened, connectivity=8)
    if n <= 1:
        return 0
    h, a = stats[1:, cv2.CC_STAT_HEIGHT], stats[1:, cv2.CC_STAT_AREA]
    big = int(np.argmax(a))
    tall = max(float(MIN_PERSON_ROWS), float(min_height * h[big]))
    return int(np.sum((h >= tall) & (a >= min_area * a[big])))
