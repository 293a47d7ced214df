"""The calibration page (calibration_report.html): self-contained, escaped, robust to missing keys."""

from __future__ import annotations

import copy
import html
import json
import re

import numpy as np
import pytest

import gaitfit.io.atomic as atomic
from gaitfit.calibration.report import RESIDUAL_SCALE, render_calibration_html, write_calibration_html
from gaitfit.camera import Camera
from gaitfit.errors import InputError

FIGURE = re.compile(
    r'<div class="gaitfit-figure" id="(?P<id>[^"]+)" data-section="(?P<section>[^"]+)"></div>\s*'
    r'<script type="application/json" id="(?P=id)-json">(?P<json>.*?)</script>',
    re.S,
)
TARGET = np.array([3.0, 0.0, 0.8])
RMS = {"cam0": 0.412, "cam1": 0.387, "cam2": 0.455, "cam3": 0.398}


def figures(page: str) -> dict[str, list[dict]]:
    out: dict[str, list[dict]] = {}
    for m in FIGURE.finditer(page):
        out.setdefault(m["section"], []).append(json.loads(m["json"].replace("<\\/", "</")))
    return out


def decode(value) -> np.ndarray:
    """plotly's typed-array JSON ({dtype, bdata}) or a list → float array (None → nan)."""
    if isinstance(value, dict) and "bdata" in value:
        import base64

        return np.frombuffer(base64.b64decode(value["bdata"]), dtype=value["dtype"]).astype(float)
    return np.array([np.nan if v is None else v for v in value], dtype=float)


def table(page: str, cls: str) -> str:
    m = re.search(rf'<table class="{cls}">.*?</table>', page, re.S)
    assert m, f"no table {cls}"
    return m.group(0)


def row(table_html: str, first: str) -> str:
    m = re.search(rf"<tr><th>{re.escape(first)}</th>.*?</tr>", table_html, re.S)
    assert m, f"no row {first}"
    return m.group(0)


@pytest.fixture(scope="module")
def cameras() -> dict[str, Camera]:
    positions = [(-1.0, -2.5, 2.2), (7.0, -2.5, 2.2), (7.0, 2.5, 2.2), (-1.0, 2.5, 2.2)]
    return {
        f"cam{i}": Camera.looking_at(
            f"cam{i}", p, TARGET, 1400.0, 1920, 1080, distortion=[-0.1, 0.02, 0, 0, 0]
        )
        for i, p in enumerate(positions)
    }


