"""BVH export of the fitted skeleton: round trip, forward kinematics by an independent reader, errors."""

from __future__ import annotations

import numpy as np
import pytest

from gaitfit.body import landmark_positions, lengths_from_height, load_model, parse_model
from gaitfit.errors import InputError
from gaitfit.io.bvh import read_bvh_angles, write_bvh
from gaitfit.io.mocap import read_bvh
from gaitfit.io.trc import trc_to_z_up

FPS = 60.0
LEG_JOINTS = ("hip_l", "knee_l", "ankle_l", "toe_l", "hip_r", "knee_r", "ankle_r", "toe_r")


def _random_states(model, rng, n):
    """States within the joint limits; free DOFs in a walkway-sized range."""
    lo, hi = model.lower.copy(), model.upper.copy()
    for i, d in enumerate(model.dofs):
        if not np.isfinite(lo[i]) or not np.isfinite(hi[i]):
            lo[i], hi[i] = (-np.pi, np.pi) if d.kind == "rotation" else (-3.0, 3.0)
    x = rng.uniform(lo, hi, (n, len(model.dofs)))
    x[:, model.dof_index("pelvis_tz")] = rng.uniform(0.7, 1.1, n)
    return x


@pytest.mark.parametrize("name", ["legs", "legs_obliquity", "full_body"])
def test_roundtrip(tmp_path, name):
    model = load_model(name)
    L = lengths_from_height(model, 1.68)
    x = _random_states(model, np.random.default_rng(7), 25)
    path = write_bvh(tmp_path / "trial.bvh", model, L, x, FPS)
    back, fps = read_bvh_angles(path, model)
    assert fps == pytest.approx(FPS, rel=1e-9)
    np.testing.assert_allclose(back, x, atol=1e-6, rtol=0)


@pytest.mark.parametrize("name", ["legs", "legs_obliquity"])
def test_independent_forward_kinematics(tmp_path, name):
    model = load_model(name)
    L = lengths_from_height(model, 1.92)
    x = _random_states(model, np.random.default_rng(11), 40)
    path = write_bvh(tmp_path / "trial.bvh", model, L, x, FPS)
    jt = read_bvh(path)  # gaitfit.io.mocap: its own BVH parser and forward kinematics, Y up
    assert jt.fps == pytest.approx(FPS) and jt.up_hint == 1
    got = trc_to_z_up(np.stack([jt.joint(n) for n in LEG_JOINTS], axis=1))  # (y, z, x) → world
    want = landmark_positions(model, x, L, LEG_JOINTS)
    np.testing.assert_allclose(got, want, atol=1e-4, rtol=0)
    assert np.abs(got - want).max() < 1e-6  # in fact limited by the 6 decimals of a centimetre


def test_file_content(tmp_path):
    model = load_model("legs")
    L = lengths_from_height(model, 1.80)
    x = np.tile(model.default_state(), (2, 1))
    x[1, model.dof_index("hip_flex_l")] = np.radians(30.0)
    text = write_bvh(tmp_path / "t.bvh", model, L, x, 100.0).read_text()
    lines = [ln.strip() for ln in text.splitlines()]
    root_channels = "CHANNELS 6 Xposition Yposition Zposition Yrotation Xrotation Zrotation"
    assert lines[:5] == ["HIERARCHY", "ROOT Hips", "{", "OFFSET 0.000000 0.000000 0.000000", root_channels]
    names = [ln.split()[1] for ln in lines if ln.startswith(("ROOT", "JOINT"))]
    assert names == ["Hips", "LeftUpLeg", "LeftLeg", "LeftFoot", "RightUpLeg", "RightLeg", "RightFoot"]
    assert lines.count("End Site") == 2 and lines.count("{") == lines.count("}") == 9
    i = lines.index("JOINT LeftLeg")
    assert lines[i + 2] == f"OFFSET 0.000000 {-100 * L[model.length_index('thigh')]:.6f} 0.000000"  # cm, Y up
    assert lines[lines.index("JOINT LeftUpLeg") + 3] == "CHANNELS 3 Zrotation Xrotation Yrotation"
    k = lines.index("MOTION")
    assert lines[k + 1 : k + 3] == ["Frames: 2", "Frame Time: 0.01"]
    row = [float(v) for v in lines[k + 4].split()]
    assert row[1] == pytest.approx(95.0)  # pelvis height 0.95 m as Yposition in cm
    assert row[7] == pytest.approx(-30.0)  # LeftUpLeg Xrotation = −hip_flex_l (deg)


