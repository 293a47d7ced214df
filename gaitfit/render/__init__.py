"""Synthetic images of the body mesh (Calow 2005, ch. 5.3): colour, index and interpolation buffers.

A numba z-buffer rasteriser renders a triangle mesh through a :class:`gaitfit.camera.Camera`
(distortion included) into a :class:`Rendering`; :func:`pixel_points` turns the index and
interpolation buffers into the 3D point of every pixel (5.15, 5.16), :func:`silhouette_contour`
and :func:`occlusion_edges` give the silhouette contour and the self-occlusion boundaries
(ch. 5.3.1, 5.3.2).
"""

from gaitfit.render.render import (
    Rendering,
    face_adjacency,
    index_buffer,
    occlusion_edges,
    pixel_points,
    render,
    silhouette_contour,
)

__all__ = [
    "Rendering",
    "face_adjacency",
    "index_buffer",
    "occlusion_edges",
    "pixel_points",
    "render",
    "silhouette_contour",
]
