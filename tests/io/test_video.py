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


def _x264():
    """PyAV's libx264, its CPU feature names and the features it detects here (x264.h's API)."""
    import ctypes
    from pathlib import Path

    import av

    root = Path(av.__file__).resolve().parent
    found = [p for d in (root.parent / "av.libs", root / ".dylibs") for p in sorted(d.glob("libx264*"))]
    if not found:
        pytest.skip("PyAV without its own libx264: x264 chooses its CPU features")

    class Name(ctypes.Structure):
        _fields_ = [("name", ctypes.c_char_p), ("flags", ctypes.c_uint32)]

    lib = ctypes.CDLL(str(found[0]))
    lib.x264_cpu_detect.restype = ctypes.c_uint32
    names = {}
    for entry in (Name * 64).in_dll(lib, "x264_cpu_names"):
        if not entry.name:
            break
        names[entry.name.decode()] = entry.flags
    return names, int(lib.x264_cpu_detect())


def test_x264_is_given_the_cpu_features_it_detects_without_avx512():
    """x264's AVX-512 code reads an uninitialised stack value (io.video): exactly that flag is
    cleared where the CPU has it, and nothing is passed where it has not."""
    names, detected = _x264()
    avx512 = names["AVX512"] & ~names["AVX2"]
    assert avx512 and avx512 & names["AVX2"] == 0
    if detected & avx512:
        assert x264_options() == {"x264-params": f"asm={detected & ~avx512}"}
    else:
        assert x264_options() == {}


def test_a_video_with_x264s_options_reads_back(tmp_path):
    """x264 takes the options (an unknown asm value would fail to open the encoder)."""
    frames = [np.full((120, 164, 3), 40 * i, np.uint8) for i in range(4)]
    with VideoWriter(tmp_path / "a.mp4", 25, 164, 120) as w:
        for f in frames:
            w.write(f)
    back = list(read_frames(tmp_path / "a.mp4"))
    assert len(back) == 4
    assert max(float(np.max(np.abs(a.astype(int) - b))) for a, b in zip(back, frames, strict=True)) <= 3