def make_report(cameras: dict[str, Camera]) -> dict:
    """A calibration_report.json of an LED calibration (docs/calibration.md, "Output") plus xy_px."""
    rng = np.random.default_rng(7)
    grid = [(x, y, 0.0, "control") for x in (0.0, 1.5, 3.0, 4.5, 6.0) for y in (-1.0, 0.0, 1.0)]
    grid += [(x, 0.0, z, "control") for x in (1.5, 4.5) for z in (0.9, 1.8)]
    grid += [(3.0, 0.5, 1.2, "tie"), (2.0, -0.5, 0.4, "height")]
    points = []
    for i, (x, y, z, kind) in enumerate(grid):
        xyz = np.array([x, y, z])
        xy, res = {}, {}
        for name, cam in cameras.items():
            p = cam.project(xyz)
            if 0 <= p[0] < cam.width and 0 <= p[1] < cam.height:
                xy[name] = p.round(2).tolist()
                res[name] = rng.normal(0, 0.3, 2).round(3).tolist()
        name = f"P{i + 1:02d}"
        if name == "P07":  # a reflection: far off
            res = {c: [1.6, -1.9] for c in res}
        rms = float(np.sqrt(np.mean([np.sum(np.square(r)) for r in res.values()])))
        points.append(
            {
                "point": name,
                "kind": kind,
                "xyz_m": (xyz + rng.normal(0, 4e-4, 3)).round(5).tolist(),
                "sd_m": [4e-4, 4e-4, 9e-4],
                "n_cameras": len(xy),
                "rms_px": round(rms, 3),
                "residuals_px": res,
                "xy_px": xy,
            }
        )
    cams = {}
    for k, (name, cam) in enumerate(cameras.items()):
        om, ph, ka = np.degrees(cam.rotation)
        values = {
            "position_x": (cam.position[0], 0.0012),
            "position_y": (cam.position[1], 0.0011),
            "position_z": (cam.position[2], 0.0009),
            "omega": (om, 0.021),
            "phi": (ph, 0.018),
            "kappa": (ka, 0.012),
            "c": (cam.c, 2.1),
            "hx": (cam.h[0], 1.4),
            "hy": (cam.h[1], 1.2),
            "s_y": (1.0, None),
            "k1": (-0.1, 0.0031),
        }
        cams[name] = {
            "n_points": sum(name in p["xy_px"] for p in points),
            "rms_px": RMS[name],
            "max_px": round(3.2 * RMS[name], 3),
            "hull_fraction": 0.41 + 0.05 * k,
            "sync_sign": -1 if name == "cam2" else 1,
            "delayed": name == "cam2",
            "parameters": {n: {"value": float(v), "sd": sd} for n, (v, sd) in values.items()},
            "warnings": ["runs one frame late (LED sign −1)"] if name == "cam2" else [],
        }
    return {
        "software_version": "0.9.0",
        "kind": "led",
        "input": "/data/lab <A&B>/CALIB",
        "created": "2024-05-02T10:14:00",
        "adjustment": {
            "sigma0": 0.83,
            "redundancy": 412,
            "n_observations": 560,
            "n_unknowns": 148,
            "iterations": 6,
            "status": "converged",
            "condition": 3.4e5,
            "rank_defect": 0,
            "undetermined": [],
            "sigma_px": 0.5,
        },
        "cameras": cams,
        "points": points,
        "volume": {
            "x_m": [0.0, 6.0],
            "y_m": [-1.0, 1.0],
            "heights_m": [0.0, 0.6, 1.2, 1.8],
            "n_points": 548,
            "error_mm": {"median": 0.84, "p95": 1.62, "max": 2.91},
            "by_height": [
                {"z_m": 0.0, "median_mm": 0.71, "max_mm": 1.9},
                {"z_m": 0.6, "median_mm": 0.78, "max_mm": 2.1},
                {"z_m": 1.2, "median_mm": 0.88, "max_mm": 2.4},
                {"z_m": 1.8, "median_mm": 1.05, "max_mm": 2.91},
            ],
        },
        "warnings": ["cam2: runs one frame late (LED sign −1)", "cam1 sees <b>only</b> 11 points & more"],
        "timings_s": {"detection_s": 41.2, "adjustment_s": 1.8, "report_s": 0.6, "total_s": 43.6},
    }


@pytest.fixture(scope="module")
def report(cameras) -> dict:
    return make_report(cameras)


@pytest.fixture(scope="module")
def page(report, cameras) -> str:
    return render_calibration_html(report, cameras)


def test_self_contained(page):
    assert page.startswith("<!DOCTYPE html>")
    assert not re.search(r"<script[^>]*\bsrc\s*=", page, re.I)
    assert page.count("<script>") == 2  # plotly.js once, the loader once
    plotly_js = re.search(r"<script>(.*?)</script>", page, re.S).group(1)
    assert "Plotly" in plotly_js and len(plotly_js) > 1_000_000  # inline
    ours = page.replace(plotly_js, "")
    assert not re.search(r"""(src|href|url)\s*[=(]\s*["']?(https?:)?//""", ours, re.I)


def test_summary(page, report):
    summary = table(page, "summary")
    for text in ("LED", "0.83", "412 = 560 − 148", "converged", "0.84 mm", "1.62 mm", "2.91 mm", "548"):
        assert text in summary, text
    rms = np.sqrt(sum(c["n_points"] * c["rms_px"] ** 2 for c in report["cameras"].values()) /
                  sum(c["n_points"] for c in report["cameras"].values()))  # fmt: skip
    assert f"{rms:.3g}" in row(summary, "<strong>reprojection RMS, all points (px)</strong>")
    assert "detection 41.20" in summary and "total 43.60" in summary
    assert html.escape(report["input"]) in summary and report["input"] not in page


