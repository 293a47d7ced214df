"""Videos of a trial (``video/<id>.mp4``, DESIGN §4): writing with PyAV (H.264), reading back.

A video is written to a temporary file next to its destination and renamed when complete, so a
failed synthesis never leaves a truncated video under the final name. :class:`ImageFolderWriter`
writes the same frames losslessly as an image folder (``video/<id>/000000.png …``).

Reproducibility: x264 encodes one frame at a time here (``threads=1``). With its default of one
thread per core and a half, the bytes — and the decoded pixels — depend on the machine's number of
cores (measured: 1, 2 and 3+ threads give three different encodings of the same frames), so the
same synthetic trial would differ between a laptop and CI. With one thread the output depends only
on the frames and on the libx264 build PyAV ships; image folders depend on neither.

On a CPU with AVX-512, x264's AVX-512 code (in the libx264 of PyAV's wheels, core 165) reads a
value from the stack that it never set (valgrind: "use of uninitialised value … created by a stack
allocation" in ``x264_encoder_encode``). The bytes of a video then depended on what the process had
done before: two syntheses of the UU rig (644 × 486) gave different videos from byte-identical
frames. x264 is given this machine's CPU features without AVX-512 (:func:`x264_options`): the
videos are reproducible, and those of a machine without AVX-512. Its AVX2 routines do not always
give the AVX-512 ones' bits: the default rig's mean-gait trial was byte for byte the same, its
trial from ``test_small.c3d`` was not (joint-angle RMSE within 0.03° of before).
"""

from __future__ import annotations

import ctypes
import functools
import logging
import os
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Self

import numpy as np
from numpy.typing import NDArray

from gaitfit.errors import InputError

__all__ = ["ImageFolderWriter", "VideoInfo", "VideoWriter", "read_frames", "video_info", "x264_options"]

log = logging.getLogger(__name__)


class _CpuName(ctypes.Structure):
    """An entry of x264's ``x264_cpu_names`` table (x264.h): a feature's name and its flags."""

    _fields_ = [("name", ctypes.c_char_p), ("flags", ctypes.c_uint32)]


@functools.cache
def x264_options() -> dict[str, str]:
    """x264's options for this machine: its CPU features without AVX-512 (module docstring).

    ``{"x264-params": "asm=N"}``, N the flags x264 detects with the AVX-512 one cleared, where the
    CPU has AVX-512; ``{}`` where it has not, or where PyAV's libx264 cannot be found or asked (a
    PyAV built against another FFmpeg): x264 then chooses as it does by itself.
    """
    import av

    root = Path(av.__file__).resolve().parent
    found = [p for d in (root.parent / "av.libs", root / ".dylibs") for p in sorted(d.glob("libx264*"))]
    if not found:
        return {}
    try:
        lib = ctypes.CDLL(str(found[0]))
        lib.x264_cpu_detect.restype = ctypes.c_uint32
        names: dict[str, int] = {}
        for entry in (_CpuName * 64).in_dll(lib, "x264_cpu_names"):
            if not entry.name:
                break
            names[entry.name.decode()] = int(entry.flags)
        avx512 = names["AVX512"] & ~names["AVX2"]
        detected = int(lib.x264_cpu_detect())
    except (OSError, AttributeError, KeyError, ValueError) as exc:
        log.debug("x264's CPU features not read from %s (%s): x264 chooses them", found[0], exc)
        return {}
    if not avx512 or not detected & avx512:
        return {}
    return {"x264-params": f"asm={detected & ~avx512}"}


class _FrameWriter:
    """A context manager that closes (publishes) on success and aborts (deletes) on an error."""

    def close(self) -> Path:  # pragma: no cover - overridden
        raise NotImplementedError

    def abort(self) -> None:  # pragma: no cover - overridden
        raise NotImplementedError

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


