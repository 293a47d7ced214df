"""Shape attachments of a body model file: the ``[shapes]`` table (see ``docs/formats.md``).

``[shapes.cones.<name>]`` attaches a truncated cone (ch. 4.3) between two landmarks,
``[shapes.templates.<name>]`` a contour template (ch. 4.2) in a bone's plane. Sizes are fractions
of body height, so one file serves every subject.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gaitfit.body import BodyModel, landmark_jacobian, point_jacobian
from gaitfit.errors import ModelFileError
from gaitfit.shape.cones import Cone
from gaitfit.shape.templates import ContourTemplate, TemplateContours

__all__ = ["TemplateAttachment", "cones_from_model", "templates_from_model"]

_CONE_KEYS = {"from", "to", "radius", "description"}
_TEMPLATE_KEYS = {"from", "to", "bone", "side", "left", "right", "degree", "description"}


@dataclass(frozen=True)
class TemplateAttachment:
    """A contour template in the plane of a bone, between two landmarks (ch. 4.2, R4.5).

    Attributes
    ----------
    name : str
        Name of the attachment.
    start, end : str
        Landmarks at u = 0 (p_k) and u = 1 (p_f).
    bone : str
        Bone whose frame holds ``side``.
    side : ndarray, shape (3,)
        Direction in the template plane in the bone frame (the left contour lies towards it).
    template : ContourTemplate
        Control points in metres.
    """

    name: str
    start: str
    end: str
    bone: str
    side: NDArray
    template: ContourTemplate

    def evaluate(
        self, model: BodyModel, x: ArrayLike, lengths: ArrayLike, n: int = 20
    ) -> tuple[TemplateContours, NDArray]:
        """World contour points of the template for states x and their derivatives w.r.t. x.

        ∂p_c/∂x = ∂p_c/∂p_k·∂p_k/∂x + ∂p_c/∂p_f·∂p_f/∂x + ∂p_c/∂s·∂s/∂x (4.15 with E.2), where
        s = R_0b·side turns with the bone.

        Parameters
        ----------
        model : BodyModel
        x : array_like, shape (n_dof,)
            State (m, rad).
        lengths : array_like, shape (n_lengths,)
            Segment lengths (m).
        n : int
            Points per contour.

        Returns
        -------
        contours : TemplateContours
            Points (2, n, 3) in world coordinates (m).
        dp_dx : ndarray, shape (2, n, 3, n_dof)
        """
        lj = landmark_jacobian(model, x, lengths, (self.start, self.end))
        # the side vector is the difference of two points fixed on the bone
        pts = np.stack([np.zeros(3), self.side])
        wb, dwb = point_jacobian(model, x, lengths, self.bone, pts)
        s = wb[1] - wb[0]
        ds = dwb[1] - dwb[0]
        c = self.template.evaluate(lj.w[0], lj.w[1], n, side=s)
        dp = c.dp_dpk @ lj.dw_dx[0] + c.dp_dpf @ lj.dw_dx[1] + c.dp_dside @ ds
        return c, dp


def _fail(model: BodyModel, where: str, problem: str) -> ModelFileError:
    return ModelFileError(f"{model.source}: [shapes.{where}]: {problem}")


def _table(model: BodyModel, kind: str) -> Mapping[str, Any]:
    shapes = model.shapes
    unknown = sorted(set(shapes) - {"cones", "templates"})
    if unknown:
        raise ModelFileError(
            f"{model.source}: [shapes]: unknown key {unknown[0]!r} (allowed: cones, templates)"
        )
    table = shapes.get(kind, {})
    if not isinstance(table, Mapping):
        raise ModelFileError(f"{model.source}: [shapes]: {kind} must be a table")
    return table


def _fraction(model: BodyModel, value: Any, where: str, key: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise _fail(
            model, where, f"{key} must hold numbers (fractions of body height), got {value!r}"
        ) from None
    if isinstance(value, bool) or not np.isfinite(v) or v < 0:
        raise _fail(model, where, f"{key} must hold finite non-negative numbers, got {value!r}")
    return v


def _check_keys(model: BodyModel, spec: Any, allowed: set[str], required: set[str], where: str) -> None:
    if not isinstance(spec, Mapping):
        raise _fail(model, where, "must be a table")
    for key in spec:
        if key not in allowed:
            raise _fail(model, where, f"unknown key {key!r} (allowed: {', '.join(sorted(allowed))})")
    for key in sorted(required):
        if key not in spec:
            raise _fail(model, where, f"missing key {key!r}")
    for key in ("from", "to"):
        if key in spec and spec[key] not in model.landmark_names:
            raise _fail(model, where, f"{key} = {spec[key]!r} is not a landmark of model {model.name!r}")


def cones_from_model(model: BodyModel, lengths: ArrayLike, height_m: float) -> list[Cone]:
    """Truncated cones of the model file's ``[shapes.cones]`` table, radii scaled to ``height_m``.

    Parameters
    ----------
    model : BodyModel
        A loaded model (``load_model("legs_cones")``).
    lengths : array_like, shape (n_lengths,)
        Segment lengths (m); unused by cones (their axes follow the landmarks) but validated.
    height_m : float
        Body height (m); ``radius = [r_o, r_u]`` are fractions of it.

    Returns
    -------
    list of Cone
        In file order; empty without ``[shapes.cones]``.

    Raises
    ------
    ModelFileError
        Naming the file and key: unknown key, missing ``from``/``to``/``radius``, an unknown
        landmark, radii that are not two non-negative numbers.
    ValueError
        If ``lengths`` is not of shape (n_lengths,) (a programming error).
    """
    if np.asarray(lengths).shape != (len(model.length_names),):
        raise ValueError(f"lengths must have shape ({len(model.length_names)},)")
    out = []
    for name, spec in _table(model, "cones").items():
        where = f"cones.{name}"
        _check_keys(model, spec, _CONE_KEYS, {"from", "to", "radius"}, where)
        radius = spec["radius"]
        if not isinstance(radius, list) or len(radius) != 2:
            raise _fail(model, where, f"radius must be [r_o, r_u] (fractions of height), got {radius!r}")
        r_o, r_u = (_fraction(model, r, where, "radius") * height_m for r in radius)
        out.append(Cone(name=name, top=spec["from"], bottom=spec["to"], r_o=r_o, r_u=r_u))
    return out


def templates_from_model(model: BodyModel, height_m: float) -> list[TemplateAttachment]:
    """Contour templates of the model file's ``[shapes.templates]`` table, scaled to ``height_m``.

    Parameters
    ----------
    model : BodyModel
    height_m : float
        Body height (m); the control points ``left`` and ``right`` are fractions of it.

    Returns
    -------
    list of TemplateAttachment

    Raises
    ------
    ModelFileError
        Naming the file and key, for unknown or missing keys, unknown landmarks or bones, bad
        control points or side vector.
    """
    out = []
    for name, spec in _table(model, "templates").items():
        where = f"templates.{name}"
        _check_keys(model, spec, _TEMPLATE_KEYS, {"from", "to", "bone", "side", "left", "right"}, where)
        if spec["bone"] not in {b.name for b in model.bones}:
            raise _fail(model, where, f"bone = {spec['bone']!r} is not a bone of model {model.name!r}")
        side = spec["side"]
        if not isinstance(side, list) or len(side) != 3:
            raise _fail(model, where, f"side must be [x, y, z] in the bone frame, got {side!r}")
        try:
            side_v = np.array([float(v) for v in side])
        except (TypeError, ValueError):
            raise _fail(model, where, f"side must hold numbers, got {side!r}") from None
        if not np.all(np.isfinite(side_v)) or np.linalg.norm(side_v) == 0:
            raise _fail(model, where, "side must be a finite, non-zero vector")
        cps = []
        for key in ("left", "right"):
            values = spec[key]
            if not isinstance(values, list) or len(values) < 2:
                raise _fail(model, where, f"{key} must be a list of at least 2 control points")
            cps.append(np.array([_fraction(model, v, where, key) * height_m for v in values]))
        if len(cps[0]) != len(cps[1]):
            raise _fail(model, where, "left and right must have the same number of control points")
        degree = spec.get("degree", 3)
        if isinstance(degree, bool) or not isinstance(degree, int) or degree < 1:
            raise _fail(model, where, f"degree must be a positive integer, got {degree!r}")
        side_v.setflags(write=False)
        out.append(
            TemplateAttachment(
                name=name, start=spec["from"], end=spec["to"], bone=spec["bone"], side=side_v,
                template=ContourTemplate(cps[0], cps[1], degree),
            )
        )  # fmt: skip
    return out
