"""HTML tables of the report: trial summary and fit quality, spatio-temporal parameters, GVS/GPS.

Every function returns an HTML fragment (escaped); several trials give one column per trial.
"""

from __future__ import annotations

import html
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from gaitfit.report.data import ANGLE_DOFS, LEG_MODEL, TrialResults, finite

__all__ = ["NOT_AVAILABLE", "not_available", "scores_table", "spatiotemporal_table", "summary_tables"]

NOT_AVAILABLE = "not available"


def not_available(what: str, why: str) -> str:
    """The note shown in place of a section's content: ``<p class="na">… not available …</p>``."""
    return f'<p class="na"><strong>{html.escape(what)}: {NOT_AVAILABLE}</strong> — {html.escape(why)}</p>'


def _fmt(value: Any, digits: int = 3) -> str:
    if value is None:
        return "—"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return f"{value:.{digits}g}" if np.isfinite(value) else "—"
    return html.escape(str(value))


def _table(header: Sequence[str], rows: Sequence[Sequence[str]], cls: str = "") -> str:
    """Rows of already escaped cells; the first column is a row header."""
    head = "".join(f"<th>{h}</th>" for h in header)
    body = "".join(
        "<tr><th>" + r[0] + "</th>" + "".join(f"<td>{c}</td>" for c in r[1:]) + "</tr>" for r in rows
    )
    return f'<table class="{cls}"><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>'


def _failed_frames(fit: Mapping[str, Any]) -> list[tuple[str, str, str]]:
    """(frame, stage, reason) of every frame fit.json reports a problem for."""
    out = []
    frames = fit.get("frames")
    failed = frames.get("failed") if isinstance(frames, Mapping) else None
    if isinstance(failed, Mapping):
        out += [(str(f), "no result", str(r)) for f, r in failed.items()]
    elif isinstance(failed, Sequence) and not isinstance(failed, str):
        out += [(str(f), "no result", "") for f in failed]
    per_frame = fit.get("per_frame_failed")
    if isinstance(per_frame, Mapping):
        stage = "per-frame fit (the sequence fit covers it)" if fit.get("motion") else "per-frame fit"
        out += [(str(f), stage, str(r)) for f, r in per_frame.items()]
    return sorted(out, key=lambda r: (int(r[0]) if r[0].isdigit() else 0, r[1]))


def _motion_status(fit: Mapping[str, Any]) -> str:
    m = fit.get("motion")
    if not isinstance(m, Mapping):
        return f"none ({_fmt(fit.get('motion_model', 'frame by frame'))})"
    parts = [f"{_fmt(m.get('status', 'unknown'))}"]
    if m.get("harmonics") is not None:
        parts.append(f"K = {_fmt(m.get('harmonics'))} harmonics")
    period = m.get("stride_period_s", m.get("period_s"))
    if finite(period):
        parts.append(f"stride {period:.3f} s")
    if finite(m.get("cadence_steps_per_min")):
        parts.append(f"cadence {m['cadence_steps_per_min']:.1f} steps/min")
    if m.get("undetermined"):
        parts.append("undetermined: " + _fmt(", ".join(map(str, m["undetermined"]))))
    return ", ".join(parts)


def _frames_cell(trial: TrialResults) -> str:
    frames = trial.fit.get("frames")
    if not isinstance(frames, Mapping):
        frames = {}
    total = frames.get("total", len(trial.frame))
    fitted = frames.get("fitted")
    if fitted is None:
        fitted = int(np.isfinite(trial.angles["knee_flex_l"]).sum())
    failed = frames.get("failed", {})
    return f"{_fmt(fitted)} / {_fmt(total)} fitted, {len(failed) if failed else 0} failed"


def _per_camera(trials: Sequence[TrialResults], key: str, digits: int) -> list[list[str]]:
    cams = list(dict.fromkeys(c for t in trials if isinstance(t.fit.get(key), Mapping) for c in t.fit[key]))
    return [[html.escape(c), *(_fmt((t.fit.get(key) or {}).get(c), digits) for t in trials)] for c in cams]


def _jackknife_cell(fit: Mapping) -> str:
    jk = (fit.get("motion") or {}).get("camera_jackknife") if isinstance(fit.get("motion"), Mapping) else None
    if isinstance(jk, Mapping) and isinstance(jk.get("cameras"), int):
        return f"yes ({jk['cameras']} cameras left out in turn)"
    unc = fit.get("uncertainty")
    frames = unc.get("camera_jackknife_frames") if isinstance(unc, Mapping) else None
    if isinstance(frames, int) and frames > 0:  # the per-frame fit's own
        return f"yes (per frame, in {frames} frames)"
    return "no"


