"""The HTML report (R11.2, R11.3, R11.6): one self-contained file, figures per section, bands, notes."""

from __future__ import annotations

import base64
import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from report_results import OPTIONAL, numeric_columns, results_folder
from typer.testing import CliRunner

from gaitfit.errors import InputError
from gaitfit.report import (
    SECTION_IDS,
    angles_figure,
    band_polygon,
    build_sections,
    camera_outline,
    cycles_figure,
    load_results,
    render_report,
    split_polygon,
    write_report,
)
from gaitfit.report.data import DOFS
from gaitfit.report.figures import _stance_intervals

FIGURE = re.compile(
    r'<div class="gaitfit-figure" id="(?P<id>[^"]+)" data-section="(?P<section>[^"]+)"></div>\s*'
    r'<script type="application/json" id="(?P=id)-json">(?P<json>.*?)</script>',
    re.S,
)
ANGLES = [d for d in DOFS if not d.startswith("pelvis")]


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    return results_folder(tmp_path_factory)[0]


@pytest.fixture(scope="module")
def report_html(results, tmp_path_factory):
    out = tmp_path_factory.mktemp("report") / "report.html"
    write_report([results], out)
    return out.read_text(encoding="utf-8")


def figures(html: str) -> list[tuple[str, dict]]:
    return [(m["section"], json.loads(m["json"].replace("<\\/", "</"))) for m in FIGURE.finditer(html)]


def decode(value):
    """plotly's typed-array JSON ({dtype, bdata}) or a list → float array (None → nan)."""
    if isinstance(value, dict) and "bdata" in value:
        return np.frombuffer(base64.b64decode(value["bdata"]), dtype=np.dtype(value["dtype"])).astype(float)
    return np.array([np.nan if v is None else v for v in value], dtype=float)


def by_kind(traces, kind: str) -> list:
    return [t for t in traces if (t.get("meta") or {}).get("kind") == kind]


def copy_results(src: Path, dst: Path, drop: tuple[str, ...] = ()) -> Path:
    shutil.copytree(src, dst, ignore=shutil.ignore_patterns("report.html", *drop))
    return dst


# ------------------------------------------------------------------------------------------ file
def test_report_is_one_self_contained_file(report_html):
    from plotly.offline import get_plotlyjs

    html = report_html
    assert html.startswith("<!DOCTYPE html>")
    # no external script, style sheet or image: everything inline
    assert not re.search(r"<script[^>]*\bsrc=", html)
    assert not re.search(r"<link[^>]*\bhref=[\"']?(https?:)?//", html)
    assert not re.search(r"<img[^>]*\bsrc=\"(?!data:)", html)
    assert not re.search(r"url\((['\"])?https?://", html)
    assert html.count(get_plotlyjs()[:300]) == 1  # plotly.js embedded exactly once
    assert html.count('<img alt="') >= 3 and 'src="data:image/' in html
    assert len(html) < 12e6


def test_one_figure_per_section_with_the_expected_traces(report_html, results):
    figs = figures(report_html)
    sections = [s for s, _ in figs]
    for sid in SECTION_IDS:
        assert f'<section id="{sid}">' in report_html
    assert {s: sections.count(s) for s in set(sections)} == {
        "angles": 1,
        "cycles": 1,
        "events": 1,
        "animation": 1,
    }
    spec = dict(figs)
    angles = spec["angles"]["data"]
    assert sorted(t["meta"]["dof"] for t in by_kind(angles, "value")) == sorted(DOFS)
    assert sorted(t["meta"]["dof"] for t in by_kind(angles, "band")) == sorted(DOFS)
    assert spec["angles"]["layout"]["shapes"], "event lines"
    cycles = spec["cycles"]["data"]
    cyc = numeric_columns(results / "cycles.csv")
    expected = sorted(
        d for d in ANGLES if np.isfinite(cyc[f"{d}_mean"][cyc["side"] == d[-1]].astype(float)).any()
    )
    assert len(expected) >= 4  # at least one side has a complete stride
    for kind in ("mean", "stride_sd", "meas_band"):
        assert sorted(t["meta"]["dof"] for t in by_kind(cycles, kind)) == expected
    from gaitfit.gait.normative import load_normative

    if load_normative() is not None:
        assert len(by_kind(cycles, "normal")) == 4
    timeline = spec["events"]["data"]
    assert {t["meta"]["side"] for t in by_kind(timeline, "stance")} == {"l", "r"}
    assert by_kind(timeline, "heel_strike") and by_kind(timeline, "toe_off")
    anim = spec["animation"]
    assert {t["meta"]["part"] for t in by_kind(anim["data"], "skeleton")} == {"l", "r", "pelvis"}
    assert by_kind(anim["data"], "cameras") and by_kind(anim["data"], "floor")
    n_frames = len(numeric_columns(results / "joints.csv")["frame"])
    assert len(anim["frames"]) == n_frames
    assert [s["label"] for s in anim["layout"]["sliders"][0]["steps"]] == [f["name"] for f in anim["frames"]]
    assert anim["layout"]["scene"]["aspectmode"] == "manual"


