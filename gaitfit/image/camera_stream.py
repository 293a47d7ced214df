"""One camera's frames: a video file or a folder of numbered images, read lazily (DESIGN §4).

:func:`open_stream` opens one camera as a :class:`CameraStream`. Opening reads only the header of
a video (PyAV) or the file list and the first image of an image folder
(:mod:`gaitfit.image.image_files`); iterating decodes the frames one by one, in order, so memory
does not grow with the length of the trial. Several synchronised cameras are
:mod:`gaitfit.image.streams`.

Every problem — a missing or unreadable video, a frame that cannot be decoded, a video that ends
early — raises :class:`~gaitfit.errors.InputError` with a one-line message naming the file, the
camera and (where it applies) the frame index.
"""

from __future__ import annotations

import math
import os
from collections.abc import Generator, Iterator, Sequence
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from gaitfit.errors import InputError
from gaitfit.image.image_files import _one_line, numbered_frames, read_image

__all__ = ["CameraStream", "open_stream"]

Size = tuple[int, int]


class CameraStream:
    """The frames of one camera: a video file or a folder of numbered images.

    Create with :func:`open_stream`. Opening reads only the header (video) or the file list and the
    first image (image folder); iterating decodes the frames one by one, in order.

    Attributes
    ----------
    camera_id : str
        The camera's id (used in every error message).
    path : Path
        The video file or the image folder.
    files : tuple of Path
        The frame files in order (image folders; empty for a video).
    repeated_frames : int
        Set while reading a video whose decoder delivers up to ``max(2, n_frames // 100)`` frames
        fewer than the container's header counts (MPEG-4 "not coded" frames of XviD/DivX AVIs,
        which FFmpeg and OpenCV do not output): the number of end slots filled by repeating the
        last decoded frame, so that the stream still yields :attr:`n_frames` frames. A larger
        shortfall is an error.

    Examples
    --------
    >>> stream = open_stream("cam0", "trial/video/cam0.mp4")  # doctest: +SKIP
    >>> stream.n_frames, stream.fps, stream.width, stream.height  # doctest: +SKIP
    (80, 50.0, 640, 480)
    >>> for image in stream:  # doctest: +SKIP
    ...     ...  # (480, 640, 3) uint8, RGB
    """

    def __init__(
        self,
        camera_id: str,
        path: Path,
        n_frames: int,
        fps: float | None,
        width: int,
        height: int,
        files: Sequence[Path] = (),
    ) -> None:
        self.camera_id = camera_id
        self.path = path
        self.files = tuple(files)
        self._n_frames = n_frames
        self._fps = fps
        self._width = width
        self._height = height
        #: Frames a video decoded short of its header count, filled by repeating its last frame.
        self.repeated_frames = 0

    # ------------------------------------------------------------------ properties
    @property
    def n_frames(self) -> int:
        """Number of frames."""
        return self._n_frames

    @property
    def fps(self) -> float | None:
        """Frame rate (Hz) from the video container; ``None`` for an image folder."""
        return self._fps

    @property
    def width(self) -> int:
        """Frame width (px)."""
        return self._width

    @property
    def height(self) -> int:
        """Frame height (px)."""
        return self._height

    @property
    def size(self) -> Size:
        """``(width, height)`` in pixels."""
        return (self._width, self._height)

    @property
    def is_image_folder(self) -> bool:
        """True for an image folder, False for a video file."""
        return self.path.is_dir()

    def __len__(self) -> int:
        return self._n_frames

    def __repr__(self) -> str:
        rate = "image folder" if self._fps is None else f"{self._fps:g} fps"
        return (
            f"CameraStream({self.camera_id!r}, {str(self.path)!r}, {self._n_frames} frames, "
            f"{rate}, {self._width}×{self._height})"
        )

    # ------------------------------------------------------------------ reading
    def _where(self, frame: int | None = None) -> str:
        where = f"{self.path} (camera {self.camera_id})"
        return where if frame is None else f"{where}: frame {frame}"

    def __iter__(self) -> Iterator[NDArray[np.uint8]]:
        return self.iter_frames()

    def iter_frames(
        self, start: int = 0, stop: int | None = None
    ) -> Generator[NDArray[np.uint8], None, None]:
        """Yield frames ``start … stop-1`` as RGB arrays (height, width, 3) uint8, decoded in order.

        A video is decoded sequentially from its first frame (frames before ``start`` are decoded
        but not converted); nothing is seeked, so the frame index is exact for any codec.

        Parameters
        ----------
        start : int
            First frame index (0-based).
        stop : int, optional
            One past the last frame index; default :attr:`n_frames`.

        Yields
        ------
        ndarray of uint8, shape (height, width, 3)
            One RGB frame.

        Raises
        ------
        InputError
            A frame cannot be read or decoded, has a different size from the first frame, or the
            video ends before :attr:`n_frames` frames; the message names the file, camera and frame.
        """
        start, stop = _check_range(start, stop, self._n_frames, self._where())
        if self.files:
            return self._iter_images(start, stop)
        return self._iter_video(start, stop)

    def read(self, index: int) -> NDArray[np.uint8]:
        """One frame by index (decodes a video from its start: for occasional use only)."""
        if isinstance(index, bool) or not isinstance(index, int | np.integer):
            raise InputError(f"{self._where()}: frame index must be an integer, got {index!r}")
        if not 0 <= index < self._n_frames:
            raise InputError(f"{self._where()}: frame {index} out of range (0 … {self._n_frames - 1})")
        frames = self.iter_frames(int(index), int(index) + 1)
        try:
            return next(frames)
        finally:
            frames.close()

    def _check_shape(self, image: NDArray, index: int) -> None:
        if image.shape[:2] != (self._height, self._width):
            raise InputError(
                f"{self._where(index)}: frame is {image.shape[1]}×{image.shape[0]}, "
                f"the first frame is {self._width}×{self._height}"
            )

    def _iter_images(self, start: int, stop: int) -> Generator[NDArray[np.uint8], None, None]:
        for index in range(start, stop):
            image = read_image(self.files[index], self.camera_id, index)
            self._check_shape(image, index)
            yield image

    def _iter_video(self, start: int, stop: int) -> Generator[NDArray[np.uint8], None, None]:
        import av

        container = _open_container(self.path, self.camera_id)
        try:
            index = 0
            last = None
            exhausted = False
            try:
                decoded = container.decode(video=0)
                while index < stop:
                    frame = None if exhausted else next(decoded, None)
                    if frame is None and not exhausted:
                        exhausted = True
                        missing = self._n_frames - index
                        if last is None or missing > _max_shortfall(self._n_frames):
                            raise InputError(
                                f"{self._where(index)}: video ends early — the header reports "
                                f"{self._n_frames} frames, only {index} could be decoded "
                                "(truncated or corrupt file?)"
                            )
                        self.repeated_frames = missing
                    if frame is None:
                        frame = last  # not-coded frames at the end: repeat the last picture
                        assert frame is not None  # a video without any frame raised above
                    last = frame
                    if index >= start:
                        image = frame.to_ndarray(format="rgb24")
                        self._check_shape(image, index)
                        yield image
                    index += 1
            except (av.error.FFmpegError, OSError, EOFError, ValueError) as exc:
                if isinstance(exc, InputError):
                    raise
                raise InputError(f"{self._where(index)}: cannot be decoded ({_one_line(exc)})") from None
        finally:
            container.close()