def test_missing_values_and_shapes_refused(tmp_path):
    model = load_model("legs")
    L = lengths_from_height(model, 1.80)
    x = np.tile(model.default_state(), (3, 1))
    x[1, 5] = np.nan
    with pytest.raises(InputError, match="finite"):
        write_bvh(tmp_path / "t.bvh", model, L, x, FPS)
    with pytest.raises(InputError, match="x: expected shape"):
        write_bvh(tmp_path / "t.bvh", model, L, x[:, :5], FPS)
    with pytest.raises(InputError, match="lengths"):
        write_bvh(tmp_path / "t.bvh", model, L[:2], np.nan_to_num(x), FPS)
    with pytest.raises(InputError, match="fps"):
        write_bvh(tmp_path / "t.bvh", model, L, np.nan_to_num(x), 0.0)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    ("ops", "match"),
    [
        ('{ op = "rz", dof = "a" }, { op = "tx", value = 1.0 }', "translation after a rotation"),
        ('{ op = "rz", dof = "a" }, { op = "s", value = 2.0 }', "operation 's'"),
        ('{ op = "rz", dof = "a" }, { op = "rz", value = 10.0 }', "rotates twice"),
    ],
)
def test_models_bvh_cannot_express(tmp_path, ops, match):
    model = parse_model(f'[model]\nname = "odd"\n[dofs]\na = {{ kind = "rotation" }}\n'
                        f'[[bones]]\nname = "b"\nops = [{ops}]\n')  # fmt: skip
    with pytest.raises(InputError, match=match):
        write_bvh(tmp_path / "t.bvh", model, np.zeros(0), np.zeros((2, 1)), FPS)


def test_bad_files(tmp_path):
    model = load_model("legs")
    good = write_bvh(tmp_path / "good.bvh", model, lengths_from_height(model, 1.7),
                     np.tile(model.default_state(), (3, 1)), FPS)  # fmt: skip
    text = good.read_text()
    cases = {
        "missing.bvh": None,
        "junk.bvh": "hello world\n",
        "empty.bvh": "",
        "cut.bvh": text[: len(text) - 40],  # a truncated last frame
        "brace.bvh": text.replace("End Site\n", "End Site\n{\n", 1),
        "word.bvh": text.replace("OFFSET", "OFFSE", 1),
        "frames.bvh": text.replace("Frames: 3", "Frames: 4"),
    }
    for name, content in cases.items():
        p = tmp_path / name
        if content is not None:
            p.write_text(content)
        with pytest.raises(InputError, match=name.replace(".", r"\.")) as exc:
            read_bvh_angles(p, model)
        assert "\n" not in str(exc.value)
    # a valid BVH of another model: the message says which joint differs
    with pytest.raises(InputError, match="good.bvh: hierarchy is not that of model 'legs_obliquity'"):
        read_bvh_angles(good, load_model("legs_obliquity"))


def test_a_bad_hierarchy_is_named_not_just_malformed(tmp_path):
    """The parsers' own messages reach the user (an InputError is a ValueError: not re-wrapped)."""
    model = load_model("legs")
    good = write_bvh(tmp_path / "good.bvh", model, lengths_from_height(model, 1.7),
                     np.tile(model.default_state(), (3, 1)), FPS)  # fmt: skip
    bad = tmp_path / "bad.bvh"
    bad.write_text(good.read_text().replace("OFFSET", "OFFSE", 1))
    with pytest.raises(InputError, match=r"bad\.bvh: unexpected token 'OFFSE' in HIERARCHY"):
        read_bvh_angles(bad, model)
    with pytest.raises(InputError, match=r"bad\.bvh: unexpected token 'OFFSE' in HIERARCHY"):
        read_bvh(bad)