# ----------------------------------------------------------------------------------------- bands
def test_time_series_bands_are_3_sigma_of_the_data(results):
    trial = load_results(results)
    ang = numeric_columns(results / "angles.csv")
    fig = angles_figure([trial])
    bands = [t for t in fig.data if (t.meta or {}).get("kind") == "band"]
    assert len(bands) == len(DOFS)
    for tr in bands:
        dof = tr.meta["dof"]
        y, sd = ang[dof].copy(), ang[f"{dof}_sd"]
        if dof == "pelvis_rz":
            y = np.degrees(np.unwrap(np.radians(y)))
        runs = split_polygon(tr.x, tr.y)
        assert runs
        x = np.concatenate([r[0] for r in runs])
        lo = np.concatenate([r[1] for r in runs])
        hi = np.concatenate([r[2] for r in runs])
        at = np.searchsorted(ang["time_s"], x)
        np.testing.assert_allclose(x, ang["time_s"][at])
        np.testing.assert_allclose(lo, y[at] - 3 * sd[at], atol=1e-9)
        np.testing.assert_allclose(hi, y[at] + 3 * sd[at], atol=1e-9)
        assert tr.meta["n_sigma"] == 3.0


def fill_stride_sd(folder: Path) -> None:
    """A trial this short has one stride per side and no stride SD: fill one in (0.4 × σ̂) to test it."""
    header, *rows = [r.split(",") for r in (folder / "cycles.csv").read_text().splitlines()]
    col = {h: i for i, h in enumerate(header)}
    for r in rows:
        for d in DOFS:
            if r[col[f"{d}_sd"]] == "" and r[col[f"{d}_meas_sd"]] != "":
                r[col[f"{d}_sd"]] = repr(0.4 * float(r[col[f"{d}_meas_sd"]]))
    (folder / "cycles.csv").write_text("\n".join(",".join(r) for r in [header, *rows]) + "\n")


def test_cycle_bands_separate_stride_sd_and_measurement_sigma(results, tmp_path):
    folder = copy_results(results, tmp_path / "res")
    fill_stride_sd(folder)
    trial = load_results(folder)
    cyc = numeric_columns(folder / "cycles.csv")
    fig = cycles_figure([trial], None, None)
    kinds = [(t.meta or {}).get("kind") for t in fig.data]
    assert kinds.count("stride_sd") == kinds.count("meas_band") == kinds.count("mean") >= 4
    for tr in fig.data:
        kind = (tr.meta or {}).get("kind")
        if kind not in ("stride_sd", "meas_band"):
            continue
        dof, side = tr.meta["dof"], tr.meta["side"]
        rows = cyc["side"] == side
        m = cyc[f"{dof}_mean"][rows].astype(float)
        half = (
            cyc[f"{dof}_sd"][rows].astype(float) if kind == "stride_sd" else 3 * cyc[f"{dof}_meas_sd"][rows]
        )
        (x, lo, hi), *_ = split_polygon(tr.x, tr.y)
        np.testing.assert_allclose(x, cyc["percent"][rows].astype(float))
        np.testing.assert_allclose(lo, m - half.astype(float), atol=1e-9)
        np.testing.assert_allclose(hi, m + half.astype(float), atol=1e-9)
    # the two kinds look different: solid translucent fill vs hatched pattern
    stride = next(t for t in fig.data if (t.meta or {}).get("kind") == "stride_sd")
    meas = next(t for t in fig.data if (t.meta or {}).get("kind") == "meas_band")
    assert stride.fillpattern.shape is None and meas.fillpattern.shape in ("/", "\\")


