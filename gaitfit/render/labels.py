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
from numba import njit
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
    f, px, lz, face_ok = projected_mesh(camera, meshes.vertices, meshes.faces)
    q = np.ascontiguousarray(q, dtype=float)
    label = np.ascontiguousarray(meshes.face_label, dtype=np.int64)
    return _labels_at_kernel(px, lz, f, face_ok, label, q, camera.width, camera.height, NEAR_M)


@njit(cache=True, nogil=True)
def _labels_at_kernel(px, lz, faces, face_ok, face_label, q, width, height, near):  # noqa: D417
    """:func:`shape_labels_at` after the projection, in one compiled pass.

    The nearest pixels of q (:func:`_nearest_pixels`), the box of the projected meshes
    (:func:`_crop_box`), the probed pixels of the box once each, sorted by row and column, and
    :func:`~gaitfit.render.raster.pixel_faces_kernel` on them — the numpy steps they replace, with
    the same arithmetic.
    """
    M = q.shape[0]
    out = np.full(M, -2, np.int64)
    cx = np.zeros(M, np.int64)
    cy = np.zeros(M, np.int64)
    ok = np.zeros(M, np.bool_)
    for i in range(M):
        rx, ry = np.rint(q[i, 0]), np.rint(q[i, 1])  # nan and ±inf fail the range tests
        if rx >= 0.0 and rx < width and ry >= 0.0 and ry < height:
            cx[i], cy[i], ok[i] = int(rx), int(ry), True
            out[i] = -1
    if faces.shape[0] == 0:
        return out
    lo_x, lo_y, hi_x, hi_y = np.inf, np.inf, -np.inf, -np.inf
    for v in range(px.shape[0]):
        if lz[v] > near and np.isfinite(px[v, 0]) and np.isfinite(px[v, 1]):
            lo_x, hi_x = min(lo_x, px[v, 0]), max(hi_x, px[v, 0])
            lo_y, hi_y = min(lo_y, px[v, 1]), max(hi_y, px[v, 1])
    if not lo_x <= hi_x:
        return out
    # clipped far outside the image before the integer cast (|px| > 2⁶³ would overflow it); the
    # box then comes out as _crop_box's Python integers give it
    lo_x, hi_x = min(max(lo_x, -1e15), 1e15), min(max(hi_x, -1e15), 1e15)
    lo_y, hi_y = min(max(lo_y, -1e15), 1e15), min(max(hi_y, -1e15), 1e15)
    x0, y0 = max(int(np.floor(lo_x)) - 2, 0), max(int(np.floor(lo_y)) - 2, 0)
    x1, y1 = min(int(np.ceil(hi_x)) + 3, width), min(int(np.ceil(hi_y)) + 3, height)
    if x1 <= x0 or y1 <= y0:
        return out
    h, w = y1 - y0, x1 - x0
    n = 0
    at = np.empty(M, np.int64)
    key = np.empty(M, np.int64)
    for i in range(M):
        bx, by = cx[i] - x0, cy[i] - y0
        if ok[i] and bx >= 0 and bx < w and by >= 0 and by < h:
            at[n], key[n] = i, by * w + bx
            n += 1
    if n == 0:
        return out
    order = np.argsort(key[:n], kind="mergesort")
    pixels = np.empty(n, np.int64)
    where = np.empty(n, np.int64)
    m = 0
    for j in range(n):
        k = key[order[j]]
        if m == 0 or pixels[m - 1] != k:
            pixels[m] = k
            m += 1
        where[order[j]] = m - 1
    pixels = pixels[:m]
    row_start = np.searchsorted(pixels, np.arange(h + 1) * w)
    box_px = np.empty_like(px)
    for v in range(px.shape[0]):
        box_px[v, 0], box_px[v, 1] = px[v, 0] - x0, px[v, 1] - y0
    index = np.zeros(m, np.int32)
    depth = np.full(m, np.inf, np.float32)
    pixel_faces_kernel(box_px, lz, faces, face_ok, h, w, row_start, pixels % w, index, depth)
    for j in range(n):
        i = index[where[j]]
        out[at[j]] = face_label[i - 1] if i > 0 else -1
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
    r = np.rint(q)  # compared before the cast: nan, ±inf and huge values are outside
    with np.errstate(invalid="ignore"):
        ok = (r[:, 0] >= 0) & (r[:, 0] < iw) & (r[:, 1] >= 0) & (r[:, 1] < ih)
    c = np.where(ok[:, None], r, 0).astype(np.int64)
    out[ok] = -1
    return out, c, ok
