"""``gaitfit db add|list|show|compare`` driven as a user would, on results folders written in tmp_path.

The main paths and the errors that matter most run as subprocesses, so exit codes and the absence of
tracebacks are real (independent commands in parallel); the other checks call the ``db`` sub-app in
process (typer's CliRunner), which is much faster.
"""

from __future__ import annotations

import json
import os
import shutil
import sqlite3
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from gaitfit.cli_db import db_app
from gaitfit.errors import GaitfitError
from gaitfit.store import Archive


def write_results(folder: Path, cadence: float, speed: float, seed: int, spatiotemporal: bool = True) -> Path:
    """A minimal results folder (DESIGN §5) with chosen cadence and speed; seed varies the content."""
    folder.mkdir(parents=True)
    (folder / "angles.csv").write_text(f"frame,time_s,phase,knee_flex_l\n0,0.0,,{seed}\n1,0.02,,{seed + 1}\n")
    (folder / "joints.csv").write_text("frame,time_s,hip_l_x\n0,0.0,0.0\n1,0.02,0.03\n")
    fit = {"software_version": "0.1.0", "sigma0": 0.9, "fps": 50.0, "frames": {"total": 2, "fitted": 2}}
    (folder / "fit.json").write_text(json.dumps(fit))
    if spatiotemporal:
        st = {
            "cadence_steps_per_min": cadence,
            "speed_m_s": speed,
            "stride_length_m": 120 * speed / cadence,
            "step_length_m": {"l": 0.7, "r": 0.71},
            "step_width_m": 0.1,
            "stance_pct": 60.0,
            "swing_pct": 40.0,
            "double_support_pct": {"l": 10.0, "r": 10.5},
        }
        (folder / "spatiotemporal.json").write_text(json.dumps(st))
    return folder


def _env(tmp_path: Path, db: Path | None) -> dict[str, str]:
    env = {
        **os.environ,
        "HOME": str(tmp_path / "home"),
        "XDG_DATA_HOME": str(tmp_path / "xdg"),
        "COLUMNS": "80",
    }
    env.pop("GAITFIT_DB", None)
    if db is not None:
        env["GAITFIT_DB"] = f"sqlite:///{db}"
    return env


def gaitfit(tmp_path: Path, *argvs: list[str], db: Path | None = None) -> list[subprocess.CompletedProcess]:
    """Run several ``gaitfit`` command lines in parallel; results in the order given."""
    procs = [
        subprocess.Popen(
            [sys.executable, "-m", "gaitfit.cli", *argv],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=_env(tmp_path, db),
        )
        for argv in argvs
    ]
    out = []
    for argv, p in zip(argvs, procs, strict=True):
        stdout, stderr = p.communicate(timeout=120)
        out.append(subprocess.CompletedProcess(argv, p.returncode, stdout, stderr))
    return out


def assert_user_error(proc: subprocess.CompletedProcess, *fragments: str) -> None:
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert "Traceback" not in proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.startswith("gaitfit: error: ")]
    assert len(lines) == 1, proc.stderr
    for fragment in fragments:
        assert fragment in lines[0], lines[0]


def in_process(tmp_path: Path, *args: str, db: Path | None = None):
    """Run ``gaitfit db ARGS`` in this process (no root callback: logging stays as pytest set it)."""
    env: dict[str, str | None] = {**_env(tmp_path, db)}
    env.setdefault("GAITFIT_DB", None)  # None: unset while the command runs
    return CliRunner().invoke(db_app, list(args), env=env)


def assert_in_process_error(result, *fragments: str) -> None:
    exc = result.exception
    assert isinstance(exc, GaitfitError), result.output
    assert exc.exit_code == 2 and "\n" not in str(exc)
    for fragment in fragments:
        assert fragment in str(exc), str(exc)


