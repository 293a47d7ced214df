import subprocess
import sys

import numpy as np
import pytest

from gaitfit.body import PigChannel, lengths_from_height, load_model, parse_model
from gaitfit.errors import ModelFileError

#: The DOFs of the leg model (DESIGN §3), in state-vector and angles.csv order.
LEG_DOFS = (
    "pelvis_tx", "pelvis_ty", "pelvis_tz", "pelvis_rz",
    "hip_flex_l", "hip_add_l", "knee_flex_l", "ankle_flex_l",
    "hip_flex_r", "hip_add_r", "knee_flex_r", "ankle_flex_r",
)  # fmt: skip

MINIMAL = """
[model]
name = "m"
[dofs]
a = { kind = "rotation", limits = [-90, 90] }
[lengths]
seg = { fraction = 0.25 }
[[bones]]
name = "root"
ops = [{ op = "rz", dof = "a" }]
[[bones]]
name = "child"
parent = "root"
ops = [{ op = "tz", length = "seg", sign = -1.0 }]
[landmarks]
tip = { bone = "child", at = [0.0, 0.0, "-0.5*seg"] }
"""


def test_legs_model_has_the_contract_dofs():
    m = load_model("legs")
    assert m.dof_names == LEG_DOFS
    assert {"hip_l", "knee_l", "ankle_l", "heel_l", "toe_l", "hip_r", "toe_r"} <= set(m.landmark_names)
    assert np.degrees(m.upper[m.dof_index("knee_flex_l")]) == pytest.approx(160.0)


def test_full_body_model_extends_the_legs():
    fb = load_model("full_body")
    assert fb.dof_names[:12] == LEG_DOFS
    assert {"head_top", "shoulder_l", "wrist_r"} <= set(fb.landmark_names)


def test_models_that_extend_legs_keep_its_chain_and_order():
    legs = load_model("legs")
    obl, cones = load_model("legs_obliquity"), load_model("legs_cones")
    assert obl.dof_names == (*LEG_DOFS, "pelvis_obliquity", "hip_rot_l", "hip_rot_r")
    assert [b.name for b in obl.bones] == [b.name for b in legs.bones]
    assert obl.bone("shank_l") == legs.bone("shank_l")
    assert [op.dof for op in obl.bone("pelvis").ops][-1] == "pelvis_obliquity"
    assert obl.anthropometry == legs.anthropometry and obl.landmarks == legs.landmarks
    assert cones.dofs == legs.dofs and cones.bones == legs.bones and "cones" in cones.shapes


def test_dof_metadata_from_the_model_file():
    legs = load_model("legs")
    knee = legs.dof("knee_flex_l")
    assert (knee.clinical, knee.label, knee.unit, knee.side, knee.base) == (
        "knee flexion", "knee flexion (deg)", "deg", "l", "knee_flex")
    assert knee.pig == (PigChannel("LKneeAngles", 0, 1.0),) and knee.pig[0].generic == "KneeAngles"
    tx = legs.dof("pelvis_tx")
    assert (tx.unit, tx.to_file, tx.from_file, tx.side) == ("m", 1.0, 1.0, None)
    assert legs.to_file[legs.dof_index("hip_flex_r")] == np.degrees(1.0)
    assert legs.from_file[legs.dof_index("hip_flex_r")] == np.radians(1.0)
    obl = load_model("legs_obliquity").dof("pelvis_obliquity")
    assert obl.pig == (PigChannel("LPelvisAngles", 1, 1.0), PigChannel("RPelvisAngles", 1, -1.0))


def test_extends_a_file_beside_it_merging_entries(tmp_path):
    (tmp_path / "base.toml").write_text(MINIMAL)
    (tmp_path / "more.toml").write_text(
        'extends = "base.toml"\n[model]\nname = "more"\n'
        '[dofs]\na = { limits = [-10, 10] }\nb = { kind = "translation" }\n'
        '[[bones]]\nname = "root"\nops = [{ op = "rz", dof = "a" }, { op = "tx", dof = "b" }]\n'
    )
    m = load_model(tmp_path / "more.toml")
    assert m.name == "more" and m.dof_names == ("a", "b") and m.dofs[0].kind == "rotation"
    assert m.dofs[0].upper == pytest.approx(np.radians(10.0))
    assert [b.name for b in m.bones] == ["root", "child"] and len(m.bone("root").ops) == 2
    assert m.landmark_names == ("tip",)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ('extends = "legs"\n', "needs its own 'name'"),
        ('extends = "nope"\n[model]\nname = "x"\n', "no built-in model 'nope'"),
        ('extends = 3\n[model]\nname = "x"\n', "'extends' must name a model"),
        ('extends = "self.toml"\n[model]\nname = "x"\n', "makes a cycle"),
    ],
)
def test_extends_errors(tmp_path, text, message):
    (tmp_path / "self.toml").write_text(text)
    with pytest.raises(ModelFileError, match=message):
        load_model(tmp_path / "self.toml")


