"""A skinned triangle mesh of a whole clothed human body for the ``full_body`` model (ch. 4.4).

The surface is lofted from cross-sections placed along the bones in the rest pose: asymmetric
superellipses (different front / back and left / right semi-axes, a flatter exponent where a
shoe sole or a trunk side is flat). One closed tube per body part (trunk with pelvis, neck and
head; each leg from inside the pelvis to inside the shoe; each shoe; each arm with its hand),
each ending in two pole vertices, so every part is a watertight, consistently oriented
2-manifold; the parts overlap where they join (hips, shoulders, ankles) like the parts of a
mannequin, which is what a z-buffer renderer needs.

Joints are blended between the two adjacent bones (4.31), (4.32) over a short zone around the
joint with a smoothstep weight, so hips, knees, ankles, shoulders, elbows and wrists bend
smoothly.

Girths and depths are fractions of body height, rounded from the mean values of the ANSUR II
anthropometric survey (Gordon et al. 2014, *2012 Anthropometric Survey of U.S. Army Personnel*,
male and female means averaged, each divided by mean stature), e.g. buttock circumference
≈ 0.57 H, waist ≈ 0.50 H, chest ≈ 0.58 H, thigh ≈ 0.34 H, knee ≈ 0.22 H, calf ≈ 0.22 H, ankle
(minimum) ≈ 0.13 H, neck ≈ 0.22 H, head ≈ 0.32 H, biceps ≈ 0.18 H, wrist ≈ 0.095 H; lengths
along the bones are fractions of the model's segment lengths. They are approximations for
synthetic images, not measurements of anyone.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gaitfit.body import BodyModel, bone_transforms, landmark_positions
from gaitfit.shape.mesh import SkinnedMesh

__all__ = ["Clothing", "body_mesh", "rest_state"]

_REGIONS = ("skin", "shirt", "shorts", "shoe", "sole", "hair")
_REQUIRED_BONES = (
    "pelvis", "thigh_l", "shank_l", "foot_l", "thigh_r", "shank_r", "foot_r", "trunk", "head",
    "upper_arm_l", "forearm_l", "hand_l", "upper_arm_r", "forearm_r", "hand_r",
)  # fmt: skip
_REQUIRED_LENGTHS = (
    "thigh",
    "shank",
    "ankle_height",
    "foot",
    "trunk",
    "head_neck",
    "upper_arm",
    "forearm",
    "hand",
)


@dataclass(frozen=True)
class Clothing:
    """Colours and cut of the clothes, RGB in [0, 1].

    Attributes
    ----------
    skin, shirt, shorts, shoes, soles, hair : tuple of float
        Base colours.
    shorts_length : float
        How far the shorts reach down the thigh, as a fraction of the thigh length.
    sleeve_length : float
        How far the sleeves reach down the upper arm, as a fraction of its length.
    stripes : bool
        Horizontal stripes on the shirt (texture for the matching of ch. 5).
    noise : float
        Amplitude of the seeded per-vertex brightness noise (fraction, e.g. 0.05).

    Raises
    ------
    ValueError
        If a colour is not three values in [0, 1], a length fraction not in [0, 1] or the noise
        not in [0, 0.3].
    """

    skin: tuple[float, float, float] = (0.86, 0.66, 0.54)
    shirt: tuple[float, float, float] = (0.18, 0.36, 0.66)
    shorts: tuple[float, float, float] = (0.16, 0.16, 0.20)
    shoes: tuple[float, float, float] = (0.30, 0.27, 0.25)
    soles: tuple[float, float, float] = (0.90, 0.90, 0.88)
    hair: tuple[float, float, float] = (0.22, 0.14, 0.08)
    shorts_length: float = 0.45
    sleeve_length: float = 0.45
    stripes: bool = True
    noise: float = 0.05

    def __post_init__(self) -> None:
        for name in ("skin", "shirt", "shorts", "shoes", "soles", "hair"):
            c = tuple(float(v) for v in getattr(self, name))
            if len(c) != 3 or not all(0.0 <= v <= 1.0 for v in c):
                raise ValueError(
                    f"Clothing.{name} must be three values in [0, 1], got {getattr(self, name)!r}"
                )
            object.__setattr__(self, name, c)
        for name in ("shorts_length", "sleeve_length"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"Clothing.{name} must lie in [0, 1], got {getattr(self, name)!r}")
        if not 0.0 <= self.noise <= 0.3:
            raise ValueError(f"Clothing.noise must lie in [0, 0.3], got {self.noise!r}")


# A key cross-section: bone, centre in the bone frame (m), and semi-axes (m) towards +e_a, −e_a,
# +e_b, −e_b with superellipse exponents for the +e_a and −e_a halves.
@dataclass(frozen=True)
class _Key:
    bone: str
    centre: tuple[float, float, float]
    radii: tuple[float, float, float, float]
    exps: tuple[float, float] = (2.0, 2.0)


@dataclass(frozen=True)
class _Part:
    name: str
    keys: tuple[_Key, ...]
    e_a: tuple[float, float, float]  # section axes in the bone frames
    e_b: tuple[float, float, float]
    joints: tuple[
        tuple[int, float, str, str], ...
    ]  # (key index at the joint, zone half-width m, proximal, distal)
    rings: int
    around: int
    cap: tuple[float, float]  # pole distance beyond the first / last ring (m)


def _smoothstep(s: NDArray) -> NDArray:
    s = np.clip(s, 0.0, 1.0)
    return s * s * (3.0 - 2.0 * s)


def rest_state(model: BodyModel, lengths: ArrayLike) -> NDArray:
    """Rest state x_G of the body mesh: standing, soles flat on the floor z = 0.

    ``model.default_state()`` with the ankle flexion chosen so that each foot is horizontal
    (ankle = knee − hip flexion; the default knee flexion is 5°) and ``pelvis_tz`` so that the
    lowest sole landmark lies at z = 0.

    Parameters
    ----------
    model : BodyModel
        A model with the leg DOFs and heel/toe landmarks (``full_body``, ``legs``).
    lengths : array_like, shape (n_lengths,)
        Segment lengths (m).

    Returns
    -------
    ndarray, shape (n_dof,)
    """
    x = model.default_state()
    for s in ("l", "r"):
        x[model.dof_index(f"ankle_flex_{s}")] = (
            x[model.dof_index(f"knee_flex_{s}")] - x[model.dof_index(f"hip_flex_{s}")]
        )
    x[model.dof_index("pelvis_tz")] = 0.0
    soles = landmark_positions(model, x, lengths, ("heel_l", "toe_l", "heel_r", "toe_r"))
    x[model.dof_index("pelvis_tz")] = -float(np.min(soles[:, 2]))
    return x


def _rings(n: int, detail: float) -> int:
    """Rings along a part that has ``n`` at detail 1 (at least 6)."""
    return max(6, int(round(n * detail)))


def _around(n: int, detail: float) -> int:
    """Points around a ring of a part that has ``n`` at detail 1 (even, at least 8)."""
    return max(8, 2 * int(round(n * detail / 2)))


def _parts(L: dict[str, float], H: float, side_names: tuple[str, str], detail: float) -> list[_Part]:
    """The body parts' key sections: the trunk, then leg, shoe and arm of each side.

    See the module docstring for the sources of the values; the right side mirrors the left (its
    section axis e_b is −y).
    """
    parts = [_trunk_part(L, H, detail)]
    for s in side_names:
        ys = 1.0 if s == side_names[0] else -1.0
        parts += [part(s, ys, L, H, detail) for part in (_leg_part, _shoe_part, _arm_part)]
    return parts


def _trunk_part(L: dict[str, float], H: float, detail: float) -> _Part:
    """Pelvis, trunk, neck and head as one tube."""
    tr, hn = L["trunk"], L["head_neck"]
    # trunk: pelvis → trunk → head, sections in the horizontal x-y plane; z as fraction of the trunk
    # length (hip level 0, shoulders 1) and of the head/neck length; (front, back, half-width) × H
    trunk_rows = [
        ("pelvis", -0.24, 0.040, 0.055, 0.080, 2.5),
        ("pelvis", -0.12, 0.054, 0.074, 0.100, 2.6),
        ("pelvis", 0.00, 0.058, 0.070, 0.102, 2.6),
        ("pelvis", 0.14, 0.058, 0.060, 0.096, 2.4),
        ("trunk", 0.32, 0.056, 0.054, 0.088, 2.4),
        ("trunk", 0.50, 0.062, 0.058, 0.094, 2.4),
        ("trunk", 0.66, 0.070, 0.064, 0.100, 2.5),
        ("trunk", 0.80, 0.069, 0.062, 0.106, 2.6),
        ("trunk", 0.92, 0.058, 0.058, 0.114, 2.8),
        ("trunk", 1.00, 0.046, 0.050, 0.110, 3.0),
        ("trunk", 1.04, 0.034, 0.038, 0.072, 2.4),
    ]
    head_rows = [
        ("head", 0.09, 0.029, 0.031, 0.034, 2.0),
        ("head", 0.26, 0.027, 0.030, 0.031, 2.0),
        ("head", 0.42, 0.046, 0.036, 0.040, 2.0),
        ("head", 0.52, 0.056, 0.048, 0.046, 2.2),
        ("head", 0.66, 0.060, 0.057, 0.049, 2.3),
        ("head", 0.80, 0.058, 0.060, 0.048, 2.3),
        ("head", 0.90, 0.050, 0.055, 0.043, 2.2),
        ("head", 0.965, 0.033, 0.038, 0.029, 2.0),
    ]
    keys = [
        _Key(b, (0.0, 0.0, z * tr), (f * H, bk * H, w * H, w * H), (p, p)) for b, z, f, bk, w, p in trunk_rows
    ]
    keys += [
        _Key(b, (0.0, 0.0, z * hn), (f * H, bk * H, w * H, w * H), (p, p)) for b, z, f, bk, w, p in head_rows
    ]
    return _Part(
        "trunk", tuple(keys), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0),
        joints=((4, 0.05 * H, "pelvis", "trunk"), (len(trunk_rows) + 1, 0.025 * H, "trunk", "head")),
        rings=_rings(34, detail), around=_around(24, detail), cap=(0.012 * H, 0.035 * hn),
    )  # fmt: skip


def _leg_part(s: str, ys: float, L: dict[str, float], H: float, detail: float) -> _Part:
    """The leg of side ``s`` (section axis e_b = ``ys``·y) from inside the pelvis to inside the shoe."""
    th, sh, A = L["thigh"], L["shank"], L["ankle_height"]
    # (front, back, lateral) × H; the calf bulges backwards (−x) and the shank narrows above the ankle
    thigh_rows = [
        (0.14, 0.046, 0.050, 0.048),
        (0.0, 0.052, 0.058, 0.055),
        (-0.25, 0.050, 0.054, 0.050),
        (-0.5, 0.045, 0.047, 0.044),
        (-0.75, 0.038, 0.037, 0.037),
        (-0.92, 0.033, 0.031, 0.034),
    ]
    shank_rows = [(0.00, 0.033, 0.030, 0.035), (-0.08, 0.030, 0.032, 0.032), (-0.25, 0.027, 0.042, 0.033),
                  (-0.36, 0.026, 0.043, 0.033), (-0.55, 0.024, 0.033, 0.028), (-.75, 0.021, 0.024, 0.022),
                  (-0.9, 0.019, 0.020, 0.020), (-1.0, 0.020, 0.022, 0.023)]  # fmt: skip
    keys = [_Key(f"thigh_{s}", (0.0, 0.0, z * th), (f * H, b * H, w * H, w * H)) for z, f, b, w in thigh_rows]
    keys += [
        _Key(f"shank_{s}", (0.0, 0.0, z * sh), (f * H, b * H, w * H, w * H)) for z, f, b, w in shank_rows
    ]
    keys.append(_Key(f"shank_{s}", (0.0, 0.0, -sh - 0.45 * A), (0.020 * H, 0.021 * H, 0.021 * H, 0.021 * H)))
    return _Part(
        f"leg_{s}", tuple(keys), (1.0, 0.0, 0.0), (0.0, ys, 0.0),
        joints=((1, 0.05 * H, "pelvis", f"thigh_{s}"),
                (len(thigh_rows), 0.035 * H, f"thigh_{s}", f"shank_{s}"),
                (len(keys) - 2, 0.02 * H, f"shank_{s}", f"foot_{s}")),
        rings=_rings(28, detail), around=_around(20, detail), cap=(0.01 * H, 0.008 * H),
    )  # fmt: skip


def _shoe_part(s: str, ys: float, L: dict[str, float], H: float, detail: float) -> _Part:
    """The shoe of side ``s`` (section axis e_b = ``ys``·y), flat-soled."""
    A, F = L["ankle_height"], L["foot"]
    # shoe along the foot's x axis (heel → toe): (x / foot, half-width × H, height × H above
    # the sole); a flat sole at z = −ankle_height, rounded upper
    shoe_rows = [(-0.26, 0.020, 0.042), (-0.20, 0.026, 0.056), (-0.10, 0.028, 0.060), (.05, 0.029, 0.054),
                 (0.25, 0.031, 0.042), (0.45, 0.033, 0.033), (0.60, 0.031, 0.027), (0.70, 0.026, 0.022),
                 (0.76, 0.015, 0.015)]  # fmt: skip
    keys = []
    hb = 0.007 * H  # the flat lower half: the same for every section, so the sole stays at −A
    for xf, w, h in shoe_rows:
        keys.append(_Key(f"foot_{s}", (xf * F, 0.0, -A + hb), (h * H - hb, hb, w * H, w * H), (2.4, 8.0)))
    return _Part(
        f"shoe_{s}", tuple(keys), (0.0, 0.0, 1.0), (0.0, ys, 0.0), joints=(),
        rings=_rings(16, detail), around=_around(16, detail), cap=(0.015 * F, 0.012 * F),
    )  # fmt: skip


def _arm_part(s: str, ys: float, L: dict[str, float], H: float, detail: float) -> _Part:
    """The arm of side ``s`` (section axis e_b = ``ys``·y) with its hand."""
    ua, fa, hd = L["upper_arm"], L["forearm"], L["hand"]
    # arm: upper arm → forearm → hand, sections in the bones' x-y planes; the wrist and hand are
    # wide front-to-back (palms towards the thighs)
    arm = [
        (f"upper_arm_{s}", 0.10 * ua, 0.028, 0.028, 0.029), (f"upper_arm_{s}", 0.0, 0.031, 0.031, 0.033),
        (f"upper_arm_{s}", -0.15 * ua, 0.030, 0.030, 0.031),
        (f"upper_arm_{s}", -0.45 * ua, 0.027, 0.028, 0.026),
        (f"upper_arm_{s}", -0.8 * ua, 0.023, 0.024, 0.022), (f"forearm_{s}", 0.0, 0.021, 0.022, 0.022),
        (f"forearm_{s}", -0.15 * fa, 0.024, 0.023, 0.025),
        (f"forearm_{s}", -0.4 * fa, 0.021, 0.020, 0.022),
        (f"forearm_{s}", -0.75 * fa, 0.017, 0.016, 0.017), (f"hand_{s}", 0.0, 0.016, 0.016, 0.011),
        (f"hand_{s}", -0.15 * hd, 0.022, 0.022, 0.010), (f"hand_{s}", -0.45 * hd, 0.026, 0.024, 0.010),
        (f"hand_{s}", -0.7 * hd, 0.024, 0.020, 0.008), (f"hand_{s}", -0.9 * hd, 0.017, 0.014, 0.006),
    ]  # fmt: skip
    keys = [_Key(b, (0.0, 0.0, z), (f * H, bk * H, w * H, w * H)) for b, z, f, bk, w in arm]
    return _Part(
        f"arm_{s}", tuple(keys), (1.0, 0.0, 0.0), (0.0, ys, 0.0),
        joints=((1, 0.03 * H, "trunk", f"upper_arm_{s}"),
                (5, 0.025 * H, f"upper_arm_{s}", f"forearm_{s}"),
                (9, 0.015 * H, f"forearm_{s}", f"hand_{s}")),
        rings=_rings(24, detail), around=_around(14, detail), cap=(0.008 * H, 0.012 * hd),
    )  # fmt: skip


def _section_offsets(around: int, radii: NDArray, exps: NDArray) -> tuple[NDArray, NDArray]:
    """Coordinates along e_a, e_b of the ring points (R, around) of asymmetric superellipses."""
    th = np.linspace(0.0, 2 * np.pi, around, endpoint=False)
    c, s = np.cos(th), np.sin(th)
    pos_a = c >= 0
    p = np.where(pos_a[None, :], exps[:, :1], exps[:, 1:2])
    ra = np.where(pos_a[None, :], radii[:, :1], radii[:, 1:2])
    rb = np.where((s >= 0)[None, :], radii[:, 2:3], radii[:, 3:4])
    ca = np.sign(c) * np.abs(c) ** (2.0 / p)
    sb = np.sign(s) * np.abs(s) ** (2.0 / p)
    return ra * ca, rb * sb


def _loft(part: _Part, rest: dict[str, NDArray]) -> dict[str, NDArray]:
    """Vertices (world, rest), faces, per-vertex bone pairs/weights and local data of one part."""
    keys = part.keys
    T = [rest[k.bone] for k in keys]
    centres = np.array([Tk[:3, :3] @ np.array(k.centre) + Tk[:3, 3] for Tk, k in zip(T, keys, strict=True)])
    ea = np.array([Tk[:3, :3] @ np.array(part.e_a) for Tk in T])
    eb = np.array([Tk[:3, :3] @ np.array(part.e_b) for Tk in T])
    t_key = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(centres, axis=0), axis=1))])
    t = np.linspace(0.0, t_key[-1], part.rings)
    t = np.unique(np.concatenate([t, t_key]))  # keep the key sections themselves
    from scipy.interpolate import PchipInterpolator  # 0.5 s to import; the analysis never needs it

    interp = PchipInterpolator(t_key, np.array([k.radii for k in keys]), axis=0)
    radii = interp(t)
    exps = np.array([np.interp(t, t_key, [k.exps[i] for k in keys]) for i in range(2)]).T
    C = np.array([np.interp(t, t_key, centres[:, i]) for i in range(3)]).T
    Ea = np.array([np.interp(t, t_key, ea[:, i]) for i in range(3)]).T
    Eb = np.array([np.interp(t, t_key, eb[:, i]) for i in range(3)]).T
    Ea /= np.linalg.norm(Ea, axis=1, keepdims=True)
    Eb -= np.sum(Eb * Ea, axis=1, keepdims=True) * Ea
    Eb /= np.linalg.norm(Eb, axis=1, keepdims=True)
    oa, ob = _section_offsets(part.around, radii, exps)
    R, n = oa.shape
    ring_pts = C[:, None, :] + oa[..., None] * Ea[:, None, :] + ob[..., None] * Eb[:, None, :]
    d0 = C[0] - C[1]
    d1 = C[-1] - C[-2]
    pole0 = C[0] + part.cap[0] * d0 / np.linalg.norm(d0)
    pole1 = C[-1] + part.cap[1] * d1 / np.linalg.norm(d1)
    verts = np.concatenate([pole0[None], ring_pts.reshape(-1, 3), pole1[None]])
    idx = 1 + np.arange(R * n).reshape(R, n)
    nxt = np.roll(idx, -1, axis=1)
    quads_a = np.stack([idx[:-1], nxt[:-1], nxt[1:]], axis=-1).reshape(-1, 3)
    quads_b = np.stack([idx[:-1], nxt[1:], idx[1:]], axis=-1).reshape(-1, 3)
    cap0 = np.stack([np.zeros(n, int), nxt[0], idx[0]], axis=-1)
    last = len(verts) - 1
    cap1 = np.stack([np.full(n, last), idx[-1], nxt[-1]], axis=-1)
    faces = np.concatenate([cap0, quads_a, quads_b, cap1]).astype(np.int32)
    # orientation: outward normals give a positive enclosed volume
    a, b, c = verts[faces[:, 0]], verts[faces[:, 1]], verts[faces[:, 2]]
    if np.sum(np.einsum("ij,ij->i", a - C.mean(0), np.cross(b - a, c - a))) < 0:
        faces = faces[:, ::-1].copy()

    # two-bone weights (4.31), (4.32) per ring from the arc length to the joints
    t_all = np.concatenate([[t[0] - part.cap[0]], np.repeat(t, n), [t[-1] + part.cap[1]]])
    bones = [part.joints[0][2] if part.joints else keys[0].bone] * len(t_all)
    b0 = np.array(bones, dtype=object)
    b1 = b0.copy()
    w1 = np.zeros(len(t_all))
    for key_index, h, prox, dist in part.joints:
        tj = t_key[key_index]
        b0[t_all >= tj - h] = prox
        b1[t_all >= tj - h] = dist
        w1 = np.where(t_all >= tj - h, _smoothstep((t_all - tj + h) / (2 * h)), w1)
    if not part.joints:
        b0[:] = b1[:] = keys[0].bone
    rigid = w1 >= 1.0
    b0[rigid] = b1[rigid]
    w1[rigid] = 0.0
    # local data for the colours: arc fraction, angle cosine towards e_a, ring of each vertex
    frac = (t_all - t[0]) / (t[-1] - t[0])
    cos_a = np.concatenate([[0.0], np.tile(np.cos(np.linspace(0, 2 * np.pi, n, endpoint=False)), R), [0.0]])
    return {
        "vertices": verts, "faces": faces, "bone0": b0, "bone1": b1, "w1": w1,
        "t": t_all, "frac": frac, "cos_a": cos_a, "t_key": t_key,
    }  # fmt: skip


def _colours(
    part: _Part, data: dict[str, NDArray], rest: dict[str, NDArray], clothing: Clothing, H: float,
    L: dict[str, float], noise: NDArray,
) -> tuple[NDArray, NDArray]:  # fmt: skip
    """Per-vertex region index and RGB colour of one part."""
    v = data["vertices"]
    t = data["t"]
    tk = data["t_key"]
    region = np.zeros(len(v), dtype=np.int32)  # skin
    if part.name == "trunk":
        waist = tk[3]
        neck = tk[10]  # just above the shoulder line: a round neckline
        region[t < waist] = _REGIONS.index("shorts")
        region[(t >= waist) & (t < neck)] = _REGIONS.index("shirt")
        # hair: head above the ears, and the back of the head from eye level
        z_head = np.einsum("ij,j->i", v - rest["head"][:3, 3], rest["head"][:3, 2])
        z_frac = z_head / L["head_neck"]
        hair = (
            (z_frac > 0.86)
            | ((z_frac > 0.6) & (data["cos_a"] < -0.15))
            | ((z_frac > 0.78) & (data["cos_a"] < 0.6))
        )
        region[hair & (t > neck)] = _REGIONS.index("hair")
    elif part.name.startswith("leg_"):
        shorts_end = tk[1] + clothing.shorts_length * (tk[6] - tk[1])
        region[t < shorts_end] = _REGIONS.index("shorts")
    elif part.name.startswith("shoe_"):
        s = part.name[-1]
        Tf = rest[f"foot_{s}"]
        z_foot = np.einsum("ij,j->i", v - Tf[:3, 3], Tf[:3, 2])
        region[:] = _REGIONS.index("shoe")
        region[z_foot < -L["ankle_height"] + 0.009 * H] = _REGIONS.index("sole")
    elif part.name.startswith("arm_"):
        sleeve_end = tk[1] + clothing.sleeve_length * (tk[5] - tk[1])
        region[t < sleeve_end] = _REGIONS.index("shirt")
    base = np.array(
        [clothing.skin, clothing.shirt, clothing.shorts, clothing.shoes, clothing.soles, clothing.hair]
    )
    rgb = base[region]
    shade = 1.0 + clothing.noise * noise
    if clothing.stripes:
        stripe = (np.floor(v[:, 2] / (0.035 * H)) % 2 == 0) & (region == _REGIONS.index("shirt"))
        shade = shade * np.where(stripe, 0.8, 1.0)
    if part.name.startswith("shoe_"):  # laces: a lighter band along the top of the instep
        lace = (data["cos_a"] > 0.9) & (data["frac"] > 0.35) & (data["frac"] < 0.65)
        shade = shade * np.where(lace, 1.6, 1.0)
    return region, np.clip(rgb * shade[:, None], 0.0, 1.0)


def body_mesh(
    model: BodyModel,
    lengths: ArrayLike,
    height_m: float,
    *,
    seed: int = 0,
    clothing: Clothing | None = None,
    detail: float = 1.0,
) -> SkinnedMesh:
    """A closed, skinned triangle mesh of a clothed human body for the ``full_body`` model.

    Parameters
    ----------
    model : BodyModel
        ``load_model("full_body")`` or a model with the same bones and lengths.
    lengths : array_like, shape (n_lengths,)
        Segment lengths (m), e.g. ``lengths_from_height(model, height_m)``.
    height_m : float
        Body height (m); girths scale with it.
    seed : int, default 0
        Seed of the brightness noise of the texture.
    clothing : Clothing, optional
        Colours and cut; default ``Clothing()`` (blue striped shirt, dark shorts, grey shoes).
    detail : float, default 1.0
        Scales the number of rings and of points per ring; 1.0 gives about 9 000 triangles,
        0.5 about 2 500.

    Returns
    -------
    SkinnedMesh
        Rest vertices for :func:`rest_state` (soles on z = 0), regions ``skin shirt shorts shoe
        sole hair``. Left and right limbs have identical colours and texture.

    Raises
    ------
    ValueError
        If the model lacks a bone or length of ``full_body``, or height/detail are out of range.
    """
    missing = [b for b in _REQUIRED_BONES if b not in {bone.name for bone in model.bones}]
    missing += [n for n in _REQUIRED_LENGTHS if n not in model.length_names]
    if missing:
        raise ValueError(f"model {model.name!r} lacks {', '.join(missing)} (body_mesh needs full_body)")
    if not np.isfinite(height_m) or not 0.5 <= height_m <= 2.8:
        raise ValueError(f"height_m must be a body height in metres (0.5–2.8), got {height_m!r}")
    if not 0.2 <= detail <= 4.0:
        raise ValueError(f"detail must lie in [0.2, 4], got {detail!r}")
    clothing = Clothing() if clothing is None else clothing
    Lv = np.asarray(lengths, dtype=float)
    L = {n: float(Lv[model.length_index(n)]) for n in model.length_names}
    xg = rest_state(model, Lv)
    rest = bone_transforms(model, xg, Lv)
    H = float(height_m)
    rng = np.random.default_rng(seed)
    bone_pos = {b.name: i for i, b in enumerate(model.bones)}
    verts, faces, b_idx, b_w, cols, regs = [], [], [], [], [], []
    offset = 0
    limb_noise: dict[str, NDArray] = {}
    for part in _parts(L, H, ("l", "r"), detail):
        data = _loft(part, rest)
        kind = part.name.rsplit("_", 1)[0] if part.name != "trunk" else "trunk"
        nv = len(data["vertices"])
        if kind not in limb_noise or limb_noise[kind].size != nv:  # the right limb reuses the left's
            limb_noise[kind] = rng.uniform(-1.0, 1.0, nv)
        region, rgb = _colours(part, data, rest, clothing, H, L, limb_noise[kind])
        verts.append(data["vertices"])
        faces.append(data["faces"] + offset)
        b_idx.append(
            np.stack([[bone_pos[b] for b in data["bone0"]], [bone_pos[b] for b in data["bone1"]]], axis=1)
        )
        b_w.append(np.stack([1.0 - data["w1"], data["w1"]], axis=1))
        cols.append(rgb)
        regs.append(region)
        offset += nv
    return SkinnedMesh(
        vertices=np.concatenate(verts),
        faces=np.concatenate(faces),
        colours=np.concatenate(cols).astype(np.float32),
        bone_index=np.concatenate(b_idx),
        bone_weights=np.concatenate(b_w),
        bone_names=tuple(b.name for b in model.bones),
        rest_state=xg,
        rest_lengths=Lv,
        regions=_REGIONS,
        vertex_region=np.concatenate(regs),
    )