@pytest.fixture(scope="module")
def archive(tmp_path_factory):
    """An archive with three trials: cadences 105 (S1, tag base), 120 (S1, tags base x), 95 (S2).

    The first is added through the CLI, the others through the library. Shared by the tests of this
    file, which do not change it.
    """
    tmp_path = tmp_path_factory.mktemp("archive")
    db = tmp_path / "lab.sqlite"
    folders = [
        write_results(tmp_path / "walk-a", 105.0, 1.2, 1),
        write_results(tmp_path / "walk-b", 120.0, 1.5, 2),
        write_results(tmp_path / "walk-c", 95.0, 1.0, 3),
    ]
    (proc,) = gaitfit(
        tmp_path, ["db", "add", str(folders[0]), "--subject", "S1", "--tag", "base", "--db", str(db)]
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == f"added trial 1 (walk-a) to {db}"
    with Archive(db) as a:
        assert a.add(folders[1], subject="S1", tags=["x", "base"]) == 2
        assert a.add(folders[2], subject="S2") == 3
        assert a.show(1)["tags"] == ["base"] and a.show(1)["subject"] == "S1"
    return db, folders


def test_list_sort_filter_show_compare(tmp_path, archive):
    db, _ = archive
    asc, desc, compare = gaitfit(
        tmp_path,
        ["db", "list", "--sort", "cadence_steps_per_min", "--json"],
        ["db", "list", "--sort", "cadence_steps_per_min", "--desc"],
        ["db", "compare", "1", "2"],
        db=db,  # through GAITFIT_DB
    )
    for proc in (asc, desc, compare):
        assert proc.returncode == 0, proc.stderr
    assert [r["cadence_steps_per_min"] for r in json.loads(asc.stdout)] == [95.0, 105.0, 120.0]
    table = desc.stdout
    assert table.index("walk-b") < table.index("walk-a") < table.index("walk-c")
    assert "120.0" in table and "1.500" in table and "base, x" in table
    assert max(len(line.rstrip()) for line in table.splitlines()) <= 80
    line = next(ln for ln in compare.stdout.splitlines() if "cadence_steps_per_min" in ln)
    assert line.split() == ["cadence_steps_per_min", "steps/min", "105.0", "120.0", "+15.0", "+14.3"]

    d = ["--db", str(db)]
    filtered = in_process(tmp_path, "list", "--subject", "S1", "--tag", "x", "--json", *d)
    assert filtered.exit_code == 0 and [r["id"] for r in json.loads(filtered.output)] == [2]
    where = ["--where", "cadence_steps_per_min>100", "--sort", "speed_m_s", "--limit", "1", "--json"]
    limited = in_process(tmp_path, "list", *where, *d)
    assert [r["id"] for r in json.loads(limited.output)] == [1]
    show = in_process(tmp_path, "show", "2", *d)
    assert show.exit_code == 0
    assert "2: walk-b" in show.output and "cadence_steps_per_min" in show.output and "S1" in show.output
    full = json.loads(in_process(tmp_path, "show", "2", "--json", *d).output)
    assert full["spatiotemporal"]["step_length_m"] == {"l": 0.7, "r": 0.71} and full["tags"] == ["base", "x"]
    rows = {
        r["parameter"]: r
        for r in json.loads(in_process(tmp_path, "compare", "1", "2", "--json", *d).output)["rows"]
    }
    assert rows["cadence_steps_per_min"]["difference"] == pytest.approx(15.0)
    assert rows["cadence_steps_per_min"]["difference_pct"] == pytest.approx(100 * 15 / 105)
    assert rows["speed_m_s"]["difference_pct"] == pytest.approx(25.0)
    narrow = CliRunner().invoke(db_app, ["list", *d], env={"COLUMNS": "50", "GAITFIT_DB": None})
    assert narrow.exit_code == 0 and max(len(ln.rstrip()) for ln in narrow.stdout.splitlines()) <= 50
    assert "walk-b" in narrow.stdout and "narrow terminal: session, tags" in narrow.stderr
    none = in_process(tmp_path, "list", "--subject", "nobody", *d)
    assert none.exit_code == 0 and none.stdout == ""


def test_user_errors_exit_2_with_one_line(tmp_path, archive):
    db, folders = archive
    copy = tmp_path / "copied" / "walk-a"
    shutil.copytree(folders[0], copy)
    corrupt = tmp_path / "archive.sqlite"
    corrupt.write_text("not a database\n")
    newer = tmp_path / "newer.sqlite"
    shutil.copy(db, newer)
    with sqlite3.connect(newer) as con:
        con.execute("update schema_version set version = 99")
    con.close()
    d = ["--db", str(db)]
    again, copied, bad_sort, bad_db, new_db = gaitfit(
        tmp_path,
        ["db", "add", str(folders[0]), *d],
        ["db", "add", str(copy), *d],
        ["db", "list", "--sort", "cadence", *d],
        ["db", "list", "--db", str(corrupt)],
        ["db", "show", "1", "--db", f"sqlite:///{newer}"],
    )
    assert_user_error(again, str(folders[0]), "already in the archive as trial 1")
    assert_user_error(copied, str(copy), "already in the archive as trial 1")
    assert_user_error(bad_sort, "unknown sort parameter 'cadence'", "cadence_steps_per_min")
    assert_user_error(bad_db, str(corrupt), "file is not a database")
    assert_user_error(new_db, str(newer), "schema version 99 is newer")
    assert corrupt.read_text() == "not a database\n"  # left untouched

    unfinished = write_results(tmp_path / "unfinished", 100.0, 1.2, 9, spatiotemporal=False)
    assert_in_process_error(
        in_process(tmp_path, "add", str(unfinished), *d), "no spatiotemporal.json", "analyze"
    )
    assert_in_process_error(
        in_process(tmp_path, "list", "--where", "speed>1", *d), "unknown --where parameter"
    )
    assert_in_process_error(in_process(tmp_path, "show", "42", *d), "no trial with id 42")
    assert_in_process_error(in_process(tmp_path, "list", "--db", "nosuchdb://h/x"), "unknown database type")
    default = (
        (str(tmp_path / "xdg" / "gaitfit" / "archive.sqlite"),) if sys.platform.startswith("linux") else ()
    )
    assert_in_process_error(in_process(tmp_path, "list"), *default, "no archive there yet")
    assert in_process(tmp_path, "list", "--limit", "0", *d).exit_code == 2  # click's own usage error
    assert [r["id"] for r in json.loads(in_process(tmp_path, "list", "--json", *d).output)] == [1, 2, 3]


def test_control_characters_in_names_do_not_reach_the_terminal(tmp_path):
    """A subject of "\\x1b]0;pwned\\x07" (set the terminal's title) is printed written out."""
    db = tmp_path / "lab.sqlite"
    folder = write_results(tmp_path / "walk-esc", 110.0, 1.3, 4)
    evil = "S\x1b]0;pwned\x07\x1b[2J"
    with Archive(db) as a:
        trial = a.add(folder, subject=evil, session="s\r1", tags=["t\x9b"])
    for cmd in (["db", "list", "--db", str(db)], ["db", "show", str(trial), "--db", str(db)]):
        (proc,) = gaitfit(tmp_path, cmd)
        assert proc.returncode == 0, proc.stderr
        assert not any(ch in proc.stdout for ch in "\x1b\x07\r\x9b"), repr(proc.stdout)
        assert "S\\x1b]0;pwned\\x07\\x1b[2J" in proc.stdout or "S\\x1b]0;pwned" in proc.stdout, proc.stdout
