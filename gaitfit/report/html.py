"""The self-contained HTML report of one trial or several overlaid (R11.2, R11.3, R11.6).

One HTML file: plotly.js embedded inline once, every figure as JSON in a
``<script type="application/json">`` beside its ``<div class="gaitfit-figure">``, images as base64
data URIs; no network access is needed to view it. Sections:

1. ``summary`` — trial, fit quality, residuals and observations per camera, segment lengths,
   timings, frames with problems;
2. ``angles`` — joint angles and pelvis pose over time with ±3σ̂ bands and gait events;
3. ``cycles`` — cycle-normalised curves, left vs right, over the normal band, with the
   stride-to-stride SD and the measurement ±3σ̂ as two separate bands;
4. ``spatiotemporal`` — spatio-temporal parameters, GVS/GPS;
5. ``events`` — event timeline with stance bars;
6. ``overlays`` — model contours over the camera images;
7. ``animation`` — 3D stick figure with the cameras.

With several trials the curves are overlaid (one colour per trial) and the tables side by side.
"""

from __future__ import annotations

import base64
import dataclasses
import html
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from gaitfit.errors import InputError
from gaitfit.io.atomic import atomic_write_text, check_output_folder
from gaitfit.report.animation import animation_figure
from gaitfit.report.data import TrialResults, finite, load_results
from gaitfit.report.figures import angles_figure, cycles_figure, timeline_figure
from gaitfit.report.style import LEFT, RIGHT, SIDE_NAMES
from gaitfit.report.tables import not_available, scores_table, spatiotemporal_table, summary_tables

__all__ = [
    "AUTO",
    "SECTION_IDS",
    "Section",
    "build_sections",
    "normal_speed_class",
    "render_html",
    "render_report",
    "write_report",
]

#: Sentinel: look the normative data up with :func:`gaitfit.gait.normative.load_normative`.
AUTO = "auto"
SECTION_IDS = ("summary", "angles", "cycles", "spatiotemporal", "events", "overlays", "animation")
_MAX_IMAGE_BYTES = 150_000
_MAX_IMAGE_WIDTH = 960
_PLOTLY_CONFIG = {"responsive": True, "displaylogo": False}


@dataclass(frozen=True)
class Section:
    """One section of the report: ``content`` is a sequence of HTML fragments and plotly figures."""

    id: str
    title: str
    content: tuple[Any, ...]

    @property
    def figures(self) -> list[Any]:
        """The plotly figures of the section, in order."""
        return [c for c in self.content if not isinstance(c, str)]


def _caption(text: str) -> str:
    return f'<p class="caption">{text}</p>'


def normal_speed_class(trials: Sequence[TrialResults]) -> tuple[str | None, str]:
    """The speed class of the normal band and where it comes from.

    From ``scores.json`` (``speed_class``) of the first trial that has one, else from the walking
    speed of ``spatiotemporal.json`` and the leg length (thigh + shank + ankle height of
    ``fit.json``) by :func:`gaitfit.gait.normative.speed_class`; None when neither is known.
    """
    for t in trials:
        if t.scores and isinstance(t.scores.get("speed_class"), str):
            return t.scores["speed_class"], f"speed class from scores.json of {t.name}"
    from gaitfit.gait.normative import speed_class

    for t in trials:
        speed = (t.spatiotemporal or {}).get("speed_m_s")
        seg = t.fit.get("segment_lengths_m") or {}
        parts: list[Any] = [
            seg.get(k, {}).get("value") if isinstance(seg.get(k), Mapping) else seg.get(k)
            for k in ("thigh", "shank", "ankle_height")
        ]
        if finite(speed) and all(finite(p) for p in parts):
            cls, v_hat = speed_class(float(speed), float(sum(parts)))
            return cls, (
                f"speed class from the speed of {t.name} ({speed:.2f} m/s, dimensionless "
                f"{v_hat:.3f}); no scores.json"
            )
    return None, "speed class unknown (no scores.json and no speed in spatiotemporal.json)"


