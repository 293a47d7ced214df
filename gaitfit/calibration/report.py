"""The self-contained HTML page of a camera calibration (``calibration_report.html``, app. G).

Built from the dict of ``calibration_report.json`` (``docs/calibration.md``, "Output", plus
``points[i]["xy_px"][cam]``, the measured image point) and the calibrated cameras, with the trial
report's machinery (:func:`gaitfit.report.render_html`): plotly.js inline once, every figure as JSON,
no network needed. Sections:

1. ``summary`` — the warnings in a coloured box, input, adjustment (σ̂0, r = n − u, …), the overall
   reprojection RMS, the expected 3D error across the walking volume, timings;
2. ``cameras`` — residuals, image coverage and LED sync per camera; the parameters ± σ̂;
3. ``points`` — per LED position (flagged when its RMS is large) or the worst board views;
4. ``rig`` — 3D view of the cameras, the points, the floor and the volume grid's box;
5. ``residuals`` — per camera its image frame with the measured points and residual vectors;
6. ``volume`` — the expected 3D error by height.

A key missing from the dict gives a "not available" note, never an error.
"""

from __future__ import annotations

import html
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, TypeGuard

import numpy as np
import plotly.graph_objects as go
from numpy.typing import ArrayLike, NDArray
from plotly.subplots import make_subplots

from gaitfit.camera.model import INTERIOR_NAMES, Camera
from gaitfit.errors import InputError
from gaitfit.io.atomic import atomic_write_text
from gaitfit.report.animation import _cameras_trace
from gaitfit.report.data import finite
from gaitfit.report.html import Section, render_html
from gaitfit.report.tables import _fmt, _table, not_available

__all__ = ["render_calibration_html", "write_calibration_html"]

#: A point is flagged when its RMS exceeds FLAG_RATIO × the overall RMS or FLAG_PX pixels.
FLAG_RATIO = 3.0
FLAG_PX = 1.0
#: Board calibrations: at most this many views (the worst) are listed.
MAX_VIEWS = 20
#: Residual vectors are drawn this many times their length in the image figures.
RESIDUAL_SCALE = 20.0

# The camera parameters in the order of the table, their labels where not the name, and units.
_PARAMETERS = ("position_x", "position_y", "position_z", "omega", "phi", "kappa", *INTERIOR_NAMES)
_LABELS = {"omega": "ω", "phi": "φ", "kappa": "κ"} | {
    k: f"{k[0]}<sub>{k[-1]}</sub>" for k in ("hx", "hy", "s_y")
}
_UNITS = {"position": "m", "omega": "deg", "phi": "deg", "kappa": "deg", "c": "px", "hx": "px", "hy": "px"}
# keyed by whatever the report's "kind" holds (any JSON value is looked up)
_KINDS: dict[object, str] = {"led": "LED", "board": "board", "led+board": "LED + board"}
_FLAG = '<strong class="flag" style="color:#b00020">⚠ {}</strong>'
_UNUSED = '<span class="muted">not used</span>'
_BOX = (
    '<div class="warnings" role="alert" style="background:#fdecea;border-left:6px solid #c62828;'
    'padding:6px 14px;margin:14px 0;max-width:1100px"><strong>{n} warning{s}</strong><ul>{items}</ul></div>'
)
_HOVER = "%{text} (%{x:.3f}, %{y:.3f}, %{z:.3f}) m<extra></extra>"
_POINTS3D = {"mode": "markers", "marker": {"size": 3, "color": "#e07b00"}, "hovertemplate": _HOVER}
_FRAME = {"mode": "lines", "line": {"color": "#999", "width": 1}, "hoverinfo": "skip", "showlegend": False}
_VECTORS = {"mode": "lines", "line": {"color": "#c62828", "width": 1.5}, "hoverinfo": "skip"}
_HOVER_PX = "%{text} (%{x:.1f}, %{y:.1f}) px<extra></extra>"
_MEASURED = {"mode": "markers", "marker": {"size": 5, "color": "#1f4e9c"}, "hovertemplate": _HOVER_PX}
_LAYOUT = {"template": "plotly_white", "margin": {"l": 50, "r": 20, "t": 40, "b": 40}}
_RIG_CAPTION = (
    "Blue: each camera's view pyramid and its optical axis (the camera's l<sub>z</sub>), labelled; orange: "
    "the points; grey: the floor z = 0 over the points' extent; green dashed: the box of the volume grid of "
    "the expected 3D error. Equal scale on all axes; drag to rotate, scroll to zoom."
)
_RESIDUAL_CAPTION = (
    "Each camera's image frame (y down, pixel coordinates) with the measured points (blue) and their "
    f"residual vectors (red) drawn <strong>{RESIDUAL_SCALE:g} times</strong> their length."
)
_NO_RESIDUALS = not_available("Image residuals", "the report's points have no measured image points (xy_px).")