def test_band_polygon_leaves_gaps_for_failed_frames():
    x = np.arange(6.0)
    y = np.array([0, 1, np.nan, 3, 4, 5.0])
    xs, ys = band_polygon(x, y - 1, y + 1)
    assert xs.count(None) == 1
    runs = split_polygon(xs, ys)
    assert [r[0].tolist() for r in runs] == [[0, 1], [3, 4, 5]]
    np.testing.assert_allclose(runs[1][2] - runs[1][1], 2.0)


def test_stance_intervals():
    iv = _stance_intervals(np.array([1.0, 3.0]), np.array([0.5, 2.2, 4.1]), 0.0, 5.0)
    assert iv == [(0.0, 0.5, False), (1.0, 2.2, True), (3.0, 4.1, True)]
    assert _stance_intervals(np.array([1.0]), np.array([]), 0.0, 2.0) == [(1.0, 2.0, False)]


def test_camera_outline_points_along_the_view():
    from gaitfit.camera import Camera

    cam = Camera.looking_at("c", [0.0, -5.0, 1.5], [1.0, 0.0, 1.0], 800.0, 320, 240)
    corners, axis_end = camera_outline(cam, 0.5)
    view = np.array([1.0, 5.0, -0.5]) / np.linalg.norm([1.0, 5.0, -0.5])
    np.testing.assert_allclose((axis_end - cam.position) / 1.0, view, atol=1e-9)
    np.testing.assert_allclose(cam.project(corners), [[0, 0], [319, 0], [319, 239], [0, 239]], atol=1e-6)


# ------------------------------------------------------------------------------- missing, several
def test_missing_optional_files_give_notes(results, tmp_path):
    bare = copy_results(results, tmp_path / "bare", drop=(*OPTIONAL, "overlays"))
    html = render_report([bare])
    sections = [s for s, _ in figures(html)]
    assert sections == ["angles", "animation"]
    for what in ("Cycle-normalised curves", "Spatio-temporal parameters", "Gait Variable / Profile Scores",
                 "Event timeline", "Overlays", "Cameras in the 3D view"):  # fmt: skip
        assert f"{what}: not available</strong>" in html, what
    assert "Gait events: not available (no events.csv)" in html


def test_no_normative_data_no_band(results):
    trial = load_results(results)
    sections = {s.id: s for s in build_sections([trial], normative=None)}
    (fig,) = sections["cycles"].figures
    assert not [t for t in fig.data if (t.meta or {}).get("kind") == "normal"]
    assert any("Normal band: not available" in c for c in sections["cycles"].content if isinstance(c, str))


def test_several_trials_one_trace_per_trial(results, tmp_path):
    a = copy_results(results, tmp_path / "walk_a")
    b = copy_results(results, tmp_path / "walk_b")
    c = copy_results(results, tmp_path / "walk_c", drop=("cycles.csv",))
    # make b differ: a stiffer knee, on a side with a complete stride
    text = (b / "cycles.csv").read_text().splitlines()
    header = text[0].split(",")
    rows = [r.split(",") for r in text[1:]]
    side = next(r[0] for r in rows if r[header.index(f"knee_flex_{r[0]}_mean")] != "")
    knee_dof = f"knee_flex_{side}"
    k = header.index(f"{knee_dof}_mean")
    for r in rows:
        if r[0] == side:
            r[k] = repr(0.5 * float(r[k]))
    (b / "cycles.csv").write_text("\n".join([text[0], *(",".join(r) for r in rows)]) + "\n")
    with pytest.raises(InputError, match="--out"):
        write_report([a, b])
    out = write_report([a, b, c], tmp_path / "cmp" / "cmp.html")
    html = out.read_text()
    spec = dict(figures(html))
    means = [t for t in by_kind(spec["cycles"]["data"], "mean") if t["meta"]["dof"] == knee_dof]
    name = load_results(a).name  # the trial's name from fit.json, the same in all three copies
    assert sorted(t["meta"]["trial"] for t in means) == [f"{name} (walk_a)", f"{name} (walk_b)"]
    knee = {t["meta"]["trial"]: decode(t["y"]) for t in means}
    np.testing.assert_allclose(knee[f"{name} (walk_b)"], 0.5 * knee[f"{name} (walk_a)"])
    assert (
        len([t for t in by_kind(spec["cycles"]["data"], "trials_mean") if t["meta"]["dof"] == "knee_flex_l"])
        == 1
    )
    values = [t for t in by_kind(spec["angles"]["data"], "value") if t["meta"]["dof"] == "knee_flex_l"]
    assert sorted(t["meta"]["trial"] for t in values) == [f"{name} (walk_{x})" for x in "abc"]
    assert len({t["line"]["color"] for t in values}) == 3
    assert f"Cycles of {name} (walk_c): not available" in html
    assert "mean ± SD over trials" in html and html.count(f"<th>{name} (walk_b)</th>") >= 2
    assert [s for s, _ in figures(html)].count("animation") == 3