def _cycle_gaps(trials: Sequence[TrialResults]) -> list[str]:
    """Notes for sides without a complete stride, or with too few strides for a stride-to-stride SD."""
    notes = []
    for t in trials:
        if not t.cycles:
            continue
        for side in ("l", "r"):
            of = f" of {t.name}" if len(trials) > 1 else ""
            name = SIDE_NAMES[side]
            cyc = t.cycles.get(side)
            if cyc is None or not any(np.isfinite(v).any() for v in cyc.mean.values()):
                notes.append(
                    not_available(f"{name.capitalize()} cycle{of}", f"no complete {name} stride recorded.")
                )
            elif not any(np.isfinite(v).any() for v in cyc.sd.values()):
                n = f"{cyc.n_strides} complete {name} stride{'s' if cyc.n_strides != 1 else ''}"
                notes.append(
                    not_available(f"Stride-to-stride SD, {name}{of}", f"it needs two strides; {n} recorded.")
                )
    return notes


def _cycles_section(trials: Sequence[TrialResults], normative: Any) -> tuple[Any, ...]:
    single = len(trials) == 1
    cls, cls_source = normal_speed_class(trials)
    fig = cycles_figure(trials, normative, cls)
    if fig is None:
        return (
            not_available(
                "Cycle-normalised curves",
                "no cycles.csv (a trial shorter than one stride has no complete gait cycle).",
            ),
        )
    content: list[Any] = []
    missing = [t.name for t in trials if not t.cycles]
    if missing:
        content.append(not_available("Cycles of " + ", ".join(missing), "no cycles.csv."))
    content += _cycle_gaps(trials)
    if normative is None:
        content.append(
            not_available(
                "Normal band",
                "no normative data found (set GAITFIT_NORMATIVE to Schwartz2008.json; see docs/report.md).",
            )
        )
    elif cls is None:
        content.append(not_available("Normal band", cls_source + "."))
    content.append(fig)
    normal = (
        f"Grey: normal band, mean ± 1 SD of {html.escape(normative.name)} at the speed class "
        f"<em>{html.escape(cls)}</em> ({html.escape(cls_source)}). "
        if normative is not None and cls
        else ""
    )
    if single:
        colours = (
            f'<span style="color:{LEFT}">left red</span>, <span style="color:{RIGHT}">right green</span>; '
            "each side is normalised to its own heel strikes (0 % and 100 % = that side's heel strike), "
            "which is the source's 50 % shift of the right side."
        )
    else:
        colours = (
            "One colour per trial; left solid, right dashed; each side normalised to its own heel "
            "strikes. The measurement bands and the mean ± SD over the trials (black) are hidden: switch "
            "them on in the legend."
        )
    content.append(
        _caption(
            normal
            + "Around every mean curve two <strong>different</strong> uncertainties are drawn separately. "
            "<strong>Solid translucent band: stride-to-stride SD</strong> (mean ± 1 SD over the strides) — "
            "how much the subject's gait varies from stride to stride, a property of the walking. "
            "<strong>Hatched band with dotted edges: measurement uncertainty</strong> (mean ± 3σ̂, σ̂ the "
            "standard deviation of the adjustment carried through the normalisation, RMS over the strides) — "
            "how well the cameras determined the curve, a property of the measurement. A wide solid band "
            "around a narrow hatched one is real variability; a hatched band as wide as the solid one means "
            "the measurement cannot tell the strides apart. Gait tools usually report only the first, with "
            "their measurement error hidden inside it. " + colours
        )
    )
    return tuple(content)


def _angles_section(trials: Sequence[TrialResults]) -> tuple[Any, ...]:
    single = len(trials) == 1
    ev = ""
    if single:
        ev = (
            " Vertical lines: heel strikes (solid) and toe offs (dotted), in the side's colour."
            if trials[0].events is not None
            else " Gait events: not available (no events.csv)."
        )
        colours = (
            f'<span style="color:{LEFT}">Left red</span>, <span style="color:{RIGHT}">right green</span> '
            "(the clinical convention), pelvis grey."
        )
    else:
        colours = "One colour per trial, left solid, right dashed; each trial on its own time axis."
    return (
        angles_figure(trials),
        _caption(
            f"{colours} Line: the estimate; shaded band: ±3σ̂, σ̂ the a-posteriori standard deviation of the "
            "adjustment (inflated for serially correlated residuals where fit.json says so). Gaps are frames "
            f"without a result. Translations in metres, angles in degrees; the heading is unwrapped.{ev}"
        ),
    )


