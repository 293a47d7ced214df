"""The overlay images of ``gaitfit analyze``: the fitted model's contours on a few camera images.

``overlays/<cam>_<frame:06d>.png`` in the results folder: model contour points (green) and the
edge points they were matched to (red), so a user sees at a glance whether the fit holds.
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from gaitfit.camera import Camera
from gaitfit.fit.contour_model import FittingModel, model_contours
from gaitfit.fit.contour_settings import ContourFitSettings
from gaitfit.fit.correspondences import correspondences
from gaitfit.io.images import png_bytes
from gaitfit.pipeline.workers import unpack_masks

__all__ = ["contour_overlays", "overlay_png"]


def overlay_png(image: np.ndarray, points: np.ndarray, targets: np.ndarray, min_height: int = 360) -> bytes:
    """Model contour points (green) and matched edge points (red) on the camera image, as PNG.

    The image is cropped to the subject (the box of the points inside the image with a margin of a
    quarter of its size; the whole image when none is) and enlarged by a whole factor to at least
    ``min_height`` px, so the contours stay legible when the subject is small in the picture.
    """
    h, w = image.shape[:2]
    pts = np.concatenate([points.reshape(-1, 2), targets.reshape(-1, 2)])
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    pts = pts[(pts[:, 0] >= 0) & (pts[:, 0] < w) & (pts[:, 1] >= 0) & (pts[:, 1] < h)]  # out of view
    x0, y0, x1, y1 = 0, 0, w, h
    if len(pts):
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        pad = 0.25 * (hi - lo) + 20.0
        x0, y0 = (int(max(0, np.floor(v))) for v in lo - pad)
        x1, y1 = int(min(w, np.ceil(hi[0] + pad[0]))), int(min(h, np.ceil(hi[1] + pad[1])))
    crop = image[y0:y1, x0:x1]
    k = max(1, int(np.ceil(min_height / max(1, crop.shape[0]))))
    out = cv2.resize(crop, (crop.shape[1] * k, crop.shape[0] * k), interpolation=cv2.INTER_LINEAR)
    r = max(1, k)
    for colour, p in (((0, 220, 0), points), ((255, 0, 0), targets)):
        for x, y in np.rint((p.reshape(-1, 2) - (x0, y0) + 0.5) * k - 0.5).astype(int):
            cv2.circle(out, (int(x), int(y)), r, colour, -1)
    return png_bytes(out)


def contour_overlays(
    fitting: FittingModel,
    cameras: Sequence[Camera],
    images: dict[int, dict[str, np.ndarray]],
    packed: list[list[np.ndarray]],
    x: np.ndarray,
    settings: ContourFitSettings,
) -> dict[str, bytes]:
    """Overlay PNGs (file name → bytes) of the frames in ``images`` that were measured (``x`` finite)."""
    shapes = [(cam.height, cam.width) for cam in cameras]
    out: dict[str, bytes] = {}
    for f, frame_images in images.items():
        if not np.all(np.isfinite(x[f])):
            continue
        obs = correspondences(fitting, cameras, unpack_masks(packed[f], shapes), x[f], settings)
        for cam, o in zip(cameras, obs, strict=True):
            cp = model_contours(fitting.model, fitting.cones, cam, x[f], fitting.lengths, settings.n_per_line,
                                templates=fitting.templates)  # fmt: skip
            out[f"{cam.name}_{f:06d}.png"] = overlay_png(frame_images[cam.name], cp.p[cp.valid], o.targets)
    return out
