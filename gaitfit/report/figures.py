"""The report's 2D figures: joint angles over time, cycle-normalised curves, event timeline.

Every builder takes one or more :class:`~gaitfit.report.data.TrialResults` and returns a
``plotly.graph_objects.Figure``. Each data trace carries ``meta`` = ``{"trial", "dof", "side",
"kind"}`` so tests and readers can find it; ``kind`` is ``value`` / ``band`` (±nσ̂ over time),
``mean`` / ``stride_sd`` / ``meas_band`` (cycles), ``normal`` (normal band), ``stance`` /
``heel_strike`` / ``toe_off`` (timeline), ``legend`` (legend-only entries that toggle a group).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import plotly.graph_objects as go
from plotly.subplots import make_subplots

from gaitfit.io.results import CycleCurves
from gaitfit.report.data import ANGLE_DOFS, LEG_MODEL, TrialResults
from gaitfit.report.style import (
    NORMAL,
    PELVIS,
    SIDE_COLOURS,
    SIDE_DASH,
    SIDE_NAMES,
    band_polygon,
    rgba,
    trial_colour,
)

__all__ = ["ANGLE_LABELS", "angles_figure", "cycles_figure", "timeline_figure"]

#: Axis titles of the DOFs (base names for the per-side angles): clinical name and file unit.
ANGLE_LABELS = {d.base: d.label for d in LEG_MODEL.dofs}
#: Panels over time: the per-side angles, then the pelvis DOFs.
_TIME_PANELS = (*ANGLE_DOFS, *(d.name for d in LEG_MODEL.dofs if not d.side))
_STRIDE_ALPHA = 0.35
_LAYOUT = {"template": "plotly_white", "margin": {"l": 60, "r": 20, "t": 40, "b": 40}}


def _legend_entry(
    fig: go.Figure,
    name: str,
    group: str,
    line: Mapping[str, Any] | None = None,
    fill: str | None = None,
    pattern: Mapping[str, Any] | None = None,
    visible: bool | str = True,
    side: str | None = None,
) -> None:
    """A legend item with no data that toggles every trace of ``group``."""
    kw: dict[str, Any] = {"mode": "lines", "line": dict(line or {"width": 0})}
    if fill is not None:
        kw.update(fill="toself", fillcolor=fill)
    if pattern is not None:
        kw.update(fill="toself", fillpattern=dict(pattern), fillcolor="rgba(0,0,0,0)")
    fig.add_trace(
        go.Scatter(
            x=[None],
            y=[None],
            name=name,
            legendgroup=group,
            showlegend=True,
            hoverinfo="skip",
            visible=visible,
            meta={"kind": "legend", "group": group, "side": side},
            **kw,
        ),
        row=1,
        col=1,
    )


def _grid(titles: Sequence[str], x_title: str, height_per_row: int) -> go.Figure:
    rows = (len(titles) + 1) // 2
    fig = make_subplots(
        rows=rows,
        cols=2,
        subplot_titles=list(titles),
        shared_xaxes=True,
        vertical_spacing=0.08 if rows > 2 else 0.12,
        horizontal_spacing=0.08,
    )
    fig.update_layout(
        **_LAYOUT,
        height=height_per_row * rows + 120,
        legend={"orientation": "h", "y": -0.06 if rows > 2 else -0.12, "x": 0},
    )
    fig.update_xaxes(title_text=x_title, row=rows)
    return fig


def _pos(k: int) -> dict[str, int]:
    return {"row": k // 2 + 1, "col": k % 2 + 1}


def _series(trial: TrialResults, dof: str) -> tuple[np.ndarray, np.ndarray]:
    """Values and σ̂ of one DOF over time; the heading is unwrapped so walking along −x is no jump."""
    y, sd = np.asarray(trial.angles[dof], float), np.asarray(trial.angles_sd[dof], float)
    if dof == "pelvis_rz" and np.isfinite(y).any():
        ok = np.isfinite(y)
        y = y.copy()
        y[ok] = np.degrees(np.unwrap(np.radians(y[ok])))
    return y, sd


def angles_figure(trials: Sequence[TrialResults], n_sigma: float = 3.0, events: bool = True) -> go.Figure:
    """Joint angles and pelvis pose over time with ±nσ̂ bands, R11.1 and R11.6.

    Parameters
    ----------
    trials : sequence of TrialResults
        One trial (sides in red/green, event lines) or several (one colour per trial).
    n_sigma : float
        Half width of the bands in σ̂ (3 by default: the source's 3σ band).
    events : bool
        Draw heel strikes (solid) and toe offs (dotted) as vertical lines, single trial only.

    Returns
    -------
    plotly.graph_objects.Figure
        Eight panels: hip flexion, hip adduction, knee flexion, ankle dorsiflexion (left and right
        in each), pelvis x, y, z and heading. Band traces are ``fill="toself"`` outlines from
        :func:`~gaitfit.report.style.band_polygon` of value ∓ nσ̂.
    """
    single = len(trials) == 1
    fig = _grid([ANGLE_LABELS[p] for p in _TIME_PANELS], "time (s)", 230)
    band_name = f"±{n_sigma:g}σ̂"
    for ti, trial in enumerate(trials):
        groups: dict[str, tuple[str, str]] = {}
        for k, panel in enumerate(_TIME_PANELS):
            sides = ("l", "r") if panel in ANGLE_DOFS else ("",)
            for side in sides:
                dof = f"{panel}_{side}" if side else panel
                if single:
                    colour = SIDE_COLOURS[side] if side else PELVIS
                    dash = "solid"
                    group = side or "pelvis"
                    label = SIDE_NAMES[side] if side else "pelvis"
                else:
                    colour, dash = trial_colour(ti), SIDE_DASH.get(side, "solid")
                    group, label = f"trial{ti}", trial.name
                groups.setdefault(group, (label, colour))
                y, sd = _series(trial, dof)
                t = trial.time_s
                xs, ys = band_polygon(t, y - n_sigma * sd, y + n_sigma * sd)
                meta = {"trial": trial.name, "dof": dof, "side": side or None}
                fig.add_trace(
                    go.Scatter(
                        x=xs,
                        y=ys,
                        fill="toself",
                        fillcolor=rgba(colour, 0.2 if single else 0.12),
                        line={"width": 0},
                        mode="lines",
                        hoverinfo="skip",
                        showlegend=False,
                        legendgroup=group,
                        name=f"{trial.name} {dof} {band_name}",
                        meta={**meta, "kind": "band", "n_sigma": n_sigma},
                    ),
                    **_pos(k),
                )
                fig.add_trace(
                    go.Scatter(
                        x=t,
                        y=y,
                        mode="lines",
                        line={"color": colour, "width": 1.6, "dash": dash},
                        name=f"{trial.name} {dof}",
                        legendgroup=group,
                        showlegend=False,
                        customdata=np.stack([sd], axis=-1),
                        hovertemplate=f"{dof}: %{{y:.3g}} ± %{{customdata[0]:.2g}} (σ̂)"
                        "<br>t = %{x:.3f} s<extra>" + trial.name + "</extra>",
                        meta={**meta, "kind": "value"},
                    ),
                    **_pos(k),
                )
        for group, (label, colour) in groups.items():
            _legend_entry(
                fig,
                f"{label} ({band_name} shaded)" if single else f"{label} (left solid, right dashed)",
                group,
                line={"color": colour, "width": 2},
                fill=rgba(colour, 0.2),
            )
    if single and events and trials[0].events is not None:
        ev = trials[0].events
        # shapes as plain dicts: fig.add_vline(row="all") costs seconds for a few dozen events
        shapes = []
        for k in range(len(_TIME_PANELS)):
            axis = "" if k == 0 else str(k + 1)
            for side, event, time in zip(ev.side, ev.event, ev.time_s, strict=True):
                shapes.append(
                    {
                        "type": "line",
                        "xref": f"x{axis}",
                        "yref": f"y{axis} domain",
                        "x0": float(time),
                        "x1": float(time),
                        "y0": 0,
                        "y1": 1,
                        "opacity": 0.6,
                        "layer": "below",
                        "line": {
                            "color": SIDE_COLOURS[side],
                            "width": 1,
                            "dash": "solid" if event == "heel_strike" else "dot",
                        },
                    }
                )
        fig.update_layout(shapes=shapes)
    return fig


def cycles_figure(
    trials: Sequence[TrialResults],
    normative: Any = None,
    speed_class: str | None = None,
    n_sigma: float = 3.0,
) -> go.Figure | None:
    """Cycle-normalised joint angles, left vs right, over the normal band (R11.2, R11.3).

    Two different uncertainties are drawn separately around each mean curve: the **stride-to-stride
    SD** (a translucent solid band, mean ± 1 SD over the strides: how the subject varies) and the
    **measurement uncertainty** (a hatched band, mean ± nσ̂ with σ̂ the adjustment's standard
    deviation carried through the normalisation: how well the cameras determined the curve).

    Parameters
    ----------
    trials : sequence of TrialResults
        Trials with ``cycles``; trials without are skipped.
    normative : gaitfit.gait.normative.Normative or None
        Normal bands (grey, mean ± 1 SD); None draws none.
    speed_class : str, optional
        Speed class of the normal band (``Free`` …); required for a band.
    n_sigma : float
        Half width of the measurement band in σ̂.

    Returns
    -------
    plotly.graph_objects.Figure or None
        Four panels (hip flexion, hip adduction, knee flexion, ankle dorsiflexion); None when no
        trial has cycles. With several trials each trial has its own colour (left solid, right
        dashed) and the measurement bands are hidden until switched on in the legend.
    """
    with_cycles = [(i, t, t.cycles) for i, t in enumerate(trials) if t.cycles]
    if not with_cycles:
        return None
    single = len(trials) == 1
    fig = _grid([ANGLE_LABELS[p] for p in ANGLE_DOFS], "gait cycle (%, from the side's own heel strike)", 300)
    if normative is not None and speed_class:
        _normal_bands(fig, normative, speed_class)
    for ti, trial, cycles in with_cycles:
        for side in ("l", "r"):
            cyc = cycles.get(side)
            if cyc is None:
                continue
            style = _CycleStyle(
                colour=SIDE_COLOURS[side] if single else trial_colour(ti),
                dash="solid" if single else SIDE_DASH[side],
                group=side if single else f"trial{ti}",
                single=single,
            )
            if _side_cycles(fig, trial.name, cyc, side, style, n_sigma):
                _side_legend(fig, trial.name, cyc, side, style, n_sigma)
    if len(with_cycles) > 1:
        _across_trials(fig, [cycles for _, _, cycles in with_cycles])
    fig.update_xaxes(range=[0, 100])
    if single:
        _side_buttons(fig)
    return fig


@dataclass(frozen=True)
class _CycleStyle:
    """How one side of one trial is drawn: colour, line dash, legend group, single-trial figure."""

    colour: str
    dash: str
    group: str
    single: bool


def _normal_bands(fig: go.Figure, normative: Any, speed_class: str) -> None:
    """The normal bands (grey, mean ± 1 SD) of every panel at a speed class, with their legend entry."""
    for k, panel in enumerate(ANGLE_DOFS):
        band = normative.band(speed_class, panel)
        if band is None:
            continue
        xs, ys = band_polygon(band.percent, band.mean - band.sd, band.mean + band.sd)
        fig.add_trace(
            go.Scatter(
                x=xs,
                y=ys,
                fill="toself",
                fillcolor=rgba(NORMAL, 0.35),
                line={"width": 0},
                mode="lines",
                hoverinfo="skip",
                showlegend=False,
                legendgroup="normal",
                name=f"normal {panel}",
                meta={"dof": panel, "kind": "normal", "speed_class": speed_class},
            ),
            **_pos(k),
        )
    _legend_entry(fig, f"normal ±1 SD ({normative.name}, {speed_class})", "normal", fill=rgba(NORMAL, 0.35))


def _side_cycles(
    fig: go.Figure, name: str, cyc: CycleCurves, side: str, style: _CycleStyle, n_sigma: float
) -> bool:
    """One side's mean curves with the stride-SD and measurement bands in every panel; False if none.

    ``name`` is the trial's, ``cyc`` the side's cycles.
    """
    meas = f"±{n_sigma:g}σ̂"
    colour, base = style.colour, style.group
    drawn = False
    for k, panel in enumerate(ANGLE_DOFS):
        dof = f"{panel}_{side}"
        if dof not in cyc.mean:
            continue
        m, sd, msd = cyc.mean[dof], cyc.sd[dof], cyc.meas_sd[dof]
        if not np.isfinite(m).any():
            continue
        drawn = True
        meta = {"trial": name, "dof": dof, "side": side, "n_strides": cyc.n_strides}
        xs, ys = band_polygon(cyc.percent, m - sd, m + sd)
        fig.add_trace(
            go.Scatter(
                x=xs,
                y=ys,
                fill="toself",
                fillcolor=rgba(colour, _STRIDE_ALPHA if style.single else 0.12),
                line={"width": 0},
                mode="lines",
                hoverinfo="skip",
                showlegend=False,
                legendgroup=f"{base}-stride",
                name=f"{name} {dof} stride SD",
                meta={**meta, "kind": "stride_sd"},
            ),
            **_pos(k),
        )
        xs, ys = band_polygon(cyc.percent, m - n_sigma * msd, m + n_sigma * msd)
        fig.add_trace(
            go.Scatter(
                x=xs,
                y=ys,
                fill="toself",
                fillcolor="rgba(0,0,0,0)",
                fillpattern=_pattern(side, colour),
                line={"width": 0.6, "color": rgba(colour, 0.8), "dash": "dot"},
                mode="lines",
                hoverinfo="skip",
                showlegend=False,
                legendgroup=f"{base}-meas",
                name=f"{name} {dof} measurement {meas}",
                visible=True if style.single else "legendonly",
                meta={**meta, "kind": "meas_band", "n_sigma": n_sigma},
            ),
            **_pos(k),
        )
        fig.add_trace(
            go.Scatter(
                x=cyc.percent,
                y=m,
                mode="lines",
                line={"color": colour, "width": 2, "dash": style.dash},
                legendgroup=f"{base}-stride",
                showlegend=False,
                name=f"{name} {dof} mean",
                customdata=np.stack([sd, n_sigma * msd], axis=-1),
                hovertemplate=f"{dof}: %{{y:.1f}}° (stride SD %{{customdata[0]:.1f}}°, "
                f"measurement {meas} %{{customdata[1]:.1f}}°)"
                "<br>%{x:.0f} % of the cycle<extra>" + name + "</extra>",
                meta={**meta, "kind": "mean"},
            ),
            **_pos(k),
        )
    return drawn


def _side_legend(
    fig: go.Figure, name: str, cyc: CycleCurves, side: str, style: _CycleStyle, n_sigma: float
) -> None:
    """The legend entries of one side's stride-SD and measurement bands (they toggle its traces).

    ``name`` is the trial's, ``cyc`` the side's cycles.
    """
    label = SIDE_NAMES[side] if style.single else f"{name} {SIDE_NAMES[side]}"
    n = f"{cyc.n_strides} stride{'s' if cyc.n_strides != 1 else ''}"
    _legend_entry(
        fig,
        f"{label}: mean ± 1 SD stride to stride ({n})",
        f"{style.group}-stride",
        line={"color": style.colour, "width": 2, "dash": style.dash},
        fill=rgba(style.colour, _STRIDE_ALPHA),
        side=side,
    )
    _legend_entry(
        fig,
        f"{label}: measurement ±{n_sigma:g}σ̂",
        f"{style.group}-meas",
        pattern=_pattern(side, style.colour),
        visible=True if style.single else "legendonly",
        side=side,
    )


def _across_trials(fig: go.Figure, cycles: Sequence[Mapping[str, CycleCurves]]) -> None:
    """Mean ± SD over the trials' mean curves (R11.2), black, hidden until switched on in the legend.

    ``cycles`` holds each trial's cycles (side → curves).
    """
    for side in ("l", "r"):
        group = f"trials-{side}"
        added = False
        for k, panel in enumerate(ANGLE_DOFS):
            dof = f"{panel}_{side}"
            curves = [
                (c[side].percent, c[side].mean[dof]) for c in cycles if side in c and dof in c[side].mean
            ]
            if len(curves) < 2:
                continue
            percent = curves[0][0]
            stack = np.array([np.interp(percent, p, m) for p, m in curves])
            mean, sd = stack.mean(axis=0), stack.std(axis=0, ddof=1)
            meta = {"dof": dof, "side": side, "n_trials": len(curves)}
            xs, ys = band_polygon(percent, mean - sd, mean + sd)
            fig.add_trace(
                go.Scatter(
                    x=xs,
                    y=ys,
                    fill="toself",
                    fillcolor="rgba(0,0,0,0.12)",
                    line={"width": 0},
                    mode="lines",
                    hoverinfo="skip",
                    showlegend=False,
                    legendgroup=group,
                    visible="legendonly",
                    name=f"{dof} SD over trials",
                    meta={**meta, "kind": "trials_sd"},
                ),
                **_pos(k),
            )
            fig.add_trace(
                go.Scatter(
                    x=percent,
                    y=mean,
                    mode="lines",
                    visible="legendonly",
                    legendgroup=group,
                    line={"color": "#000", "width": 2.5, "dash": SIDE_DASH[side]},
                    showlegend=False,
                    name=f"{dof} mean over trials",
                    meta={**meta, "kind": "trials_mean"},
                ),
                **_pos(k),
            )
            added = True
        if added:
            _legend_entry(
                fig,
                f"{SIDE_NAMES[side]}: mean ± SD over the trials",
                group,
                line={"color": "#000", "width": 2.5, "dash": SIDE_DASH[side]},
                fill="rgba(0,0,0,0.12)",
                visible="legendonly",
                side=side,
            )


def _pattern(side: str, colour: str) -> dict[str, Any]:
    return {"shape": "/" if side == "l" else "\\", "fgcolor": colour, "size": 7, "solidity": 0.2}


def _side_buttons(fig: go.Figure) -> None:
    """Buttons that show both sides or one (the normal band stays)."""
    sides = [(t.meta or {}).get("side") for t in fig.data]
    buttons = []
    for label, keep in (("both sides", ("l", "r")), ("left only", ("l",)), ("right only", ("r",))):
        visible = [s is None or s in keep for s in sides]
        buttons.append({"label": label, "method": "restyle", "args": [{"visible": visible}]})
    fig.update_layout(
        updatemenus=[
            {
                "type": "buttons",
                "direction": "left",
                "x": 0.0,
                "xanchor": "left",
                "y": 1.06,
                "yanchor": "bottom",
                "showactive": True,
                "active": 0,
                "buttons": buttons,
            }
        ]
    )


def _stance_intervals(
    hs: np.ndarray, to: np.ndarray, t0: float, t1: float
) -> list[tuple[float, float, bool]]:
    """(start, end, complete) of each stance: heel strike → next toe off of the same side.

    A toe off before the first heel strike gives a stance from the trial's start; a heel strike
    with no toe off after it one that lasts to the trial's end (both ``complete=False``).
    """
    out = []
    if to.size and (not hs.size or to[0] < hs[0]):
        out.append((t0, float(to[0]), False))
    for i, h in enumerate(hs):
        nxt = hs[i + 1] if i + 1 < hs.size else np.inf
        after = to[(to > h) & (to <= nxt)]
        out.append((float(h), float(after[0]), True) if after.size else (float(h), t1, False))
    return out


def timeline_figure(trials: Sequence[TrialResults]) -> go.Figure | None:
    """Event timeline: per side a stance bar from each heel strike to the next toe off.

    Returns
    -------
    plotly.graph_objects.Figure or None
        One row per trial and side (bars in the side's colour, lighter when the stance is cut by
        the trial's start or end; triangles at heel strikes, crosses at toe offs); None when no
        trial has events. Where a left and a right bar overlap the subject is in double support.
    """
    with_events = [(t, t.events) for t in trials if t.events is not None]
    if not with_events:
        return None
    single = len(trials) == 1
    fig = go.Figure()
    rows = []
    for trial, ev in with_events:
        t = trial.time_s[np.isfinite(trial.time_s)]
        t0, t1 = (float(t[0]), float(t[-1])) if t.size else (0.0, float(np.nanmax(ev.time_s, initial=0.0)))
        for side in ("l", "r"):
            row = SIDE_NAMES[side] if single else f"{trial.name} · {SIDE_NAMES[side]}"
            rows.append(row)
            colour = SIDE_COLOURS[side]
            meta = {"trial": trial.name, "side": side}
            iv = _stance_intervals(ev.times(side, "heel_strike"), ev.times(side, "toe_off"), t0, t1)
            if iv:
                starts = np.array([a for a, _, _ in iv])
                ends = np.array([b for _, b, _ in iv])
                full = np.array([c for _, _, c in iv])
                fig.add_trace(
                    go.Bar(
                        y=[row] * len(iv),
                        x=ends - starts,
                        base=starts,
                        orientation="h",
                        marker={
                            "color": [rgba(colour, 0.75 if c else 0.3) for c in full],
                            "line": {"color": colour, "width": 1},
                        },
                        name=f"{row} stance",
                        showlegend=False,
                        width=0.5,
                        customdata=ends,
                        hovertemplate="stance %{base:.3f} – %{customdata:.3f} s<extra>" + row + "</extra>",
                        meta={**meta, "kind": "stance"},
                    )
                )
            for event, symbol in (("heel_strike", "triangle-up"), ("toe_off", "x")):
                times = ev.times(side, event)
                fig.add_trace(
                    go.Scatter(
                        x=times,
                        y=[row] * times.size,
                        mode="markers",
                        marker={
                            "symbol": symbol,
                            "size": 11,
                            "color": colour,
                            "line": {"width": 1, "color": "#222"},
                        },
                        name=f"{row} {event.replace('_', ' ')}",
                        showlegend=False,
                        hovertemplate=event.replace("_", " ") + " %{x:.3f} s<extra>" + row + "</extra>",
                        meta={**meta, "kind": event},
                    )
                )
    for event, symbol in (("heel strike", "triangle-up"), ("toe off", "x")):
        fig.add_trace(
            go.Scatter(
                x=[None],
                y=[None],
                mode="markers",
                name=event,
                hoverinfo="skip",
                marker={"symbol": symbol, "size": 11, "color": "#888", "line": {"width": 1, "color": "#222"}},
                meta={"kind": "legend"},
            )
        )
    fig.update_layout(
        **_LAYOUT,
        height=110 + 55 * len(rows),
        barmode="overlay",
        bargap=0.4,
        xaxis_title="time (s)",
        legend={"orientation": "h", "y": 1.12, "x": 0},
    )
    fig.update_yaxes(categoryorder="array", categoryarray=rows[::-1], type="category")
    return fig
