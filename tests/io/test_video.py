import numpy as np
import pytest

from gaitfit.errors import InputError
from gaitfit.io.video import VideoWriter, read_frames, video_info, x264_options


def test_video_round_trip_keeps_count_size_rate_and_content(tmp_path):
    rng = np.random.default_rng(0)
    frames = [
        np.full((48, 64, 3), 40 * i, np.uint8) + rng.integers(0, 5, (48, 64, 3), dtype=np.uint8)
        for i in range(6)
    ]
    path = tmp_path / "cam0.mp4"
    with VideoWriter(path, 50.0, 64, 48, crf=10) as w:
        for f in frames:
            w.write(f)
    assert not (tmp_path / "cam0.mp4.part").exists()
    info = video_info(path)
    assert (info.frames, info.fps, info.width, info.height, info.codec) == (6, 50.0, 64, 48, "h264")
    back = list(read_frames(path))
    assert len(back) == 6
    for a, b in zip(frames, back, strict=True):
        assert np.abs(a.astype(int) - b.astype(int)).mean() < 3.0


def test_failed_writing_leaves_no_video(tmp_path):
    path = tmp_path / "cam0.mp4"
    with pytest.raises(RuntimeError), VideoWriter(path, 25.0, 32, 32) as w:
        w.write(np.zeros((32, 32, 3), np.uint8))
        raise RuntimeError("renderer failed")
    assert not path.exists() and not (tmp_path / "cam0.mp4.part").exists()


def test_bad_frames_and_files(tmp_path):
    with pytest.raises(InputError, match=r"a\.mp4: width and height must be even"):
        VideoWriter(tmp_path / "a.mp4", 25.0, 33, 32)
    w = VideoWriter(tmp_path / "b.mp4", 25.0, 32, 32)
    with pytest.raises(ValueError, match="uint8 of shape"):
        w.write(np.zeros((32, 32), np.uint8))
    w.abort()
    junk = tmp_path / "junk.mp4"
    junk.write_bytes(b"not a video")
    with pytest.raises(InputError, match="junk.mp4: cannot be read as a video"):
        video_info(junk)
    with pytest.raises(InputError, match="no such video"):
        video_info(tmp_path / "missing.mp4")


def test_image_folder_round_trip_is_exact_and_a_failure_leaves_nothing(tmp_path):
    from gaitfit.image import open_stream
    from gaitfit.io.video import ImageFolderWriter

    rng = np.random.default_rng(1)
    frames = [rng.integers(0, 256, (24, 40, 3), dtype=np.uint8) for _ in range(5)]
    path = tmp_path / "video" / "cam0"
    path.parent.mkdir()
    with ImageFolderWriter(path, 40, 24) as w:
        for f in frames:
            w.write(f)
    assert sorted(p.name for p in path.iterdir()) == [f"{i:06d}.png" for i in range(5)]
    assert not (tmp_path / "video" / "cam0.part").exists()
    back = list(open_stream("cam0", path).iter_frames())
    assert len(back) == 5 and all(np.array_equal(a, b) for a, b in zip(frames, back, strict=True))
    with pytest.raises(ValueError, match="uint8 of shape"), ImageFolderWriter(tmp_path / "cam1", 40, 24) as w:
        w.write(frames[0])
        w.write(frames[0][:, :20])
    assert not (tmp_path / "cam1").exists() and not (tmp_path / "cam1.part").exists()


def _x264_capabilities(options: dict[str, str]) -> list[str]:
    """The CPU features x264 says it uses ("using cpu capabilities: …") when opened with ``options``."""
    import io
    from fractions import Fraction

    import av
    import av.logging

    level = av.logging.get_level()
    av.logging.set_level(av.logging.INFO)
    try:
        with av.logging.Capture() as logs:
            container = av.open(io.BytesIO(), "w", format="mp4")
            stream = container.add_stream("libx264", rate=Fraction(25))
            stream.width, stream.height, stream.pix_fmt = 64, 64, "yuv420p"
            stream.options = {"threads": "1", **options}
            for packet in stream.encode(
                av.VideoFrame.from_ndarray(np.zeros((64, 64, 3), np.uint8), format="rgb24")
            ):
                container.mux(packet)
            container.close()
    finally:
        av.logging.set_level(level)
    lines = [text for _, _, text in logs if "using cpu capabilities:" in text]
    assert len(lines) == 1, logs
    return lines[0].split(":", 1)[1].split()


def test_x264_runs_without_its_avx512_code_and_with_every_other_feature_it_detects():
    """x264's AVX-512 code reads an uninitialised stack value (io.video): with ``x264_options`` x264
    uses exactly the features it picks by itself but AVX-512 (all of them on a CPU without it)."""
    own, ours = _x264_capabilities({}), _x264_capabilities(x264_options())
    assert "AVX512" not in ours
    assert ours == [c for c in own if c != "AVX512"], (own, ours)
    assert ("AVX512" in own) == bool(x264_options())  # nothing passed where there is nothing to clear


def test_a_video_with_x264s_options_reads_back(tmp_path):
    """A video written with x264's options reads back: every frame, the size, the content.

    (x264 ignores a parameter it cannot parse, with a log line only; that the flag takes effect was
    checked by hand: two syntheses of the UU rig give the same bytes with it, not without it.)"""
    frames = [np.full((120, 164, 3), 40 * i, np.uint8) for i in range(4)]
    with VideoWriter(tmp_path / "a.mp4", 25, 164, 120) as w:
        for f in frames:
            w.write(f)
    back = list(read_frames(tmp_path / "a.mp4"))
    assert len(back) == 4
    assert max(float(np.max(np.abs(a.astype(int) - b))) for a, b in zip(back, frames, strict=True)) <= 3
