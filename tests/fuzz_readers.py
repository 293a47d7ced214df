"""Seeded mutations of every file gaitfit reads, and what each reader must do with them.

Shared by ``tests/test_fuzz_readers.py`` (a few cases per reader, in CI) and
``bench/bench_fuzz.py`` (thousands). A case takes a well-formed seed file of a format, changes
it — bytes flipped, inserted or cut, the file truncated, a line deleted or doubled, a number
replaced by an extreme one (1e308, nan, a 30-digit integer, empty, a word) — and hands it to the
reader. The reader must return or raise a gaitfit error; anything else is a failure, and the case
is kept with its seed so that it can be replayed.
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gaitfit.errors import GaitfitError

EXTREMES = ("1e308", "-1e308", "nan", "inf", "0", "-1", "999999999999999999999999999999", "", "x", "1e-320")
NUMBER = re.compile(rb"-?\d+(\.\d+)?([eE][-+]?\d+)?")


@dataclass(frozen=True)
class Reader:
    """A reader under test: which seed file it reads, and how (``read(path)``)."""

    name: str
    seed: str  # path relative to the seed folder: a file, or a folder whose one file is mutated
    target: str  # the file inside ``seed`` that is mutated ("" when seed is the file)
    read: Callable[[Path], object]
    shared: bool = False  # the seed is a file of the shared real data (SHARED_SEEDS), absent without it


#: Real files of the shared data used as seeds where they are present (formats gaitfit does not write).
SHARED_SEEDS = {
    "shared/test_small.c3d": "mocap/test_small.c3d",
    "shared/test_small.mot": "mocap/test_small.mot",
    "shared/Calib.qca.txt": "multicam/pose2sim_demo/calibration/Calib.qca.txt",
    "shared/camera_array.toml": "multicam/caliscope_charuco_4cam/camera_array.toml",
    "shared/uu/cam1/config.xml": "multicam/uu_4cam/cam1/config.xml",
}


def _readers() -> list[Reader]:
    from gaitfit.body import load_model
    from gaitfit.calibration.boards import read_board
    from gaitfit.calibration.folder import read_settings
    from gaitfit.calibration.points import read_observations_csv, read_points_csv
    from gaitfit.camera import read_cameras
    from gaitfit.gait.normative import load_normative
    from gaitfit.image.camera_stream import open_stream
    from gaitfit.image.streams import open_trial_streams
    from gaitfit.io.bvh import read_bvh_angles
    from gaitfit.io.c3d import read_results_c3d
    from gaitfit.io.keypoints import read_openpose_folder
    from gaitfit.io.mocap import read_joints
    from gaitfit.io.opensim import read_mot
    from gaitfit.io.trc import read_trc
    from gaitfit.report.data import load_results
    from gaitfit.store.folder import read_results_folder

    legs = load_model("legs")

    def frames(stream) -> int:  # noqa: ANN001
        return sum(1 for _ in stream.iter_frames())

    def observations(path: Path) -> object:
        pts = read_points_csv(path.parent / "points.csv", need_frames=False)
        return read_observations_csv(path, pts, ["cam0", "cam1"])

    return [
        Reader("c3d (results)", "res/trial.c3d", "", read_results_c3d),
        Reader("c3d (motion, Plug-in Gait)", "shared/test_small.c3d", "", read_joints, shared=True),
        Reader("mot (OpenSim)", "shared/test_small.mot", "", read_mot, shared=True),
        Reader("qualisys xml", "shared/Calib.qca.txt", "", read_cameras, shared=True),
        Reader("caliscope toml", "shared/camera_array.toml", "", read_cameras, shared=True),
        Reader("opencv folder", "shared/uu", "cam1/config.xml",
               lambda p: read_cameras(p.parent.parent, size=(644, 486)), shared=True),  # fmt: skip
        Reader("trc", "res/trial.trc", "", read_trc),
        Reader("trc (motion)", "res/trial.trc", "", read_joints),
        Reader("mot", "res/trial.mot", "", read_mot),
        Reader("bvh (motion)", "res/trial.bvh", "", read_joints),
        Reader("bvh (angles)", "res/trial.bvh", "", lambda p: read_bvh_angles(p, legs)),
        Reader("asf", "asf", "s.asf", lambda p: read_joints(p.parent)),
        Reader("amc", "asf", "s.amc", lambda p: read_joints(p.parent)),
        Reader("openpose json", "trial/keypoints/cam0", "cam0_000000000002_keypoints.json",
               lambda p: read_openpose_folder(p.parent)),  # fmt: skip
        Reader("cameras.toml", "trial/cameras.toml", "", read_cameras),
        Reader("pose2sim toml", "calib/pose2sim.toml", "", read_cameras),
        Reader("opencv xml", "calib/opencv.xml", "", lambda p: read_cameras(p, size=(160, 120))),
        Reader("trial.toml", "trial", "trial.toml", lambda p: open_trial_streams(p.parent)),
        Reader("points.csv", "calib/points.csv", "", lambda p: read_points_csv(p, need_frames=False)),
        Reader("observations.csv", "calib", "observations.csv", observations),
        Reader("calibration.toml", "calib", "calibration.toml", lambda p: read_settings(p.parent)),
        Reader("board.toml", "calib/board.toml", "", read_board),
        Reader("normative json", "normative.json", "", load_normative),
        Reader("results: fit.json (report)", "res", "fit.json", lambda p: load_results(p.parent)),
        Reader("results: angles.csv (report)", "res", "angles.csv", lambda p: load_results(p.parent)),
        Reader("results: scores.json (report)", "res", "scores.json", lambda p: load_results(p.parent)),
        Reader("results: events.csv (report)", "res", "events.csv", lambda p: load_results(p.parent)),
        Reader("results: cycles.csv (report)", "res", "cycles.csv", lambda p: load_results(p.parent)),
        Reader("results: fit.json (db)", "res", "fit.json", lambda p: read_results_folder(p.parent)),
        Reader("results: spatiotemporal (db)", "res", "spatiotemporal.json",
               lambda p: read_results_folder(p.parent)),  # fmt: skip
        Reader("video (mp4)", "video/cam0.mp4", "", lambda p: frames(open_stream("cam0", p))),
        Reader("image folder (png)", "trial/video/cam0", "000002.png",
               lambda p: frames(open_stream("cam0", p.parent))),  # fmt: skip
    ]


def readers(names: list[str] | None = None) -> list[Reader]:
    """The readers (all, or those named)."""
    out = _readers()
    return out if names is None else [r for r in out if r.name in names]


def build_seeds(root: Path, shared_data: Path | None = None) -> Path:
    """Well-formed seed files of every format into ``root`` (a few seconds: a tiny trial analysed).

    Files of ``shared_data`` (:data:`SHARED_SEEDS`) are copied in where they exist.
    """
    from gaitfit.camera import read_cameras
    from gaitfit.io.video import VideoWriter

    root.mkdir(parents=True, exist_ok=True)
    small = ("--frames", "6", "--width", "160", "--height", "120", "--cameras", "2", "--seed", "2")
    analyze = ["analyze", str(root / "trial"), "--out", str(root / "res"), "--motion-model", "none"]
    for args in (["synth", str(root / "trial"), *small, "--lossless"], analyze):
        proc = subprocess.run([sys.executable, "-m", "gaitfit.cli", *args], capture_output=True, text=True)
        assert proc.returncode == 0, proc.stderr[-2000:]
    if not (root / "res" / "scores.json").exists():
        (root / "res" / "scores.json").write_text(json.dumps({"gps_deg": {"l": 3.1, "r": 3.4, "overall": 3.3},
                                                              "gvs_deg": {"knee_flex_l": 4.2}}))  # fmt: skip
    root.joinpath("video").mkdir(exist_ok=True)
    with VideoWriter(root / "video" / "cam0.mp4", 25.0, 32, 24) as w:
        rng = np.random.default_rng(0)
        for _ in range(6):
            w.write(rng.integers(0, 255, (24, 32, 3), dtype=np.uint8))
    _asf(root / "asf")
    calib = root / "calib"
    calib.mkdir()
    cams = read_cameras(root / "trial" / "cameras.toml")
    _pose2sim_and_opencv(calib, cams)
    (calib / "points.csv").write_text(
        "point,kind,x_m,y_m,z_m\n"
        + "".join(f"p{i},control,{i % 3 * 0.5},{i // 3 * 0.5},0\n" for i in range(9))
    )
    rows = ["point,camera,x_px,y_px"] + [f"p{i},cam{k},{40 + 10 * i},{30 + 5 * i + k}" for i in range(9)
                                         for k in range(2)]  # fmt: skip
    (calib / "observations.csv").write_text("\n".join(rows) + "\n")
    (calib / "calibration.toml").write_text('[calibration]\ncameras = ["cam0", "cam1"]\nfps = 25.0\n'
                                            'sigma_px = 0.5\ninterior = ["c", "h"]\n')  # fmt: skip
    (calib / "board.toml").write_text('[board]\ntype = "charuco"\ncolumns = 5\nrows = 7\nsquare_m = 0.04\n'
                                      'marker_m = 0.03\ndictionary = "DICT_4X4_50"\n')  # fmt: skip
    (root / "normative.json").write_text(json.dumps(_normative()))
    for name, source in SHARED_SEEDS.items():
        if shared_data is not None and (shared_data / source).is_file():
            (root / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(shared_data / source, root / name)
    return root


def _asf(folder: Path) -> None:
    folder.mkdir()
    bones = [("lhipjoint", (1, 0, 0), 4.5, ""), ("lfemur", (0, -1, 0), 18.0, "rx ry rz"),
             ("ltibia", (0, -1, 0), 18.0, "rx"), ("lfoot", (0, 0, 1), 4.5, "rx rz"),
             ("rhipjoint", (-1, 0, 0), 4.5, ""), ("rfemur", (0, -1, 0), 18.0, "rx ry rz"),
             ("rtibia", (0, -1, 0), 18.0, "rx"), ("rfoot", (0, 0, 1), 4.5, "rx rz")]  # fmt: skip
    data = "".join(
        f"  begin\n     id {i}\n     name {n}\n     direction {' '.join(map(str, d))}\n     length {length}\n"
        f"     axis 0 0 0 XYZ\n{'    dof ' + dof if dof else ''}\n  end\n"
        for i, (n, d, length, dof) in enumerate(bones, 1)
    )
    (folder / "s.asf").write_text(
        ":version 1.10\n:name test\n:units\n  mass 1.0\n  length 0.45\n  angle deg\n:root\n"
        "   order TX TY TZ RX RY RZ\n   axis XYZ\n   position 0 0 0\n   orientation 0 0 0\n:bonedata\n"
        + data + ":hierarchy\n  begin\n    root lhipjoint rhipjoint\n    lhipjoint lfemur\n"
        "    lfemur ltibia\n    ltibia lfoot\n    rhipjoint rfemur\n    rfemur rtibia\n"
        "    rtibia rfoot\n  end\n"
    )
    frame = ("{n}\nroot 0 36 {n} 0 0 0\nlfemur {n} 0 0\nltibia {k}\nlfoot 0 0\nrfemur 0 0 0\nrtibia 0\n"
             "rfoot 0 0\n")  # fmt: skip
    body = "".join(frame.format(n=n, k=3 * n) for n in range(1, 9))
    (folder / "s.amc").write_text(":FULLY-SPECIFIED\n:DEGREES\n" + body)


def _pose2sim_and_opencv(folder: Path, cams: dict) -> None:
    import cv2

    text = []
    xml = cv2.FileStorage(str(folder / "opencv.xml"), cv2.FILE_STORAGE_WRITE | cv2.FILE_STORAGE_FORMAT_XML)
    for name, cam in cams.items():
        K, dist, R, t = cam.to_opencv()
        rvec = cv2.Rodrigues(R)[0].ravel()
        text.append(f'[{name}]\nname = "{name}"\nsize = [ {cam.width}.0, {cam.height}.0]\n'
                    f"matrix = {np.round(K, 6).tolist()}\ndistortions = {np.round(dist[:4], 8).tolist()}\n"
                    f"rotation = {np.round(rvec, 8).tolist()}\ntranslation = {np.round(t, 6).tolist()}\n"
                    "fisheye = false\n")  # fmt: skip
        if name == "cam0":
            xml.write("CameraMatrix", K)
            xml.write("DistortionCoeffs", np.asarray(dist[:5], float).reshape(5, 1))
            xml.write("Rotation", rvec.reshape(3, 1))
            xml.write("Translation", (1000.0 * t).reshape(3, 1))
    xml.release()
    (folder / "pose2sim.toml").write_text("\n".join(text) + '[metadata]\nadjusted = false\nerror = 0.0\n')


def _normative() -> dict:
    pct = np.arange(0, 101, 2.0)
    ph = 2 * np.pi * pct / 100

    def ch(mean: np.ndarray, sd: float) -> list:
        return [[float(p), float(m - sd), float(m + sd)] for p, m in zip(pct, mean, strict=True)]

    zero = ch(0 * ph, 1.0)
    return {"Fuzz": {"Free": {
        "HipAngles": {"X": ch(30 * np.cos(ph) + 10, 4.0), "Y": ch(5 * np.sin(ph), 2.0), "Z": zero},
        "KneeAngles": {"X": ch(30 * (1 - np.cos(ph)), 5.0), "Y": zero, "Z": zero},
        "AnkleAngles": {"X": ch(10 * np.sin(ph), 3.0), "Y": zero, "Z": zero},
        "PelvisAngles": {"X": ch(10 + 2 * np.sin(2 * ph), 3.0), "Y": zero, "Z": zero},
    }}}  # fmt: skip


def mutate(data: bytes, rng: np.random.Generator) -> bytes:
    """One seeded change of a file's bytes."""
    b = bytearray(data)
    kind = int(rng.integers(0, 8))
    if not b:
        return bytes(rng.integers(0, 256, 16, dtype=np.uint8))
    if kind == 0:  # flip 1-4 bytes
        for _ in range(int(rng.integers(1, 5))):
            b[int(rng.integers(0, len(b)))] = int(rng.integers(0, 256))
    elif kind == 1:  # truncate
        b = b[: int(rng.integers(0, len(b)))]
    elif kind == 2:  # insert random bytes
        i = int(rng.integers(0, len(b) + 1))
        b[i:i] = bytes(rng.integers(0, 256, int(rng.integers(1, 64)), dtype=np.uint8))
    elif kind == 3:  # delete a run
        i = int(rng.integers(0, len(b)))
        del b[i : i + int(rng.integers(1, 256))]
    elif kind == 4:  # duplicate a run
        i = int(rng.integers(0, len(b)))
        b[i:i] = b[i : i + int(rng.integers(1, 512))]
    else:  # a number replaced by an extreme one (text formats: most of their content)
        numbers = list(NUMBER.finditer(bytes(b)))
        if not numbers:
            b[int(rng.integers(0, len(b)))] = int(rng.integers(0, 256))
        else:
            m = numbers[int(rng.integers(0, len(numbers)))]
            b[m.start() : m.end()] = EXTREMES[int(rng.integers(0, len(EXTREMES)))].encode()
    return bytes(b)


