"""Triangle meshes deformed by the skeleton (ch. 4.4, 4.4.1, (4.30)–(4.32)).

A :class:`SkinnedMesh` stores its vertices w_G in world coordinates for a rest state x_G (the
"Grundstellung" of a body scan). A posed vertex is

    w_t = Σ_b α_b · T_0b(x_t) · T_0b⁻¹(x_G) · w_G,    Σ_b α_b = 1           (4.30)–(4.32)

with at most two bones b per vertex (rigid vertices have α = (1, 0)). The product
T_0b(x_t)·T_0b⁻¹(x_G) is formed once per bone and frame, as the source suggests.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike, NDArray

from gaitfit.body import BodyModel, bone_transforms
from gaitfit.geometry import invert_rigid

__all__ = ["SkinnedMesh", "face_normals", "mesh_edges"]


def _readonly(a: NDArray) -> NDArray:
    a = np.ascontiguousarray(a)
    a.setflags(write=False)
    return a


def mesh_edges(faces: ArrayLike) -> tuple[NDArray, NDArray]:
    """Directed edges of all faces and, per edge, the face it belongs to.

    Parameters
    ----------
    faces : array_like, shape (F, 3), int
        Vertex indices, counter-clockwise seen from outside.

    Returns
    -------
    edges : ndarray, shape (3F, 2)
        (from, to) vertex pairs in face order: edge j of face f is row 3f + j.
    face_of_edge : ndarray, shape (3F,)
    """
    f = np.asarray(faces)
    edges = np.stack([f, np.roll(f, -1, axis=1)], axis=-1).reshape(-1, 2)
    return edges, np.repeat(np.arange(len(f)), 3)


def face_normals(vertices: ArrayLike, faces: ArrayLike, normalise: bool = True) -> NDArray:
    """Face normals (w_1 − w_0) × (w_2 − w_0) (ch. 4.4), shape (..., F, 3).

    Unnormalised, their length is twice the face area (m²).
    """
    v = np.asarray(vertices, dtype=float)
    f = np.asarray(faces)
    n = np.cross(v[..., f[:, 1], :] - v[..., f[:, 0], :], v[..., f[:, 2], :] - v[..., f[:, 0], :])
    if normalise:
        length = np.linalg.norm(n, axis=-1, keepdims=True)
        n = n / np.where(length > 0, length, 1.0)
    return n


@dataclass(frozen=True, eq=False)
class SkinnedMesh:
    """A triangle mesh bound to the bones of a body model (ch. 4.4.1).

    Parameters
    ----------
    vertices : array_like, shape (V, 3)
        Rest vertices w_G (world, m) for the rest state ``rest_state``.
    faces : array_like, shape (F, 3)
        Vertex indices (int32), counter-clockwise seen from outside (outward normals).
    colours : array_like, shape (V, 3)
        Per-vertex RGB in [0, 1] (float32).
    bone_index : array_like, shape (V, 2)
        Two bones per vertex, indices into ``bone_names`` (= ``model.bones``).
    bone_weights : array_like, shape (V, 2)
        Weights α_a, α_b ≥ 0 summing to 1 (4.32).
    bone_names : tuple of str
        Names of the model's bones in ``model.bones`` order.
    rest_state : array_like, shape (n_dof,)
        x_G (m, rad).
    rest_lengths : array_like, shape (n_lengths,)
        Segment lengths (m) of the rest pose.
    regions : tuple of str, optional
        Names of the body regions (``"shoe"``, ``"skin"`` …) that ``vertex_region`` refers to.
    vertex_region : array_like, shape (V,), optional
        Region of every vertex, index into ``regions``.

    Raises
    ------
    ValueError
        On inconsistent shapes, indices out of range, weights that do not sum to 1 or colours
        outside [0, 1].
    """

    vertices: NDArray
    faces: NDArray
    colours: NDArray
    bone_index: NDArray
    bone_weights: NDArray
    bone_names: tuple[str, ...]
    rest_state: NDArray
    rest_lengths: NDArray
    regions: tuple[str, ...] = ()
    vertex_region: NDArray | None = None
    _rest_inverse: NDArray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        v = np.array(self.vertices, dtype=float)
        f = np.array(self.faces, dtype=np.int32)
        c = np.array(self.colours, dtype=np.float32)
        bi = np.array(self.bone_index, dtype=np.int32)
        bw = np.array(self.bone_weights, dtype=float)
        V = len(v)
        if v.ndim != 2 or v.shape[1] != 3:
            raise ValueError(f"vertices must have shape (V, 3), got {v.shape}")
        if f.ndim != 2 or f.shape[1] != 3 or (f.size and (f.min() < 0 or f.max() >= V)):
            raise ValueError(f"faces must have shape (F, 3) with indices < {V}")
        if c.shape != (V, 3) or np.any(c < 0) or np.any(c > 1):
            raise ValueError(f"colours must have shape ({V}, 3) with values in [0, 1]")
        if bi.shape != (V, 2) or bw.shape != (V, 2):
            raise ValueError(f"bone_index and bone_weights must have shape ({V}, 2)")
        if bi.size and (bi.min() < 0 or bi.max() >= len(self.bone_names)):
            raise ValueError("bone_index out of range of bone_names")
        if np.any(bw < 0) or np.max(np.abs(bw.sum(axis=1) - 1.0), initial=0.0) > 1e-9:
            raise ValueError("bone_weights must be non-negative and sum to 1 per vertex (4.32)")
        if self.vertex_region is not None:
            vr = np.array(self.vertex_region, dtype=np.int32)
            if vr.shape != (V,) or (V and (vr.min() < 0 or vr.max() >= len(self.regions))):
                raise ValueError("vertex_region must have shape (V,) with indices into regions")
            object.__setattr__(self, "vertex_region", _readonly(vr))
        for name, arr in (
            ("vertices", v),
            ("faces", f),
            ("colours", c),
            ("bone_index", bi),
            ("bone_weights", bw),
        ):
            object.__setattr__(self, name, _readonly(arr))
        object.__setattr__(self, "bone_names", tuple(self.bone_names))
        object.__setattr__(self, "regions", tuple(self.regions))
        object.__setattr__(self, "rest_state", _readonly(np.array(self.rest_state, dtype=float)))
        object.__setattr__(self, "rest_lengths", _readonly(np.array(self.rest_lengths, dtype=float)))
        object.__setattr__(self, "_rest_inverse", None)

    # ----------------------------------------------------------------- sizes
    @property
    def n_vertices(self) -> int:
        """Number of vertices V."""
        return int(len(self.vertices))

    @property
    def n_faces(self) -> int:
        """Number of triangles F."""
        return int(len(self.faces))

    def _check_model(self, model: BodyModel) -> None:
        names = tuple(b.name for b in model.bones)
        if names != self.bone_names:
            raise ValueError(
                f"model {model.name!r} has bones {names}, the mesh was bound to {self.bone_names}"
            )

    # ------------------------------------------------------------------ pose
    def bone_matrices(self, model: BodyModel, x: ArrayLike, lengths: ArrayLike | None = None) -> NDArray:
        """T_0b(x_t)·T_0b⁻¹(x_G) of every bone, shape (..., B, 4, 4) (4.30).

        Parameters
        ----------
        model : BodyModel
            The model the mesh was bound to.
        x : array_like, shape (..., n_dof)
            States (m, rad); leading axes are frames.
        lengths : array_like, shape (n_lengths,), optional
            Segment lengths of the posed skeleton (m); default the rest lengths.
        """
        self._check_model(model)
        L = self.rest_lengths if lengths is None else np.asarray(lengths, dtype=float)
        inv = self._rest_inverse
        if inv is None:
            rest = bone_transforms(model, self.rest_state, self.rest_lengths)
            inv = np.stack([invert_rigid(rest[b]) for b in self.bone_names])
            object.__setattr__(self, "_rest_inverse", inv)
        T = bone_transforms(model, x, L)
        return np.stack([T[b] for b in self.bone_names], axis=-3) @ inv

    def pose(self, model: BodyModel, x: ArrayLike, lengths: ArrayLike | None = None) -> NDArray:
        """Posed vertices w_t by linear blend skinning (4.30)–(4.32).

        Parameters
        ----------
        model : BodyModel
            The model the mesh was bound to (same bones in the same order).
        x : array_like, shape (..., n_dof)
            States (m, rad); leading axes are frames.
        lengths : array_like, shape (n_lengths,), optional
            Segment lengths (m); default the rest lengths. Other lengths move the bones' origins
            and carry their vertices along rigidly (the surface is not stretched).

        Returns
        -------
        ndarray, shape (..., V, 3)
            World coordinates (m).
        """
        M = self.bone_matrices(model, x, lengths)[..., :3, :]  # (..., B, 3, 4)
        w0, w1 = self.bone_weights[:, 0], self.bone_weights[:, 1]
        A = w0[:, None, None] * M[..., self.bone_index[:, 0], :, :]
        blended = self.bone_weights[:, 1] > 0
        if np.any(blended):
            A = A + w1[:, None, None] * M[..., self.bone_index[:, 1], :, :]
        return np.einsum("...vij,vj->...vi", A[..., :3], self.vertices) + A[..., 3]

    # ------------------------------------------------------------- topology
    def face_adjacency(self) -> sp.csr_matrix:
        """Faces sharing an edge, a symmetric (F, F) boolean CSR matrix.

        Entry (f, g) is True if faces f and g share an edge (both of its vertices). The
        renderer looks for edges between a front- and a back-facing face (occlusion contours,
        ch. 5.3.2).
        """
        edges, face_of = mesh_edges(self.faces)
        key = np.sort(edges, axis=1)
        key = key[:, 0].astype(np.int64) * self.n_vertices + key[:, 1]
        order = np.argsort(key, kind="stable")
        ks, fs = key[order], face_of[order]
        same = ks[1:] == ks[:-1]
        i, j = fs[:-1][same], fs[1:][same]
        F = self.n_faces
        data = np.ones(2 * i.size, dtype=bool)
        A = sp.csr_matrix((data, (np.r_[i, j], np.r_[j, i])), shape=(F, F))
        A.sum_duplicates()
        return A

    def edge_face_counts(self) -> tuple[NDArray, NDArray]:
        """Undirected edges and how many faces use each, and per edge the direction balance.

        Returns
        -------
        edges : ndarray, shape (E, 2)
            Undirected edges (smaller vertex index first).
        counts : ndarray, shape (E, 2)
            Column 0: faces using the edge as (a, b), column 1: as (b, a).
        """
        edges, _ = mesh_edges(self.faces)
        forward = edges[:, 0] < edges[:, 1]
        key = np.sort(edges, axis=1)
        uniq, inverse = np.unique(key, axis=0, return_inverse=True)
        inverse = inverse.reshape(-1)
        counts = np.zeros((len(uniq), 2), dtype=np.int64)
        np.add.at(counts, (inverse, np.where(forward, 0, 1)), 1)
        return uniq, counts

    def is_watertight(self) -> bool:
        """True if every edge belongs to exactly two faces (closed 2-manifold edges)."""
        _, counts = self.edge_face_counts()
        return bool(np.all(counts.sum(axis=1) == 2))

    def is_consistently_oriented(self) -> bool:
        """True if every edge is used once in each direction (neighbouring faces agree)."""
        _, counts = self.edge_face_counts()
        return bool(np.all(counts == 1))

    def signed_volume(self, vertices: ArrayLike | None = None) -> NDArray:
        """Enclosed volume (m³), positive for outward normals, shape (...)."""
        v = self.vertices if vertices is None else np.asarray(vertices, dtype=float)
        f = self.faces
        a, b, c = v[..., f[:, 0], :], v[..., f[:, 1], :], v[..., f[:, 2], :]
        return np.sum(np.einsum("...i,...i->...", a, np.cross(b, c)), axis=-1) / 6.0

    # --------------------------------------------------------------- normals
    def vertex_normals(self, vertices: ArrayLike | None = None) -> NDArray:
        """Area-weighted vertex normals, unit length, shape (..., V, 3).

        Parameters
        ----------
        vertices : array_like, shape (..., V, 3), optional
            Posed vertices (e.g. from :meth:`pose`); default the rest vertices.

        Raises
        ------
        ValueError
            If ``vertices`` is not of shape (..., V, 3) for the mesh's V vertices.
        """
        v = self.vertices if vertices is None else np.asarray(vertices, dtype=float)
        if v.shape[-2:] != (self.n_vertices, 3):
            raise ValueError(f"vertices must have shape (..., {self.n_vertices}, 3), got {v.shape}")
        fn = face_normals(v, self.faces, normalise=False)  # (..., F, 3)
        F = self.n_faces
        inc = sp.csr_matrix(
            (np.ones(3 * F), (self.faces.reshape(-1), np.repeat(np.arange(F), 3))), shape=(self.n_vertices, F)
        )
        batch = fn.shape[:-2]
        flat = np.moveaxis(fn, -2, 0).reshape(F, -1)
        vn = np.asarray(inc @ flat).reshape((self.n_vertices,) + batch + (3,))
        vn = np.moveaxis(vn, 0, -2)
        length = np.linalg.norm(vn, axis=-1, keepdims=True)
        return vn / np.where(length > 0, length, 1.0)
