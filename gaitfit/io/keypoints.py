"""2D keypoints in OpenPose's JSON format: reading, layout detection, camera and person matching.

A trial's ``keypoints/<id>/`` folder holds one JSON file per frame (DESIGN §4), as written by
OpenPose (``000000000012_keypoints.json``) or Pose2Sim (``cam01.0012.json``). Each file holds
``{"people": [{"pose_keypoints_2d": [x0, y0, c0, x1, y1, c1, ...]}, ...]}`` with pixel coordinates
(origin at the centre of the top-left pixel, x right, y down) and a detection confidence; OpenPose
writes ``(0, 0, 0)`` for a keypoint it did not find. The two 25-point layouts ``BODY_25`` and
``BODY_25B`` share the file format but order the joints differently; ``layout="auto"`` tells them
apart from the data.
"""

from __future__ import annotations

import json
import logging
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gaitfit.errors import InputError, KeypointError
from gaitfit.io.atomic import atomic_write_text
from gaitfit.io.jsonfile import read_json

__all__ = [
    "BODY_25",
    "BODY_25B",
    "LAYOUTS",
    "N_KEYPOINTS",
    "KeypointSequence",
    "choose_person",
    "detect_layout",
    "frame_number",
    "layout_indices",
    "match_cameras",
    "read_keypoints_dir",
    "read_openpose_folder",
    "write_openpose_folder",
]

log = logging.getLogger(__name__)

#: Number of keypoints of both supported layouts.
N_KEYPOINTS = 25

_BODY_25_NAMES = (
    "nose", "neck", "shoulder_r", "elbow_r", "wrist_r", "shoulder_l", "elbow_l", "wrist_l",
    "mid_hip", "hip_r", "knee_r", "ankle_r", "hip_l", "knee_l", "ankle_l",
    "eye_r", "eye_l", "ear_r", "ear_l",
    "toe_l", "small_toe_l", "heel_l", "toe_r", "small_toe_r", "heel_r",
)  # fmt: skip
_BODY_25B_NAMES = (
    "nose", "eye_l", "eye_r", "ear_l", "ear_r", "shoulder_l", "shoulder_r", "elbow_l", "elbow_r",
    "wrist_l", "wrist_r", "hip_l", "hip_r", "knee_l", "knee_r", "ankle_l", "ankle_r",
    "upper_neck", "head_top",
    "toe_l", "small_toe_l", "heel_l", "toe_r", "small_toe_r", "heel_r",
)  # fmt: skip

#: OpenPose BODY_25: our joint name -> keypoint index (``toe`` = big toe).
BODY_25: Mapping[str, int] = MappingProxyType({n: i for i, n in enumerate(_BODY_25_NAMES)})
#: OpenPose BODY_25B (used by Pose2Sim): our joint name -> keypoint index. It has no base-of-neck
#: point; ``upper_neck`` and ``head_top`` are its own.
BODY_25B: Mapping[str, int] = MappingProxyType({n: i for i, n in enumerate(_BODY_25B_NAMES)})
#: The supported layouts by name.
LAYOUTS: Mapping[str, Mapping[str, int]] = MappingProxyType({"BODY_25": BODY_25, "BODY_25B": BODY_25B})

# Layout detection (see detect_layout). Ankles lie a few centimetres from the heels and toes of the
# same foot, eyes a body height away. BODY_25 has its ankles at 11 and 14, BODY_25B at 15 and 16;
# the feet (19..24) are at the same indices in both layouts.
_FEET = (19, 20, 21, 22, 23, 24)
_ANKLES = {"BODY_25": (11, 14), "BODY_25B": (15, 16)}
# A point at the midpoint of two others: BODY_25 neck (1) between the shoulders (2, 5), BODY_25B
# upper neck (17) between the shoulders (5, 6). (BODY_25's mid-hip 8 has no BODY_25B counterpart
# to compare with; in BODY_25B index 8 is an elbow.)
_MIDPOINTS = {"BODY_25": ((1, 2, 5),), "BODY_25B": ((17, 5, 6),)}
_CLEAR_RATIO = 0.5  # one layout's residual must be below half the other's to cast a vote
_MAJORITY = 0.8  # fraction of votes needed for a decision

_SUFFIX_RE = re.compile(r"[\s_.\-]*(json|keypoints|openpose|pose|2d)$")