def _model_error_cell(fit: Mapping) -> str:
    """The contour model's own error in the σ̂ (gaitfit/fit/model_error.py): "0.5° angles, 3 mm pelvis_tx"."""
    unc = fit.get("uncertainty")
    sd = unc.get("model_error_sd") if isinstance(unc, Mapping) else None
    if not isinstance(sd, Mapping) or not sd:
        return "no"
    angles = sorted({float(v) for k, v in sd.items() if not str(k).startswith("pelvis_t")})
    parts = ["/".join(f"{a:g}" for a in angles) + "° angles"] if angles else []
    moves = {str(k): float(v) for k, v in sd.items() if str(k).startswith("pelvis_t")}
    parts += [f"{v:g} mm {html.escape(k)}" for k, v in moves.items()]
    return ", ".join(parts)


def _warnings_cell(fit: Mapping) -> str:
    warnings = fit.get("warnings")
    if not isinstance(warnings, list) or not warnings:
        return "none"
    return "<br>".join(html.escape(str(w)) for w in warnings)


def _start_cell(fit: Mapping) -> str:
    """Where the starting values came from; for a start from the images its checks (ch. 9)."""
    text = _fmt(fit.get("starting_values"))
    init = fit.get("initialisation")
    if not isinstance(init, Mapping):
        return text
    margin = (init.get("leading_leg") or {}).get("relative_margin")
    checks = (
        f"cadence {_fmt(init.get('cadence_start_steps_per_min'), 4)} at the start, "
        f"{_fmt(init.get('cadence_after_fit_steps_per_min'), 4)} fitted; the other leg leading "
        f"disagrees {_fmt(100 * margin if isinstance(margin, float) else None, 3)} % more with the "
        "silhouettes"
    )
    unseen = init.get("frames_not_seen") or {}
    if unseen:
        where = (f"{html.escape(c)} frames {html.escape(w)}" for c, w in unseen.items())
        checks += "; not seen: " + "; ".join(where)
    return f"{text}<br><span class='muted'>{checks}</span>"


def summary_tables(trials: Sequence[TrialResults]) -> str:
    """Section 1: trial, fit quality, per-camera residuals, segment lengths, timings, problem frames."""
    names = [html.escape(t.name) for t in trials]
    general = [
        ["results folder", *(html.escape(str(t.folder)) for t in trials)],
        ["frame rate (Hz)", *(_fmt(t.fps, 4) for t in trials)],
        ["frames", *(_frames_cell(t) for t in trials)],
        [
            "duration (s)",
            *(
                _fmt(float(np.nanmax(t.time_s) - np.nanmin(t.time_s)) if len(t.time_s) else None, 3)
                for t in trials
            ),
        ],
        ["observations", *(_fmt(t.fit.get("observations")) for t in trials)],
        ["starting values", *(_start_cell(t.fit) for t in trials)],
        ["σ̂0 (a-posteriori σ of unit weight)", *(_fmt(t.fit.get("sigma0"), 4) for t in trials)],
        ["redundancy", *(_fmt(t.fit.get("redundancy")) for t in trials)],
        ["iterations", *(_fmt(t.fit.get("iterations")) for t in trials)],
        ["rank defect", *(_fmt(t.fit.get("rank_defect")) for t in trials)],
        ["motion model", *(_motion_status(t.fit) for t in trials)],
        [
            "σ̂ inflation for correlated residuals",
            *(_fmt((t.fit.get("uncertainty") or {}).get("sd_inflation"), 3) for t in trials),
        ],
        ["σ̂ include the camera jackknife", *(_jackknife_cell(t.fit) for t in trials)],
        ["σ̂ include the contour model's own error", *(_model_error_cell(t.fit) for t in trials)],
        ["warnings", *(_warnings_cell(t.fit) for t in trials)],
        [
            "software",
            *(
                _fmt(f"{t.fit.get('software', 'gaitfit')} {t.fit.get('software_version', '?')}")
                for t in trials
            ),
        ],
    ]
    parts = ["<h3>Trial and fit quality</h3>", _table(["", *names], general, "summary")]
    rms = _per_camera(trials, "residual_rms_px", 3)
    obs = _per_camera(trials, "observations_per_camera", 6)
    if rms or obs:
        header = [
            "camera",
            *(f"{n}: residual RMS (px)" for n in names),
            *(f"{n}: observations" for n in names),
        ]
        cams = list(dict.fromkeys([r[0] for r in rms] + [r[0] for r in obs]))
        by = {r[0]: r[1:] for r in rms}
        bo = {r[0]: r[1:] for r in obs}
        rows = [[c, *by.get(c, ["—"] * len(trials)), *bo.get(c, ["—"] * len(trials))] for c in cams]
        parts += ["<h3>Per camera</h3>", _table(header, rows, "cameras")]
    seg_names = list(
        dict.fromkeys(
            s
            for t in trials
            if isinstance(t.fit.get("segment_lengths_m"), Mapping)
            for s in t.fit["segment_lengths_m"]
        )
    )
    if seg_names:
        rows = []
        for s in seg_names:
            cells = []
            for t in trials:
                v = (t.fit.get("segment_lengths_m") or {}).get(s)
                if isinstance(v, Mapping):
                    sd = f" ± {v['sd'] * 1000:.1f} mm" if finite(v.get("sd")) else ""
                    how = (
                        f' <span class="muted">({html.escape(str(v["estimated_in"]))})</span>'
                        if v.get("estimated_in")
                        else ""
                    )
                    cells.append(f"{_fmt(v.get('value'), 4)} m{sd}{how}")
                else:
                    cells.append(_fmt(v, 4) + (" m" if finite(v) else ""))
            rows.append([html.escape(s.replace("_", " ")), *cells])
        parts += ["<h3>Segment lengths (value ± σ̂)</h3>", _table(["segment", *names], rows, "segments")]
    stages = list(
        dict.fromkeys(
            s for t in trials if isinstance(t.fit.get("timings_s"), Mapping) for s in t.fit["timings_s"]
        )
    )
    if stages:
        rows = [
            [
                html.escape(s.removesuffix("_s")),
                *(_fmt((t.fit.get("timings_s") or {}).get(s), 3) for t in trials),
            ]
            for s in stages
        ]
        rows.append(
            [
                "total",
                *(
                    _fmt(float(sum(v for v in (t.fit.get("timings_s") or {}).values() if finite(v))), 3)
                    for t in trials
                ),
            ]
        )
        parts += ["<h3>Timings (s)</h3>", _table(["stage", *names], rows, "timings")]
    problems = [(t, _failed_frames(t.fit)) for t in trials]
    parts.append("<h3>Frames with problems</h3>")
    for t, failed in problems:
        prefix = f"{html.escape(t.name)}: " if len(trials) > 1 else ""
        if not failed:
            parts.append(f"<p>{prefix}every frame fitted without problems.</p>")
        else:
            parts.append(
                (f"<p>{prefix}</p>" if prefix else "")
                + _table(
                    ["frame", "stage", "reason"], [[html.escape(c) for c in r] for r in failed], "problems"
                )
            )
    return "\n".join(parts)