def _events_section(trials: Sequence[TrialResults]) -> tuple[Any, ...]:
    fig = timeline_figure(trials)
    if fig is None:
        return (
            not_available(
                "Event timeline",
                "no events.csv in the results folder" + ("s" if len(trials) > 1 else "") + ".",
            ),
        )
    content: list[Any] = [fig]
    missing = [t.name for t in trials if t.events is None]
    if missing:
        content.append(not_available("Events of " + ", ".join(missing), "no events.csv."))
    content.append(
        _caption(
            "Bars: stance, from each heel strike (▲) to the next toe off (✕) of the same side; "
            "a paler bar is cut by the start or end of the recording. Where the left and right "
            "bars overlap the subject is in double support."
        )
    )
    return tuple(content)


def _image_uri(path: Path) -> str:
    """A data URI of an overlay image; large ones are re-encoded as JPEG (size of the report)."""
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise InputError(f"{path}: cannot read ({exc.strerror or exc})") from None
    if len(data) <= _MAX_IMAGE_BYTES:
        return "data:image/png;base64," + base64.b64encode(data).decode("ascii")
    import cv2

    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    if img is None:
        raise InputError(f"{path}: not a readable image")
    if img.shape[1] > _MAX_IMAGE_WIDTH:
        scale = _MAX_IMAGE_WIDTH / img.shape[1]
        img = cv2.resize(img, (_MAX_IMAGE_WIDTH, round(img.shape[0] * scale)), interpolation=cv2.INTER_AREA)
    ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 90])
    if not ok:  # pragma: no cover - OpenCV always encodes a decoded image
        raise InputError(f"{path}: cannot re-encode")
    return "data:image/jpeg;base64," + base64.b64encode(buf.tobytes()).decode("ascii")


def _overlays_section(trials: Sequence[TrialResults]) -> tuple[Any, ...]:
    per_camera = 6 if len(trials) == 1 else 3
    parts: list[str] = []
    for t in trials:
        if len(trials) > 1:
            parts.append(f"<h3>{html.escape(t.name)}</h3>")
        if not t.overlays:
            parts.append(
                not_available(
                    "Overlays" + (f" of {t.name}" if len(trials) > 1 else ""),
                    "no overlays/ images in the results folder.",
                )
            )
            continue
        for cam, images in t.overlays.items():
            pick = np.unique(
                np.linspace(0, len(images) - 1, min(per_camera, len(images))).round().astype(int)
            )
            cells = "".join(
                f'<figure><img alt="{html.escape(cam)} frame {f}" src="{_image_uri(p)}">'
                f"<figcaption>{html.escape(cam)}, frame {f}</figcaption></figure>"
                for f, p in (images[i] for i in pick)
            )
            parts.append(f'<div class="overlays" data-camera="{html.escape(cam)}">{cells}</div>')
    parts.append(
        _caption(
            "The fitted model's contours drawn over the camera images (written by the analysis); "
            "an evenly spaced choice of the frames saved."
        )
    )
    return tuple(parts)


def _animation_section(trials: Sequence[TrialResults]) -> tuple[Any, ...]:
    content: list[Any] = []
    for t in trials:
        if len(trials) > 1:
            content.append(f"<h3>{html.escape(t.name)}</h3>")
        fig = animation_figure(t)
        if fig is None:
            content.append(not_available("3D animation", "joints.csv has no frame with every joint."))
            continue
        if not t.cameras:
            content.append(not_available("Cameras in the 3D view", "no cameras.toml in the results folder."))
        content.append(fig)
    content.append(
        _caption(
            "Stick figure of the fitted model from joints.csv "
            f'(<span style="color:{LEFT}">left leg red</span>, '
            f'<span style="color:{RIGHT}">right leg green</span>, pelvis grey: hip–knee–ankle, '
            "ankle–heel–toe), the path of the hip centre, the floor z = 0 and (left view) each camera as a "
            "view pyramid with its optical axis. Equal scale on all axes; drag to rotate, scroll to zoom, "
            "▶ to play, the slider to step."
        )
    )
    return tuple(content)


