"""3D animation of the fitted model with the cameras (R11.6).

A stick figure from ``joints.csv`` — pelvis line hip_l–hip_r, thigh hip–knee, shank knee–ankle,
foot ankle–heel–toe–ankle — animated with plotly frames (play button and slider), the floor
z = 0, the path of the hip-joint centre midpoint, and every camera of ``cameras.toml`` as a small
view pyramid (centre, image corners) with its optical axis. Two views side by side, both animated:
the whole rig and a close-up of the subject, each with equal scale on all axes.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import plotly.graph_objects as go
from numpy.typing import NDArray

from gaitfit.report.data import TrialResults
from gaitfit.report.style import LEFT, PELVIS, RIGHT

__all__ = ["LEG_CHAINS", "animation_figure", "camera_outline"]

#: Joint chains drawn as one polyline per side (heel and toe on the sole).
LEG_CHAINS = {
    "l": ("hip_l", "knee_l", "ankle_l", "heel_l", "toe_l", "ankle_l"),
    "r": ("hip_r", "knee_r", "ankle_r", "heel_r", "toe_r", "ankle_r"),
}
_PELVIS = ("hip_l", "hip_r")
MAX_FRAMES = 400

#: x, y and z of a line through joints, None where a joint is missing (plotly breaks the line there).
_Polyline = tuple[list[float | None], list[float | None], list[float | None]]


def camera_outline(camera, depth_m: float) -> tuple[NDArray, NDArray]:
    """Corners of a camera's view pyramid at ``depth_m`` in front of it, and its optical axis end.

    Inverts (5.3) for the image corners: with u = (h_x − p_x)/c and v = (h_y − p_y)/(c·s_y), the
    ray is l = depth·[−u, −v, 1] in camera coordinates (the camera looks along +l_z), then
    w = position + R_world_cam·l.

    Parameters
    ----------
    camera : gaitfit.camera.Camera
    depth_m : float
        Distance of the pyramid's base from the centre, metres.

    Returns
    -------
    corners : ndarray, shape (4, 3)
        World points of the pixel corners (0, 0), (W−1, 0), (W−1, H−1), (0, H−1).
    axis_end : ndarray, shape (3,)
        The point 2·depth_m along the optical axis.
    """
    w, h = camera.width - 1.0, camera.height - 1.0
    px = np.array([[0.0, 0.0], [w, 0.0], [w, h], [0.0, h]])
    u = (camera.h[0] - px[:, 0]) / camera.c
    v = (camera.h[1] - px[:, 1]) / (camera.c * camera.s_y)
    rays = np.stack([-u, -v, np.ones(4)], axis=-1) * depth_m
    R = camera.R_world_cam
    corners = camera.position + rays @ R.T
    axis_end = camera.position + R[:, 2] * 2.0 * depth_m
    return corners, axis_end


def _polyline(points: NDArray) -> _Polyline:
    pts = np.where(np.isfinite(points), points, np.nan)
    xs, ys, zs = ([None if math.isnan(v) else float(v) for v in pts[:, a]] for a in range(3))
    return xs, ys, zs


def _skeleton(joints: NDArray, index: Mapping[str, int], f: int) -> list[_Polyline]:
    chains = [LEG_CHAINS["l"], LEG_CHAINS["r"], _PELVIS]
    return [_polyline(joints[f, [index[n] for n in chain]]) for chain in chains]


def _cameras_trace(cameras: Mapping, depth_m: float) -> tuple[go.Scatter3d, go.Scatter3d, NDArray]:
    xs: list = []
    ys: list = []
    zs: list = []
    centres = []
    for cam in cameras.values():
        corners, axis_end = camera_outline(cam, depth_m)
        c = cam.position
        centres.append(c)
        segments = [[c, corners[i]] for i in range(4)] + [list(corners) + [corners[0]]] + [[c, axis_end]]
        for seg in segments:
            for p in seg:
                xs.append(float(p[0]))
                ys.append(float(p[1]))
                zs.append(float(p[2]))
            xs.append(None)
            ys.append(None)
            zs.append(None)
    centres_arr = np.array(centres, dtype=float).reshape(-1, 3)
    lines = go.Scatter3d(
        x=xs,
        y=ys,
        z=zs,
        mode="lines",
        line={"color": "#1f4e9c", "width": 3},
        name="cameras (view pyramid, optical axis)",
        hoverinfo="skip",
        meta={"kind": "cameras"},
    )
    names = list(cameras)
    labels = go.Scatter3d(
        x=centres_arr[:, 0],
        y=centres_arr[:, 1],
        z=centres_arr[:, 2],
        mode="markers+text",
        text=names,
        textposition="top center",
        marker={"size": 4, "color": "#1f4e9c"},
        name="camera centres",
        showlegend=False,
        hovertemplate="%{text}<br>(%{x:.2f}, %{y:.2f}, %{z:.2f}) m<extra></extra>",
        meta={"kind": "camera_centres", "cameras": names},
    )
    return lines, labels, centres_arr


def _scene_range(points: NDArray, pad: float) -> list[list[float]]:
    lo = np.nanmin(points, axis=0) - pad
    hi = np.nanmax(points, axis=0) + pad
    lo[2] = min(lo[2], 0.0)
    return [[float(a), float(b)] for a, b in zip(lo, hi, strict=True)]


def _aspect(ranges: Sequence[Sequence[float]]) -> dict[str, float]:
    ext = np.array([b - a for a, b in ranges])
    ext = ext / ext.max()
    return {"x": float(ext[0]), "y": float(ext[1]), "z": float(ext[2])}


def animation_figure(trial: TrialResults, max_frames: int = MAX_FRAMES) -> go.Figure | None:
    """The fitted stick figure animated over the trial, with the floor and the cameras.

    Two 3D views, both animated: the whole rig (``scene``: cameras, floor, hip path, stick figure) and a
    close-up of the subject (``scene2``: floor, hip path, stick figure). Both have equal scale on all
    axes.

    Parameters
    ----------
    trial : TrialResults
        Needs ``joints`` with the joints of :data:`LEG_CHAINS`; ``cameras`` is drawn when present.
    max_frames : int
        At most this many animation frames (every k-th frame of a longer trial).

    Returns
    -------
    plotly.graph_objects.Figure or None
        Per scene the static traces (floor mesh3d, hip path, and in the rig view the cameras and camera
        centres) and the animated left leg, right leg and pelvis line (``meta.kind == "skeleton"``);
        one plotly frame per shown trial frame, named by its frame number. None when ``joints.csv``
        lacks the joints or has no finite frame.
    """
    index = {n: i for i, n in enumerate(trial.joint_names)}
    if any(n not in index for chain in LEG_CHAINS.values() for n in chain):
        return None
    joints = trial.joints
    ok = np.isfinite(joints).all(axis=(1, 2))
    if not ok.any():
        return None
    body = joints[ok].reshape(-1, 3)
    step = max(1, math.ceil(len(joints) / max_frames))
    shown = list(range(0, len(joints), step))
    first = int(np.flatnonzero(ok)[0])
    mid_hip = 0.5 * (joints[:, index["hip_l"]] + joints[:, index["hip_r"]])

    subject_range = _scene_range(body, 0.3)
    subject_range[2] = [0.0, max(subject_range[2][1], 1.2)]
    everything = body
    cam_traces: tuple = ()
    if trial.cameras:
        centres = np.array([c.position for c in trial.cameras.values()], dtype=float)
        extent = float(np.ptp(np.vstack([body, centres]), axis=0).max())
        lines, labels, centres = _cameras_trace(trial.cameras, depth_m=max(0.4, 0.05 * extent))
        cam_traces = (lines, labels)
        everything = np.vstack([body, centres])
    rig_range = _scene_range(everything, 0.5)
    fig = go.Figure()
    animated = []
    for scene, rng, cams in (("scene", rig_range, cam_traces), ("scene2", subject_range, ())):
        animated += _scene_traces(fig, scene, rng, mid_hip, cams, _skeleton(joints, index, first))
    frames = []
    for f in shown:
        data = [go.Scatter3d(x=x, y=y, z=z) for x, y, z in _skeleton(joints, index, f)] * 2
        frames.append(go.Frame(data=data, traces=animated, name=str(int(trial.frame[f]))))
    fig.frames = frames
    duration = 1000.0 * step / trial.fps if math.isfinite(trial.fps) else 40.0
    _animation_layout(fig, rig_range, subject_range, frames, duration)
    return fig


def _scene_traces(
    fig: go.Figure,
    scene: str,
    rng: list[list[float]],
    mid_hip: NDArray,
    cam_traces: Sequence[Any],
    skeleton: Sequence[_Polyline],
) -> list[int]:
    """One 3D view's traces: floor, hip path, cameras, the stick figure; the indices of the animated ones.

    The rig view (``scene``) carries the legend entries; the close-up (``scene2``) draws thicker lines.
    """
    (x0, x1), (y0, y1) = rng[0], rng[1]
    legend = scene == "scene"
    fig.add_trace(
        go.Mesh3d(
            x=[x0, x1, x1, x0],
            y=[y0, y0, y1, y1],
            z=[0, 0, 0, 0],
            i=[0, 0],
            j=[1, 2],
            k=[2, 3],
            color="#cfcfcf",
            opacity=0.5,
            flatshading=True,
            hoverinfo="skip",
            name="floor (z = 0)",
            showlegend=legend,
            legendgroup="floor",
            scene=scene,
            meta={"kind": "floor"},
        )
    )
    px, py, pz = _polyline(mid_hip)
    fig.add_trace(
        go.Scatter3d(
            x=px,
            y=py,
            z=pz,
            mode="lines",
            line={"color": "#999999", "width": 2},
            name="hip-centre path",
            hoverinfo="skip",
            showlegend=legend,
            legendgroup="path",
            scene=scene,
            meta={"kind": "path"},
        )
    )
    for tr in cam_traces:
        tr.scene = scene
        fig.add_trace(tr)
    animated = []
    styles = [("left leg", LEFT, "l"), ("right leg", RIGHT, "r"), ("pelvis", PELVIS, "pelvis")]
    for (name, colour, part), (x, y, z) in zip(styles, skeleton, strict=True):
        fig.add_trace(
            go.Scatter3d(
                x=x,
                y=y,
                z=z,
                mode="lines+markers",
                name=name,
                scene=scene,
                line={"color": colour, "width": 6 if legend else 8},
                marker={"size": 2 if legend else 3, "color": colour},
                hoverinfo="skip",
                showlegend=legend,
                legendgroup=part,
                meta={"kind": "skeleton", "part": part, "scene": scene},
            )
        )
        animated.append(len(fig.data) - 1)
    return animated


def _scene_layout(rng: list[list[float]], domain: list[float], eye: dict) -> dict:
    """A 3D view at equal scale on all axes, z up, in the horizontal ``domain`` of the figure."""
    return {
        "xaxis": {"title": {"text": "x (m)"}, "range": rng[0]},
        "yaxis": {"title": {"text": "y (m)"}, "range": rng[1]},
        "zaxis": {"title": {"text": "z (m)"}, "range": rng[2]},
        "aspectmode": "manual",
        "aspectratio": _aspect(rng),
        "domain": {"x": domain, "y": [0.08, 0.95]},
        "camera": {"eye": eye, "up": {"x": 0, "y": 0, "z": 1}},
    }


def _animation_layout(
    fig: go.Figure,
    rig_range: list[list[float]],
    subject_range: list[list[float]],
    frames: Sequence[go.Frame],
    duration: float,
) -> None:
    """The two views side by side with their titles, the play/pause buttons and the frame slider."""
    anim = {
        "frame": {"duration": duration, "redraw": True},
        "transition": {"duration": 0},
        "mode": "immediate",
    }
    steps = [
        {
            "label": fr.name,
            "method": "animate",
            "args": [[fr.name], {**anim, "frame": {"duration": 0, "redraw": True}}],
        }
        for fr in frames
    ]
    fig.update_layout(
        template="plotly_white",
        height=620,
        margin={"l": 0, "r": 0, "t": 60, "b": 10},
        legend={"orientation": "h", "x": 0.0, "y": 1.0, "yanchor": "bottom"},
        scene=_scene_layout(rig_range, [0.0, 0.42], {"x": 0.9, "y": -0.9, "z": 0.9}),
        scene2=_scene_layout(subject_range, [0.42, 1.0], {"x": 0.25, "y": -1.1, "z": 0.35}),
        annotations=[
            {
                "text": "whole rig",
                "x": 0.21,
                "y": 0.95,
                "xref": "paper",
                "yref": "paper",
                "showarrow": False,
                "font": {"size": 14},
            },
            {
                "text": "subject",
                "x": 0.71,
                "y": 0.95,
                "xref": "paper",
                "yref": "paper",
                "showarrow": False,
                "font": {"size": 14},
            },
        ],
        updatemenus=[
            {
                "type": "buttons",
                "direction": "left",
                "x": 0.0,
                "y": 0.06,
                "xanchor": "left",
                "yanchor": "top",
                "pad": {"t": 10},
                "showactive": False,
                "buttons": [
                    {"label": "▶ play", "method": "animate", "args": [None, {**anim, "fromcurrent": True}]},
                    {
                        "label": "❚❚ pause",
                        "method": "animate",
                        "args": [[None], {**anim, "frame": {"duration": 0, "redraw": False}}],
                    },
                ],
            },
        ],
        sliders=[
            {
                "active": 0,
                "x": 0.16,
                "len": 0.82,
                "y": 0.06,
                "yanchor": "top",
                "pad": {"t": 10},
                "currentvalue": {"prefix": "frame ", "font": {"color": "#333", "size": 13}},
                "steps": steps,
                # with many frames the tick labels overlap: hide them, the current value shows the frame
                **({"font": {"color": "rgba(0,0,0,0)"}, "ticklen": 2} if len(steps) > 40 else {}),
            }
        ],
    )