@dataclass(frozen=True)
class KeypointSequence:
    """The 2D keypoints of one camera over a sequence of frames.

    Attributes
    ----------
    camera : str
        Name of the folder the keypoints come from (matched to a camera by :func:`match_cameras`).
    layout : str
        ``"BODY_25"`` or ``"BODY_25B"``; see :data:`LAYOUTS`.
    frames : tuple of int
        Frame numbers parsed from the file names, ascending.
    people : tuple of ndarray
        One read-only array per frame, shape (P, 25, 3): x (px), y (px), confidence. A missing
        keypoint has confidence 0 and x = y = nan. P may be 0.
    source : pathlib.Path
        The folder read.
    """

    camera: str
    layout: str
    frames: tuple[int, ...]
    people: tuple[NDArray[np.float64], ...]
    source: Path

    def __len__(self) -> int:
        """Return the number of frames."""
        return len(self.frames)

    def index_of(self, frame: int) -> int:
        """Return the position of a frame number in :attr:`frames`.

        Raises
        ------
        InputError
            If the frame has no keypoint file.
        """
        try:
            return self.frames.index(frame)
        except ValueError:
            raise InputError(f"{self.source}: no keypoint file for frame {frame}") from None

    def joints(self, frame_index: int, person: int, names: Sequence[str]) -> NDArray[np.float64]:
        """Return named keypoints of one person in one frame.

        Parameters
        ----------
        frame_index : int
            Position in :attr:`frames` (not the frame number; see :meth:`index_of`).
        person : int
            Index of the person in that frame.
        names : sequence of str
            Our joint names, e.g. ``["hip_l", "knee_l"]``; see :data:`BODY_25`, :data:`BODY_25B`.

        Returns
        -------
        ndarray, shape (J, 3)
            x (px), y (px), confidence per name (a copy).

        Raises
        ------
        InputError
            If a name is not in the layout, or the frame or person index is out of range.
        """
        if not 0 <= frame_index < len(self.people):
            raise InputError(f"frame_index: {frame_index} out of range 0..{len(self.people) - 1}")
        arr = self.people[frame_index]
        if not 0 <= person < arr.shape[0]:
            raise InputError(
                f"person: {person} out of range; frame {self.frames[frame_index]} of "
                f"{self.source} has {arr.shape[0]} people"
            )
        return arr[person, layout_indices(self.layout, names)].copy()


def layout_indices(layout: str, names: Sequence[str]) -> NDArray[np.intp]:
    """Return the keypoint indices of joint names in a layout.

    Parameters
    ----------
    layout : str
        ``"BODY_25"`` or ``"BODY_25B"``.
    names : sequence of str
        Our joint names.

    Returns
    -------
    ndarray of int, shape (J,)

    Raises
    ------
    InputError
        If the layout or a name is unknown.

    Examples
    --------
    >>> layout_indices("BODY_25B", ["hip_l", "heel_r"]).tolist()
    [11, 24]
    """
    if layout not in LAYOUTS:
        raise InputError(f"layout: unknown {layout!r}; expected one of {sorted(LAYOUTS)}")
    mapping = LAYOUTS[layout]
    unknown = [n for n in names if n not in mapping]
    if unknown:
        raise InputError(f"names: {unknown} not in layout {layout}; known: {sorted(mapping)}")
    return np.array([mapping[n] for n in names], dtype=np.intp)


def frame_number(path: str | Path) -> int:
    """Parse the frame number from a keypoint file name: the last group of digits of its stem.

    Parameters
    ----------
    path : str or pathlib.Path
        File name or path.

    Returns
    -------
    int

    Raises
    ------
    KeypointError
        If the name holds no digits.

    Examples
    --------
    >>> frame_number("cam01.0012.json"), frame_number("000000000012_keypoints.json")
    (12, 12)
    """
    p = Path(path)
    digits = re.findall(r"\d+", p.name.removesuffix(".json"))
    if not digits:
        raise KeypointError(f"{p}: no frame number in the file name")
    if len(digits[-1].lstrip("0")) > 12:  # OpenPose pads to 12 digits; more is not a frame number
        raise KeypointError(f"{p}: frame number {digits[-1]} in the file name is too large")
    return int(digits[-1])