# -------------------------------------------------------------------------------------- errors
def test_bad_folders_raise_input_errors_naming_the_file(results, tmp_path):
    with pytest.raises(InputError, match="nowhere"):
        write_report([tmp_path / "nowhere"])
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(InputError, match="angles.csv"):
        load_results(empty)
    bad = copy_results(results, tmp_path / "bad")
    (bad / "fit.json").write_text("{not json")
    with pytest.raises(InputError, match=r"fit\.json"):
        load_results(bad)
    bad2 = copy_results(results, tmp_path / "bad2")
    (bad2 / "cycles.csv").write_text("side,percent,knee_flex_l_mean\nl,0,abc\n")
    with pytest.raises(InputError, match=r"cycles\.csv.*knee_flex_l_mean"):
        load_results(bad2)
    bad3 = copy_results(results, tmp_path / "bad3")
    (bad3 / "events.csv").write_text("side,event,frame,time_s\nx,heel_strike,1,0.04\n")
    with pytest.raises(InputError, match=r"events\.csv"):
        load_results(bad3)
    bad4 = copy_results(results, tmp_path / "bad4")  # header only: was an IndexError in the animation
    angles = bad4 / "angles.csv"
    angles.write_text(angles.read_text().splitlines()[0] + "\n")
    with pytest.raises(InputError, match=r"angles\.csv: no frames"):
        write_report([bad4])


@pytest.mark.parametrize(
    ("name", "content", "why"),
    [
        ("scores.json", '{"gps_deg": "x"}', "gps_deg must be an object of numbers, got str"),
        ("scores.json", '{"gvs_deg": {"knee_flex_l": "a lot"}}', "gvs_deg.knee_flex_l must be a number"),
        ("scores.json", '{"speed_class": 3}', "speed_class must be a string, got 3"),
        ("fit.json", "[" * 100_000 + "]" * 100_000, "not valid JSON here (nested too deep)"),
        ("scores.json", '{"gps_deg": {"l": ' + "9" * 5000 + "}}", "a number with more than 4300 digits"),
    ],
)
def test_damaged_results_files_are_one_line_naming_them(results, tmp_path, name, content, why):
    folder = copy_results(results, tmp_path / "res")
    (folder / name).write_text(content)
    with pytest.raises(InputError) as exc:
        write_report([folder])
    assert str(exc.value).startswith(f"{folder / name}: ") and why in str(exc.value), str(exc.value)
    assert not (folder / "report.html").exists()


@pytest.mark.parametrize(
    ("name", "column", "value", "why"),
    [  # found by bench/bench_fuzz.py: a RuntimeWarning casting nan to int, an OverflowError
        ("angles.csv", "frame", "nan", "row 2: frame nan is not a frame number"),
        ("angles.csv", "frame", "1e300", "row 2: frame 1e+300 is not a frame number"),
        ("cycles.csv", "n_strides", "inf", "side l: n_strides [inf] is not a number of strides"),
    ],
)
def test_numbers_no_results_file_holds(results, tmp_path, name, column, value, why):
    folder = copy_results(results, tmp_path / "res")
    lines = (folder / name).read_text().splitlines()
    k = lines[0].split(",").index(column)
    row = lines[1].split(",")
    row[k] = value
    lines[1] = ",".join(row)
    (folder / name).write_text("\n".join(lines) + "\n")
    with pytest.raises(InputError) as exc:
        load_results(folder)
    assert str(exc.value) == f"{folder / name}: {why}"


