"""Image files gaitfit writes (masks, backgrounds, previews, overlays)."""

from __future__ import annotations

import cv2
from numpy.typing import NDArray

__all__ = ["png_bytes"]


def png_bytes(image: NDArray) -> bytes:
    """PNG encoding of an RGB (H, W, 3) or grey (H, W) uint8 image."""
    ok, buf = cv2.imencode(".png", cv2.cvtColor(image, cv2.COLOR_RGB2BGR) if image.ndim == 3 else image)
    if not ok:
        raise RuntimeError("PNG encoding failed")
    return buf.tobytes()