def _parse_file(path: Path) -> NDArray[np.float64]:
    """Read one OpenPose JSON file into an array of shape (P, 25, 3) with nan for missing."""
    doc = read_json(path, error=KeypointError)
    if not isinstance(doc, dict) or not isinstance(doc.get("people"), list):
        raise KeypointError(f'{path}: no "people" list at the top level')
    rows = []
    for i, person in enumerate(doc["people"]):
        values = person.get("pose_keypoints_2d") if isinstance(person, dict) else None
        if not isinstance(values, list):
            raise KeypointError(f"{path}: people[{i}] has no pose_keypoints_2d list")
        if len(values) != 3 * N_KEYPOINTS:
            raise KeypointError(
                f"{path}: people[{i}].pose_keypoints_2d has {len(values)} values; expected "
                f"{3 * N_KEYPOINTS} (25 keypoints x (x, y, confidence))"
            )
        try:
            rows.append(np.array(values, dtype=np.float64).reshape(N_KEYPOINTS, 3))
        except (TypeError, ValueError):
            raise KeypointError(f"{path}: people[{i}].pose_keypoints_2d holds non-numbers") from None
        except OverflowError:  # an integer too large for a float
            raise KeypointError(f"{path}: people[{i}].pose_keypoints_2d holds a number out of range") from None  # noqa: E501
    arr = np.array(rows, dtype=np.float64).reshape(len(rows), N_KEYPOINTS, 3)
    far = np.abs(arr[..., :2]) >= 1e6  # no image is a million pixels wide (inf and 1e300 included)
    if far.any():
        i, k, _ = np.argwhere(far)[0]
        where = arr[i, k, :2].tolist()
        raise KeypointError(f"{path}: people[{i}] keypoint {k}: {where} is no pixel position")
    missing = ~(np.isfinite(arr).all(axis=-1) & (arr[..., 2] > 0))
    arr[missing] = (np.nan, np.nan, 0.0)
    arr.flags.writeable = False
    return arr


def _read_raw(folder: Path) -> tuple[tuple[int, ...], tuple[NDArray[np.float64], ...]]:
    """Read all frames of one folder, sorted by frame number."""
    if not folder.is_dir():
        raise KeypointError(f"{folder}: not a folder")
    files = list(folder.glob("*.json"))
    odd = [p for p in files if not p.is_file()]
    if odd:
        raise KeypointError(f"{odd[0]}: is a folder (or not a regular file), not a keypoint file")
    if not files:
        raise KeypointError(f"{folder}: no keypoint files (*.json)")
    numbered = sorted((frame_number(p), p) for p in files)
    for (n0, p0), (n1, p1) in zip(numbered, numbered[1:], strict=False):
        if n0 == n1:
            raise KeypointError(f"{p1}: frame number {n1} also used by {p0.name}")
    return tuple(n for n, _ in numbered), tuple(_parse_file(p) for _, p in numbered)


def _layout_votes(people: Sequence[NDArray[np.float64]]) -> tuple[int, int]:
    """Count the persons whose geometry clearly fits BODY_25 and BODY_25B respectively."""
    if not people:
        return 0, 0
    pts = np.concatenate([np.asarray(p, dtype=np.float64)[..., :2] for p in people])
    if pts.shape[0] == 0:
        return 0, 0
    # fmin/fmax ignore nan without the warnings of nanmin/nanmax on all-nan slices
    extent = np.fmax.reduce(pts, axis=1) - np.fmin.reduce(pts, axis=1)  # (N, 2)
    scale = np.fmax.reduce(extent, axis=-1)  # (N,), nan if the person has no point
    residual = {}
    for name in LAYOUTS:
        terms = []
        for a in _ANKLES[name]:  # distance of each ankle to the nearest foot point
            d = np.linalg.norm(pts[:, a, None, :] - pts[:, _FEET, :], axis=-1)
            terms.append(np.fmin.reduce(d, axis=1))
        for m, p, q in _MIDPOINTS[name]:
            terms.append(np.linalg.norm(pts[:, m] - 0.5 * (pts[:, p] + pts[:, q]), axis=-1))
        residual[name] = np.stack(terms, axis=1)  # (N, 3), nan where not measurable
    # compare like with like: only terms measurable for both layouts (ankle k vs ankle k)
    r25, r25b = residual["BODY_25"], residual["BODY_25B"]
    both = np.isfinite(r25) & np.isfinite(r25b)
    with np.errstate(divide="ignore", invalid="ignore"):
        s25 = np.where(both, r25, 0.0).sum(axis=1) / scale
        s25b = np.where(both, r25b, 0.0).sum(axis=1) / scale
    usable = both.any(axis=1) & (scale > 0)
    votes_25 = int(np.count_nonzero(usable & (s25 < _CLEAR_RATIO * s25b)))
    votes_25b = int(np.count_nonzero(usable & (s25b < _CLEAR_RATIO * s25)))
    return votes_25, votes_25b


