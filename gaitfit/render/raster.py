"""Numba kernels of the software rasteriser (private; use :mod:`gaitfit.render.render`).

All kernels take contiguous arrays of fixed dtypes (float64 coordinates, int64 faces, int32 index
buffer, float32 depth and barycentric buffers) so that each compiles once and is cached on disk
(``cache=True``).

Pixel centres sit at integer coordinates (origin = centre of the top-left pixel, x right, y down).
A pixel belongs to a triangle when its centre lies inside it; a centre exactly on an edge belongs
to the triangle only if that edge is a *top* or *left* edge (the Direct3D/OpenGL fill rule), so
two triangles sharing an edge never both claim, nor both miss, a pixel on it.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = [
    "occlusion_kernel",
    "rasterize_kernel",
    "shade_kernel",
    "vertex_normals_kernel",
]


@njit(cache=True, nogil=True)
def _is_top_left(x0: float, y0: float, x1: float, y1: float) -> bool:
    # For a triangle that is clockwise on screen (y down), edge 0→1 is a top edge when it is
    # horizontal and runs to the right, a left edge when it runs upwards.
    return (y0 == y1 and x1 > x0) or (y1 < y0)


@njit(cache=True, nogil=True)
def rasterize_kernel(px, lz, faces, face_ok, index, bary, depth):  # noqa: D417
    """Z-buffer rasterisation of triangles with perspective-correct barycentric weights.

    Parameters
    ----------
    px : ndarray, shape (V, 2), float64
        Image coordinates of the vertices, px.
    lz : ndarray, shape (V,), float64
        Camera depth l_z of the vertices, metres (> 0 for every vertex of an enabled face).
    faces : ndarray, shape (F, 3), int64
        Vertex indices.
    face_ok : ndarray, shape (F,), bool
        Faces to draw.
    index : ndarray, shape (H, W), int32
        Index buffer, initialised to 0; receives face id + 1.
    bary : ndarray, shape (H, W, 3), float32
        Interpolation buffer; receives the perspective-correct weights of the face's vertices
        in the order of ``faces``.
    depth : ndarray, shape (H, W), float32
        Depth buffer l_z, initialised to +inf.

    Notes
    -----
    With screen-space weights λ_i (edge functions divided by the doubled area) the depth is
    1/l_z = Σ λ_i/l_z,i and the perspective-correct weights are b_i = (λ_i/l_z,i)·l_z, exact for
    a pinhole camera.
    """
    height, width = index.shape
    for f in range(faces.shape[0]):
        if not face_ok[f]:
            continue
        ia = faces[f, 0]
        ib = faces[f, 1]
        ic = faces[f, 2]
        ax = px[ia, 0]
        ay = px[ia, 1]
        bx = px[ib, 0]
        by = px[ib, 1]
        cx = px[ic, 0]
        cy = px[ic, 1]
        area = (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)
        if not (area != 0.0 and math.isfinite(area)):
            continue
        # Orient every triangle clockwise on screen; remember which buffer slot each vertex
        # feeds so that the weights keep the order of ``faces`` (no back-face culling).
        sb = 1
        sc = 2
        if area < 0.0:
            ib, ic = ic, ib
            bx, cx = cx, bx
            by, cy = cy, by
            sb = 2
            sc = 1
            area = -area
        x_lo = max(0, int(math.ceil(min(ax, bx, cx))))
        x_hi = min(width - 1, int(math.floor(max(ax, bx, cx))))
        y_lo = max(0, int(math.ceil(min(ay, by, cy))))
        y_hi = min(height - 1, int(math.floor(max(ay, by, cy))))
        if x_lo > x_hi or y_lo > y_hi:
            continue
        tl_a = _is_top_left(bx, by, cx, cy)  # edge b→c, opposite a
        tl_b = _is_top_left(cx, cy, ax, ay)  # edge c→a, opposite b
        tl_c = _is_top_left(ax, ay, bx, by)  # edge a→b, opposite c
        inv_area = 1.0 / area
        iza = 1.0 / lz[ia]
        izb = 1.0 / lz[ib]
        izc = 1.0 / lz[ic]
        for y in range(y_lo, y_hi + 1):
            fy = float(y)
            for x in range(x_lo, x_hi + 1):
                fx = float(x)
                wa = (cx - bx) * (fy - by) - (cy - by) * (fx - bx)
                if wa < 0.0 or (wa == 0.0 and not tl_a):
                    continue
                wb = (ax - cx) * (fy - cy) - (ay - cy) * (fx - cx)
                if wb < 0.0 or (wb == 0.0 and not tl_b):
                    continue
                wc = (bx - ax) * (fy - ay) - (by - ay) * (fx - ax)
                if wc < 0.0 or (wc == 0.0 and not tl_c):
                    continue
                pa = wa * inv_area * iza
                pb = wb * inv_area * izb
                pc = wc * inv_area * izc
                inv_z = pa + pb + pc
                z = 1.0 / inv_z
                if z < depth[y, x]:
                    depth[y, x] = z
                    index[y, x] = f + 1
                    bary[y, x, 0] = pa * z
                    bary[y, x, sb] = pb * z
                    bary[y, x, sc] = pc * z


@njit(cache=True, nogil=True)
def vertex_normals_kernel(vertices, faces):  # noqa: D417
    """Area-weighted vertex normals (unit length; zero for unused vertices).

    Parameters
    ----------
    vertices : ndarray, shape (V, 3), float64
        Vertex positions, metres.
    faces : ndarray, shape (F, 3), int64
        Vertex indices, counter-clockwise seen from outside.

    Returns
    -------
    ndarray, shape (V, 3), float64
        Sum of the incident faces' cross products (twice their area times their normal),
        normalised.
    """
    n = np.zeros((vertices.shape[0], 3))
    for f in range(faces.shape[0]):
        i0 = faces[f, 0]
        i1 = faces[f, 1]
        i2 = faces[f, 2]
        e1x = vertices[i1, 0] - vertices[i0, 0]
        e1y = vertices[i1, 1] - vertices[i0, 1]
        e1z = vertices[i1, 2] - vertices[i0, 2]
        e2x = vertices[i2, 0] - vertices[i0, 0]
        e2y = vertices[i2, 1] - vertices[i0, 1]
        e2z = vertices[i2, 2] - vertices[i0, 2]
        nx = e1y * e2z - e1z * e2y
        ny = e1z * e2x - e1x * e2z
        nz = e1x * e2y - e1y * e2x
        for i in (i0, i1, i2):
            n[i, 0] += nx
            n[i, 1] += ny
            n[i, 2] += nz
    for i in range(n.shape[0]):
        norm = math.sqrt(n[i, 0] ** 2 + n[i, 1] ** 2 + n[i, 2] ** 2)
        if norm > 0.0:
            n[i, 0] /= norm
            n[i, 1] /= norm
            n[i, 2] /= norm
    return n


@njit(cache=True, nogil=True)
def shade_kernel(index, bary, faces, vertex_rgb, face_rgb, gouraud, color):  # noqa: D417
    """Write the shaded colour of every foreground pixel into ``color``.

    Parameters
    ----------
    index : ndarray, shape (H, W), int32
        Index buffer (face id + 1, 0 = background).
    bary : ndarray, shape (H, W, 3), float32
        Interpolation buffer.
    faces : ndarray, shape (F, 3), int64
        Vertex indices.
    vertex_rgb : ndarray, shape (V, 3), float64
        Shaded vertex colours in [0, 1] (Gouraud).
    face_rgb : ndarray, shape (F, 3), float64
        Shaded face colours in [0, 1] (flat).
    gouraud : bool
        Interpolate ``vertex_rgb`` with the weights (True) or use ``face_rgb`` (False).
    color : ndarray, shape (H, W, 3), uint8
        Image, holding the background; foreground pixels are overwritten.
    """
    height, width = index.shape
    for y in range(height):
        for x in range(width):
            f = index[y, x] - 1
            if f < 0:
                continue
            for k in range(3):
                if gouraud:
                    v = (
                        bary[y, x, 0] * vertex_rgb[faces[f, 0], k]
                        + bary[y, x, 1] * vertex_rgb[faces[f, 1], k]
                        + bary[y, x, 2] * vertex_rgb[faces[f, 2], k]
                    )
                else:
                    v = face_rgb[f, k]
                v = v * 255.0 + 0.5
                if v < 0.0:
                    v = 0.0
                elif v > 255.0:
                    v = 255.0
                color[y, x, k] = np.uint8(v)


@njit(cache=True, nogil=True)
def _adjacent(indptr, indices, f, g) -> bool:
    for k in range(indptr[f], indptr[f + 1]):
        if indices[k] == g:
            return True
    return False


@njit(cache=True, nogil=True)
def occlusion_kernel(index, depth, indptr, indices, min_gap, out):  # noqa: D417
    """Mark pixels next to a farther pixel of a non-adjacent face (ch. 5.3.2).

    Parameters
    ----------
    index : ndarray, shape (H, W), int32
        Index buffer (face id + 1, 0 = background).
    depth : ndarray, shape (H, W), float32
        Depth buffer l_z, metres.
    indptr, indices : ndarray, int64
        CSR structure of the face adjacency matrix (F, F).
    min_gap : float
        The neighbour must be farther by more than this, metres.
    out : ndarray, shape (H, W), bool
        Initialised to False; receives the marks.
    """
    height, width = index.shape
    for y in range(height):
        for x in range(width):
            f = index[y, x] - 1
            if f < 0:
                continue
            zf = depth[y, x]
            for d in range(4):
                if d == 0:
                    qy = y
                    qx = x - 1
                elif d == 1:
                    qy = y
                    qx = x + 1
                elif d == 2:
                    qy = y - 1
                    qx = x
                else:
                    qy = y + 1
                    qx = x
                if qx < 0 or qx >= width or qy < 0 or qy >= height:
                    continue
                g = index[qy, qx] - 1
                if g < 0 or g == f:
                    continue
                if depth[qy, qx] - zf > min_gap and not _adjacent(indptr, indices, f, g):
                    out[y, x] = True
                    break