@dataclass
class Tally:
    """What the cases of one reader ended in."""

    results: int = 0
    gaitfit_errors: int = 0
    other: int = 0
    examples: list | None = None

    def as_dict(self) -> dict:
        return {"result": self.results, "gaitfit_error": self.gaitfit_errors, "other_exception": self.other,
                "examples": self.examples or []}  # fmt: skip


def run_cases(reader: Reader, seeds: Path, work: Path, cases: range, base_seed: int = 0) -> Tally:
    """Mutated copies of the reader's seed, case by case; the seed of case i is (base_seed, i)."""
    tally = Tally(examples=[])
    src = seeds / reader.seed
    original = (src / reader.target if reader.target else src).read_bytes()
    for i in cases:
        rng = np.random.default_rng([base_seed, i])
        case = work / f"case{i}"
        if src.is_dir():
            shutil.copytree(src, case, ignore=shutil.ignore_patterns(".gaitfit-*"))
            path = case / reader.target
        else:
            case.mkdir(parents=True)
            path = case / src.name
        path.write_bytes(mutate(original, rng))
        try:
            reader.read(path)
            tally.results += 1
        except GaitfitError:
            tally.gaitfit_errors += 1
        except Exception as exc:  # noqa: BLE001 - what the fuzzing is for
            tally.other += 1
            if len(tally.examples) < 5:
                frame = traceback.extract_tb(exc.__traceback__)[-1]
                tally.examples.append({"case": i, "exception": f"{type(exc).__name__}: {str(exc)[:200]}",
                                       "at": f"{Path(frame.filename).name}:{frame.lineno}"})  # fmt: skip
        finally:
            shutil.rmtree(case, ignore_errors=True)
    return tally
