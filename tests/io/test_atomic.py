from __future__ import annotations

import os
import stat

import pytest

from gaitfit.errors import InputError
from gaitfit.io import RESULT_FILES, atomic_write_bytes, atomic_write_text, prepare_output_dir


def test_write_text_and_bytes(tmp_path):
    path = tmp_path / "a.csv"
    atomic_write_text(path, "x,y\r\n1,2\n")
    assert path.read_bytes() == b"x,y\r\n1,2\n"  # no newline translation
    atomic_write_bytes(path, b"\x00\x01")
    assert path.read_bytes() == b"\x00\x01"
    assert os.listdir(tmp_path) == ["a.csv"]


def test_permissions_follow_umask(tmp_path):
    path = atomic_write_text(tmp_path / "p.txt", "hi")
    ordinary = tmp_path / "q.txt"
    ordinary.write_text("hi")
    assert stat.S_IMODE(path.stat().st_mode) == stat.S_IMODE(ordinary.stat().st_mode)


def test_failed_write_leaves_old_file(tmp_path, monkeypatch):
    path = tmp_path / "fit.json"
    path.write_text("old")

    def boom(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", boom)
    with pytest.raises(OSError, match="disk full"):
        atomic_write_text(path, "new")
    assert path.read_text() == "old"
    assert os.listdir(tmp_path) == ["fit.json"]


def test_write_needs_folder(tmp_path):
    with pytest.raises(InputError, match="does not exist"):
        atomic_write_text(tmp_path / "missing" / "a.txt", "x")
    with pytest.raises(InputError, match="is a folder"):
        atomic_write_text(tmp_path, "x")


def test_prepare_output_dir(tmp_path):
    out = prepare_output_dir(tmp_path / "a" / "b", force=False)
    assert out.is_dir()
    (out / "notes.txt").write_text("unrelated files are fine")
    assert prepare_output_dir(out, force=False) == out
    (out / "angles.csv").write_text("frame\n")
    with pytest.raises(InputError) as exc:
        prepare_output_dir(out, force=False)
    assert str(exc.value) == f"{out}: results exist (angles.csv); use --force to overwrite"
    for name in ("cameras.toml", "report.html"):  # any entry a run would replace counts
        (out / name).write_text("")
    (out / "overlays").mkdir()
    with pytest.raises(InputError) as exc:
        prepare_output_dir(out, force=False)
    shown = "angles.csv, report.html and 2 more"
    assert str(exc.value) == f"{out}: results exist ({shown}); use --force to overwrite"
    assert prepare_output_dir(out, force=True) == out
    assert (out / "angles.csv").exists()  # force does not delete
    assert "trial.trc" in RESULT_FILES


def test_prepare_output_dir_on_a_file(tmp_path):
    f = tmp_path / "f"
    f.write_text("")
    with pytest.raises(InputError, match="not a folder"):
        prepare_output_dir(f, force=True)
