"""Synchronised multi-camera input: one frame stream per camera, read in lock-step (DESIGN §4).

Each camera is a :class:`~gaitfit.image.camera_stream.CameraStream` (a video file, ``video/<id>.mp4``,
or an image folder, ``video/<id>/000000.png …``). :func:`open_streams` opens a set of cameras from
explicit paths and :func:`open_trial_streams` the cameras of a trial folder, and both check that
they agree; :class:`SyncedStreams` reads them frame by frame, one frame per camera in flight, so
memory does not grow with the length of the trial.

Every problem — a missing video, cameras that disagree in frame count, rate or size, a frame that
cannot be decoded — raises :class:`~gaitfit.errors.InputError` with a one-line message naming the
file, the camera and (where it applies) the frame index.
"""

from __future__ import annotations

import math
import os
from collections import Counter
from collections.abc import Iterable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gaitfit.errors import InputError
from gaitfit.image.camera_stream import CameraStream, Size, _check_range, open_stream
from gaitfit.io.trial import read_trial

__all__ = [
    "VIDEO_SUFFIXES",
    "SyncedStreams",
    "open_streams",
    "open_trial_streams",
    "split_cam_pattern",
]

#: Video file endings looked for in a trial's ``video/`` folder, in order of preference.
VIDEO_SUFFIXES: tuple[str, ...] = (".mp4", ".avi", ".mov", ".mkv")

#: Two frame rates agree when they differ by less than this fraction (29.97 vs 30000/1001).
_RATE_RTOL = 1e-3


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

    videos = [(s, s.fps) for s in listed if s.fps is not None]  # (stream, its rate)
    if fps is not None:
        for s, s_fps in videos:
            if not math.isclose(s_fps, fps, rel_tol=_RATE_RTOL):
                raise InputError(f"{s._where()}: video is at {s_fps:g} fps, the trial's rate is {fps:g} fps")
        rate: float | None = float(fps)
    elif videos:
        rate = _reference(round(s_fps, 3) for _, s_fps in videos)
        for s, s_fps in videos:
            if not math.isclose(s_fps, rate, rel_tol=_RATE_RTOL):
                raise InputError(
                    f"{s._where()}: video is at {s_fps:g} fps, the other cameras at {rate:g} fps"
                )
        rate = next(s_fps for _, s_fps in videos if math.isclose(s_fps, rate, rel_tol=_RATE_RTOL))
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
    trial = read_trial(Path(trial_dir), missing_ok=True)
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