def build_sections(trials: Sequence[TrialResults], normative: Any = AUTO) -> list[Section]:
    """The report's sections (see the module docstring) for one or several trials.

    Parameters
    ----------
    trials : sequence of TrialResults
        At least one; several are overlaid.
    normative : gaitfit.gait.normative.Normative, None or ``"auto"``
        Normal bands; ``"auto"`` looks them up with ``load_normative()``, None draws none.

    Returns
    -------
    list of Section
        In the order of :data:`SECTION_IDS`.
    """
    if not trials:
        raise InputError("report: no results folder given")
    if isinstance(normative, str) and normative == AUTO:
        from gaitfit.gait.normative import load_normative

        normative = load_normative()
    return [
        Section("summary", "1. Trial summary and fit quality", (summary_tables(trials),)),
        Section("angles", "2. Joint angles over time", _angles_section(trials)),
        Section("cycles", "3. Gait cycle: left vs right against normal", _cycles_section(trials, normative)),
        Section(
            "spatiotemporal",
            "4. Spatio-temporal parameters and gait scores",
            (
                "<h3>Spatio-temporal parameters</h3>",
                spatiotemporal_table(trials),
                "<h3>Gait Variable Scores and Gait Profile Score</h3>",
                scores_table(trials),
            ),
        ),
        Section("events", "5. Gait events", _events_section(trials)),
        Section("overlays", "6. Model contours over the camera images", _overlays_section(trials)),
        Section("animation", "7. 3D model", _animation_section(trials)),
    ]


_CSS = """
body{font-family:system-ui,-apple-system,"Segoe UI",Roboto,sans-serif;margin:0;color:#222;background:#fff}
header{background:#24364b;color:#fff;padding:14px 24px}header h1{margin:0;font-size:1.5em}
header p{margin:4px 0 0;opacity:.85}
nav{position:sticky;top:0;background:#f3f5f8;border-bottom:1px solid #dde;padding:6px 24px;z-index:10}
nav a{margin-right:14px;color:#24364b;text-decoration:none;font-size:.92em}
main{padding:0 24px 40px;max-width:1400px}section{margin-top:28px}
h2{border-bottom:2px solid #24364b;padding-bottom:4px}h3{margin:18px 0 6px;font-size:1.05em}
table{border-collapse:collapse;margin:6px 0 12px;font-size:.9em}
th,td{border:1px solid #d5d9e0;padding:3px 9px;text-align:left;vertical-align:top}
thead th{background:#eef1f5}tbody th{font-weight:normal;background:#fafbfc}
td{font-variant-numeric:tabular-nums}
.caption{color:#444;font-size:.9em;max-width:1100px;line-height:1.4}
.muted{color:#777}.na{background:#fff6e0;border-left:4px solid #e0a800;padding:6px 10px;max-width:1100px}
.overlays{display:flex;flex-wrap:wrap;gap:8px;margin-bottom:8px}
.overlays figure{margin:0}.overlays img{max-width:320px;height:auto;border:1px solid #ccc;display:block}
.overlays figcaption{font-size:.8em;color:#555}
.gaitfit-figure{width:100%}
"""

_LOADER = """
(function () {
  var config = %s;
  document.querySelectorAll("div.gaitfit-figure").forEach(function (div) {
    var spec = JSON.parse(document.getElementById(div.id + "-json").textContent);
    Plotly.newPlot(div, spec.data, spec.layout, config).then(function () {
      if (spec.frames && spec.frames.length) { return Plotly.addFrames(div, spec.frames); }
    });
  });
})();
"""


def _figure_html(fig: Any, fig_id: str, section: str) -> str:
    spec = fig.to_json().replace("</", "<\\/")
    return (
        f'<div class="gaitfit-figure" id="{fig_id}" data-section="{section}"></div>\n'
        f'<script type="application/json" id="{fig_id}-json">{spec}</script>'
    )