def _decide(votes_25: int, votes_25b: int, source: str) -> str:
    total = votes_25 + votes_25b
    if total and votes_25 >= _MAJORITY * total:
        layout = "BODY_25"
    elif total and votes_25b >= _MAJORITY * total:
        layout = "BODY_25B"
    else:
        raise KeypointError(
            f"{source}: cannot tell BODY_25 from BODY_25B (votes {votes_25}:{votes_25b} over "
            f"detected people); pass the layout explicitly"
        )
    log.info(
        "%s: keypoint layout %s (person-frames voting BODY_25: %d, BODY_25B: %d)",
        source, layout, votes_25, votes_25b,
    )  # fmt: skip
    return layout


def detect_layout(people: Sequence[ArrayLike], source: str = "keypoints") -> str:
    """Decide whether keypoints follow the BODY_25 or the BODY_25B layout.

    Every detected person votes for the layout whose anatomy its points fit clearly better: the
    ankles lie next to the foot points 19..24 (BODY_25: indices 11, 14; BODY_25B: 15, 16, where
    BODY_25 has the eyes) and a neck point lies at the midpoint of the shoulders (BODY_25: 1
    between 2 and 5; BODY_25B: 17 between 5 and 6).
    Residuals are divided by the person's extent in the image; a vote needs one layout's residual
    below half the other's. The layout with at least 80 % of the votes wins.

    Parameters
    ----------
    people : sequence of array_like, each shape (P, 25, 3)
        Keypoints per frame (x px, y px, confidence), nan for missing points.
    source : str, optional
        Names the data in messages and the log.

    Returns
    -------
    str
        ``"BODY_25"`` or ``"BODY_25B"``.

    Raises
    ------
    KeypointError
        If no person votes or neither layout has a clear majority.
    """
    return _decide(*_layout_votes([np.asarray(p, dtype=np.float64) for p in people]), source)


def _check_layout(layout: str) -> None:
    if layout != "auto" and layout not in LAYOUTS:
        raise InputError(f"layout: unknown {layout!r}; expected 'auto' or one of {sorted(LAYOUTS)}")


def read_openpose_folder(folder: str | Path, layout: str = "auto") -> KeypointSequence:
    """Read one camera's folder of OpenPose JSON files, one file per frame.

    Parameters
    ----------
    folder : str or pathlib.Path
        Folder with ``*.json`` files; the frame number is the last group of digits in each name
        (``cam01.0012.json``, ``000000000012_keypoints.json`` -> 12).
    layout : str, optional
        ``"BODY_25"``, ``"BODY_25B"`` or ``"auto"`` (decide from the data, see
        :func:`detect_layout`).

    Returns
    -------
    KeypointSequence
        ``camera`` is the folder's name.

    Raises
    ------
    KeypointError
        If the folder has no JSON files, a file is not valid JSON, has no ``people`` list, a
        person's ``pose_keypoints_2d`` does not hold 75 numbers, two files have the same frame
        number, or the layout cannot be decided. The message names the file.
    """
    _check_layout(layout)
    path = Path(folder)
    frames, people = _read_raw(path)
    if layout == "auto":
        layout = detect_layout(people, str(path))
    return KeypointSequence(path.name, layout, frames, people, path)


def write_openpose_folder(
    folder: str | Path,
    camera: str,
    frames: Sequence[int] | NDArray[np.integer],
    keypoints: ArrayLike,
    decimals: int = 3,
) -> list[Path]:
    """Write one camera's keypoints as OpenPose JSON, one file per frame (the format read here).

    Each file is ``<camera>_<frame:012d>_keypoints.json`` holding one person (or none), with
    ``(0, 0, 0)`` for a keypoint that is missing (nan or confidence 0), as OpenPose writes it.
    Every file is written atomically.

    Parameters
    ----------
    folder : str or pathlib.Path
        The camera's folder (created with its parents).
    camera : str
        Camera id, the prefix of the file names.
    frames : sequence of int or ndarray of int
        Frame numbers, shape (F,).
    keypoints : array_like, shape (F, 25, 3)
        x (px), y (px), confidence per frame; a frame whose keypoints are all missing is written
        with an empty ``people`` list.
    decimals : int, optional
        Decimals kept of every value.

    Returns
    -------
    list of pathlib.Path
        The files written, in frame order.

    Raises
    ------
    InputError
        If the shapes do not agree.
    """
    kp = np.asarray(keypoints, dtype=np.float64)
    if kp.ndim != 3 or kp.shape[1:] != (N_KEYPOINTS, 3) or len(kp) != len(frames):
        raise InputError(f"keypoints: expected shape ({len(frames)}, {N_KEYPOINTS}, 3), got {kp.shape}")
    root = Path(folder)
    root.mkdir(parents=True, exist_ok=True)
    found = np.isfinite(kp).all(axis=-1) & (kp[..., 2] > 0)
    kp = np.where(found[..., None], kp, 0.0)
    written = []
    for f, points, ok in zip(frames, kp, found, strict=True):
        values = [round(float(v), decimals) for v in points.ravel()]
        people = [{"person_id": [-1], "pose_keypoints_2d": values}] if ok.any() else []
        doc = {"version": 1.3, "people": people}
        written.append(atomic_write_text(root / f"{camera}_{int(f):012d}_keypoints.json", json.dumps(doc)))
    return written


