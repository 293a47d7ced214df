"""The results archive's library API (gaitfit.store) on results folders written in tmp_path."""

from __future__ import annotations

import json
import shutil
import sqlite3
from pathlib import Path

import pytest

from gaitfit.errors import InputError
from gaitfit.store import (
    PARAMETER_NAMES,
    SCHEMA_VERSION,
    Archive,
    ArchiveDatabaseError,
    ArchiveError,
    DuplicateTrialError,
    TrialNotFoundError,
    content_hash,
    default_archive_path,
    default_url,
)
from gaitfit.store.schema import Trial


def write_results(
    folder: Path,
    cadence: float = 110.0,
    speed: float = 1.3,
    stride: float = 1.4,
    seed: int = 0,
    scores: dict | None = None,
    spatiotemporal: bool = True,
) -> Path:
    """A results folder with the contract files (DESIGN §5) and chosen values; seed varies the content."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "angles.csv").write_text(
        "frame,time_s,phase,knee_flex_l\n" + "".join(f"{f},{f / 50},,{10.0 + seed + f}\n" for f in range(3))
    )
    (folder / "joints.csv").write_text("frame,time_s,hip_l_x\n0,0.0,0.0\n1,0.02,0.03\n2,0.04,0.05\n")
    fit = {
        "software": "gaitfit",
        "software_version": "0.1.0",
        "sigma0": 0.8 + 0.01 * seed,
        "fps": 50.0,
        "frames": {"total": 3, "fitted": 3, "failed": {}},
        "residual_rms_px": {"cam0": 3.0, "cam1": 4.0},
        "motion": {"cadence_steps_per_min": cadence, "period_s": 120.0 / cadence},
        "timings_s": {"fit_s": 1.0},
    }
    (folder / "fit.json").write_text(json.dumps(fit))
    if spatiotemporal:
        st = {
            "cadence_steps_per_min": cadence,
            "speed_m_s": speed,
            "stride_length_m": stride,
            "step_length_m": {"l": stride / 2 - 0.01, "r": stride / 2 + 0.01},
            "step_width_m": 0.1,
            "stance_pct": 60.0,
            "swing_pct": 40.0,
            "double_support_pct": {"l": 10.0, "r": 11.0},
            "per_side": {
                s: {
                    "stance_pct": 60.0,
                    "swing_pct": 40.0,
                    "stride_length_m": stride,
                    "stride_time_s": 120.0 / cadence,
                    "n_strides": 2,
                    "double_support_pct": 10.0,
                }
                for s in "lr"
            },
            "symmetry": {"stance": 1.0},
        }
        (folder / "spatiotemporal.json").write_text(json.dumps(st))
    if scores is not None:
        (folder / "scores.json").write_text(json.dumps(scores))
    return folder


@pytest.fixture
def archive(tmp_path):
    with Archive(tmp_path / "archive.sqlite") as a:
        yield a


@pytest.fixture
def three(tmp_path, archive):
    """Three trials: cadences 105, 120, 95; subjects S1, S1, S2; tags."""
    ids = [
        archive.add(write_results(tmp_path / "t1", cadence=105.0, speed=1.2, seed=1), "S1", "pre", ["base"]),
        archive.add(
            write_results(tmp_path / "t2", cadence=120.0, speed=1.5, seed=2), "S1", "post", ["base", "x"]
        ),
        archive.add(write_results(tmp_path / "t3", cadence=95.0, speed=1.0, seed=3), "S2", "pre", ["x"]),
    ]
    return ids


def test_add_stores_parameters_and_documents(tmp_path, archive):
    scores = {
        "speed_class": "normal",
        "gps_deg": {"l": 5.0, "r": 6.0, "overall": 5.5},
        "gvs_deg": {"knee_flex_l": 4},
    }
    folder = write_results(tmp_path / "walk01", cadence=111.0, speed=1.31, stride=1.42, scores=scores)
    trial_id = archive.add(folder, subject="S01", session="pre", tags=["baseline", "baseline", "barefoot"])
    t = archive.show(trial_id)
    assert t["trial_name"] == "walk01" and t["subject"] == "S01" and t["session"] == "pre"
    assert t["tags"] == ["barefoot", "baseline"]
    assert t["results_path"] == str(folder.resolve())
    assert t["content_hash"] == content_hash(folder) and len(t["content_hash"]) == 64
    assert t["cadence_steps_per_min"] == 111.0 and t["speed_m_s"] == 1.31
    assert t["step_length_l_m"] == pytest.approx(0.70) and t["step_length_r_m"] == pytest.approx(0.72)
    assert (t["double_support_l_pct"], t["double_support_r_pct"]) == (10.0, 11.0)
    assert (t["gps_deg"], t["gps_l_deg"], t["gps_r_deg"]) == (5.5, 5.0, 6.0)
    assert t["n_frames"] == 3 and t["fps"] == 50.0 and t["software_version"] == "0.1.0"
    assert t["residual_rms_px"] == pytest.approx((12.5) ** 0.5)
    assert t["stride_period_s"] == pytest.approx(120.0 / 111.0)  # from motion.period_s
    assert t["spatiotemporal"]["symmetry"] == {"stance": 1.0}
    assert t["scores"]["speed_class"] == "normal" and t["fit"]["timings_s"] == {"fit_s": 1.0}
    assert t["added_at"].endswith("+00:00")


def test_parameter_columns_match_the_registry():
    columns = {c.name for c in Trial.__table__.columns}
    assert set(PARAMETER_NAMES) <= columns


def test_list_sorted_by_cadence(archive, three):
    asc = archive.list(sort_by="cadence_steps_per_min")
    assert [r["cadence_steps_per_min"] for r in asc] == [95.0, 105.0, 120.0]
    assert [r["id"] for r in asc] == [three[2], three[0], three[1]]
    desc = archive.list(sort_by="cadence_steps_per_min", descending=True)
    assert [r["cadence_steps_per_min"] for r in desc] == [120.0, 105.0, 95.0]
    assert [r["cadence_steps_per_min"] for r in archive.list(sort_by="speed_m_s", limit=2)] == [95.0, 105.0]
    assert [r["id"] for r in archive.list()] == three


def test_missing_values_sort_last(tmp_path, archive, three):
    extra = archive.add(write_results(tmp_path / "t4", seed=4, scores={"gps_deg": {"overall": 7.0}}))
    gps = archive.add(write_results(tmp_path / "t5", seed=5, scores={"gps_deg": {"overall": 4.0}}))
    assert [r["id"] for r in archive.list(sort_by="gps_deg")][:2] == [gps, extra]
    assert [r["id"] for r in archive.list(sort_by="gps_deg", descending=True)][:2] == [extra, gps]


def test_filters(archive, three):
    assert [r["id"] for r in archive.list(subject="S1")] == three[:2]
    assert [r["id"] for r in archive.list(session="pre")] == [three[0], three[2]]
    assert [r["id"] for r in archive.list(tags="x")] == three[1:]
    assert [r["id"] for r in archive.list(tags=["base", "x"])] == [three[1]]
    assert [r["id"] for r in archive.list(subject="S1", tags=["x"])] == [three[1]]
    assert archive.list(subject="nobody") == []
    assert [r["id"] for r in archive.list(where=["cadence_steps_per_min>100"])] == three[:2]
    assert [r["id"] for r in archive.list(where=["cadence_steps_per_min > 100", "speed_m_s<1.4"])] == [
        three[0]
    ]
    assert [r["id"] for r in archive.list(where=[("cadence_steps_per_min", "<=", 105)])] == [
        three[0],
        three[2],
    ]
    assert [r["id"] for r in archive.list(where=["cadence_steps_per_min=120"])] == [three[1]]


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"sort_by": "cadence"}, "unknown sort parameter 'cadence'"),
        ({"where": ["cadence>100"]}, "unknown --where parameter 'cadence'"),
        ({"where": ["speed_m_s>fast"]}, "'fast' is not a number"),
        ({"where": ["speed_m_s ~ 1"]}, "expected PARAMETER OP NUMBER"),
        ({"limit": 0}, "--limit"),
    ],
)
def test_bad_list_arguments(archive, kwargs, message):
    with pytest.raises(InputError, match=message):
        archive.list(**kwargs)


def test_compare_differences(archive, three):
    c = archive.compare(three[0], three[1])
    cad = c.row("cadence_steps_per_min")
    assert (cad.a, cad.b, cad.unit) == (105.0, 120.0, "steps/min")
    assert cad.difference == pytest.approx(15.0)
    assert cad.difference_pct == pytest.approx(100 * 15 / 105)
    speed = c.row("speed_m_s")
    assert speed.difference == pytest.approx(0.3) and speed.difference_pct == pytest.approx(25.0)
    gps = c.row("gps_deg")
    assert gps.a is None and gps.difference is None and gps.difference_pct is None
    assert c.a["id"] == three[0] and c.b["trial_name"] == "t2"
    assert json.dumps(c.as_dict())


def test_compare_gvs_rows(tmp_path, archive):
    a = archive.add(
        write_results(tmp_path / "a", seed=1, scores={"gvs_deg": {"knee_flex_l": 4.0, "hip_flex_l": 0}})
    )
    b = archive.add(write_results(tmp_path / "b", seed=2, scores={"gvs_deg": {"knee_flex_l": 5.0}}))
    c = archive.compare(a, b)
    assert c.row("gvs_knee_flex_l_deg").difference == pytest.approx(1.0)
    hip = c.row("gvs_hip_flex_l_deg")
    assert hip.a == 0.0 and hip.b is None and hip.difference_pct is None


def test_same_trial_twice_is_refused(tmp_path, archive):
    folder = write_results(tmp_path / "walk", seed=1)
    first = archive.add(folder)
    with pytest.raises(DuplicateTrialError, match=f"already in the archive as trial {first} ") as info:
        archive.add(folder, subject="S9")
    assert info.value.existing_id == first and info.value.exit_code == 2
    copy = tmp_path / "elsewhere" / "walk-copy"
    shutil.copytree(folder, copy)
    with pytest.raises(DuplicateTrialError, match=f"walk-copy: this analysis is already .* trial {first} "):
        archive.add(copy)
    assert len(archive) == 1
    # another analysis of the same trial (different angles) is a new entry
    (copy / "angles.csv").write_text((copy / "angles.csv").read_text() + "3,0.06,,99.0\n")
    assert archive.add(copy) != first


def test_results_folder_errors(tmp_path, archive):
    with pytest.raises(InputError, match="no such folder"):
        archive.add(tmp_path / "nope")
    unfinished = write_results(tmp_path / "unfinished", spatiotemporal=False)
    with pytest.raises(InputError, match="no spatiotemporal.json .*run `gaitfit analyze` first"):
        archive.add(unfinished)
    partial = write_results(tmp_path / "partial")
    (partial / "joints.csv").unlink()
    with pytest.raises(InputError, match="partial: no joints.csv"):
        archive.add(partial)
    bad = write_results(tmp_path / "bad")
    (bad / "fit.json").write_text("{not json")
    with pytest.raises(InputError, match=r"fit.json: not valid JSON"):
        archive.add(bad)
    wrong = write_results(tmp_path / "wrong")
    (wrong / "spatiotemporal.json").write_text(json.dumps({"cadence_steps_per_min": "fast"}))
    with pytest.raises(InputError, match=r"spatiotemporal.json: cadence_steps_per_min: expected a number"):
        archive.add(wrong)
    with pytest.raises(InputError, match="--tag: must not be empty"):
        archive.add(write_results(tmp_path / "ok"), tags=[" "])
    assert len(archive) == 0


def test_show_unknown_id(archive, three):
    with pytest.raises(TrialNotFoundError, match="no trial with id 99"):
        archive.show(99)
    with pytest.raises(TrialNotFoundError):
        archive.compare(three[0], 99)


def test_remove(archive, three):
    archive.remove(three[1])
    assert [r["id"] for r in archive.list()] == [three[0], three[2]]
    assert [r["id"] for r in archive.list(tags="x")] == [three[2]]


def test_reopen_keeps_trials(tmp_path, archive, three):
    archive.close()
    with Archive(f"sqlite:///{tmp_path / 'archive.sqlite'}", create=False) as again:
        assert [r["id"] for r in again.list()] == three


def test_in_memory_database(tmp_path):
    with Archive("sqlite://") as a:
        a.add(write_results(tmp_path / "m"))
        assert len(a) == 1


def test_corrupt_and_missing_database_files(tmp_path):
    text = tmp_path / "archive.sqlite"
    text.write_text("these are my notes, not a database\n" * 10)
    with pytest.raises(ArchiveDatabaseError, match=f"{text}: .*file is not a database"):
        Archive(text)
    good = tmp_path / "good.sqlite"
    with Archive(good) as a:
        a.add(write_results(tmp_path / "r"))
    truncated = tmp_path / "truncated.sqlite"
    truncated.write_bytes(good.read_bytes()[:3000])
    with pytest.raises(ArchiveDatabaseError, match=f"{truncated}: .*malformed"):
        Archive(truncated)
    with pytest.raises(ArchiveError, match="no archive there yet"):
        Archive(tmp_path / "missing.sqlite", create=False)
    assert not (tmp_path / "missing.sqlite").exists()
    with pytest.raises(ArchiveError, match="folder .*nodir does not exist"):
        Archive(tmp_path / "nodir" / "a.sqlite")
    with pytest.raises(ArchiveError, match="is a folder"):
        Archive(tmp_path)


def test_bad_urls():
    with pytest.raises(ArchiveError, match="unknown database type 'nosuchdb'"):
        Archive("nosuchdb://host/db")
    with pytest.raises(ArchiveError, match="not a database URL"):
        Archive("postgresql://host:notaport/db")


def test_schema_versions(tmp_path):
    path = tmp_path / "a.sqlite"
    Archive(path).close()
    with sqlite3.connect(path) as con:
        assert con.execute("select version from schema_version").fetchall() == [(SCHEMA_VERSION,)]
        con.execute("update schema_version set version = ?", (SCHEMA_VERSION + 1,))
    con.close()
    with pytest.raises(
        ArchiveDatabaseError, match=f"schema version {SCHEMA_VERSION + 1} is newer .* upgrade gaitfit"
    ):
        Archive(path)
    with sqlite3.connect(path) as con:
        con.execute("update schema_version set version = 0")
    con.close()
    with pytest.raises(ArchiveDatabaseError, match="schema version 0 is older than this gaitfit can migrate"):
        Archive(path)


def test_foreign_database_is_refused(tmp_path):
    path = tmp_path / "other.sqlite"
    with sqlite3.connect(path) as con:
        con.execute("create table trials (x integer)")
    con.close()
    with pytest.raises(ArchiveDatabaseError, match="no schema_version: not a gaitfit archive"):
        Archive(path)


def test_default_location(monkeypatch, tmp_path):
    monkeypatch.delenv("GAITFIT_DB", raising=False)
    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path / "xdg"))
    if default_archive_path().is_relative_to(tmp_path):  # Linux
        assert default_archive_path() == tmp_path / "xdg" / "gaitfit" / "archive.sqlite"
        with Archive() as a:  # creates the folder
            assert a.file == default_archive_path() and a.file.exists()
    monkeypatch.setenv("GAITFIT_DB", "sqlite:///elsewhere.sqlite")
    assert default_url() == "sqlite:///elsewhere.sqlite"


def test_non_finite_values_become_null(tmp_path, archive):
    folder = write_results(tmp_path / "nan")
    text = (folder / "spatiotemporal.json").read_text().replace('"step_width_m": 0.1', '"step_width_m": NaN')
    (folder / "spatiotemporal.json").write_text(text)
    t = archive.show(archive.add(folder))
    assert t["step_width_m"] is None and t["spatiotemporal"]["step_width_m"] is None
    assert archive.list(where=["step_width_m>0"]) == []
