"""Head detection in foreground masks (ch. 9.2, 9.1–9.3)."""

from __future__ import annotations

import subprocess
import sys

import cv2
import numpy as np
import pytest

from gaitfit.init import coarse_head, find_head, head_template, row_profile


def figure(h: int = 240, w: int = 320, head=(150.0, 40.0), H: int = 24) -> np.ndarray:
    """A standing figure: an elliptic head of height H centred at ``head`` above neck, trunk, legs."""
    m = np.zeros((h, w), np.uint8)
    cx, cy = head
    cv2.ellipse(m, (int(cx), int(cy)), (int(0.37 * H), H // 2), 0, 0, 360, 1, -1)
    cv2.rectangle(m, (int(cx - 0.2 * H), int(cy + H // 2)), (int(cx + 0.2 * H), int(cy + 0.8 * H)), 1, -1)
    cv2.rectangle(m, (int(cx - 0.9 * H), int(cy + 0.8 * H)), (int(cx + 0.9 * H), int(cy + 4 * H)), 1, -1)
    cv2.rectangle(m, (int(cx - 0.6 * H), int(cy + 4 * H)), (int(cx + 0.6 * H), int(cy + 7.5 * H)), 1, -1)
    return m.astype(bool)


def test_row_profile_is_mass_and_centroid():
    m = np.zeros((4, 10), bool)
    m[1, 2:5] = True  # mass 3, centroid 3
    m[2, [0, 9]] = True  # mass 2, centroid 4.5
    mass, centroid = row_profile(m)
    np.testing.assert_array_equal(mass, [0, 3, 2, 0])
    np.testing.assert_allclose(centroid[1:3], [3.0, 4.5])
    assert np.isnan(centroid[0]) and np.isnan(centroid[3])


@pytest.mark.parametrize("head", [(150.0, 40.0), (60.0, 25.0), (270.0, 52.0)])
def test_coarse_head_finds_the_head_of_a_figure(head):
    o = coarse_head(figure(head=head), head_rows=24)
    assert o.present and o.rows == 24
    # the window starts at the head's first row; the figure's head ellipse is 24 rows high
    assert abs(o.xy[0] - head[0]) < 0.6 and abs(o.xy[1] - head[1]) < 1.0
    assert abs(o.top[1] - (head[1] - 12)) <= 1.0


def test_head_rows_default_from_the_silhouette_height():
    o = coarse_head(figure(H=24))  # the figure is 8 H high: H ≈ 0.12 · 192 = 23
    assert o.present and 21 <= o.rows <= 25


def test_no_person_no_head():
    assert not coarse_head(np.zeros((240, 320), bool)).present
    noise = np.zeros((240, 320), bool)
    noise[::7, ::5] = True  # speckle over the whole image: rows massive, but no compact head
    noise[100:103, :] = True
    assert not find_head(noise[:, :3]).present  # too narrow for a head anywhere
    thin = np.zeros((240, 320), bool)
    thin[20:200, 150] = True  # a pole one pixel wide
    assert not coarse_head(thin, head_rows=24).present


def test_correlation_scores_a_head_higher_than_a_box():
    H = 24
    head = find_head(figure(H=H), head_rows=H)
    box = np.zeros((240, 320), bool)
    box[30:220, 100:220] = True  # a wall-like blob: rows massive from the top, nothing head-like
    blob = find_head(box, head_rows=H)
    assert head.present and blob.present
    assert head.score > 0.6 and blob.score < head.score - 0.3  # 0.76 and 0.36


def test_refined_peak_is_the_template_position_on_the_template_itself():
    t = head_template(30) > 0.5
    m = np.zeros((200, 200), bool)
    th, tw = t.shape
    m[40 : 40 + th, 70 : 70 + tw] = t  # the template's centre at (70 + tw//2, 40 + th//2)
    o = find_head(m, head_rows=30, refine=True)
    assert o.score == pytest.approx(1.0, abs=1e-4)
    np.testing.assert_allclose(o.xy, [70 + tw // 2, 40 + th // 2], atol=0.51)


def test_heads_in_a_synthetic_trial_within_a_pixel(tmp_path):
    """Against the projected true head centre (ground_truth/head.csv), on the true silhouettes."""
    from gaitfit.camera import read_cameras
    from gaitfit.io.results import read_joints_csv

    trial = tmp_path / "walk"
    proc = subprocess.run([sys.executable, "-m", "gaitfit.cli", "synth", str(trial), "--frames", "12",
                           "--fps", "25", "--width", "320", "--height", "240", "--seed", "3"],
                          capture_output=True, text=True, timeout=600)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    cams = read_cameras(trial / "cameras.toml")
    truth = read_joints_csv(trial / "ground_truth" / "head.csv", ("head", "head_top"))["joints"]
    for c, cam in cams.items():
        err = []
        for f in range(12):
            m = cv2.imread(str(trial / "ground_truth" / "masks" / c / f"{f:06d}.png"), cv2.IMREAD_GRAYSCALE)
            o = find_head(m > 127)
            assert o.present, (c, f)
            err.append(np.linalg.norm(o.xy - cam.project(truth[f, 0])))
        assert np.median(err) < 1.5, (c, np.round(err, 2))