def read_keypoints_dir(keypoints_dir: str | Path, layout: str = "auto") -> dict[str, KeypointSequence]:
    """Read a trial's ``keypoints/`` folder: one sub-folder of JSON files per camera.

    Sub-folders without JSON files are skipped (with a log warning). With ``layout="auto"`` one
    layout is decided from the people of all cameras together, so every camera gets the same one.

    Parameters
    ----------
    keypoints_dir : str or pathlib.Path
        The folder holding the per-camera sub-folders.
    layout : str, optional
        ``"BODY_25"``, ``"BODY_25B"`` or ``"auto"``.

    Returns
    -------
    dict of str to KeypointSequence
        Keyed by sub-folder name (e.g. ``"cam01_json"``), in sorted order; see
        :func:`match_cameras` for matching them to cameras.

    Raises
    ------
    KeypointError
        If ``keypoints_dir`` is not a folder, no sub-folder holds JSON files, or any file is bad.
    """
    _check_layout(layout)
    root = Path(keypoints_dir)
    if not root.is_dir():
        raise KeypointError(f"{root}: not a folder")
    raw = {}
    for sub in sorted(p for p in root.iterdir() if p.is_dir()):
        if not any(sub.glob("*.json")):
            log.warning("%s: no *.json files; skipped", sub)
            continue
        raw[sub.name] = (sub, *_read_raw(sub))
    if not raw:
        raise KeypointError(f"{root}: no sub-folder with keypoint files (*.json), one per camera")
    if not any(len(p) for _, _, people in raw.values() for p in people):
        raise KeypointError(f"{root}: no person was detected in any of its keypoint files")
    if layout == "auto":
        votes = [_layout_votes(people) for _, _, people in raw.values()]
        layout = _decide(sum(v[0] for v in votes), sum(v[1] for v in votes), str(root))
    return {
        name: KeypointSequence(name, layout, frames, people, sub)
        for name, (sub, frames, people) in raw.items()
    }


def _normalise(name: str) -> str:
    """Return a camera name reduced for fuzzy matching: ``cam01_json``, ``Cam_1`` -> ``cam1``."""
    s = name.lower().strip()
    while True:
        stripped = _SUFFIX_RE.sub("", s)
        if stripped == s or not stripped:
            break
        s = stripped
    s = re.sub(r"[^0-9a-z]", "", s)
    return re.sub(r"\d+", lambda m: str(int(m.group())), s)


