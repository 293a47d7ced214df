"""Head track: triangulation, path, heading, master camera, body height (ch. 9.3, R9.4)."""

from __future__ import annotations

import numpy as np
import pytest

from gaitfit.camera import Camera
from gaitfit.errors import MeasurementError
from gaitfit.init import HeadObservation, track_head

FPS = 25.0


def rig() -> list[Camera]:
    """Two side views (along ±y), one from the front and one from behind the walkway (along x)."""
    target = [0.0, 0.0, 1.0]
    pos = {"side_a": [0.0, -4.0, 1.2], "side_b": [0.5, 4.5, 1.5],
           "front": [6.0, 0.3, 1.4], "back": [-6.0, -0.2, 1.3]}  # fmt: skip
    return [Camera.looking_at(n, p, target, 700.0, 640, 480) for n, p in pos.items()]


def walk(heading_deg: float, n: int = 75, speed: float = 1.3):
    """Head and head-top points of a subject walking straight through the origin, bobbing 2 cm."""
    t = (np.arange(n) - n / 2) / FPS
    u = np.array([np.cos(np.radians(heading_deg)), np.sin(np.radians(heading_deg))])
    xy = t[:, None] * speed * u
    z = 1.63 + 0.02 * np.sin(2 * np.pi * 1.8 * t)
    head = np.column_stack([xy, z])
    top = head + [0.0, 0.0, 0.11]
    return head, top


def observe(cams, head, top, hide=()):
    out = []
    for f in range(len(head)):
        row = []
        for k, c in enumerate(cams):
            if (f, k) in hide:
                row.append(HeadObservation(False, np.full(2, np.nan), np.full(2, np.nan), 0, np.nan))
            else:
                row.append(HeadObservation(True, c.project(head[f]), c.project(top[f]), 20, 0.9))
        out.append(row)
    return out


@pytest.mark.parametrize("heading", [0.0, 180.0, 20.0, -160.0])
def test_heading_path_height_and_master(heading):
    cams = rig()
    head, top = walk(heading)
    tr = track_head(cams, observe(cams, head, top), FPS)
    np.testing.assert_allclose(tr.head, head, atol=1e-6)
    err = np.degrees((tr.heading - np.radians(heading) + np.pi) % (2 * np.pi) - np.pi)
    assert np.max(np.abs(err)) < 0.5
    np.testing.assert_allclose(tr.path, head[:, :2], atol=2e-3)  # the bob is vertical; z is dropped
    assert np.linalg.norm(tr.velocity, axis=1) == pytest.approx(np.full(len(head), 1.3), rel=1e-3)
    assert tr.height_m == pytest.approx(np.median(top[:, 2]), abs=1e-6)
    assert cams[tr.master].name in ("side_a", "side_b")
    assert tr.side_view[2] < 0.5 and tr.side_view[3] < 0.5  # front and back see the subject head-on
    assert np.nanmax(tr.reprojection_px) < 1e-6 and np.all(tr.views == 4)


def test_frames_seen_by_fewer_than_two_cameras():
    cams = rig()
    head, top = walk(0.0)
    hide = {(f, k) for f in range(30, 40) for k in (0, 1, 2)}  # only "back" sees frames 30-39
    tr = track_head(cams, observe(cams, head, top, hide), FPS)
    assert np.all(np.isnan(tr.head[30:40])) and np.all(tr.views[30:40] < 2)
    assert np.all(np.isfinite(tr.path))  # bridged on the floor
    np.testing.assert_allclose(tr.path[30:40], head[30:40, :2], atol=5e-3)
    # the master counts only the frames a camera sees
    hide = {(f, 0) for f in range(75)}
    tr = track_head(cams, observe(cams, head, top, hide), FPS)
    assert cams[tr.master].name == "side_b" and tr.side_view[0] == 0.0


def test_no_track_without_two_views():
    cams = rig()
    head, top = walk(0.0, n=10)
    hide = {(f, k) for f in range(10) for k in range(1, 4)}
    with pytest.raises(MeasurementError, match="two cameras in 0 of 10 frames"):
        track_head(cams, observe(cams, head, top, hide), FPS)


def test_on_a_treadmill_the_head_tells_no_heading():
    cams = rig()
    head, top = walk(0.0, speed=0.0)
    head[:, 1] += 0.03 * np.sin(2 * np.pi * 0.9 * np.arange(len(head)) / FPS)  # sideways sway
    tr = track_head(cams, observe(cams, head, top + (head - walk(0.0, speed=0.0)[0])), FPS)
    assert tr.treadmill and tr.master == -1
    assert np.all(np.isnan(tr.heading)) and np.all(np.isnan(tr.side_view))
    assert tr.height_m == pytest.approx(np.median(top[:, 2]), abs=1e-3)
