"""Synchronised multi-camera input: videos and image folders read in lock-step, bad input named."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from gaitfit.errors import InputError
from gaitfit.image import SyncedStreams, open_stream, open_streams, open_trial_streams
from gaitfit.io.video import VideoWriter, read_frames

W, H = 32, 24


def _frame(i: int, cam: int, width: int = W, height: int = H) -> np.ndarray:
    """A frame whose content depends on frame and camera (smooth, so H.264 keeps it)."""
    y, x = np.mgrid[0:height, 0:width]
    img = np.empty((height, width, 3), np.uint8)
    img[..., 0] = (x * 6 + i * 10) % 256
    img[..., 1] = (y * 8 + cam * 40) % 256
    img[..., 2] = 60 + 10 * cam
    return img


def _write_video(path: Path, n: int, cam: int, fps: float = 25.0, width: int = W, height: int = H) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    with VideoWriter(path, fps, width, height, crf=10) as w:
        for i in range(n):
            w.write(_frame(i, cam, width, height))
    return path


def _write_folder(folder: Path, n: int, cam: int, width: int = W, height: int = H) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    for i in range(n):
        bgr = cv2.cvtColor(_frame(i, cam, width, height), cv2.COLOR_RGB2BGR)
        assert cv2.imwrite(str(folder / f"{i:06d}.png"), bgr)
    return folder


def _trial(root: Path, cameras: list[str], fps: float | None = 25.0) -> Path:
    root.mkdir(parents=True, exist_ok=True)
    lines = ["[trial]", f"cameras = {cameras!r}".replace("'", '"')]
    if fps is not None:
        lines.append(f"fps = {fps}")
    (root / "trial.toml").write_text("\n".join(lines) + "\n", encoding="utf-8")
    return root


# ----------------------------------------------------------------------------- one camera
def test_video_stream_properties_and_content(tmp_path: Path) -> None:
    path = _write_video(tmp_path / "cam0.mp4", 6, 0)
    s = open_stream("cam0", path)
    assert (s.n_frames, s.fps, s.width, s.height, s.path) == (6, 25.0, W, H, path)
    assert len(s) == 6 and not s.is_image_folder
    frames = list(s)
    assert len(frames) == 6 and all(f.shape == (H, W, 3) and f.dtype == np.uint8 for f in frames)
    for got, ref in zip(frames, read_frames(path), strict=True):
        np.testing.assert_array_equal(got, ref)
    # lossy, but close to what was written, and RGB order kept
    assert np.abs(frames[3].astype(int) - _frame(3, 0)).mean() < 4
    np.testing.assert_array_equal(s.read(4), frames[4])
    assert [f.tobytes() for f in s.iter_frames(2, 4)] == [frames[2].tobytes(), frames[3].tobytes()]


def test_image_folder_stream(tmp_path: Path) -> None:
    folder = _write_folder(tmp_path / "cam1", 5, 1)
    s = open_stream("cam1", folder)
    assert (s.n_frames, s.fps, s.width, s.height) == (5, None, W, H) and s.is_image_folder
    for i, img in enumerate(s):
        np.testing.assert_array_equal(img, _frame(i, 1))  # png: exact, RGB


def test_image_folder_numeric_order_not_lexical(tmp_path: Path) -> None:
    folder = tmp_path / "cam0"
    folder.mkdir()
    for i in range(12):  # 0.png … 11.png: lexical order would put 10 before 2
        cv2.imwrite(str(folder / f"{i}.png"), cv2.cvtColor(_frame(i, 0), cv2.COLOR_RGB2BGR))
    (folder / "notes.txt").write_text("ignored", encoding="utf-8")
    frames = list(open_stream("cam0", folder))
    assert len(frames) == 12
    np.testing.assert_array_equal(frames[10], _frame(10, 0))


def test_image_folder_gap_and_bad_names(tmp_path: Path) -> None:
    folder = _write_folder(tmp_path / "cam0", 4, 0)
    (folder / "000002.png").unlink()
    with pytest.raises(InputError, match=r"camera cam0.*000001\.png to 000003\.png"):
        open_stream("cam0", folder)
    other = _write_folder(tmp_path / "cam1", 2, 1)
    cv2.imwrite(str(other / "frame_a.png"), _frame(0, 1))
    with pytest.raises(InputError, match=r"frame_a\.png \(camera cam1\): image name is not a frame number"):
        open_stream("cam1", other)
    empty = tmp_path / "cam2"
    empty.mkdir()
    with pytest.raises(InputError, match="camera cam2.*no .*frames"):
        open_stream("cam2", empty)


def test_corrupt_frame_in_image_folder_names_camera_and_frame(tmp_path: Path) -> None:
    folder = _write_folder(tmp_path / "video" / "cam1", 6, 1)
    (folder / "000003.png").write_bytes(b"\x89PNG garbage, not an image" * 10)
    s = open_stream("cam1", folder)  # opening reads only the first image
    it = iter(s)
    assert [next(it).shape for _ in range(3)] == [(H, W, 3)] * 3
    with pytest.raises(InputError, match=r"000003\.png \(camera cam1\): frame 3: not a readable image") as e:
        next(it)
    assert "\n" not in str(e.value)


def test_image_of_other_size_in_folder(tmp_path: Path) -> None:
    folder = _write_folder(tmp_path / "cam0", 3, 0)
    cv2.imwrite(str(folder / "000002.png"), _frame(2, 0, W + 2, H))
    with pytest.raises(InputError, match=r"camera cam0\): frame 2: frame is 34×24, the first frame is 32×24"):
        list(open_stream("cam0", folder))


def test_truncated_mp4_is_a_clear_input_error(tmp_path: Path) -> None:
    path = _write_video(tmp_path / "cam0.mp4", 20, 0)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(InputError, match=r"cam0\.mp4 \(camera cam0\): cannot be read as a video") as e:
        open_stream("cam0", path)
    msg = str(e.value)
    assert "\n" not in msg and "Traceback" not in msg
    assert e.value.__cause__ is None and e.value.__suppress_context__


def test_video_ending_before_its_header_count(tmp_path: Path) -> None:
    import av

    path = tmp_path / "cam0.mp4"
    with av.open(str(path), mode="w", format="mp4", options={"movflags": "faststart"}) as out:
        stream = out.add_stream("mpeg4", rate=25)
        stream.width, stream.height, stream.pix_fmt = W, H, "yuv420p"
        stream.options = {"g": "1"}  # intra only: every frame decodes on its own
        for i in range(40):
            for packet in stream.encode(av.VideoFrame.from_ndarray(_frame(i, 0), format="rgb24")):
                out.mux(packet)
        for packet in stream.encode():
            out.mux(packet)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])  # index (moov) kept at the front, half the frames gone
    s = open_stream("cam0", path)
    assert s.n_frames == 40
    with pytest.raises(InputError, match=r"camera cam0\): frame \d+: (video ends early|cannot be decoded)"):
        list(s)


def test_not_a_video_and_missing_path(tmp_path: Path) -> None:
    bad = tmp_path / "cam0.mp4"
    bad.write_bytes(b"not a video at all")
    with pytest.raises(InputError, match=r"camera cam0\): cannot be read as a video"):
        open_stream("cam0", bad)
    with pytest.raises(InputError, match=r"camera cam9\): no such video or image folder"):
        open_stream("cam9", tmp_path / "nope.mp4")


def test_frame_range_validated(tmp_path: Path) -> None:
    s = open_stream("cam0", _write_folder(tmp_path / "cam0", 3, 0))
    with pytest.raises(InputError, match="frame range"):
        s.iter_frames(2, 5)
    with pytest.raises(InputError, match="out of range"):
        s.read(3)


# ----------------------------------------------------------------------------- synchronised
def test_lockstep_matches_per_stream_reading(tmp_path: Path) -> None:
    root = _trial(tmp_path / "trial", ["cam0", "cam1", "cam2"])
    for c in range(3):
        _write_video(root / "video" / f"cam{c}.mp4", 8, c)
    synced = open_trial_streams(root)
    assert isinstance(synced, SyncedStreams)
    assert (len(synced), synced.n_frames, synced.fps) == (8, 8, 25.0)
    assert synced.cameras == ("cam0", "cam1", "cam2")
    assert synced.sizes == {f"cam{c}": (W, H) for c in range(3)}
    assert synced.frame_counts == {f"cam{c}": 8 for c in range(3)}
    per_stream = {cid: list(s) for cid, s in synced.streams.items()}
    indices = []
    for index, images in synced.frames():
        indices.append(index)
        assert list(images) == ["cam0", "cam1", "cam2"]
        for cid, img in images.items():
            np.testing.assert_array_equal(img, per_stream[cid][index])
    assert indices == list(range(8))
    part = [(i, imgs["cam1"]) for i, imgs in synced.frames(start=3, stop=6)]
    assert [i for i, _ in part] == [3, 4, 5]
    np.testing.assert_array_equal(part[0][1], per_stream["cam1"][3])


def test_abandoned_iteration_closes_readers(tmp_path: Path) -> None:
    paths = {f"cam{c}": _write_video(tmp_path / f"cam{c}.mp4", 5, c) for c in range(2)}
    synced = open_streams(paths)
    frames = synced.frames()
    next(frames)
    frames.close()  # must not raise; a new iteration starts from frame 0 again
    assert next(iter(synced))[0] == 0


def test_different_frame_counts_name_camera_and_both_counts(tmp_path: Path) -> None:
    root = _trial(tmp_path / "trial", ["cam0", "cam1", "cam2"])
    _write_video(root / "video" / "cam0.mp4", 8, 0)
    _write_video(root / "video" / "cam1.mp4", 8, 1)
    _write_video(root / "video" / "cam2.mp4", 7, 2)
    with pytest.raises(InputError, match=r"cam2\.mp4 \(camera cam2\): 7 frames, the other cameras have 8"):
        open_trial_streams(root)


def test_different_rates_and_trial_fps(tmp_path: Path) -> None:
    paths = {
        "cam0": _write_video(tmp_path / "cam0.mp4", 4, 0, fps=25),
        "cam1": _write_video(tmp_path / "cam1.mp4", 4, 1, fps=25),
        "cam2": _write_video(tmp_path / "cam2.mp4", 4, 2, fps=30),
    }
    with pytest.raises(InputError, match=r"camera cam2\): video is at 30 fps, the other cameras at 25 fps"):
        open_streams(paths)
    two = {k: paths[k] for k in ("cam0", "cam1")}
    with pytest.raises(InputError, match=r"camera cam0\): video is at 25 fps, the trial's rate is 50 fps"):
        open_streams(two, fps=50)
    assert open_streams(two, fps=25).fps == 25.0


def test_missing_video_names_camera_and_expected_paths(tmp_path: Path) -> None:
    root = _trial(tmp_path / "trial", ["cam0", "cam1"])
    _write_video(root / "video" / "cam0.mp4", 4, 0)
    with pytest.raises(InputError, match=r"camera cam1: no video — expected .*cam1\.mp4 or .*video/cam1"):
        open_trial_streams(root)


def test_image_folders_take_the_trial_fps(tmp_path: Path) -> None:
    root = _trial(tmp_path / "trial", ["a", "b"], fps=100)
    for c, cid in enumerate(("a", "b")):
        _write_folder(root / "video" / cid, 4, c)
    synced = open_trial_streams(root)
    assert (synced.fps, len(synced), synced.sizes["b"]) == (100.0, 4, (W, H))
    for index, images in synced:
        np.testing.assert_array_equal(images["b"], _frame(index, 1))
    # explicit arguments override trial.toml; no fps anywhere → unknown rate
    bare = tmp_path / "bare"
    _write_folder(bare / "video" / "a", 2, 0)
    assert open_trial_streams(bare, cameras=["a"]).fps is None
    assert open_trial_streams(root, cameras=["b"], fps=10).fps == 10.0


def test_mixed_video_and_image_folder(tmp_path: Path) -> None:
    root = _trial(tmp_path / "trial", ["v", "f"], fps=None)
    _write_video(root / "video" / "v.mp4", 5, 0)
    _write_folder(root / "video" / "f", 5, 1)
    synced = open_trial_streams(root)
    assert synced.fps == 25.0 and len(list(synced.frames())) == 5


def test_corrupt_frame_during_lockstep_names_camera_and_frame(tmp_path: Path) -> None:
    root = _trial(tmp_path / "trial", ["cam0", "cam1"])
    _write_video(root / "video" / "cam0.mp4", 6, 0)
    folder = _write_folder(root / "video" / "cam1", 6, 1)
    (folder / "000004.png").write_bytes(b"garbage")
    seen = []
    with pytest.raises(InputError, match=r"000004\.png \(camera cam1\): frame 4"):
        for index, _ in open_trial_streams(root).frames():
            seen.append(index)
    assert seen == [0, 1, 2, 3]


def test_size_differs_from_cameras_toml(tmp_path: Path) -> None:
    root = _trial(tmp_path / "trial", ["cam0", "cam1"])
    _write_video(root / "video" / "cam0.mp4", 3, 0)
    _write_video(root / "video" / "cam1.mp4", 3, 1, width=W + 2)
    sizes = {"cam0": (W, H), "cam1": (W, H)}
    with pytest.raises(InputError, match=r"camera cam1\): frames are 34×24, cameras\.toml says 32×24"):
        open_trial_streams(root, sizes=sizes, sizes_from="cameras.toml says")
    # without calibrated sizes, differing sizes are reported, not an error (unless asked)
    assert open_trial_streams(root).sizes == {"cam0": (W, H), "cam1": (W + 2, H)}
    paths = {c: root / "video" / f"{c}.mp4" for c in ("cam0", "cam1")}
    with pytest.raises(InputError, match=r"camera cam1\): frames are 34×24, the other cameras' 32×24"):
        open_streams(paths, same_size=True)
    with pytest.raises(InputError, match=r"camera cam0\): frames are 32×24, expected 30×24"):
        open_streams(paths, sizes={"cam0": (30, 24)})


def test_trial_toml_problems(tmp_path: Path) -> None:
    root = tmp_path / "trial"
    root.mkdir()
    with pytest.raises(InputError, match="no \\[trial\\] cameras"):
        open_trial_streams(root)
    (root / "trial.toml").write_text("[trial\n", encoding="utf-8")
    with pytest.raises(InputError, match="not a valid trial.toml"):
        open_trial_streams(root)
    (root / "trial.toml").write_text('[trial]\ncameras = ["a", "a"]\n', encoding="utf-8")
    with pytest.raises(InputError, match="listed twice: a"):
        open_trial_streams(root)
    (root / "trial.toml").write_text('[trial]\ncameras = ["a"]\nfps = -5\n', encoding="utf-8")
    with pytest.raises(InputError, match="fps must be a number > 0"):
        open_trial_streams(root)


# ----------------------------------------------------------------------------- real data
def test_uu_rig_videos(shared_data: Path) -> None:
    rig = shared_data / "multicam" / "uu_4cam"
    if not rig.is_dir():
        pytest.skip(f"UU 4-camera rig not found at {rig}")
    streams = [open_stream(f"cam{i}", rig / f"cam{i}" / "video.avi") for i in range(1, 5)]
    for s in streams:
        assert (s.n_frames, s.fps, s.width, s.height) == (428, 50.0, 644, 486)
    synced = open_streams({s.camera_id: s.path for s in streams})
    assert len(synced) == 428 and synced.fps == 50.0
    last = list(synced.frames(start=424))  # decodes through the whole video, sequentially
    assert [i for i, _ in last] == [424, 425, 426, 427]
    assert all(img.shape == (486, 644, 3) for _, imgs in last for img in imgs.values())


def test_pose2sim_demo_widths_differ(shared_data: Path) -> None:
    videos = shared_data / "multicam" / "pose2sim_demo" / "videos"
    if not videos.is_dir():
        pytest.skip(f"Pose2Sim demo videos not found at {videos}")
    paths = {f"cam0{i}": videos / f"cam0{i}.mp4" for i in range(1, 5)}
    synced = open_streams(paths)
    assert len(synced) == 100 and synced.fps == 60.0
    sizes = {"cam01": (1080, 1920), "cam02": (1080, 1920), "cam03": (1088, 1920), "cam04": (1088, 1920)}
    assert synced.sizes == sizes
    expected = r"cam03\.mp4 \(camera cam03\): frames are 1088×1920, the other cameras' 1080×1920"
    with pytest.raises(InputError, match=expected):
        open_streams(paths, same_size=True)