def _map(value: Any) -> Mapping[str, Any]:
    return value if isinstance(value, Mapping) else {}


def _xy(value: Any, n: int = 2) -> TypeGuard[Sequence[float]]:
    """Whether ``value`` is a list of ``n`` finite numbers."""
    return isinstance(value, list | tuple) and len(value) == n and all(map(finite, value))


def _num(value: Any, fmt: str, scale: float = 1.0) -> str:
    """A finite number formatted (no "-0.000"), else a dash."""
    text = format(value * scale, fmt) if finite(value) else "—"
    return text[1:] if text.startswith("-") and float(text) == 0 else text


def _caption(text: str) -> str:
    return f'<p class="caption">{text}</p>'


def _pm(entry: Any) -> str:
    """``value ± sd`` with the value rounded to the second significant digit of sd."""
    value, sd = (entry.get("value"), entry.get("sd")) if isinstance(entry, Mapping) else (entry, None)
    if not finite(value):
        return "—"
    if finite(sd) and sd > 0:
        d = min(max(0, 1 - math.floor(math.log10(sd))), 10)
        return f"{_num(value, f'.{d}f')} ± {sd:.{d}f}"
    return f'{_fmt(float(value), 6)} <span class="muted">(no σ̂)</span>'


def _overall_rms(report: Mapping[str, Any]) -> tuple[float | None, str]:
    """The reprojection RMS over all image points (px) and where it comes from."""
    for src in (_map(report.get("adjustment")), report):
        if finite(src.get("rms_px")):
            return float(src["rms_px"]), ""
    n = s = 0.0
    for cam in _map(report.get("cameras")).values():
        cam = _map(cam)
        if finite(cam.get("n_points")) and finite(cam.get("rms_px")):
            n += cam["n_points"]
            s += cam["n_points"] * cam["rms_px"] ** 2
    if n:
        return math.sqrt(s / n), "the cameras' RMS, weighted by their points"
    return None, ""


def _warnings(report: Mapping[str, Any]) -> list[str]:
    """The report's warnings, plus any camera warning not already among them."""
    out = [str(w) for w in report.get("warnings") or []]
    for name, cam in _map(report.get("cameras")).items():
        for w in _map(cam).get("warnings") or []:
            if not any(str(w) in o for o in out):
                out.append(f"{name}: {w}")
    return out


def _summary(report: Mapping[str, Any]) -> tuple[str, ...]:
    adj = _map(report.get("adjustment"))
    rms, rms_src = _overall_rms(report)
    r, n, u = adj.get("redundancy"), adj.get("n_observations"), adj.get("n_unknowns")
    vol = _map(report.get("volume"))
    err = _map(vol.get("error_mm"))
    volume = "not available (no volume in the report)"
    if err:
        volume = (
            f"median {_num(err.get('median'), '.2f')} mm, p95 {_num(err.get('p95'), '.2f')} mm, "
            f"max {_num(err.get('max'), '.2f')} mm"
            + (f" ({_fmt(vol.get('n_points'))} grid points)" if vol.get("n_points") is not None else "")
        )
    undetermined = ", ".join(map(str, adj.get("undetermined") or []))
    undetermined = f" (undetermined: {html.escape(undetermined)})" if undetermined else ""
    rms_src = f' <span class="muted">({rms_src})</span>' if rms_src else ""
    timings = ", ".join(
        f"{html.escape(str(k).removesuffix('_s'))} {_num(v, '.2f')}"
        for k, v in _map(report.get("timings_s")).items()
    )
    rows = [
        ["kind", _fmt(_KINDS.get(report.get("kind"), report.get("kind")))],
        ["input folder", _fmt(report.get("input"))],
        ["created", _fmt(report.get("created"))],
        ["software", _fmt(f"gaitfit {report.get('software_version', '?')}")],
        ["σ̂0 (a-posteriori σ of unit weight)", _fmt(adj.get("sigma0"), 4)],
        ["redundancy r = n − u", f"{_fmt(r)} = {_fmt(n)} − {_fmt(u)}" if r is not None else "—"],
        ["a-priori σ of an image point (px)", _fmt(adj.get("sigma_px"))],
        ["iterations", _fmt(adj.get("iterations"))],
        ["status", _fmt(adj.get("status"))],
        ["condition number", _fmt(adj.get("condition"), 3)],
        ["rank defect", _fmt(adj.get("rank_defect")) + undetermined],
        [
            "<strong>reprojection RMS, all points (px)</strong>",
            f"<strong>{_num(rms, '.3g')}</strong>{rms_src}",
        ],
        ["<strong>expected 3D error across the walking volume</strong>", f"<strong>{volume}</strong>"],
        ["timings (s)", timings or "not available"],
    ]
    warnings = _warnings(report)
    items = "".join(f"<li>{html.escape(w)}</li>" for w in warnings)
    box = _BOX.format(n=len(warnings), s="s" if len(warnings) != 1 else "", items=items) if warnings else ""
    return (
        box,
        _table(["", "value"], rows, "summary"),
        _caption(
            "σ̂0 ≈ 1 means the image residuals agree with the assumed σ of an image point. The expected 3D "
            "error is the standard deviation a point triangulated by these cameras inherits from their "
            "covariance, over a grid across the walkway from the floor to 1.8 m."
        ),
    )