# (label, key in spatiotemporal.json, key in per_side, digits, symmetry keys)
_ST_ROWS = (
    ("cadence (steps/min)", "cadence_steps_per_min", None, 4, ("cadence",)),
    ("speed (m/s)", "speed_m_s", None, 3, ("speed",)),
    ("stride length (m)", "stride_length_m", "stride_length_m", 3, ("stride_length_m", "stride_length")),
    ("stride time (s)", "stride_time_s", "stride_time_s", 3, ("stride_time_s", "stride_time")),
    ("step length (m)", "step_length_m", "step_length_m", 3, ("step_length_m", "step_length")),
    ("step width (m)", "step_width_m", None, 3, ("step_width_m", "step_width")),
    ("stance (% of the stride)", "stance_pct", "stance_pct", 3, ("stance_pct", "stance")),
    ("swing (% of the stride)", "swing_pct", "swing_pct", 3, ("swing_pct", "swing")),
    (
        "double support (%)",
        "double_support_pct",
        "double_support_pct",
        3,
        ("double_support_pct", "double_support"),
    ),
    ("strides", None, "n_strides", 3, ()),
)


def _st_values(st: Mapping[str, Any]) -> list[tuple[str, list[Any], tuple[int]]]:
    """(label, [overall, left, right, symmetry], (digits,)) for one spatiotemporal.json."""
    per_side = st.get("per_side")
    if not isinstance(per_side, Mapping):
        per_side = {}
    sym = st.get("symmetry_index_pct")
    if not isinstance(sym, Mapping):
        sym = {}
    used: set[str] = set()
    rows: list[tuple[str, list[Any], tuple[int]]] = []
    for label, key, side_key, digits, sym_keys in _ST_ROWS:
        top = st.get(key) if key else None
        overall = top if not isinstance(top, Mapping) else None
        sides = []
        for s in ("l", "r"):
            v = top.get(s) if isinstance(top, Mapping) else None
            if v is None and side_key and isinstance(per_side.get(s), Mapping):
                v = per_side[s].get(side_key)
            sides.append(v)
        s_key = next((k for k in sym_keys if k in sym), None)
        if s_key:
            used.add(s_key)
        vals: list[Any] = [overall, *sides, sym.get(s_key) if s_key else None]
        if any(v is not None for v in vals):
            rows.append((label, vals, (digits,)))
    for k, v in sym.items():
        if k not in used:
            rows.append((html.escape(k.replace("_", " ")), [None, None, None, v], (3,)))
    return rows


