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
    "pixel_faces_kernel",
    "rasterize_kernel",
    "shade_kernel",
    "vertex_normals_kernel",
]


@njit(cache=True, nogil=True)
def _is_top_left(x0: float, y0: float, x1: float, y1: float) -> bool:
    # For a triangle that is clockwise on screen (y down), edge 0→1 is a top edge when it is
    # horizontal and runs to the right, a left edge when it runs upwards.
    return (y0 == y1 and x1 > x0) or (y1 < y0)


@njit(cache=True, nogil=True, inline="always")
def _face_setup(px, lz, faces, f, height, width):  # noqa: D417
    """Screen set-up of face f: the triangle made clockwise, its clipped box, edge flags, 1/l_z.

    Returns (drawn, sb, sc, x_lo, x_hi, y_lo, y_hi, ax, ay, bx, by, cx, cy, tl_a, tl_b, tl_c,
    inv_area, iza, izb, izc); ``drawn`` is False for a degenerate face or one outside the image.
    Vertices b and c are swapped for a counter-clockwise face; sb, sc are the buffer slots of
    their weights, so that the weights keep the order of ``faces`` (no back-face culling).
    """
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
    sb = 1
    sc = 2
    drawn = area != 0.0 and math.isfinite(area)
    if area < 0.0:
        ib, ic = ic, ib
        bx, cx = cx, bx
        by, cy = cy, by
        sb = 2
        sc = 1
        area = -area
    x_lo = 0
    x_hi = -1
    y_lo = 0
    y_hi = -1
    if drawn:
        x_lo = max(0, int(math.ceil(min(ax, bx, cx))))
        x_hi = min(width - 1, int(math.floor(max(ax, bx, cx))))
        y_lo = max(0, int(math.ceil(min(ay, by, cy))))
        y_hi = min(height - 1, int(math.floor(max(ay, by, cy))))
        drawn = x_lo <= x_hi and y_lo <= y_hi
    tl_a = _is_top_left(bx, by, cx, cy)  # edge b→c, opposite a
    tl_b = _is_top_left(cx, cy, ax, ay)  # edge c→a, opposite b
    tl_c = _is_top_left(ax, ay, bx, by)  # edge a→b, opposite c
    inv_area = 1.0 / area if drawn else 0.0
    iza = 1.0 / lz[ia] if drawn else 0.0
    izb = 1.0 / lz[ib] if drawn else 0.0
    izc = 1.0 / lz[ic] if drawn else 0.0
    return (
        drawn, sb, sc, x_lo, x_hi, y_lo, y_hi,
        ax, ay, bx, by, cx, cy, tl_a, tl_b, tl_c, inv_area, iza, izb, izc,
    )  # fmt: skip


@njit(cache=True, nogil=True, inline="always")
def _pixel_weights(fx, fy, ax, ay, bx, by, cx, cy, tl_a, tl_b, tl_c, inv_area, iza, izb, izc):  # noqa: D417
    """(inside, p_a, p_b, p_c, l_z) at the pixel centre (fx, fy): edge functions, fill rule, depth.

    p_i = λ_i/l_z,i with the screen-space weights λ_i (edge function / doubled area) and
    l_z = 1/Σp_i (see :func:`rasterize_kernel`); all zero when the centre is outside.
    """
    wa = (cx - bx) * (fy - by) - (cy - by) * (fx - bx)
    if wa < 0.0 or (wa == 0.0 and not tl_a):
        return False, 0.0, 0.0, 0.0, 0.0
    wb = (ax - cx) * (fy - cy) - (ay - cy) * (fx - cx)
    if wb < 0.0 or (wb == 0.0 and not tl_b):
        return False, 0.0, 0.0, 0.0, 0.0
    wc = (bx - ax) * (fy - ay) - (by - ay) * (fx - ax)
    if wc < 0.0 or (wc == 0.0 and not tl_c):
        return False, 0.0, 0.0, 0.0, 0.0
    pa = wa * inv_area * iza
    pb = wb * inv_area * izb
    pc = wc * inv_area * izc
    return True, pa, pb, pc, 1.0 / (pa + pb + pc)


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
        (drawn, sb, sc, x_lo, x_hi, y_lo, y_hi,
         ax, ay, bx, by, cx, cy, tl_a, tl_b, tl_c, inv_area, iza, izb, izc) = _face_setup(
            px, lz, faces, f, height, width
        )  # fmt: skip
        if not drawn:
            continue
        for y in range(y_lo, y_hi + 1):
            fy = float(y)
            for x in range(x_lo, x_hi + 1):
                inside, pa, pb, pc, z = _pixel_weights(
                    float(x), fy, ax, ay, bx, by, cx, cy, tl_a, tl_b, tl_c, inv_area, iza, izb, izc
                )
                if inside and z < depth[y, x]:
                    depth[y, x] = z
                    index[y, x] = f + 1
                    bary[y, x, 0] = pa * z
                    bary[y, x, sb] = pb * z
                    bary[y, x, sc] = pc * z


@njit(cache=True, nogil=True)
def pixel_faces_kernel(px, lz, faces, face_ok, height, width, row_start, qx, index, depth):  # noqa: D417
    """:func:`rasterize_kernel`'s index buffer at a few pixels only: the face seen at each.

    Parameters
    ----------
    px, lz, faces, face_ok
        As :func:`rasterize_kernel`.
    height, width : int
        Size of the buffer the pixels lie in.
    row_start : ndarray, shape (height + 1,), int64
        The pixels of row y are ``row_start[y] ≤ j < row_start[y + 1]``.
    qx : ndarray, shape (Q,), int64
        Column of each pixel, increasing within a row, no pixel twice.
    index : ndarray, shape (Q,), int32
        Initialised to 0; receives face id + 1, as the index buffer at that pixel.
    depth : ndarray, shape (Q,), float32
        Initialised to +inf.

    Notes
    -----
    The same face set-up, fill rule, depth arithmetic and float32 depth test as
    :func:`rasterize_kernel`, so each value equals the full buffer's at that pixel; the cost is
    per face and row of its box, not per pixel of the box.
    """
    for f in range(faces.shape[0]):
        if not face_ok[f]:
            continue
        (drawn, _, _, x_lo, x_hi, y_lo, y_hi,
         ax, ay, bx, by, cx, cy, tl_a, tl_b, tl_c, inv_area, iza, izb, izc) = _face_setup(
            px, lz, faces, f, height, width
        )  # fmt: skip
        if not drawn:
            continue
        for y in range(y_lo, y_hi + 1):
            fy = float(y)
            for j in range(row_start[y], row_start[y + 1]):
                x = qx[j]
                if x < x_lo:
                    continue
                if x > x_hi:
                    break
                inside, _, _, _, z = _pixel_weights(
                    float(x), fy, ax, ay, bx, by, cx, cy, tl_a, tl_b, tl_c, inv_area, iza, izb, izc
                )
                if inside and z < depth[j]:
                    depth[j] = z
                    index[j] = f + 1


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