def _sync(cam: Mapping[str, Any]) -> tuple[str, str]:
    sign = cam.get("sync_sign")
    texts: dict[object, str] = {1: "+1 (LED on in even frames)", -1: "−1 (LED on in odd frames)"}
    text = texts.get(sign, "not available")
    delayed = cam.get("delayed")
    late = "not available" if delayed is None else (_FLAG.format("yes") if delayed else "no")
    return text, late


def _cameras_section(report: Mapping[str, Any]) -> tuple[str, ...]:
    cams = {str(k): _map(v) for k, v in _map(report.get("cameras")).items()}
    if not cams:
        return (not_available("Per-camera results", "the report has no cameras."),)
    rows = []
    for name, c in cams.items():
        warn = "<br>".join(html.escape(str(w)) for w in c.get("warnings") or []) or "—"
        cells = [_fmt(c.get(k)) for k in ("n_points", "rms_px", "max_px")]
        rows.append([html.escape(name), *cells, _num(c.get("hull_fraction"), ".0f", 100.0), *_sync(c), warn])
    header = "camera|points seen|RMS (px)|max (px)|image coverage (%)|LED sync sign|runs one frame late"
    par = [_map(c.get("parameters")) for c in cams.values()]
    names = list(
        dict.fromkeys([n for n in _PARAMETERS if any(n in q for q in par)] + [n for q in par for n in q])
    )
    params = []
    for p in names:
        unit = _UNITS.get(p.split("_")[0] if p.startswith("position") else p, "")
        label = _LABELS.get(p, html.escape(p.replace("_", " ") if p.startswith("position") else p))
        params.append([label + (f" ({unit})" if unit else ""), *(_pm(q.get(p)) for q in par)])
    return (
        _table([*header.split("|"), "warnings"], rows, "cameras"),
        _caption(
            "Image coverage: the convex hull of the camera's points as a share of its image. LED sync sign: "
            "whether the camera sees the LED on in the even frames (+1) or the odd ones (−1); a camera "
            "whose sign differs from the majority runs one frame late (or early) — the calibration is not "
            "affected, the LED stands still, but the trials' frames must be shifted."
        ),
        "<h3>Camera parameters (value ± σ̂)</h3>",
        _table(["parameter", *map(html.escape, cams)], params, "parameters")
        if names
        else not_available("Camera parameters", "the report has no parameters."),
    )