def match_cameras(
    folder_names: Sequence[str], camera_names: Sequence[str]
) -> tuple[dict[str, str], dict[str, str]]:
    """Match keypoint folder names to camera names.

    In order: exact name; then the normalised name (lower case, suffixes such as ``_json`` and
    ``_keypoints`` removed, only letters and digits kept, leading zeros of numbers dropped, so
    ``cam01_json``, ``cam_01`` and ``cam1`` agree), which must be unique on both sides;
    finally the folders still unmatched are paired with the cameras still unmatched in sorted
    order, when their counts agree. Cameras without a folder are allowed.

    Parameters
    ----------
    folder_names : sequence of str
        Keypoint sub-folder names.
    camera_names : sequence of str
        Camera ids of the calibration / ``trial.toml``.

    Returns
    -------
    mapping : dict of str to str
        Folder name -> camera name, for every folder.
    how : dict of str to str
        Folder name -> ``"exact"``, ``"normalised"`` or ``"order"``, for logging.

    Raises
    ------
    KeypointError
        If names repeat, normalised names are ambiguous, or some folders cannot be matched.

    Examples
    --------
    >>> match_cameras(["cam01_json", "cam02_json"], ["cam_02", "cam_01"])[0]
    {'cam01_json': 'cam_01', 'cam02_json': 'cam_02'}
    """
    for what, names in (("keypoint folders", folder_names), ("cameras", camera_names)):
        if len(set(names)) != len(names):
            raise KeypointError(f"{what}: repeated names in {list(names)}")
    mapping: dict[str, str] = {}
    how: dict[str, str] = {}
    cams = set(camera_names)
    for f in folder_names:
        if f in cams:
            mapping[f], how[f] = f, "exact"
    left_f = [f for f in folder_names if f not in mapping]
    left_c = [c for c in camera_names if c not in mapping.values()]
    norm_f = [_normalise(f) for f in left_f]
    norm_c = [_normalise(c) for c in left_c]
    for f, nf in zip(left_f, norm_f, strict=True):
        if nf not in norm_c:
            continue
        if norm_f.count(nf) > 1 or norm_c.count(nf) > 1:
            # pairing these by order would silently swap cameras; make the user rename them
            same = [x for x, n in zip(left_f + left_c, norm_f + norm_c, strict=True) if n == nf]
            raise KeypointError(f"keypoint folders / cameras {same}: ambiguous names")
        mapping[f], how[f] = left_c[norm_c.index(nf)], "normalised"
    left_f = sorted(f for f in folder_names if f not in mapping)
    left_c = sorted(c for c in camera_names if c not in mapping.values())
    if left_f:
        if len(left_f) != len(left_c):
            raise KeypointError(
                f"keypoint folders {left_f}: cannot match to cameras {sorted(camera_names)} "
                f"(by name or, with equal counts, by order)"
            )
        for f, c in zip(left_f, left_c, strict=True):
            mapping[f], how[f] = c, "order"
    return {f: mapping[f] for f in folder_names}, {f: how[f] for f in folder_names}


def choose_person(
    people: ArrayLike,
    predicted: ArrayLike | None,
    indices: ArrayLike,
    min_confidence: float = 0.1,
) -> int | None:
    """Pick the detected person that is the subject.

    With a prediction, the person whose keypoints lie nearest the predicted image points (median
    distance over the joints present in both) is chosen. Without a prediction, or when no person
    shares a joint with it, the person with the highest summed confidence over ``indices`` wins.

    Parameters
    ----------
    people : array_like, shape (P, 25, 3)
        One frame's keypoints (x px, y px, confidence).
    predicted : array_like, shape (J, 2), or None
        Predicted image positions (px) of the joints ``indices``; nan rows are ignored.
    indices : array_like of int, shape (J,)
        Keypoint indices to compare, e.g. from :func:`layout_indices`.
    min_confidence : float, optional
        A keypoint counts as present when its confidence is at least this.

    Returns
    -------
    int or None
        Index of the chosen person; None if no person has any of the joints.

    Raises
    ------
    InputError
        If the shapes do not agree.
    """
    arr = np.asarray(people, dtype=np.float64)
    idx = np.asarray(indices, dtype=np.intp).reshape(-1)
    if arr.ndim != 3 or arr.shape[2] != 3:
        raise InputError(f"people: expected shape (P, K, 3), got {arr.shape}")
    if idx.size and (idx.min() < 0 or idx.max() >= arr.shape[1]):
        raise InputError(f"indices: out of range 0..{arr.shape[1] - 1}")
    if arr.shape[0] == 0 or idx.size == 0:
        return None
    sel = arr[:, idx]  # (P, J, 3)
    present = (sel[..., 2] >= min_confidence) & np.isfinite(sel[..., :2]).all(axis=-1)
    if not present.any():
        return None
    if predicted is not None:
        pred = np.asarray(predicted, dtype=np.float64)
        if pred.shape != (idx.size, 2):
            raise InputError(f"predicted: expected shape ({idx.size}, 2), got {pred.shape}")
    if arr.shape[0] == 1:  # the one person, nearest or most confident
        return 0
    if predicted is not None:
        common = present & np.isfinite(pred).all(axis=-1)
        if common.any():
            dist = np.linalg.norm(sel[..., :2] - pred, axis=-1)
            med = [np.median(d[c]) if c.any() else np.inf for d, c in zip(dist, common, strict=True)]
            return int(np.argmin(med))
    score = np.where(present, sel[..., 2], 0.0).sum(axis=1)
    score[~present.any(axis=1)] = -np.inf
    return int(np.argmax(score))
