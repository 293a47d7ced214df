"""Silhouettes given instead of segmented (MaskFolder, ``analyze --masks``): reading and bad input."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from gaitfit.camera import Camera
from gaitfit.errors import InputError
from gaitfit.image.masks import MaskFolder

CAMS = [Camera.looking_at(n, [0.0, -4.0, 1.0], [0.0, 0.0, 1.0], 500.0, 64, 48) for n in ("a", "b")]


def _write(root, n=3, size=(48, 64)):
    for cam in CAMS:
        (root / cam.name).mkdir(parents=True, exist_ok=True)
        for f in range(n):
            m = np.zeros(size, np.uint8)
            m[10 + f : 30, 20:40] = 255
            cv2.imwrite(str(root / cam.name / f"{f:06d}.png"), m)


def test_masks_are_read_as_the_non_zero_pixels(tmp_path):
    _write(tmp_path)
    masks = MaskFolder(tmp_path, CAMS, 3)
    m = masks.mask(2, 1)
    assert m.dtype == bool and m.shape == (48, 64)
    expected = np.zeros((48, 64), bool)
    expected[12:30, 20:40] = True
    np.testing.assert_array_equal(m, expected)


def test_a_missing_folder_camera_or_frame_is_named(tmp_path):
    with pytest.raises(InputError, match=r"nowhere: --masks: no such folder"):
        MaskFolder(tmp_path / "nowhere", CAMS, 3)
    _write(tmp_path)
    with pytest.raises(InputError, match=r"/b/000003\.png: --masks: missing \(2 of 5 frames of camera b"):
        (tmp_path / "a" / "000003.png").write_bytes((tmp_path / "a" / "000000.png").read_bytes())
        (tmp_path / "a" / "000004.png").write_bytes((tmp_path / "a" / "000000.png").read_bytes())
        MaskFolder(tmp_path, CAMS, 5)
    (tmp_path / "b").rename(tmp_path / "c")
    with pytest.raises(InputError, match=r"/b: --masks: no folder for camera b"):
        MaskFolder(tmp_path, CAMS, 3)


def test_a_mask_of_another_size_is_refused(tmp_path):
    _write(tmp_path)
    cv2.imwrite(str(tmp_path / "a" / "000001.png"), np.zeros((24, 32), np.uint8))
    masks = MaskFolder(tmp_path, CAMS, 3)
    with pytest.raises(InputError, match=r"a/000001\.png: --masks: 32×24 px, but camera a is 64×48 px"):
        masks.mask(1, 0)
