"""Shape labels per pixel: the fitting model's meshes rendered into a camera's index buffer (ch. 5.3, R5.5).

:func:`shape_label_image` (and its cropped form :func:`shape_label_crop`, which renders only the
box of the projected meshes) maps the index buffer of :func:`gaitfit.render.render` to the shape of
each face (:class:`gaitfit.shape.fitting_mesh.ShapeMeshes`); :func:`sample_labels` reads the labels
at image points. The contour fit's visibility test and the automatic start's model silhouettes
are built on them.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from gaitfit.camera import Camera
from gaitfit.render import index_buffer
from gaitfit.render.render import NEAR_M, projected_mesh
from gaitfit.shape.fitting_mesh import ShapeMeshes

__all__ = ["sample_labels", "shape_label_crop", "shape_label_image"]


def shape_label_crop(camera: Camera, meshes: ShapeMeshes) -> tuple[NDArray, tuple[int, int]]:
    """:func:`shape_label_image` inside the box of the projected meshes only, and its origin.

    The fitting model covers a small part of the image; rendering only that box
    (:func:`gaitfit.render.index_buffer`) gives the same index buffer there at a fraction of the
    cost. Returns the labels (h, w) and the image position (x0, y0) of their first pixel.
    """
    projected = projected_mesh(camera, meshes.vertices, meshes.faces)
    _, px, lz, _ = projected
    q = px[(lz > NEAR_M) & np.isfinite(px).all(axis=1)]
    if q.size == 0:
        return np.full((0, 0), -1, dtype=np.int64), (0, 0)
    x0, y0 = (max(int(v), 0) for v in np.floor(q.min(axis=0)) - 2)
    x1, y1 = np.ceil(q.max(axis=0)).astype(int) + 3
    x1, y1 = min(int(x1), camera.width), min(int(y1), camera.height)
    if x1 <= x0 or y1 <= y0:
        return np.full((0, 0), -1, dtype=np.int64), (0, 0)
    index = index_buffer(camera, meshes.vertices, meshes.faces, (x0, y0, x1, y1), projected)
    out = np.full(index.shape, -1, dtype=np.int64)
    fg = index > 0
    out[fg] = meshes.face_label[index[fg] - 1]
    return out, (x0, y0)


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
    iw, ih = (W, H) if image is None else image
    out = np.full(q.shape[0], -2, dtype=np.int64)
    ok = np.all(np.isfinite(q), axis=1)
    c = np.rint(np.where(ok[:, None], q, -10)).astype(np.int64)
    ok &= (c[:, 0] >= 0) & (c[:, 0] < iw) & (c[:, 1] >= 0) & (c[:, 1] < ih)
    out[ok] = -1
    cx, cy = c[:, 0] - origin[0], c[:, 1] - origin[1]
    inside = ok & (cx >= 0) & (cx < W) & (cy >= 0) & (cy < H)
    out[inside] = labels[cy[inside], cx[inside]]
    return out
