"""``trial.toml``: the one reader and writer (io/trial.py) — round trip and every refusal."""

from __future__ import annotations

from pathlib import Path

import pytest

from gaitfit.errors import InputError
from gaitfit.io.trial import Trial, read_trial, write_trial


def test_round_trip_keeps_every_key_and_the_other_tables(tmp_path: Path) -> None:
    turn = [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]]
    source = {"videos": "raw/{cam}.avi", "world_rotation": turn, "video_storage": {"cam0": "copied"}}
    trial = Trial(tmp_path, "walk 01", 50.0, ("cam0", "cam1"), 120, 1.72, {"source": source})
    write_trial(trial)
    back = read_trial(tmp_path)
    assert back == Trial(tmp_path, "walk 01", 50.0, ("cam0", "cam1"), 120, 1.72, back.tables)
    assert dict(back.tables) == {"source": source}
    assert back.path == tmp_path / "trial.toml"
    # what is None is left out, and the folder's name stands in for a missing name
    write_trial(Trial(tmp_path, "x", fps=25.0))
    assert "cameras" not in (tmp_path / "trial.toml").read_text()
    (tmp_path / "trial.toml").write_text("[trial]\nfps = 30\n")
    assert read_trial(tmp_path) == Trial(tmp_path, tmp_path.name, fps=30.0)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[trial\n", "not a valid trial.toml (Expected ']'"),
        ("trial = 5\n", "[trial] must be a table"),
        ("[trial]\nname = 3\n", "[trial] name must be a string, got 3"),
        ('[trial]\nfps = "fast"\n', "[trial] fps must be a number > 0, got 'fast'"),
        ("[trial]\nfps = -25\n", "[trial] fps must be a number > 0, got -25"),
        ("[trial]\nfps = true\n", "[trial] fps must be a number > 0, got True"),
        ('[trial]\ncameras = "cam0"\n', "[trial] cameras must be a list of camera ids, got 'cam0'"),
        ('[trial]\ncameras = ["a", ""]\n', "[trial] cameras must be a list of camera ids, got ['a', '']"),
        ('[trial]\ncameras = ["a", "b", "a"]\n', "camera ids listed twice: a"),
        ("[trial]\nframes = 0\n", "[trial] frames must be a whole number ≥ 1, got 0"),
        ("[trial]\nframes = 12.5\n", "[trial] frames must be a whole number ≥ 1, got 12.5"),
        (
            "[trial]\nsubject_height_m = 0.3\n",
            "[trial] subject_height_m must be a body height in m (0.5–2.8), got 0.3",
        ),
        ('[trial]\nsubject_height_m = "tall"\n', "[trial] subject_height_m must be a body height in m"),
    ],
)
def test_a_malformed_file_is_refused_naming_it_and_the_key(tmp_path: Path, text: str, message: str) -> None:
    (tmp_path / "trial.toml").write_text(text)
    with pytest.raises(InputError) as err:
        read_trial(tmp_path)
    assert str(err.value).startswith(f"{tmp_path / 'trial.toml'}: {message}")


def test_no_file_and_no_folder(tmp_path: Path) -> None:
    with pytest.raises(InputError, match=r"not a trial folder \(no trial.toml\)$"):
        read_trial(tmp_path)
    assert read_trial(tmp_path, missing_ok=True) == Trial(tmp_path, tmp_path.name)
    with pytest.raises(InputError, match=r"nowhere: no such trial folder$"):
        read_trial(tmp_path / "nowhere", missing_ok=True)


def test_writing_a_bad_value_writes_nothing(tmp_path: Path) -> None:
    write_trial(Trial(tmp_path, "good", fps=50.0))
    before = (tmp_path / "trial.toml").read_bytes()
    with pytest.raises(InputError, match="subject_height_m must be a body height"):
        write_trial(Trial(tmp_path, "bad", fps=50.0, subject_height_m=4.0))
    with pytest.raises(InputError, match="camera ids listed twice: c"):
        write_trial(Trial(tmp_path, "bad", cameras=("c", "c")))
    assert (tmp_path / "trial.toml").read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["trial.toml"]  # no temporary file left
