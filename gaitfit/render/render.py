"""Synthetic images of a triangle mesh: colour, silhouette, index and interpolation buffers.

Implements ch. 5.3 of Calow (2005): for every (real) camera a virtual camera with the same
parameters renders the model into an *index buffer* (face id + 1 per pixel, 0 = background) and
an *interpolation buffer* (barycentric weights, from which (5.15), (5.16) give the 3D point of
every pixel); the silhouette and its contour follow from the index buffer (ch. 5.3.1), and
occluding boundaries from the index buffer plus the mesh adjacency matrix (ch. 5.3.2).

Unlike the source (which rendered with OpenGL and no lens distortion) the vertices are
projected with the full camera model, distortion included; each triangle is then filled as a
straight-edged triangle in the distorted image, which is accurate for triangles that are small
in the image (the error is the sagitta of the distorted edge, well below a pixel for edges of a
few tens of pixels under ordinary lens distortion).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike, NDArray

from gaitfit.camera import Camera
from gaitfit.errors import InputError
from gaitfit.render.raster import (
    occlusion_kernel,
    rasterize_kernel,
    shade_kernel,
    vertex_normals_kernel,
)

__all__ = [
    "Rendering",
    "face_adjacency",
    "index_buffer",
    "occlusion_edges",
    "pixel_points",
    "projected_mesh",
    "render",
    "silhouette_contour",
]

# Triangles with a vertex closer to the camera plane than this (l_z, metres) are skipped.
NEAR_M = 1e-3
_DEFAULT_COLOR = (0.8, 0.8, 0.8)


@dataclass(frozen=True, eq=False)
class Rendering:
    """The synthetic image of one camera and its buffers (ch. 5.3); arrays are read-only.

    Parameters
    ----------
    color : ndarray, shape (H, W, 3), uint8
        Shaded image, composited over the background where no triangle is drawn.
    silhouette : ndarray, shape (H, W), bool
        Foreground (``index > 0``).
    index : ndarray, shape (H, W), int32
        Index buffer: face id + 1 of the visible triangle, 0 = background.
    bary : ndarray, shape (H, W, 3), float32
        Interpolation buffer: perspective-correct barycentric weights (r, g, b) of the visible
        triangle's vertices in the order of ``faces`` (sum 1; zeros on background), i.e. the
        normalised colours of (5.15).
    depth : ndarray, shape (H, W), float32
        Camera depth l_z of the visible surface, metres; +inf on background.
    """

    color: NDArray
    silhouette: NDArray
    index: NDArray
    bary: NDArray
    depth: NDArray

    def __post_init__(self) -> None:
        for key in ("color", "silhouette", "index", "bary", "depth"):
            getattr(self, key).setflags(write=False)

    @property
    def shape(self) -> tuple[int, int]:
        """Image size ``(H, W)`` in pixels."""
        return self.index.shape


# ------------------------------------------------------------------------------ validation
def _points(name: str, value: Any, n: int | None = None) -> NDArray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name} must be a numeric array of shape (N, 3): {exc}") from None
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise InputError(f"{name} must have shape (N, 3), got {arr.shape}")
    if n is not None and arr.shape[0] != n:
        raise InputError(f"{name} must have shape ({n}, 3) (one row per vertex), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{name} must be finite")
    return np.ascontiguousarray(arr)


def _faces(value: Any, n_vertices: int) -> NDArray:
    arr = np.asarray(value)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise InputError(f"faces must have shape (F, 3), got {arr.shape}")
    if arr.size and not np.issubdtype(arr.dtype, np.integer):
        raise InputError(f"faces must be an integer array, got dtype {arr.dtype}")
    arr = np.ascontiguousarray(arr, dtype=np.int64)
    if arr.size and (arr.min() < 0 or arr.max() >= n_vertices):
        raise InputError(
            f"faces holds vertex indices in [{arr.min()}, {arr.max()}], outside [0, {n_vertices - 1}]"
        )
    return arr


def _check_rendering(rendering: Any) -> Rendering:
    if not isinstance(rendering, Rendering):
        raise InputError(f"rendering must be a Rendering, got {type(rendering).__name__}")
    return rendering


# --------------------------------------------------------------------------------- helpers
def _max_radius2(distortion: NDArray | None) -> float:
    """Squared normalised radius up to which the radial distortion is monotonic.

    Beyond the first zero of d(r·radial(r))/dr = 1 + 3k1·r² + 5k2·r⁴ + 7k3·r⁶ the polynomial
    folds back and points far outside the field of view would land inside the image.
    """
    if distortion is None:
        return np.inf
    k1, k2, _, _, k3 = distortion
    roots = np.roots([7.0 * k3, 5.0 * k2, 3.0 * k1, 1.0]) if (k1 or k2 or k3) else np.array([])
    real = roots[np.abs(roots.imag) < 1e-12].real
    positive = real[real > 0.0]
    return float(positive.min()) if positive.size else np.inf


def _lambert(normals: NDArray, light: NDArray, ambient: float) -> NDArray:
    return ambient + (1.0 - ambient) * np.clip(normals @ light, 0.0, None)


def _vertex_colours(colors: ArrayLike | None, n_vertices: int) -> NDArray:
    """Vertex colours (V, 3) RGB in [0, 1]; a uniform light grey for None."""
    if colors is None:
        return np.broadcast_to(np.array(_DEFAULT_COLOR), (n_vertices, 3))
    rgb = _points("colors", colors, n_vertices)
    if rgb.size and (rgb.min() < 0.0 or rgb.max() > 1.0):
        raise InputError(f"colors must lie in [0, 1], got [{rgb.min()}, {rgb.max()}]")
    return rgb


def _unit_light(light_dir: ArrayLike) -> NDArray:
    """The direction towards the light (3,), normalised."""
    light = np.asarray(light_dir, dtype=np.float64)
    if light.shape != (3,) or not np.all(np.isfinite(light)) or not np.any(light):
        raise InputError(f"light_dir must be a finite non-zero 3-vector, got {light_dir!r}")
    return light / np.linalg.norm(light)


def _canvas(background: ArrayLike | None, height: int, width: int) -> NDArray:
    """The colour image (H, W, 3) uint8 to draw into: a copy of the background, or black."""
    if background is None:
        return np.zeros((height, width, 3), dtype=np.uint8)
    bg = np.asarray(background)
    if bg.shape != (height, width, 3) or bg.dtype != np.uint8:
        raise InputError(
            f"background must be a uint8 array of shape ({height}, {width}, 3), got {bg.dtype} {bg.shape}"
        )
    return bg.copy()


def _projected(camera: Camera, v: NDArray, f: NDArray) -> tuple[NDArray, NDArray, NDArray]:
    """Image points (V, 2) px and depths l_z (V,) m of the vertices, and which faces (F,) are drawn.

    A face is drawn when all its vertices lie beyond :data:`NEAR_M`, inside the radius where the
    radial distortion is monotonic, and project to finite points.
    """
    l_cam = camera.world_to_camera(v)
    lz = np.ascontiguousarray(l_cam[:, 2])
    px = np.ascontiguousarray(camera.project(v))
    ok_v = lz > NEAR_M
    r2_max = _max_radius2(camera.distortion)
    if np.isfinite(r2_max):
        with np.errstate(divide="ignore", invalid="ignore"):
            r2 = (l_cam[:, 0] ** 2 + l_cam[:, 1] ** 2) / lz**2
        ok_v &= r2 < r2_max
    # column by column: numpy's reductions over an axis of length 2 or 3 cost ~20 µs here
    ok_v &= np.isfinite(px[:, 0]) & np.isfinite(px[:, 1])
    face_ok = ok_v[f[:, 0]] & ok_v[f[:, 1]] & ok_v[f[:, 2]] if f.size else np.zeros(0, dtype=bool)
    return px, lz, face_ok


def _shaded_colours(
    v: NDArray,
    f: NDArray,
    rgb: NDArray,
    light: NDArray,
    ambient: float,
    normals: ArrayLike | None,
    shading: str,
) -> tuple[NDArray, NDArray]:
    """Lambert-shaded colours: per vertex (V, 3) for Gouraud shading, per face (F, 3) for flat.

    The other of the two is empty, shape (0, 3).
    """
    if shading == "gouraud":
        if normals is None:
            nrm = vertex_normals_kernel(v, f)
        else:
            nrm = _points("normals", normals, v.shape[0])
            length = np.linalg.norm(nrm, axis=1, keepdims=True)
            nrm = np.divide(nrm, length, out=np.zeros_like(nrm), where=length > 0)
        return np.ascontiguousarray(rgb * _lambert(nrm, light, ambient)[:, None]), np.zeros((0, 3))
    tri = v[f]
    fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    length = np.linalg.norm(fn, axis=1, keepdims=True)
    fn = np.divide(fn, length, out=np.zeros_like(fn), where=length > 0)
    return np.zeros((0, 3)), np.ascontiguousarray(rgb[f].mean(axis=1) * _lambert(fn, light, ambient)[:, None])


# ------------------------------------------------------------------------------ public API
def render(
    camera: Camera,
    vertices: ArrayLike,
    faces: ArrayLike,
    colors: ArrayLike | None = None,
    *,
    background: ArrayLike | None = None,
    light_dir: ArrayLike = (0.3, -0.5, 0.8),
    ambient: float = 0.35,
    normals: ArrayLike | None = None,
    shading: Literal["gouraud", "flat"] = "gouraud",
) -> Rendering:
    """Render a triangle mesh into the camera's image with a z-buffer (ch. 5.3).

    Every vertex is projected with the full camera model, (5.2), (5.3) and lens distortion;
    each triangle is filled as a straight-edged triangle between its projected vertices (see
    the module notes). A pixel (centre at integer coordinates, origin = centre of the top-left
    pixel) belongs to the nearest triangle containing its centre, the depth being interpolated
    as 1/l_z, so the index, interpolation and depth buffers are perspective-correct.
    Triangles are drawn from both sides (no back-face culling).

    Parameters
    ----------
    camera : Camera
        The virtual camera (same parameters as the real one); its ``width × height`` is the
        image size.
    vertices : array_like, shape (V, 3)
        Vertex positions in world coordinates, metres.
    faces : array_like, shape (F, 3), int
        Vertex indices per triangle, counter-clockwise seen from outside (this orients the
        computed normals outward; it does not affect visibility).
    colors : array_like, shape (V, 3), or None
        Vertex colours (RGB) in [0, 1]; None is a uniform light grey.
    background : array_like, shape (H, W, 3), uint8, or None
        Image to composite the rendering over; None is black.
    light_dir : array_like, shape (3,)
        Direction *towards* a distant light, world coordinates (normalised here).
    ambient : float
        Ambient share in [0, 1]: intensity = ambient + (1 − ambient)·max(0, n·light).
    normals : array_like, shape (V, 3), or None
        Vertex normals, world coordinates (normalised here); None computes area-weighted
        normals from the faces.
    shading : {"gouraud", "flat"}
        Gouraud: Lambert intensity per vertex, colours interpolated perspective-correctly;
        flat: per face, with the face normal and the mean vertex colour.

    Returns
    -------
    Rendering
        Colour image, silhouette, index, interpolation and depth buffers.

    Raises
    ------
    InputError
        (a ValueError) naming the argument, for wrong shapes, dtypes or non-finite values,
        face indices outside ``[0, V)``, colours outside [0, 1], a background of the wrong size.

    Notes
    -----
    Triangles with any vertex at l_z ≤ 1 mm (behind or on the camera plane) are skipped, not
    clipped; so are triangles with a vertex outside the radius where the radial distortion is
    monotonic (a distortion polynomial folds points from far outside the field of view back
    into the image). Triangles reaching the camera plane must therefore be meshed finely
    enough for the loss of one triangle to be acceptable.

    Examples
    --------
    >>> cam = Camera.looking_at("c", [0, -3, 1], [0, 0, 1], 500.0, 64, 48)
    >>> r = render(cam, [[-1, 0, 0], [1, 0, 0], [0, 0, 2]], [[0, 1, 2]])
    >>> r.index.shape, int(r.index.max())
    ((48, 64), 1)
    """
    if not isinstance(camera, Camera):
        raise InputError(f"camera must be a gaitfit.camera.Camera, got {type(camera).__name__}")
    v = _points("vertices", vertices)
    n_vertices = v.shape[0]
    f = _faces(faces, n_vertices)
    rgb = _vertex_colours(colors, n_vertices)
    light = _unit_light(light_dir)
    ambient = float(ambient)
    if not 0.0 <= ambient <= 1.0:
        raise InputError(f"ambient must lie in [0, 1], got {ambient!r}")
    if shading not in ("gouraud", "flat"):
        raise InputError(f"shading must be 'gouraud' or 'flat', got {shading!r}")
    height, width = camera.height, camera.width
    color = _canvas(background, height, width)

    px, lz, face_ok = _projected(camera, v, f)
    index = np.zeros((height, width), dtype=np.int32)
    bary = np.zeros((height, width, 3), dtype=np.float32)
    depth = np.full((height, width), np.inf, dtype=np.float32)
    rasterize_kernel(px, lz, f, face_ok, index, bary, depth)

    vertex_rgb, face_rgb = _shaded_colours(v, f, rgb, light, ambient, normals, shading)
    shade_kernel(index, bary, f, vertex_rgb, face_rgb, shading == "gouraud", color)
    return Rendering(color=color, silhouette=index > 0, index=index, bary=bary, depth=depth)


def projected_mesh(
    camera: Camera, vertices: ArrayLike, faces: ArrayLike
) -> tuple[NDArray, NDArray, NDArray, NDArray]:
    """The mesh as :func:`render` draws it: faces, image points, depths and the faces drawn.

    Returns faces (F, 3) int64, image points (V, 2) px, depths l_z (V,) m and which faces (F,)
    are drawn.

    A face is drawn when all its vertices lie beyond :data:`NEAR_M`, inside the radius where the
    radial distortion is monotonic, and project to finite points (:func:`index_buffer` takes it).

    Raises
    ------
    InputError
        (a ValueError) for wrong shapes or values, as :func:`render`.
    """
    v = _points("vertices", vertices)
    f = _faces(faces, v.shape[0])
    return (f, *_projected(camera, v, f))


def index_buffer(
    camera: Camera,
    vertices: ArrayLike,
    faces: ArrayLike,
    box: tuple[int, int, int, int] | None = None,
    projected: tuple[NDArray, NDArray, NDArray, NDArray] | None = None,
) -> NDArray:
    """The index buffer of :func:`render` alone (no colours): 1 + the face seen at each pixel, 0 = none.

    Parameters
    ----------
    camera : Camera
    vertices : array_like, shape (V, 3)
    faces : array_like, shape (F, 3), int
    box : (x0, y0, x1, y1), optional
        Only the pixels x0 ≤ x < x1, y0 ≤ y < y1 of the image (the same values there as the
        whole image's buffer): a mesh covering a small part of the image costs that part.
    projected : tuple, optional
        :func:`projected_mesh` of these camera, vertices and faces, when the caller has it.

    Returns
    -------
    ndarray of int32, shape (y1 − y0, x1 − x0), or (height, width) without ``box``

    Raises
    ------
    InputError
        (a ValueError) for wrong shapes or values, as :func:`render`.
    """
    f, px, lz, face_ok = projected_mesh(camera, vertices, faces) if projected is None else projected
    x0, y0, x1, y1 = (0, 0, camera.width, camera.height) if box is None else box
    if x0 or y0:
        px = np.ascontiguousarray(px - np.array([x0, y0], dtype=float))
    shape = (max(y1 - y0, 0), max(x1 - x0, 0))
    index = np.zeros(shape, dtype=np.int32)
    bary, depth = np.zeros(shape + (3,), np.float32), np.full(shape, np.inf, np.float32)
    rasterize_kernel(px, lz, f, face_ok, index, bary, depth)
    return index


def pixel_points(rendering: Rendering, vertices: ArrayLike, faces: ArrayLike) -> NDArray:
    """The 3D point of every foreground pixel, (5.15) and (5.16).

    w = r·w₁ + g·w₂ + b·w₃ with the face from the index buffer and the weights (r, g, b) from
    the interpolation buffer (already normalised to sum 1, (5.15)).

    Parameters
    ----------
    rendering : Rendering
        Result of :func:`render` for the same mesh.
    vertices : array_like, shape (V, 3)
        Vertex positions, world coordinates, metres (those that were rendered).
    faces : array_like, shape (F, 3), int
        Vertex indices per triangle.

    Returns
    -------
    ndarray, shape (H, W, 3), float64
        World points, metres; nan on background.

    Raises
    ------
    InputError
        For wrong shapes or an index buffer that refers to faces beyond ``F``.
    """
    r = _check_rendering(rendering)
    v = _points("vertices", vertices)
    f = _faces(faces, v.shape[0])
    if r.index.max(initial=0) > f.shape[0]:
        raise InputError(
            f"faces has {f.shape[0]} rows but rendering.index refers to face {r.index.max() - 1}"
        )
    out = np.full(r.index.shape + (3,), np.nan)
    fg = r.index > 0
    tri = v[f[r.index[fg] - 1]]  # (N, 3 vertices, 3)
    out[fg] = np.einsum("nk,nkd->nd", r.bary[fg].astype(np.float64), tri)
    return out


def silhouette_contour(rendering: Rendering) -> NDArray:
    """Foreground pixels with a background 4-neighbour: the silhouette contour (ch. 5.3.1).

    Parameters
    ----------
    rendering : Rendering
        Result of :func:`render`.

    Returns
    -------
    ndarray, shape (H, W), bool
        The inner contour of the silhouette; the image border does not count as background.
    """
    fg = _check_rendering(rendering).silhouette
    bg_next = np.zeros_like(fg)
    bg_next[:, 1:] |= ~fg[:, :-1]
    bg_next[:, :-1] |= ~fg[:, 1:]
    bg_next[1:, :] |= ~fg[:-1, :]
    bg_next[:-1, :] |= ~fg[1:, :]
    return fg & bg_next


def face_adjacency(faces: ArrayLike, *, rings: int = 1) -> sp.csr_matrix:
    """Adjacency matrix of the triangles of a mesh (ch. 5.3.2).

    The source marks two triangles as neighbours when they share an edge and initialises the
    matrix as the identity; here they are neighbours when they share at least one vertex, which
    also keeps pixels around a vertex of high valence from looking like an occlusion.

    Parameters
    ----------
    faces : array_like, shape (F, 3), int
        Vertex indices per triangle.
    rings : int
        1: faces sharing a vertex; k > 1: faces within k such steps (A^k). Use 2 when many
        triangles are narrower than a pixel (a pixel step can then skip a whole triangle).

    Returns
    -------
    scipy.sparse.csr_matrix, shape (F, F), bool
        Symmetric, with a true diagonal, sorted column indices.

    Raises
    ------
    InputError
        For faces of the wrong shape or dtype, negative indices, or rings < 1.
    """
    arr = np.asarray(faces)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise InputError(f"faces must have shape (F, 3), got {arr.shape}")
    if arr.size and not np.issubdtype(arr.dtype, np.integer):
        raise InputError(f"faces must be an integer array, got dtype {arr.dtype}")
    if arr.size and arr.min() < 0:
        raise InputError(f"faces holds negative vertex indices (min {arr.min()})")
    if isinstance(rings, bool) or int(rings) != rings or rings < 1:
        raise InputError(f"rings must be a positive integer, got {rings!r}")
    n_faces = arr.shape[0]
    n_vertices = int(arr.max()) + 1 if arr.size else 0
    rows = np.repeat(np.arange(n_faces), 3)
    incidence = sp.csr_matrix(
        (np.ones(3 * n_faces, dtype=np.int32), (rows, arr.reshape(-1).astype(np.int64))),
        shape=(n_faces, n_vertices),
    )
    adj = (incidence @ incidence.T).astype(bool).tocsr()
    step = adj
    for _ in range(int(rings) - 1):
        adj = (adj.astype(np.int32) @ step.astype(np.int32)).astype(bool).tocsr()
    adj = (adj + sp.identity(n_faces, dtype=bool, format="csr")).astype(bool).tocsr()
    adj.sort_indices()
    return adj


def occlusion_edges(rendering: Rendering, adjacency: Any, *, min_depth_gap: float = 0.0) -> NDArray:
    """Occluding boundaries from the index buffer and the mesh adjacency (ch. 5.3.2).

    A foreground pixel is marked when one of its 4-neighbours shows a different face that is
    not adjacent in the mesh (a neighbourhood made by the projection, not by the mesh topology:
    a self-occlusion such as one leg in front of the other) and lies farther away. Only the
    nearer, occluding side is marked; the silhouette contour against the background is
    :func:`silhouette_contour`.

    Parameters
    ----------
    rendering : Rendering
        Result of :func:`render`.
    adjacency : scipy.sparse matrix or array_like, shape (F, F), bool
        Face adjacency, e.g. :func:`face_adjacency` of the rendered faces.
    min_depth_gap : float
        The neighbour must be farther by more than this, metres (≥ 0).

    Returns
    -------
    ndarray, shape (H, W), bool
        Occluding-boundary pixels (on the front surface).

    Raises
    ------
    InputError
        If ``adjacency`` is not square or smaller than the faces in the index buffer, or
        ``min_depth_gap`` is negative.
    """
    r = _check_rendering(rendering)
    adj = sp.csr_matrix(adjacency) if not sp.issparse(adjacency) else adjacency.tocsr()
    if adj.ndim != 2 or adj.shape[0] != adj.shape[1]:
        raise InputError(f"adjacency must be a square (F, F) matrix, got shape {adj.shape}")
    n_max = int(r.index.max(initial=0))
    if adj.shape[0] < n_max:
        raise InputError(f"adjacency has {adj.shape[0]} rows but rendering.index refers to face {n_max - 1}")
    gap = float(min_depth_gap)
    if not gap >= 0.0:
        raise InputError(f"min_depth_gap must be non-negative, got {min_depth_gap!r}")
    adj = adj.copy()
    adj.eliminate_zeros()
    out = np.zeros(r.index.shape, dtype=bool)
    occlusion_kernel(
        r.index,
        r.depth,
        adj.indptr.astype(np.int64),
        adj.indices.astype(np.int64),
        gap,
        out,
    )
    return out
