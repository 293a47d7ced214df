"""Synchronised multi-camera input: one frame stream per camera, read in lock-step (DESIGN §4).

A camera's images come either from a video file (``video/<id>.mp4``) or from an image folder
(``video/<id>/000000.png …``, consecutive numeric file names, png or jpg). :func:`open_stream`
opens one camera, :func:`open_streams` a set of cameras from explicit paths and
:func:`open_trial_streams` the cameras of a trial folder. Opening reads only the headers (and the
first image of an image folder); frames are decoded lazily and sequentially, one frame per camera
in flight, so memory does not grow with the length of the trial.

Every problem — a missing video, cameras that disagree in frame count, rate or size, a frame that
cannot be decoded — raises :class:`~gaitfit.errors.InputError` with a one-line message naming the
file, the camera and (where it applies) the frame index.
"""

from __future__ import annotations

import contextlib
import math
import os
import re
from collections import Counter
from collections.abc import Iterable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gaitfit.errors import InputError
from gaitfit.io.trial import read_trial

__all__ = [
    "IMAGE_SUFFIXES",
    "VIDEO_SUFFIXES",
    "CameraStream",
    "SyncedStreams",
    "open_stream",
    "open_streams",
    "open_trial_streams",
    "read_image",
    "split_cam_pattern",
]

#: File name endings of the frames of an image folder (compared case-insensitively).
IMAGE_SUFFIXES: tuple[str, ...] = (".png", ".jpg", ".jpeg")
#: Video file endings looked for in a trial's ``video/`` folder, in order of preference.
VIDEO_SUFFIXES: tuple[str, ...] = (".mp4", ".avi", ".mov", ".mkv")

#: Two frame rates agree when they differ by less than this fraction (29.97 vs 30000/1001).
_RATE_RTOL = 1e-3

Size = tuple[int, int]


def _one_line(exc: BaseException) -> str:
    """The message of an exception on a single line."""
    text = " ".join(str(exc).split())
    return text or type(exc).__name__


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

    def iter_frames(self, start: int = 0, stop: int | None = None) -> Iterator[NDArray[np.uint8]]:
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

    def _iter_images(self, start: int, stop: int) -> Iterator[NDArray[np.uint8]]:
        for index in range(start, stop):
            image = read_image(self.files[index], self.camera_id, index)
            self._check_shape(image, index)
            yield image

    def _iter_video(self, start: int, stop: int) -> Iterator[NDArray[np.uint8]]:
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


def split_cam_pattern(pattern: str, option: str, example: str) -> tuple[str, str]:
    """The text before and after the one ``{cam}`` of a per-camera file pattern.

    Raises
    ------
    InputError
        Naming ``option``: no ``{cam}`` (with ``example``), or another placeholder.
    """
    if "{cam}" not in pattern:
        raise InputError(f"{option}: {pattern!r} has no {{cam}} placeholder (e.g. {example!r})")
    head, _, tail = pattern.partition("{cam}")
    if "{" in head + tail or "}" in head + tail:
        raise InputError(f"{option}: {pattern!r}: only the placeholder {{cam}} is known")
    return head, tail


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
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)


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


_NUMBER = re.compile(r"\d+")


def _open_image_folder(camera_id: str, path: Path) -> CameraStream:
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
    files = [numbered[n] for n in numbers]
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