def _max_shortfall(n_frames: int) -> int:
    """How many frames a video may decode fewer than its header reports (then the last is repeated)."""
    return max(2, n_frames // 100)


def _check_range(start: int, stop: int | None, n: int, where: str) -> tuple[int, int]:
    """Validate a frame range ``start … stop-1`` of ``n`` frames."""
    stop = n if stop is None else stop
    for name, value in (("start", start), ("stop", stop)):
        if isinstance(value, bool) or not isinstance(value, int | np.integer):
            raise InputError(f"{where}: {name} must be an integer frame index, got {value!r}")
    if not 0 <= start <= stop <= n:
        raise InputError(f"{where}: frame range {start}…{stop} must satisfy 0 ≤ start ≤ stop ≤ {n}")
    return int(start), int(stop)


def _open_container(path: Path, camera_id: str):  # noqa: ANN202 - av container, imported lazily
    import av

    if not path.is_file():
        raise InputError(f"{path} (camera {camera_id}): no such video")
    try:
        container = av.open(str(path))
    except (av.error.FFmpegError, OSError, ValueError) as exc:
        raise InputError(
            f"{path} (camera {camera_id}): cannot be read as a video ({_one_line(exc)})"
        ) from None
    if not container.streams.video:
        container.close()
        raise InputError(f"{path} (camera {camera_id}): has no video stream")
    return container


def _open_video(camera_id: str, path: Path) -> CameraStream:
    import av

    container = _open_container(path, camera_id)
    try:
        stream = container.streams.video[0]
        try:
            width, height = int(stream.width), int(stream.height)
        except AttributeError:  # PyAV gives a stream without a codec context no size
            raise InputError(f"{path} (camera {camera_id}): video reports no frame size") from None
        rate = stream.average_rate or stream.base_rate or stream.guessed_rate
        fps = float(rate) if rate else None
        n_frames = int(stream.frames)
        if n_frames <= 0:  # no count in the header (e.g. some mkv/webm): count the packets
            try:
                n_frames = sum(1 for p in container.demux(stream) if p.size > 0)
            except (av.error.FFmpegError, OSError, EOFError) as exc:
                raise InputError(
                    f"{path} (camera {camera_id}): cannot be read as a video ({_one_line(exc)})"
                ) from None
    finally:
        container.close()
    if width <= 0 or height <= 0:
        raise InputError(f"{path} (camera {camera_id}): video reports no frame size")
    if n_frames <= 0:
        raise InputError(f"{path} (camera {camera_id}): video has no frames")
    if fps is None or not math.isfinite(fps) or fps <= 0:
        raise InputError(f"{path} (camera {camera_id}): video reports no frame rate")
    return CameraStream(camera_id, path, n_frames, fps, width, height)


def _open_image_folder(camera_id: str, path: Path) -> CameraStream:
    files = numbered_frames(path, camera_id)
    first = read_image(files[0], camera_id, 0)
    return CameraStream(camera_id, path, len(files), None, first.shape[1], first.shape[0], files)


def open_stream(camera_id: str, path: str | os.PathLike[str]) -> CameraStream:
    """Open the frames of one camera: a video file or a folder of numbered images.

    Parameters
    ----------
    camera_id : str
        The camera's id, named in every error message.
    path : path-like
        A video file (anything FFmpeg reads: mp4, avi, …) or a folder of images with numeric
        names (``000000.png``, ``000001.png``, …; png or jpg), consecutive, in numeric order.

    Returns
    -------
    CameraStream
        Frame count, rate (video only) and size; iterate it for the frames.

    Raises
    ------
    InputError
        The path does not exist, is not a readable video, or the folder holds no frames,
        non-numeric or duplicate frame names, a gap in the numbering, or an unreadable first image.
    """
    p = Path(path)
    if p.is_dir():
        return _open_image_folder(camera_id, p)
    if p.is_file():
        return _open_video(camera_id, p)
    raise InputError(f"{p} (camera {camera_id}): no such video or image folder")
