"""Shape labels per pixel: the fitting model's meshes rendered into a camera's index buffer (ch. 5.3, R5.5).

:func:`shape_label_image` (and its cropped form :func:`shape_label_crop`, which renders only the
box of the projected meshes) maps the index buffer of :func:`gaitfit.render.render` to the shape of
each face (:class:`gaitfit.shape.fitting_mesh.ShapeMeshes`); :func:`sample_labels` reads the labels
at image points. The contour fit's visibility test and the automatic start's model silhouettes
are built on them.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from gaitfit.camera import Camera
from gaitfit.render import index_buffer
from gaitfit.render.raster import pixel_faces_kernel
from gaitfit.render.render import NEAR_M, projected_mesh
from gaitfit.shape.fitting_mesh import ShapeMeshes

__all__ = ["sample_labels", "shape_label_crop", "shape_label_image", "shape_labels_at"]


def _crop_box(camera: Camera, projected: tuple[NDArray, ...]) -> tuple[int, int, int, int] | None:
    """The box (x0, y0, x1, y1) of the projected meshes in the image, 2 px around; None if empty."""
    _, px, lz, _ = projected
    use = (lz > NEAR_M) & np.isfinite(px[:, 0]) & np.isfinite(px[:, 1])
    if not use.any():
        return None
    qx, qy = px[use, 0], px[use, 1]  # by column: an axis-0 min of an (n, 2) array costs ~30 µs
    x0, y0 = max(math.floor(qx.min()) - 2, 0), max(math.floor(qy.min()) - 2, 0)
    x1, y1 = min(math.ceil(qx.max()) + 3, camera.width), min(math.ceil(qy.max()) + 3, camera.height)
    if x1 <= x0 or y1 <= y0:
        return None
    return x0, y0, x1, y1


def shape_label_crop(camera: Camera, meshes: ShapeMeshes) -> tuple[NDArray, tuple[int, int]]:
    """:func:`shape_label_image` inside the box of the projected meshes only, and its origin.

    The fitting model covers a small part of the image; rendering only that box
    (:func:`gaitfit.render.index_buffer`) gives the same index buffer there at a fraction of the
    cost. Returns the labels (h, w) and the image position (x0, y0) of their first pixel.
    """
    projected = projected_mesh(camera, meshes.vertices, meshes.faces)
    box = _crop_box(camera, projected)
    if box is None:
        return np.full((0, 0), -1, dtype=np.int64), (0, 0)
    index = index_buffer(camera, meshes.vertices, meshes.faces, box, projected)
    out = np.full(index.shape, -1, dtype=np.int64)
    fg = index > 0
    out[fg] = meshes.face_label[index[fg] - 1]
    return out, box[:2]


def shape_labels_at(camera: Camera, meshes: ShapeMeshes, q: NDArray) -> NDArray:
    """``sample_labels(crop, q, origin, (width, height))`` of :func:`shape_label_crop`, rendered at q only.

    The visibility test of a fit reads the labels at a few hundred pixels of a box of tens of
    thousands: :func:`~gaitfit.render.raster.pixel_faces_kernel` decides those pixels alone, with
    the rasteriser's arithmetic in the same box coordinates, so every label equals the crop's.
    Returns −2 outside the image or for a non-finite point, −1 on background, else the shape.
    """
    projected = projected_mesh(camera, meshes.vertices, meshes.faces)
    box = _crop_box(camera, projected)
    out, c, ok = _nearest_pixels(q, (camera.width, camera.height))
    if box is None or meshes.faces.shape[0] == 0:
        return out
    x0, y0, x1, y1 = box
    h, w = y1 - y0, x1 - x0
    cx, cy = c[:, 0] - x0, c[:, 1] - y0
    inside = ok & (cx >= 0) & (cx < w) & (cy >= 0) & (cy < h)
    if not inside.any():
        return out
    pixels, where = np.unique(cy[inside] * w + cx[inside], return_inverse=True)  # sorted by row, then column
    row_start = np.searchsorted(pixels, np.arange(h + 1) * w)
    f, px, lz, face_ok = projected
    px = np.ascontiguousarray(px - np.array([x0, y0], dtype=float))  # as index_buffer's box
    index = np.zeros(pixels.size, np.int32)
    depth = np.full(pixels.size, np.inf, np.float32)
    pixel_faces_kernel(px, lz, f, face_ok, h, w, row_start, pixels % w, index, depth)
    labels = np.where(index > 0, meshes.face_label[np.maximum(index, 1) - 1], -1)
    out[inside] = labels[where]
    return out


def shape_label_image(camera: Camera, meshes: ShapeMeshes) -> NDArray:
    """Shape label per pixel from the index buffer of the rendered fitting model (ch. 5.3, R5.5).

    Parameters
    ----------
    camera : Camera
    meshes : ShapeMeshes
        From :func:`gaitfit.shape.fitting_mesh.shape_meshes` at the current state.

    Returns
    -------
    ndarray of int64, shape (height, width)
        Index of the visible shape per pixel (:attr:`ShapeMeshes.face_label`), −1 = background.
    """
    crop, (x0, y0) = shape_label_crop(camera, meshes)
    out = np.full((camera.height, camera.width), -1, dtype=np.int64)
    out[y0 : y0 + crop.shape[0], x0 : x0 + crop.shape[1]] = crop
    return out


def sample_labels(
    labels: NDArray, q: NDArray, origin: tuple[int, int] = (0, 0), image: tuple[int, int] | None = None
) -> NDArray:
    """Labels at the nearest pixels of image points q (M, 2); −2 outside the image or non-finite.

    ``labels`` may be a crop whose first pixel is at ``origin`` of an image of size ``image``
    (width, height); pixels of the image outside the crop are background (−1).
    """
    H, W = labels.shape
    out, c, ok = _nearest_pixels(q, (W, H) if image is None else image)
    cx, cy = c[:, 0] - origin[0], c[:, 1] - origin[1]
    inside = ok & (cx >= 0) & (cx < W) & (cy >= 0) & (cy < H)
    out[inside] = labels[cy[inside], cx[inside]]
    return out


def _nearest_pixels(q: NDArray, image: tuple[int, int]) -> tuple[NDArray, NDArray, NDArray]:
    """(labels −2 outside / −1 inside the image, the nearest pixels (M, 2), inside the image)."""
    iw, ih = image
    out = np.full(q.shape[0], -2, dtype=np.int64)
    ok = np.isfinite(q[:, 0]) & np.isfinite(q[:, 1])
    c = np.rint(np.where(ok[:, None], q, -10)).astype(np.int64)
    ok &= (c[:, 0] >= 0) & (c[:, 0] < iw) & (c[:, 1] >= 0) & (c[:, 1] < ih)
    out[ok] = -1
    return out, c, ok