@pytest.mark.parametrize("pig", ['"LKneeAngles.X"', '["KneeAngles.X"]', '["LKneeAngles.W"]', "[1]"])
def test_bad_pig_channel_is_refused(pig):
    with pytest.raises(ModelFileError, match=r"\[dofs\.a\]: 'pig'"):
        parse_model(MINIMAL.replace("limits = [-90, 90]", f"limits = [-90, 90], pig = {pig}"), "m.toml")


def test_minimal_model_parses_with_degrees_and_lengths():
    m = parse_model(MINIMAL, "mini.toml")
    assert m.bones[1].parent == "root"
    assert m.dofs[0].upper == pytest.approx(np.pi / 2)
    assert m.landmark("tip").at[2].sign == -0.5
    np.testing.assert_allclose(lengths_from_height(m, 2.0), [0.5])


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (
            MINIMAL.replace('name = "m"', 'name = "m"\ncolour = "red"'),
            "mini.toml: [model]: unknown key 'colour'",
        ),
        (
            MINIMAL.replace(
                'ops = [{ op = "rz", dof = "a" }]', 'ops = [{ op = "rz", dof = "a", speed = 1 }]'
            ),
            "unknown key 'speed'",
        ),
        (
            MINIMAL.replace('name = "root"', 'name = "root"\nparent = "child"'),
            "cycle in the bone tree: root -> child -> root",
        ),
        (MINIMAL.replace('parent = "root"', 'parent = "nowhere"'), "unknown parent 'nowhere'"),
        (MINIMAL.replace('dof = "a"', 'dof = "b"'), "unknown DOF 'b'"),
        (MINIMAL.replace('"-0.5*seg"', '"-0.5*leg"'), "unknown length 'leg'"),
        (MINIMAL.replace("limits = [-90, 90]", "limits = [90, -90]"), "limits [90, -90] are not increasing"),
        (MINIMAL.replace('op = "rz"', 'op = "qz"'), "'op' must be one of"),
        (MINIMAL.replace("[model]", "[modle]"), "unknown key 'modle'"),
        ("[model\n", "not valid TOML"),
    ],
)
def test_bad_model_files_name_file_and_problem(text, message):
    with pytest.raises(ModelFileError) as info:
        parse_model(text, "mini.toml")
    assert message in str(info.value)
    assert str(info.value).startswith("mini.toml: ")
    assert "\n" not in str(info.value)


def test_missing_builtin_model():
    with pytest.raises(ModelFileError, match="no built-in model 'robot'"):
        load_model("robot")


def test_height_must_be_plausible():
    with pytest.raises(ValueError, match="height_m"):
        lengths_from_height(load_model("legs"), 175.0)


def test_model_file_error_reaches_the_cli_as_one_line(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(MINIMAL.replace('name = "root"', 'name = "root"\nparent = "child"'))
    code = "from gaitfit.body import load_model\nimport sys\nload_model(sys.argv[1])"
    proc = subprocess.run([sys.executable, "-c", code, str(bad)], capture_output=True, text=True)
    assert proc.returncode != 0 and "cycle in the bone tree" in proc.stderr


@pytest.mark.parametrize("name", ["legs", "legs_obliquity", "legs_cones", "full_body"])
def test_a_model_pickles_for_worker_processes(name):
    """A spawned worker gets the model by pickle: same DOFs, lengths, shapes and kinematics."""
    import pickle
    from types import MappingProxyType

    from gaitfit.body import landmark_positions

    model = load_model(name)
    copy = pickle.loads(pickle.dumps(model))
    assert copy.dof_names == model.dof_names and copy.length_names == model.length_names
    assert copy.bones == model.bones and copy.landmarks == model.landmarks and copy.dofs == model.dofs
    np.testing.assert_array_equal(copy.length_fractions, model.length_fractions)
    assert isinstance(copy.shapes, MappingProxyType) and dict(copy.shapes) == dict(model.shapes)
    x = np.random.default_rng(0).normal(0.0, 0.2, (3, len(model.dofs)))
    lengths = lengths_from_height(model, 1.75)
    names = model.landmark_names
    expected = landmark_positions(model, x, lengths, names)
    np.testing.assert_array_equal(landmark_positions(copy, x, lengths, names), expected)
    assert copy.dof_index(model.dof_names[-1]) == len(model.dofs) - 1