def _points_section(report: Mapping[str, Any], rms_all: float | None) -> tuple[str, ...]:
    out: list[str] = []
    points = [_map(p) for p in report.get("points") or []]
    if points:
        limit = min(FLAG_PX, FLAG_RATIO * rms_all) if finite(rms_all) else FLAG_PX
        rows, flagged = [], 0
        for p in points:
            xyz, sd, rms = p.get("xyz_m") or [], p.get("sd_m"), p.get("rms_px")
            sds = sd if isinstance(sd, Sequence) and not isinstance(sd, str) else [sd]
            flag = finite(rms) and rms > limit
            flagged += flag
            cells = [
                ", ".join(_num(v, ".3f") for v in xyz) or "—",
                ", ".join(_num(v, ".1f", 1e3) for v in sds),
            ]
            cells += [
                _fmt(p.get("n_cameras")),
                _fmt(rms),
                _FLAG.format("flagged") if flag else _UNUSED * (p.get("used") is False),
            ]
            rows.append([html.escape(str(p.get("point", "?"))), _fmt(p.get("kind")), *cells])
        out += [
            _table("point|kind|x, y, z (m)|σ̂ x, y, z (mm)|cameras|RMS (px)|".split("|"), rows, "points"),
            _caption(
                f"{flagged} of {len(points)} points flagged: RMS above {FLAG_RATIO:g} × the overall RMS "
                f"({_num(rms_all, '.3g')} px) or above {FLAG_PX:g} px, i.e. above {limit:.3g} px — a "
                "misdetected LED (a reflection) or a point that moved."
            ),
        ]
    views = [_map(v) for v in report.get("views") or []]
    if views:
        views.sort(key=lambda v: -v["rms_px"] if finite(v.get("rms_px")) else math.inf)
        rows = []
        for v in views[:MAX_VIEWS]:
            cams = v.get("cameras")
            cams = ", ".join(map(str, cams)) if isinstance(cams, list | tuple) else cams
            rows.append([_fmt(v.get("frame")), _fmt(cams), _fmt(v.get("rms_px"))])
        more = len(views) - MAX_VIEWS
        out += [
            "<h3>Board views, worst first</h3>",
            _table(["frame", "cameras", "RMS (px)"], rows, "views"),
            _caption(
                f"The {min(len(views), MAX_VIEWS)} worst of {len(views)} views"
                + (f"; {more} more not shown." if more > 0 else ".")
            ),
        ]
    return tuple(out) or (
        not_available("Per-point residuals", "the report has neither points (LED) nor views (board)."),
    )


def _points_array(report: Mapping[str, Any], points_xyz: ArrayLike | None) -> tuple[NDArray | None, list]:
    """The points to draw, shape (N, 3) metres, and their names (from the report when they match)."""
    points = [_map(p) for p in report.get("points") or []]
    names = [str(p.get("point", "")) for p in points]
    if points_xyz is not None:
        pts = np.asarray(points_xyz, dtype=float)
        if pts.ndim != 2 or pts.shape[1] != 3:
            raise InputError(f"points_xyz: must have shape (N, 3), got {pts.shape}")
        return pts, names if len(names) == len(pts) else [""] * len(pts)
    ok = [(n, v) for n, p in zip(names, points, strict=True) if _xy(v := p.get("xyz_m"), 3)]
    return (np.array([v for _, v in ok], dtype=float), [n for n, _ in ok]) if ok else (None, [])


def _lines3d(segments: list[NDArray], name: str, colour: str, kind: str, dash: str = "solid") -> go.Scatter3d:
    xyz: list[list] = [[], [], []]
    for seg in segments:
        for a in range(3):
            xyz[a] += [*map(float, seg[:, a]), None]
    line = {"color": colour, "width": 3, "dash": dash}
    return go.Scatter3d(x=xyz[0], y=xyz[1], z=xyz[2], mode="lines", name=name, line=line, meta={"kind": kind})