class SyncedStreams:
    """Synchronised cameras: equal frame counts and rates, read frame by frame in lock-step.

    Create with :func:`open_streams` or :func:`open_trial_streams`, which check that the cameras
    agree. Frame sizes may differ between cameras (see :attr:`sizes`) unless a check was asked for.

    Attributes
    ----------
    streams : dict of str to CameraStream
        The cameras in order.

    Examples
    --------
    >>> synced = open_trial_streams("trial")  # doctest: +SKIP
    >>> for index, images in synced.frames():  # doctest: +SKIP
    ...     images["cam0"].shape  # (height, width, 3) uint8 RGB
    """

    def __init__(self, streams: Mapping[str, CameraStream], fps: float | None) -> None:
        if not streams:
            raise InputError("no cameras given")
        self.streams = dict(streams)
        counts = {s.n_frames for s in self.streams.values()}
        if len(counts) != 1:
            raise InputError(f"cameras differ in frame count: {self.frame_counts}")
        self._n_frames = counts.pop()
        self._fps = fps

    @property
    def cameras(self) -> tuple[str, ...]:
        """Camera ids in order."""
        return tuple(self.streams)

    @property
    def n_frames(self) -> int:
        """Number of frames (the same for every camera)."""
        return self._n_frames

    @property
    def fps(self) -> float | None:
        """Frame rate (Hz) common to the cameras; ``None`` when unknown (image folders, no fps given)."""
        return self._fps

    @property
    def sizes(self) -> dict[str, Size]:
        """``(width, height)`` per camera."""
        return {cid: s.size for cid, s in self.streams.items()}

    @property
    def frame_counts(self) -> dict[str, int]:
        """Frame count per camera."""
        return {cid: s.n_frames for cid, s in self.streams.items()}

    def __len__(self) -> int:
        return self._n_frames

    def __getitem__(self, camera_id: str) -> CameraStream:
        return self.streams[camera_id]

    def __repr__(self) -> str:
        rate = "unknown rate" if self._fps is None else f"{self._fps:g} fps"
        sizes = ", ".join(f"{cid} {w}×{h}" for cid, (w, h) in self.sizes.items())
        return f"SyncedStreams({self._n_frames} frames, {rate}; {sizes})"

    def __iter__(self) -> Iterator[tuple[int, dict[str, NDArray[np.uint8]]]]:
        return self.frames()

    def frames(
        self, start: int = 0, stop: int | None = None
    ) -> Iterator[tuple[int, dict[str, NDArray[np.uint8]]]]:
        """Yield ``(frame_index, {camera_id: image})`` for frames ``start … stop-1`` in lock-step.

        Each camera is decoded sequentially (no seeking), one frame per camera in flight; the
        readers are closed when the iteration ends or is abandoned.

        Parameters
        ----------
        start : int
            First frame index (0-based).
        stop : int, optional
            One past the last frame index; default :attr:`n_frames`.

        Yields
        ------
        tuple of (int, dict of str to ndarray)
            The frame index and each camera's RGB image (height, width, 3) uint8.

        Raises
        ------
        InputError
            A frame of some camera cannot be read; the message names file, camera and frame.
        """
        start, stop = _check_range(start, stop, self._n_frames, "synchronised cameras")
        return self._frames(start, stop)

    def _frames(self, start: int, stop: int) -> Iterator[tuple[int, dict[str, NDArray[np.uint8]]]]:
        readers = {cid: s.iter_frames(start, stop) for cid, s in self.streams.items()}
        try:
            for index in range(start, stop):
                yield index, {cid: next(reader) for cid, reader in readers.items()}
        finally:
            for reader in readers.values():
                reader.close()


def _reference(values: Iterable[Any]) -> Any:
    """The value most cameras share (ties: the first camera's)."""
    counts = Counter(values)
    best = max(counts.values())
    return next(v for v in counts if counts[v] == best)


def open_streams(
    paths: Mapping[str, str | os.PathLike[str]],
    fps: float | None = None,
    *,
    sizes: Mapping[str, Size] | None = None,
    same_size: bool = False,
) -> SyncedStreams:
    """Open a set of synchronised cameras from explicit paths and check that they agree.

    Parameters
    ----------
    paths : mapping of str to path-like
        Camera id → video file or image folder, in camera order.
    fps : float, optional
        The trial's frame rate (Hz). Required to agree with every video's rate; gives the rate of
        image folders. Default: the rate the videos share (``None`` for image folders only).
    sizes : mapping of str to (width, height), optional
        Expected frame size per camera (e.g. the calibration's width and height); cameras not in
        the mapping are not checked.
    same_size : bool
        Also require every camera to have the same frame size.

    Returns
    -------
    SyncedStreams
        The cameras, ready to be read in lock-step.

    Raises
    ------
    InputError
        A camera cannot be opened, or differs from the others in frame count, frame rate or
        (when asked) size; the message names the differing camera and both values, e.g.
        ``video/cam2.mp4 (camera cam2): 79 frames, the other cameras have 80``.
    """
    if not paths:
        raise InputError("no cameras given")
    if fps is not None and (isinstance(fps, bool) or not math.isfinite(fps) or fps <= 0):
        raise InputError(f"fps must be a number > 0, got {fps!r}")
    streams = {str(cid): open_stream(str(cid), path) for cid, path in paths.items()}
    listed = list(streams.values())
    several = len(listed) > 1

    n_ref = _reference(s.n_frames for s in listed)
    for s in listed:
        if s.n_frames != n_ref:
            raise InputError(f"{s._where()}: {s.n_frames} frames, the other cameras have {n_ref}")

    videos = [s for s in listed if s.fps is not None]
    if fps is not None:
        for s in videos:
            if not math.isclose(s.fps, fps, rel_tol=_RATE_RTOL):
                raise InputError(f"{s._where()}: video is at {s.fps:g} fps, the trial's rate is {fps:g} fps")
        rate: float | None = float(fps)
    elif videos:
        rate = _reference(round(s.fps, 3) for s in videos)
        for s in videos:
            if not math.isclose(s.fps, rate, rel_tol=_RATE_RTOL):
                raise InputError(
                    f"{s._where()}: video is at {s.fps:g} fps, the other cameras at {rate:g} fps"
                )
        rate = next(s.fps for s in videos if math.isclose(s.fps, rate, rel_tol=_RATE_RTOL))
    else:
        rate = None

    _check_sizes(streams, sizes or {}, "expected")
    if same_size and several:
        w_ref = _reference(s.width for s in listed)
        h_ref = _reference(s.height for s in listed)
        for s in listed:
            if (s.width, s.height) != (w_ref, h_ref):
                raise InputError(
                    f"{s._where()}: frames are {s.width}×{s.height}, the other cameras' {w_ref}×{h_ref}"
                )
    return SyncedStreams(streams, rate)