def test_refuses_to_overwrite_without_force(results, tmp_path):
    folder = copy_results(results, tmp_path / "res")
    path = write_report([folder])
    assert path == folder / "report.html"
    before = path.stat().st_mtime_ns
    with pytest.raises(InputError, match=r"report\.html: exists; use --force"):
        write_report([folder])
    assert path.stat().st_mtime_ns == before
    write_report([folder], force=True)
    angles = (folder / "angles.csv").read_bytes()
    with pytest.raises(InputError, match=r"angles\.csv: the report is an HTML file"):
        write_report([folder], folder / "angles.csv", force=True)  # not even --force writes over results
    assert (folder / "angles.csv").read_bytes() == angles


def test_cli_command(results, tmp_path):
    import typer

    from gaitfit.cli_report import report

    app = typer.Typer()
    app.command()(report)
    folder = copy_results(results, tmp_path / "res")
    runner = CliRunner()
    got = runner.invoke(app, [str(folder)])
    assert got.exit_code == 0, got.output
    assert "report:" in got.output and (folder / "report.html").is_file()
    got = runner.invoke(app, [str(folder)])
    assert isinstance(got.exception, InputError) and "--force" in str(got.exception)
    got = runner.invoke(app, [str(folder), str(folder), "--out", str(tmp_path / "c.html"), "--force"])
    assert got.exit_code == 0, got.output


def test_cli_exit_code_2_for_a_bad_folder(tmp_path):
    from gaitfit.cli import app

    if "report" not in {c.name for c in app.registered_commands}:
        pytest.skip("gaitfit report is not registered in gaitfit/cli.py yet")
    proc = subprocess.run([sys.executable, "-m", "gaitfit.cli", "report", str(tmp_path / "nope")],
                          capture_output=True, text=True)  # fmt: skip
    assert proc.returncode == 2
    assert "nope" in proc.stderr and "Traceback" not in proc.stderr


def test_a_start_from_the_images_shows_its_checks(results, tmp_path):
    auto = copy_results(results, tmp_path / "auto")
    fit = json.loads((auto / "fit.json").read_text())
    fit["starting_values"] = "automatic from the images (ch. 9): head track, Gabor phase, mean gait"
    fit["initialisation"] = {
        "cadence_start_steps_per_min": 111.6, "cadence_after_fit_steps_per_min": 110.1,
        "leading_leg": {"relative_margin": 0.85}, "frames_not_seen": {"cam2": "22–35", "cam3": "17–35"},
    }  # fmt: skip
    (auto / "fit.json").write_text(json.dumps(fit))
    html = render_report([auto])
    row = re.search(r"<th>starting values</th><td>(.*?)</td>", html, re.S)
    assert row is not None, "no starting-values row"
    cell = row[1]
    assert cell.startswith("automatic from the images")
    assert "cadence 111.6 at the start, 110.1 fitted" in cell and "disagrees 85 % more" in cell
    assert "not seen: cam2 frames 22–35; cam3 frames 17–35" in cell
    plain = render_report([results])  # a keypoint start: the source alone
    assert re.search(r"<th>starting values</th><td>[^<]*</td>", plain)


def test_what_the_sd_leave_out_is_in_the_report(results, tmp_path):
    """fit.json's warnings (escaped) and whether σ̂ hold the camera jackknife, in the summary table."""
    folder = copy_results(results, tmp_path / "res")
    fit = json.loads((folder / "fit.json").read_text())
    fit["warnings"] = ["σ̂ from the rows alone: <only 2 cameras>"]
    fit.setdefault("motion", {})
    if isinstance(fit["motion"], dict):
        fit["motion"]["camera_jackknife"] = {"cameras": 4, "left_out_impossible": []}
    (folder / "fit.json").write_text(json.dumps(fit))
    page = write_report([folder]).read_text(encoding="utf-8")
    assert "σ̂ from the rows alone: &lt;only 2 cameras&gt;" in page and "<only 2 cameras>" not in page
    assert "yes (4 cameras left out in turn)" in page
    # and the contour model's own error the σ̂ hold (fit.json uncertainty.model_error_sd)
    assert "own error" in page and "0.5° angles, 3 mm pelvis_tx" in page
    # a per-frame fit (no motion model) with its own jackknife says so too
    fit["motion"] = None
    fit["uncertainty"]["camera_jackknife_frames"] = 36
    (folder / "fit.json").write_text(json.dumps(fit))
    assert "yes (per frame, in 36 frames)" in write_report([folder], force=True).read_text(encoding="utf-8")