def _rig_figure(
    report: Mapping[str, Any], cameras: Mapping[str, Camera], pts: NDArray | None, names: list
) -> go.Figure | None:
    fig = go.Figure()
    centres = np.array([c.position for c in cameras.values()], dtype=float).reshape(-1, 3)
    every = np.vstack([centres, pts if pts is not None else np.empty((0, 3))])
    if cameras:
        extent = float(np.ptp(every, axis=0).max()) if len(every) > 1 else 1.0
        fig.add_traces(_cameras_trace(cameras, depth_m=max(0.2, 0.04 * extent))[:2])
    if pts is not None and len(pts):
        x, y, z = pts.T.tolist()
        text = [html.escape(n) for n in names]
        fig.add_trace(
            go.Scatter3d(x=x, y=y, z=z, text=text, name="points", meta={"kind": "points"}, **_POINTS3D)
        )
    vol = _map(report.get("volume"))
    xr, yr, zs = vol.get("x_m"), vol.get("y_m"), [z for z in vol.get("heights_m") or [] if finite(z)]
    box = (xr, yr) if _xy(xr) and _xy(yr) else None
    if pts is not None and len(pts):
        (x0, y0), (x1, y1) = np.nanmin(pts[:, :2], axis=0), np.nanmax(pts[:, :2], axis=0)
    elif box is not None:
        (x0, x1), (y0, y1) = box
    if (pts is not None and len(pts)) or box is not None:
        floor = np.array([[x0, y0, 0], [x1, y0, 0], [x1, y1, 0], [x0, y1, 0], [x0, y0, 0]], dtype=float)
        fig.add_trace(_lines3d([floor], "floor z = 0", "#777777", "floor"))
    if box is not None:
        z0, z1 = (min(zs), max(zs)) if zs else (0.0, 1.8)
        c = np.array([[x, y, z] for z in (z0, z1) for y in box[1] for x in box[0]], dtype=float)
        edges = [(a, b) for a in range(8) for b in range(a + 1, 8) if (a ^ b) in (1, 2, 4)]
        fig.add_trace(_lines3d([c[[a, b]] for a, b in edges], "volume grid", "#2ca02c", "volume", "dash"))
    scene = {f"{a}axis": {"title": f"{a} (m)", "showbackground": False} for a in "xyz"}
    fig.update_layout(**_LAYOUT, height=620, legend={"x": 0, "y": 1}, scene={"aspectmode": "data", **scene})
    return fig if fig.data else None