def spatiotemporal_table(trials: Sequence[TrialResults]) -> str:
    """Section 4a: spatio-temporal parameters (R11.4).

    One trial: columns overall, left, right, symmetry index (%). Several trials: one column per
    trial (rows per side where the parameter has sides) and the mean ± SD over the trials — the
    reproducibility of the source's ch. 11.3.
    """
    have = [(t, t.spatiotemporal) for t in trials if t.spatiotemporal is not None]
    if not have:
        return not_available(
            "Spatio-temporal parameters",
            "no spatiotemporal.json in the results folder" + ("s" if len(trials) > 1 else "") + ".",
        )
    note = ""
    if len(trials) == 1:
        st = have[0][1]
        rows = [[label, *(_fmt(v, 4) for v in vals)] for label, vals, _ in _st_values(st)]
        table = _table(
            ["parameter", "overall", "left", "right", "symmetry index (%)"], rows, "spatiotemporal"
        )
        note = (
            '<p class="caption">Overall values over both sides; left and right from each side\'s own '
            "strides; symmetry indices (%) as computed by the analysis (0 = symmetric)."
        )
        method = st.get("events_method") or (st.get("events") or {}).get("method")
        if method:
            note += f" Gait events by the {html.escape(str(method))} method."
        if finite(st.get("treadmill_belt_speed_m_s")) and st["treadmill_belt_speed_m_s"] != 0:
            note += f" Treadmill belt speed {st['treadmill_belt_speed_m_s']:.3g} m/s."
        return table + note + "</p>"
    per_trial = {t.name: {lab: vals for lab, vals, _ in _st_values(st)} for t, st in have}
    labels = list(dict.fromkeys(lab for _, st in have for lab, _, _ in _st_values(st)))
    rows = []
    for lab in labels:
        for i, col in enumerate(("", "left", "right", "symmetry index (%)")):
            vals = [per_trial[t.name].get(lab, [None] * 4)[i] for t, _ in have]
            if all(v is None for v in vals):
                continue
            nums = np.array([v for v in vals if finite(v)], dtype=float)
            stat = f"{nums.mean():.4g} ± {nums.std(ddof=1):.2g}" if nums.size > 1 else "—"
            name = lab if not col else f"{lab}, {col}"
            rows.append([name, *(_fmt(v, 4) for v in vals), stat])
    header = ["parameter", *(html.escape(t.name) for t, _ in have), "mean ± SD over trials"]
    missing = [t.name for t in trials if t.spatiotemporal is None]
    if missing:
        note = not_available("Spatio-temporal parameters of " + ", ".join(missing), "no spatiotemporal.json.")
    return _table(header, rows, "spatiotemporal") + note


_GVS_LABELS = {d.base: d.clinical for d in LEG_MODEL.dofs if d.base in ANGLE_DOFS}


def scores_table(trials: Sequence[TrialResults]) -> str:
    """Section 4b: Gait Variable Scores and Gait Profile Score (deg) against the normal data."""
    have = [(t.name, t.scores) for t in trials if t.scores is not None]
    if not have:
        return not_available(
            "Gait Variable / Profile Scores", "no scores.json (it needs cycles and normative data)."
        )
    rows = []
    multi = len(trials) > 1
    for base, label in _GVS_LABELS.items():
        for s, side in (("l", "left"), ("r", "right")):
            rows.append(
                [
                    f"GVS {label}, {side}",
                    *(_fmt((sc.get("gvs_deg") or {}).get(f"{base}_{s}"), 3) for _, sc in have),
                ]
            )
    for key, label in (("l", "GPS left"), ("r", "GPS right"), ("overall", "GPS overall")):
        rows.append(
            [f"<strong>{label}</strong>", *(_fmt((sc.get("gps_deg") or {}).get(key), 3) for _, sc in have)]
        )
    rows.append(["normative data", *(_fmt(sc.get("normative")) for _, sc in have)])
    rows.append(
        [
            "speed class (dimensionless speed)",
            *(f"{_fmt(sc.get('speed_class'))} ({_fmt(sc.get('dimensionless_speed'), 3)})" for _, sc in have),
        ]
    )
    header = ["score (deg)", *(html.escape(name) for name, _ in have)] if multi else ["score (deg)", "value"]
    caption = (
        '<p class="caption">GVS: RMS over the gait cycle of the difference between the mean cycle and '
        "the normal mean (Baker et al. 2009); GPS: RMS of the GVS of one side or both. Our leg model has "
        "four of the nine kinematic variables of the original GPS per side, so this GPS is not "
        "numerically comparable with a nine-variable GPS.</p>"
    )
    missing = [t.name for t in trials if t.scores is None]
    note = not_available("Scores of " + ", ".join(missing), "no scores.json.") if missing else ""
    return _table(header, rows, "scores") + note + caption