class VideoWriter(_FrameWriter):
    """Write RGB frames (H, W, 3) uint8 to an H.264 ``.mp4`` at a fixed frame rate.

    Parameters
    ----------
    path : str or Path
        Destination; written as ``<path>.part`` and renamed on :meth:`close`.
    fps : float
        Frame rate (Hz); stored as a rational so 50, 60 or 29.97 survive.
    width, height : int
        Frame size in pixels (even numbers, as yuv420p needs).
    crf : int
        x264 constant rate factor: 0 lossless, 18–23 visually good, higher = more compression.

    Raises
    ------
    InputError
        If the width or height is odd (a rig file's camera can be), naming the video.

    Examples
    --------
    >>> with VideoWriter("cam0.mp4", 50, 640, 480) as w:  # doctest: +SKIP
    ...     w.write(frame)
    """

    def __init__(self, path: str | Path, fps: float, width: int, height: int, crf: int = 20) -> None:
        from fractions import Fraction

        import av

        if width % 2 or height % 2:
            raise InputError(
                f"{path}: width and height must be even for H.264 (yuv420p), got {width}×{height}"
            )
        self.path = Path(path)
        self._part = self.path.with_name(self.path.name + ".part")
        self._container = av.open(str(self._part), mode="w", format="mp4")
        self._stream = self._container.add_stream("libx264", rate=Fraction(fps).limit_denominator(1001))
        self._stream.width, self._stream.height = width, height
        self._stream.pix_fmt = "yuv420p"
        # one thread and no AVX-512: else x264's output depends on the machine (module docstring)
        self._stream.options = {"crf": str(crf), "preset": "veryfast", "threads": "1", **x264_options()}
        self._shape = (height, width, 3)
        self.frames = 0

    def write(self, frame: NDArray) -> None:
        """Append one RGB frame, shape (height, width, 3), uint8.

        Raises
        ------
        ValueError
            If the frame is not uint8 of the writer's shape (height, width, 3).
        """
        import av

        if frame.shape != self._shape or frame.dtype != np.uint8:
            raise ValueError(f"frame must be uint8 of shape {self._shape}, got {frame.dtype} {frame.shape}")
        for packet in self._stream.encode(
            av.VideoFrame.from_ndarray(np.ascontiguousarray(frame), format="rgb24")
        ):
            self._container.mux(packet)
        self.frames += 1

    def close(self) -> Path:
        """Flush, close and move the file to its final name; returns the path."""
        for packet in self._stream.encode():
            self._container.mux(packet)
        self._container.close()
        os.replace(self._part, self.path)
        return self.path

    def abort(self) -> None:
        """Close and delete the partial file."""
        try:
            self._container.close()
        finally:
            self._part.unlink(missing_ok=True)


class ImageFolderWriter(_FrameWriter):
    """Write RGB frames (H, W, 3) uint8 losslessly as numbered PNG files, ``<path>/000000.png`` on.

    The interface of :class:`VideoWriter` (``write``, ``close``, ``abort``, context manager); the
    frames go into ``<path>.part/`` and the folder is renamed on :meth:`close`. The pixels read back
    are exactly those written, on every machine (no codec in between).

    Parameters
    ----------
    path : str or Path
        Destination folder (e.g. ``video/cam0``); must not exist yet.
    width, height : int
        Frame size in pixels.
    """

    def __init__(self, path: str | Path, width: int, height: int) -> None:
        import shutil

        self.path = Path(path)
        self._part = self.path.with_name(self.path.name + ".part")
        shutil.rmtree(self._part, ignore_errors=True)
        self._part.mkdir(parents=True)
        self._shape = (height, width, 3)
        self.frames = 0

    def write(self, frame: NDArray) -> None:
        """Append one RGB frame, shape (height, width, 3), uint8.

        Raises
        ------
        ValueError
            If the frame is not uint8 of the writer's shape (height, width, 3).
        """
        from gaitfit.io.images import png_bytes

        if frame.shape != self._shape or frame.dtype != np.uint8:
            raise ValueError(f"frame must be uint8 of shape {self._shape}, got {frame.dtype} {frame.shape}")
        (self._part / f"{self.frames:06d}.png").write_bytes(png_bytes(frame))
        self.frames += 1

    def close(self) -> Path:
        """Move the folder to its final name; returns the path."""
        os.replace(self._part, self.path)
        return self.path

    def abort(self) -> None:
        """Delete the partial folder."""
        import shutil

        shutil.rmtree(self._part, ignore_errors=True)


@dataclass(frozen=True)
class VideoInfo:
    """Frame count, rate (Hz) and size (px) of a video as its container reports them."""

    frames: int
    fps: float
    width: int
    height: int
    codec: str


def _open(path: str | Path):  # noqa: ANN202 - av.container type, imported lazily
    import av

    p = Path(path)
    if not p.exists():
        raise InputError(f"{p}: no such video")
    try:
        return av.open(str(p))
    except (av.error.FFmpegError, OSError) as exc:
        raise InputError(f"{p}: cannot be read as a video ({exc})") from None


def video_info(path: str | Path) -> VideoInfo:
    """Frame count, rate and size of a video; counts by decoding when the header has no count."""
    with _open(path) as container:
        if not container.streams.video:
            raise InputError(f"{path}: has no video stream")
        s = container.streams.video[0]
        frames = int(s.frames) or sum(1 for _ in container.decode(video=0))
        return VideoInfo(
            frames, float(s.average_rate or 0.0), int(s.width), int(s.height), s.codec_context.name
        )


def read_frames(path: str | Path) -> Iterator[NDArray]:
    """Decode a video frame by frame as RGB arrays (H, W, 3) uint8."""
    with _open(path) as container:
        for frame in container.decode(video=0):
            yield frame.to_ndarray(format="rgb24")