def render_html(sections: Sequence[Section], title: str, subtitle: str = "") -> str:
    """The complete HTML document of the sections, with plotly.js inline (about 4.8 MB)."""
    import json

    from plotly.offline import get_plotlyjs

    body = []
    n = 0
    for s in sections:
        parts = [f'<section id="{s.id}"><h2>{html.escape(s.title)}</h2>']
        for c in s.content:
            if isinstance(c, str):
                parts.append(c)
            else:
                n += 1
                parts.append(_figure_html(c, f"fig-{s.id}-{n}", s.id))
        parts.append("</section>")
        body.append("\n".join(parts))
    nav = "".join(f'<a href="#{s.id}">{html.escape(s.title)}</a>' for s in sections)
    plotly_js = get_plotlyjs().replace("</script", "<\\/script")
    return (
        '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">\n'
        '<meta name="viewport" content="width=device-width, initial-scale=1">\n'
        f"<title>{html.escape(title)}</title>\n<style>{_CSS}</style>\n<script>{plotly_js}</script>\n</head><body>\n"
        f"<header><h1>{html.escape(title)}</h1><p>{html.escape(subtitle)}</p></header>\n"
        f"<nav>{nav}</nav>\n<main>\n"
        + "\n".join(body)
        + f"\n</main>\n<script>{_LOADER % json.dumps(_PLOTLY_CONFIG)}</script>\n</body></html>\n"
    )


def _unique_names(trials: Sequence[TrialResults]) -> list[TrialResults]:
    """Trials with distinct names: where names collide the results folder's name is added."""
    names = [t.name for t in trials]
    out = []
    for t in trials:
        if names.count(t.name) > 1 and t.folder.resolve().name != t.name:
            t = dataclasses.replace(t, name=f"{t.name} ({t.folder.resolve().name})")
        out.append(t)
    seen: dict[str, int] = {}
    result = []
    for t in out:
        k = seen.get(t.name, 0)
        seen[t.name] = k + 1
        result.append(dataclasses.replace(t, name=f"{t.name} #{k + 1}") if k else t)
    return result


def render_report(folders: Sequence[str | os.PathLike[str]], normative: Any = AUTO) -> str:
    """The HTML report of one results folder, or of several overlaid.

    Parameters
    ----------
    folders : sequence of path-like
        Results folders (DESIGN §5).
    normative : Normative, None or ``"auto"``
        See :func:`build_sections`.

    Returns
    -------
    str
        The HTML document.

    Raises
    ------
    InputError
        A folder is missing or a file in it malformed (the message names it).
    """
    trials = _unique_names([load_results(f) for f in folders])
    sections = build_sections(trials, normative)
    version = trials[0].fit.get("software_version", "")
    if len(trials) == 1:
        title = f"gaitfit report — {trials[0].name}"
        subtitle = f"{trials[0].folder} · gaitfit {version}"
    else:
        title = f"gaitfit comparison of {len(trials)} trials"
        subtitle = " · ".join(t.name for t in trials) + f" · gaitfit {version}"
    return render_html(sections, title, subtitle)


def write_report(
    folders: Sequence[str | os.PathLike[str]],
    out: str | os.PathLike[str] | None = None,
    force: bool = False,
    normative: Any = AUTO,
) -> Path:
    """Write the HTML report atomically.

    Parameters
    ----------
    folders : sequence of path-like
        One or more results folders.
    out : path-like, optional
        The HTML file; default ``RESULTS/report.html`` for one folder, required for several.
    force : bool
        Overwrite an existing file.
    normative : Normative, None or ``"auto"``
        See :func:`build_sections`.

    Returns
    -------
    pathlib.Path
        The file written.

    Raises
    ------
    InputError
        No folder, several folders without ``out``, ``out`` exists without ``force`` or is a folder,
        or a results folder is missing or malformed.

    Examples
    --------
    >>> write_report(["results-walk01"])  # doctest: +SKIP
    PosixPath('results-walk01/report.html')
    """
    folders = [Path(f) for f in folders]
    if not folders:
        raise InputError("report: give at least one results folder")
    if out is None:
        if len(folders) > 1:
            raise InputError("--out: required when comparing several results folders")
        if not folders[0].is_dir():
            raise InputError(f"{folders[0]}: results folder not found")
        out = folders[0] / "report.html"
    out = Path(out)
    if out.is_dir():
        raise InputError(f"{out}: is a folder; give a file name such as {out / 'report.html'}")
    if out.exists() and not force:
        raise InputError(f"{out}: exists; use --force to overwrite")
    if out.suffix.lower() not in (".html", ".htm"):  # not even --force may put a report over angles.csv
        raise InputError(f"{out}: the report is an HTML file; give a name ending in .html")
    check_output_folder(out.parent)  # before the work of rendering
    text = render_report(folders, normative)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"{out.parent}: cannot create folder ({exc.strerror or exc})") from None
    return atomic_write_text(out, text)
