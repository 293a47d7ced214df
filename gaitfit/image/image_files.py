"""Image files: one frame from a png/jpg file, and a folder of numbered frames (DESIGN §4).

A camera's images may come as an image folder (``video/<id>/000000.png …``, consecutive numeric
file names, png or jpg): :func:`numbered_frames` lists and checks its files, :func:`read_image`
decodes one. Every problem raises :class:`~gaitfit.errors.InputError` with a one-line message
naming the file, the camera and (where it applies) the frame index.
"""

from __future__ import annotations

import contextlib
import os
import re
from collections.abc import Iterator
from pathlib import Path
from typing import cast

import numpy as np
from numpy.typing import NDArray

from gaitfit.errors import InputError

__all__ = ["IMAGE_SUFFIXES", "native_stderr_silenced", "numbered_frames", "read_image"]

#: File name endings of the frames of an image folder (compared case-insensitively).
IMAGE_SUFFIXES: tuple[str, ...] = (".png", ".jpg", ".jpeg")

_NUMBER = re.compile(r"\d+")


def _one_line(exc: BaseException) -> str:
    """The message of an exception on a single line."""
    text = " ".join(str(exc).split())
    return text or type(exc).__name__


@contextlib.contextmanager
def native_stderr_silenced() -> Iterator[int | None]:
    """File descriptor 2 to /dev/null for the block: libpng prints every damaged image's fault there.

    ("libpng error: IDAT: CRC error" before gaitfit's own one-line message.) A few microseconds.
    Yields a descriptor of the real stderr, valid inside the block (None when there is none).
    """
    try:
        saved = os.dup(2)
    except OSError:  # no stderr at all
        yield None
        return
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 2)
        yield saved
    finally:
        os.dup2(saved, 2)
        os.close(saved)
        os.close(devnull)


def read_image(path: str | os.PathLike[str], camera_id: str, index: int | None = None) -> NDArray[np.uint8]:
    """Read one image as RGB uint8 (H, W, 3), or raise InputError naming file, camera (and frame)."""
    import cv2

    path = Path(path)
    where = f"{path} (camera {camera_id})" + ("" if index is None else f": frame {index}")
    try:
        data = np.fromfile(path, dtype=np.uint8)
    except OSError as exc:
        raise InputError(f"{where}: cannot be read ({_one_line(exc)})") from None
    with native_stderr_silenced():
        image = cv2.imdecode(data, cv2.IMREAD_COLOR) if data.size else None
    if image is None:
        raise InputError(f"{where}: not a readable image (corrupt or empty file)")
    # cv2's stubs type every image as an int or float MatLike; a uint8 image converts to uint8
    return cast("NDArray[np.uint8]", cv2.cvtColor(image, cv2.COLOR_BGR2RGB))


def numbered_frames(path: Path, camera_id: str) -> list[Path]:
    """The frame files of an image folder in numeric order (``000000.png``, ``000001.png``, …).

    Raises
    ------
    InputError
        Naming the folder or file and the camera: no png/jpg frames, a name that is not a frame
        number, a number twice, or a gap in the numbering.
    """
    where = f"{path} (camera {camera_id})"
    numbered: dict[int, Path] = {}
    for file in path.iterdir():
        if not file.is_file() or file.suffix.lower() not in IMAGE_SUFFIXES:
            continue
        if not _NUMBER.fullmatch(file.stem):
            raise InputError(
                f"{file} (camera {camera_id}): image name is not a frame number (e.g. 000000.png)"
            )
        number = int(file.stem)
        if number in numbered:
            raise InputError(
                f"{where}: frame number {number} appears twice ({numbered[number].name}, {file.name})"
            )
        numbered[number] = file
    if not numbered:
        raise InputError(f"{where}: image folder holds no {'/'.join(IMAGE_SUFFIXES)} frames")
    numbers = sorted(numbered)
    for previous, number in zip(numbers, numbers[1:], strict=False):
        if number != previous + 1:
            raise InputError(
                f"{where}: frame numbers jump from {numbered[previous].name} to {numbered[number].name} "
                f"(frame {numbers.index(previous) + 1} missing)"
            )
    return [numbered[n] for n in numbers]