def test_each_camera_with_its_rms(page, report):
    cams = table(page, "cameras")
    for name, rms in RMS.items():
        r = row(cams, name)
        assert f"<td>{rms:.3g}</td>" in r
        assert f"<td>{100 * report['cameras'][name]['hull_fraction']:.0f}</td>" in r
    assert 'class="flag"' in row(cams, "cam2") and "−1 (LED on in odd frames)" in row(cams, "cam2")
    assert 'class="flag"' not in row(cams, "cam0")
    params = table(page, "parameters")
    assert "<th>cam0</th>" in params
    pos = row(params, "position x (m)")
    x0 = report["cameras"]["cam0"]["parameters"]["position_x"]["value"]
    assert f"{x0:.4f} ± 0.0012" in pos
    assert "−1400.0 ± 2.1".replace("−", "-") in row(params, "c (px)")
    assert "(no σ̂)" in row(params, "s<sub>y</sub>")


def test_warnings_box_only_with_warnings(page, report, cameras):
    box = re.search(r'<div class="warnings".*?</div>', page, re.S)
    assert box and "2 warnings" in box.group(0)
    assert "cam1 sees &lt;b&gt;only&lt;/b&gt; 11 points &amp; more" in box.group(0)
    assert "<b>only</b>" not in page
    assert page.index('class="warnings"') < page.index('<table class="summary"')
    quiet = copy.deepcopy(report)
    quiet["warnings"] = []
    for c in quiet["cameras"].values():
        c["warnings"] = []
    assert 'class="warnings"' not in render_calibration_html(quiet, cameras)
    only_camera = copy.deepcopy(quiet)
    only_camera["cameras"]["cam3"]["warnings"] = ["covers 18 % of the image"]
    box = re.search(r'<div class="warnings".*?</div>', render_calibration_html(only_camera, cameras), re.S)
    assert box and "cam3: covers 18 % of the image" in box.group(0)


def test_flagged_point_is_marked(page, report):
    pts = table(page, "points")
    assert 'class="flag"' in row(pts, "P07")
    assert 'class="flag"' not in row(pts, "P01")
    assert "1 of 21 points flagged" in page
    assert "0.4, 0.4, 0.9" in row(pts, "P01") and "-0.000" not in pts


def test_unused_point(report, cameras):
    dropped = copy.deepcopy(report)
    p = dropped["points"][2]
    p.update(used=False, xyz_m=None, sd_m=None, rms_px=None, residuals_px={}, xy_px={})
    page = render_calibration_html(dropped, cameras)
    assert "not used" in row(table(page, "points"), "P03")
    (rig,) = figures(page)["rig"]
    drawn = next(t for t in rig["data"] if t["meta"]["kind"] == "points")
    assert "P03" not in drawn["text"] and len(drawn["text"]) == len(report["points"]) - 1


def test_flag_rule_relative_to_overall_rms(report, cameras):
    good = copy.deepcopy(report)
    for c in good["cameras"].values():
        c["rms_px"] = 0.1
    good["points"][0]["rms_px"] = 0.5  # > 3 × 0.1 px but < 1 px
    pts = table(render_calibration_html(good, cameras), "points")
    assert 'class="flag"' in row(pts, "P01") and 'class="flag"' in row(pts, "P07")
    given = copy.deepcopy(report)  # the overall RMS as run_calibrate writes it wins over the cameras'
    given["rms_px"] = 0.15
    given["points"][0]["rms_px"] = 0.5
    page = render_calibration_html(given, cameras)
    assert "<strong>0.15</strong>" in table(page, "summary")
    assert 'class="flag"' in row(table(page, "points"), "P01")


def test_figures_parse(page, cameras, report):
    figs = figures(page)
    assert set(figs) == {"rig", "residuals"}
    (rig,) = figs["rig"]
    kinds = {t.get("meta", {}).get("kind") for t in rig["data"]}
    assert {"cameras", "camera_centres", "points", "floor", "volume"} <= kinds
    centres = next(t for t in rig["data"] if t["meta"]["kind"] == "camera_centres")
    assert centres["text"] == list(cameras)
    lines = next(t for t in rig["data"] if t["meta"]["kind"] == "cameras")
    xyz = np.stack([decode(lines[a]) for a in "xyz"], axis=-1)
    for cam in cameras.values():  # one segment from the centre along the optical axis R_world_cam[:, 2]
        starts = np.flatnonzero(np.all(np.isclose(xyz[:-1], cam.position), axis=1))
        dirs = [xyz[i + 1] - xyz[i] for i in starts if np.isfinite(xyz[i + 1]).all()]
        assert any(np.allclose(d / np.linalg.norm(d), cam.R_world_cam[:, 2]) for d in dirs)
    volume = next(t for t in rig["data"] if t["meta"]["kind"] == "volume")
    assert np.nanmax(decode(volume["z"])) == pytest.approx(1.8)
    (res,) = figs["residuals"]
    for name in cameras:
        measured = next(t for t in res["data"] if t["meta"] == {"kind": "measured", "camera": name})
        vec = next(t for t in res["data"] if t["meta"] == {"kind": "residuals", "camera": name})
        seen = [p for p in report["points"] if name in p["xy_px"]]
        assert len(decode(measured["x"])) == len(seen)
        vx, vy = decode(vec["x"]).reshape(-1, 3), decode(vec["y"]).reshape(-1, 3)
        p = seen[0]
        assert vx[0, 0] == pytest.approx(p["xy_px"][name][0])
        assert vy[0, 1] == pytest.approx(p["xy_px"][name][1] + RESIDUAL_SCALE * p["residuals_px"][name][1])
    assert res["layout"]["yaxis"]["range"] == [1079.5, -0.5]  # y down
    assert f"{RESIDUAL_SCALE:g} times" in page