def _residual_figure(report: Mapping[str, Any], cameras: Mapping[str, Camera]) -> go.Figure | None:
    points = [_map(p) for p in report.get("points") or []]
    shown = [n for n in cameras if any(n in _map(p.get("xy_px")) for p in points)]
    if not shown:
        return None
    cols = min(2, len(shown))
    rows = math.ceil(len(shown) / cols)
    rms = {str(k): _map(v).get("rms_px") for k, v in _map(report.get("cameras")).items()}
    titles = [
        f"{html.escape(n)}: {cameras[n].width}×{cameras[n].height} px, RMS {_fmt(rms.get(n))} px"
        for n in shown
    ]
    fig = make_subplots(
        rows=rows, cols=cols, subplot_titles=titles, horizontal_spacing=0.06, vertical_spacing=0.2 / rows
    )
    for k, name in enumerate(shown):
        cam, at = cameras[name], {"row": k // cols + 1, "col": k % cols + 1}
        w, h = cam.width - 0.5, cam.height - 0.5
        frame = go.Scatter(x=[-0.5, w, w, -0.5, -0.5], y=[-0.5, -0.5, h, h, -0.5], **_FRAME)
        fig.add_trace(frame.update(meta={"kind": "frame", "camera": name}), **at)
        xy, label, vx, vy = [], [], [], []
        for p in points:
            m, d = _map(p.get("xy_px")).get(name), _map(p.get("residuals_px")).get(name)
            if not _xy(m):
                continue
            xy.append(m)
            label.append(html.escape(str(p.get("point", ""))))
            if _xy(d):
                vx += [m[0], m[0] + RESIDUAL_SCALE * d[0], None]
                vy += [m[1], m[1] + RESIDUAL_SCALE * d[1], None]
        vectors = go.Scatter(x=vx, y=vy, name=f"residual × {RESIDUAL_SCALE:g}", showlegend=k == 0, **_VECTORS)
        fig.add_trace(vectors.update(meta={"kind": "residuals", "camera": name}), **at)
        x, y = [q[0] for q in xy], [q[1] for q in xy]
        measured = go.Scatter(x=x, y=y, text=label, name="measured point", showlegend=k == 0, **_MEASURED)
        fig.add_trace(measured.update(meta={"kind": "measured", "camera": name}), **at)
        fig.update_xaxes(range=[-0.5, w], showgrid=False, zeroline=False, **at)
        anchor = "x" if k == 0 else f"x{k + 1}"
        fig.update_yaxes(range=[h, -0.5], showgrid=False, zeroline=False, scaleanchor=anchor, **at)
    fig.update_layout(**_LAYOUT, height=330 * rows, legend={"orientation": "h", "y": -0.04})
    return fig


def _volume_section(report: Mapping[str, Any]) -> tuple[str, ...]:
    by = [_map(b) for b in _map(report.get("volume")).get("by_height") or []]
    if not by:
        return (not_available("Volume error by height", "the report has no volume.by_height."),)
    rows = [
        [_num(b.get("z_m"), ".2f"), _num(b.get("median_mm"), ".2f"), _num(b.get("max_mm"), ".2f")] for b in by
    ]
    return (
        _table(["height z (m)", "median (mm)", "max (mm)"], rows, "volume"),
        _caption(
            "The expected 3D error (sqrt of the trace of a triangulated point's covariance) over the "
            "grid points of each height seen by at least two cameras."
        ),
    )


def render_calibration_html(
    report: Mapping[str, Any], cameras: Mapping[str, Camera], points_xyz: ArrayLike | None = None
) -> str:
    """The self-contained HTML page of a calibration (see the module docstring for its sections).

    Parameters
    ----------
    report : mapping
        The content of ``calibration_report.json`` (``docs/calibration.md``, "Output"), with the
        measured image points ``points[i]["xy_px"][cam] = [x, y]`` (px) for the residual figures.
        Missing optional keys give "not available" notes.
    cameras : mapping of str to gaitfit.camera.Camera
        The calibrated cameras by name (the 3D view and the image sizes).
    points_xyz : array_like, shape (N, 3), optional
        World points to draw in the 3D view, metres; default the report's ``points[i]["xyz_m"]``.

    Returns
    -------
    str
        The HTML document, plotly.js inline (about 4.8 MB), no network access needed.

    Raises
    ------
    InputError
        ``report`` is not a mapping, a camera is not a Camera, or ``points_xyz`` has a wrong shape.
    """
    if not isinstance(report, Mapping):
        raise InputError(f"report: must be the dict of calibration_report.json, got {type(report).__name__}")
    if not isinstance(cameras, Mapping):
        raise InputError(f"cameras: must map camera names to Camera, got {type(cameras).__name__}")
    for name, cam in cameras.items():
        if not isinstance(cam, Camera):
            raise InputError(f"cameras[{name!r}]: must be a gaitfit.camera.Camera, got {type(cam).__name__}")
    rms, _ = _overall_rms(report)
    pts, names = _points_array(report, points_xyz)
    residuals = _residual_figure(report, cameras)
    rig_fig = _rig_figure(report, cameras, pts, names)
    rig: tuple[Any, ...] = () if cameras else (not_available("Cameras in the 3D view", "no cameras given."),)
    rig += (rig_fig, _caption(_RIG_CAPTION)) if rig_fig is not None else ()
    res = (residuals, _caption(_RESIDUAL_CAPTION)) if residuals is not None else (_NO_RESIDUALS,)
    sections = [
        Section("summary", "1. Calibration summary", _summary(report)),
        Section("cameras", "2. Cameras", _cameras_section(report)),
        Section("points", "3. Points", _points_section(report, rms)),
        Section("rig", "4. The rig in 3D", rig),
        Section("residuals", "5. Image residuals per camera", res),
        Section("volume", "6. Expected 3D error by height", _volume_section(report)),
    ]
    kind = _KINDS.get(report.get("kind"))
    title = "gaitfit calibration report" + (f" — {kind}" if kind else "")
    subtitle = [str(v) for v in (report.get("input"), report.get("created")) if v]
    return render_html(
        sections, title, " · ".join([*subtitle, f"gaitfit {report.get('software_version', '?')}"])
    )


def write_calibration_html(
    path: str | os.PathLike[str],
    report: Mapping[str, Any],
    cameras: Mapping[str, Camera],
    points_xyz: ArrayLike | None = None,
) -> Path:
    """Render the calibration page and write it atomically, replacing an existing file.

    Whether an existing file may be replaced (``--force``) is the caller's decision; the page is
    rendered before anything is written, and :func:`gaitfit.io.atomic.atomic_write_text` leaves either
    the old file or the complete new one, never a partial one.

    Parameters
    ----------
    path : str or os.PathLike
        The HTML file; its folder must exist.
    report, cameras, points_xyz
        As for :func:`render_calibration_html`.

    Returns
    -------
    pathlib.Path
        The file written.

    Raises
    ------
    InputError
        As for :func:`render_calibration_html`, or the folder of ``path`` does not exist.
    """
    return atomic_write_text(path, render_calibration_html(report, cameras, points_xyz))