def _check_sizes(streams: Mapping[str, CameraStream], sizes: Mapping[str, Size], source: str) -> None:
    """Raise InputError for the first camera whose frame size is not ``sizes[camera]``."""
    for cid, expected in sizes.items():
        s = streams.get(cid)
        if s is not None and s.size != (int(expected[0]), int(expected[1])):
            raise InputError(
                f"{s._where()}: frames are {s.width}×{s.height}, {source} {expected[0]}×{expected[1]}"
            )


def _camera_path(video_dir: Path, camera_id: str) -> Path:
    """``video/<id>.mp4`` (or another video suffix) or ``video/<id>/``, exactly one of them."""
    found = [video_dir / f"{camera_id}{suffix}" for suffix in VIDEO_SUFFIXES]
    found = [p for p in found if p.is_file()]
    folder = video_dir / camera_id
    if folder.is_dir():
        found.append(folder)
    if not found:
        raise InputError(
            f"camera {camera_id}: no video — expected {video_dir / (camera_id + '.mp4')} "
            f"or an image folder {video_dir / camera_id}{os.sep}"
        )
    if len(found) > 1:
        names = ", ".join(p.name for p in found)
        raise InputError(
            f"{video_dir} (camera {camera_id}): several inputs for one camera ({names}); keep one"
        )
    return found[0]


def open_trial_streams(
    trial_dir: str | os.PathLike[str],
    cameras: Sequence[str] | None = None,
    fps: float | None = None,
    sizes: Mapping[str, Size] | None = None,
    sizes_from: str = "the calibration says",
) -> SyncedStreams:
    """Open the synchronised camera inputs of a trial folder (DESIGN §4).

    Each camera ``<id>`` is read from ``video/<id>.mp4`` (or ``.avi``, ``.mov``, ``.mkv``) or from
    the image folder ``video/<id>/``; ``trial.toml`` is read by :func:`gaitfit.io.trial.read_trial`.

    Parameters
    ----------
    trial_dir : path-like
        The trial folder.
    cameras : sequence of str, optional
        Camera ids in order; default ``[trial] cameras`` of ``trial.toml``.
    fps : float, optional
        Frame rate (Hz); default ``[trial] fps`` of ``trial.toml``, else the videos' rate.
    sizes : mapping of str to (width, height), optional
        The calibrated image size per camera, e.g. of the trial's ``cameras.toml``: each camera's
        frames must have it.
    sizes_from : str, optional
        Where the sizes come from, for the message ("…: frames are 34×24, <sizes_from> 32×24").

    Returns
    -------
    SyncedStreams
        The cameras, checked to agree in frame count and rate.

    Raises
    ------
    InputError
        No camera list, a missing or unreadable video (the message names the camera and the paths
        looked for), or cameras that disagree in frame count, rate or calibrated size.
    """
    trial = read_trial(trial_dir, missing_ok=True)
    root, toml_path = trial.folder, trial.path
    if cameras is None:
        if trial.cameras is None:
            raise InputError(
                f"{toml_path}: no [trial] cameras list (or trial.toml missing); give the cameras"
            )
        cameras = trial.cameras
    cameras = [str(c) for c in cameras]
    if not cameras:
        raise InputError(f"{root}: no cameras given")
    if len(set(cameras)) != len(cameras):
        twice = sorted({c for c in cameras if cameras.count(c) > 1})
        raise InputError(f"{toml_path}: camera ids listed twice: {', '.join(twice)}")
    fps = trial.fps if fps is None else fps
    video_dir = root / "video"
    paths = {cid: _camera_path(video_dir, cid) for cid in cameras}
    synced = open_streams(paths, fps)
    _check_sizes(synced.streams, sizes or {}, sizes_from)
    if (n := trial.frames) is not None:  # a trial.toml that contradicts its videos is another's
        if n != len(synced):
            raise InputError(
                f"{toml_path}: [trial] frames = {n}, but the videos have {len(synced)} frames each"
            )
    return synced