def test_optional_keys_missing(report, cameras):
    bare = copy.deepcopy(report)
    for key in ("points", "views", "volume", "timings_s", "warnings", "created"):
        bare.pop(key, None)
    for c in bare["cameras"].values():
        c.update(sync_sign=None, delayed=None, warnings=[])
        c.pop("hull_fraction")
    page = render_calibration_html(bare, cameras)
    assert page.count("not available") >= 5
    assert "Per-point residuals: not available" in page and "Image residuals: not available" in page
    assert "Volume error by height: not available" in page
    assert "not available" in row(table(page, "cameras"), "cam0")
    assert set(figures(page)) == {"rig"}
    empty = render_calibration_html({}, {})
    assert empty.count("not available") >= 6 and figures(empty) == {}


def test_board_views(report, cameras):
    board = copy.deepcopy(report)
    board["kind"] = "board"
    del board["points"]
    board["views"] = [
        {"frame": 10 * i, "cameras": ["cam0", "cam1"], "rms_px": 0.2 + 0.01 * i} for i in range(30)
    ]
    page = render_calibration_html(board, cameras)
    views = table(page, "views")
    assert views.split("<tbody>")[1].count("<tr><th>") == 20
    assert views.index("<th>290</th>") < views.index("<th>280</th>")  # worst first
    assert "<th>90</th>" not in views and "10 more not shown" in page


def test_bad_arguments(report, cameras):
    with pytest.raises(InputError, match="points_xyz"):
        render_calibration_html(report, cameras, np.zeros((4, 2)))
    with pytest.raises(InputError, match="report"):
        render_calibration_html([], cameras)
    with pytest.raises(InputError, match="cam0"):
        render_calibration_html(report, {"cam0": "not a camera"})


def test_points_xyz_drawn(report, cameras):
    pts = np.array([[0.0, 0.0, 0.0], [1.0, 2.0, 0.5]])
    (rig,) = figures(render_calibration_html(report, cameras, pts))["rig"]
    drawn = next(t for t in rig["data"] if t["meta"]["kind"] == "points")
    assert np.allclose(np.stack([decode(drawn[a]) for a in "xyz"], axis=-1), pts)


def test_write_is_atomic(tmp_path, report, cameras, monkeypatch):
    out = tmp_path / "calibration_report.html"
    assert write_calibration_html(out, report, cameras) == out
    assert out.read_text(encoding="utf-8") == render_calibration_html(report, cameras)
    out.write_text("old", encoding="utf-8")
    write_calibration_html(out, report, cameras)  # replacing is the caller's decision
    assert out.read_text(encoding="utf-8").startswith("<!DOCTYPE html>")

    out.write_text("old", encoding="utf-8")
    with pytest.raises(InputError):  # rendering fails before anything is written
        write_calibration_html(out, report, cameras, np.zeros(3))

    def fail(*_):
        raise OSError("disk full")

    monkeypatch.setattr(atomic.os, "replace", fail)
    with pytest.raises(OSError, match="disk full"):
        write_calibration_html(out, report, cameras)
    assert out.read_text(encoding="utf-8") == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == [out.name]  # no partial or temporary file
    with pytest.raises(InputError, match="does not exist"):
        write_calibration_html(tmp_path / "missing" / "c.html", report, cameras)
