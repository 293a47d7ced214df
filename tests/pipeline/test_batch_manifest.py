"""What ``gaitfit batch`` analyses and what it plans for each trial, on tiny fake trial folders.

No cluster and no analysis: a fake trial is a folder with an empty ``trial.toml``, which is all
:func:`read_batch_input` looks at, and the results states tested here are decided before a trial's
files would be read (docs/batch.md).
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

import gaitfit
from gaitfit.errors import InputError
from gaitfit.pipeline import batch
from gaitfit.pipeline.batch import plan_batch, run_batch
from gaitfit.pipeline.batch_manifest import BatchEntry, read_batch_input
from gaitfit.pipeline.batch_task import results_state
from gaitfit.pipeline.options import AnalyzeOptions


def fake_trial(folder: Path) -> Path:
    """A folder :func:`read_batch_input` takes for a trial: an empty ``trial.toml``."""
    folder.mkdir(parents=True)
    (folder / "trial.toml").write_text("")
    return folder


def write_csv(path: Path, text: str) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text, encoding="utf-8")
    return path


def input_error(source: Path, out_dir: Path) -> str:
    with pytest.raises(InputError) as info:
        read_batch_input(source, out_dir)
    return str(info.value)


# -- a folder of trial folders ---------------------------------------------------------------------


def test_folder_lists_its_trial_folders_sorted_with_results_under_dir(tmp_path: Path) -> None:
    trials, out = tmp_path / "trials", tmp_path / "out"
    for name in ("walk_b", "walk_a", "walk_c"):
        fake_trial(trials / name)
    entries = read_batch_input(trials, out)
    assert [e.name for e in entries] == ["walk_a", "walk_b", "walk_c"]
    assert [e.trial for e in entries] == [trials / n for n in ("walk_a", "walk_b", "walk_c")]
    assert [e.out for e in entries] == [out / n for n in ("walk_a", "walk_b", "walk_c")]
    assert all(e.subject is None and e.session is None and e.tags == () for e in entries)


def test_folder_ignores_hidden_folders_folders_without_trial_toml_and_files(tmp_path: Path) -> None:
    trials = tmp_path / "trials"
    fake_trial(trials / "walk01")
    fake_trial(trials / ".hidden")  # e.g. an editor's or a sync tool's folder
    (trials / "notes").mkdir()  # no trial.toml
    (trials / "notes" / "readme.txt").write_text("not a trial")
    (trials / "trial.toml").write_text("")  # a file, not a sub-folder
    (trials / "summary.csv").write_text("trial\n")
    entries = read_batch_input(trials, tmp_path / "out")
    assert [e.name for e in entries] == ["walk01"]


def test_folder_ignores_the_results_folder_inside_it(tmp_path: Path) -> None:
    trials = tmp_path / "trials"
    fake_trial(trials / "walk01")
    out = fake_trial(trials / "results")  # even one that looks like a trial folder
    (out / "walk01").mkdir()
    (out / "walk01" / "angles.csv").write_text("frame\n")
    entries = read_batch_input(trials, out)
    assert [(e.name, e.trial, e.out) for e in entries] == [("walk01", trials / "walk01", out / "walk01")]
    # the same folder named through another path is still the results folder
    entries = read_batch_input(trials, trials / "walk01" / ".." / "results")
    assert [e.name for e in entries] == ["walk01"]


def test_folder_without_trials(tmp_path: Path) -> None:
    trials = tmp_path / "trials"
    (trials / "notes").mkdir(parents=True)
    fake_trial(trials / ".hidden")
    message = input_error(trials, tmp_path / "out")
    assert message == f"{trials}: no trial folders in it (sub-folders with a trial.toml)"


def test_input_that_does_not_exist_or_is_not_a_csv(tmp_path: Path) -> None:
    missing = tmp_path / "nowhere"
    assert input_error(missing, tmp_path / "out") == f"{missing}: not found"
    listing = tmp_path / "trials.txt"
    listing.write_text("trial\nwalk01\n")
    assert input_error(listing, tmp_path / "out") == (
        f"{listing}: expected a folder of trial folders or a .csv manifest"
    )


# -- a CSV manifest --------------------------------------------------------------------------------


def test_manifest_paths_labels_and_tags(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    a = fake_trial(tmp_path / "data" / "s01" / "walk01")
    b = fake_trial(tmp_path / "data" / "s02" / "walk01")
    c = fake_trial(tmp_path / "elsewhere" / "run03")
    manifest = write_csv(
        tmp_path / "data" / "manifest.csv",
        "trial,out,subject,session,tags\n"
        "s01/walk01,s01/walk01,S01,pre,baseline; shod;;\n"  # relative to the CSV's folder
        f"{b},{tmp_path / 'absolute-out'},S02,,\n"  # absolute trial and out
        f"{c},,,post,barefoot\n",  # out defaults to DIR/<trial folder name>
    )
    monkeypatch.chdir(tmp_path / "elsewhere")  # relative paths do not depend on the working folder
    out = Path("results")  # DIR itself relative to the working folder, as on the command line
    entries = read_batch_input(manifest, out)

    first, second, third = entries
    assert first.trial.resolve() == a.resolve()
    assert first.out == out.absolute() / "s01" / "walk01"  # absolute: a remote worker finds it too
    assert first.out.is_absolute() and first.trial.is_absolute()
    assert first.name == "s01/walk01"
    assert (first.subject, first.session, first.tags) == ("S01", "pre", ("baseline", "shod"))

    assert second.trial == b
    assert second.out == tmp_path / "absolute-out"
    assert second.name == str(tmp_path / "absolute-out")
    assert (second.subject, second.session, second.tags) == ("S02", None, ())

    assert third.trial == c
    assert third.out == out.absolute() / "run03"
    assert third.name == "run03"
    assert (third.subject, third.session, third.tags) == (None, "post", ("barefoot",))


def test_manifest_with_only_a_trial_column_in_any_order_with_bom_and_spaces(tmp_path: Path) -> None:
    fake_trial(tmp_path / "walk01")
    fake_trial(tmp_path / "walk02")
    only = tmp_path / "only.csv"
    only.write_text("trial\nwalk01\n\nwalk02\n", encoding="utf-8")
    assert [e.name for e in read_batch_input(only, tmp_path / "out")] == ["walk01", "walk02"]
    # as a spreadsheet saves it: a byte order mark, spaces around the names, columns in any order
    excel = tmp_path / "excel.csv"
    excel.write_text(" tags , trial ,subject\n a;b , walk02 , S7 \n", encoding="utf-8-sig")
    (entry,) = read_batch_input(excel, tmp_path / "out")
    assert (entry.name, entry.trial, entry.subject, entry.tags) == (
        "walk02",
        tmp_path / "walk02",
        "S7",
        ("a", "b"),
    )


def test_manifest_unknown_column(tmp_path: Path) -> None:
    fake_trial(tmp_path / "walk01")
    manifest = write_csv(tmp_path / "m.csv", "trial,subject,speed\nwalk01,S01,1.2\n")
    assert input_error(manifest, tmp_path / "out") == (
        f"{manifest}: unknown column 'speed' (expected trial, out, subject, session, tags)"
    )


def test_manifest_without_trial_column(tmp_path: Path) -> None:
    manifest = write_csv(tmp_path / "m.csv", "subject,out\nS01,walk01\n")
    assert input_error(manifest, tmp_path / "out") == (
        f"{manifest}: no 'trial' column (the columns are subject, out)"
    )


def test_manifest_empty_or_without_rows(tmp_path: Path) -> None:
    empty = write_csv(tmp_path / "empty.csv", "")
    assert input_error(empty, tmp_path / "out") == (
        f"{empty}: empty manifest (expected a header with a 'trial' column)"
    )
    header = write_csv(tmp_path / "header.csv", "trial,subject\n")
    assert input_error(header, tmp_path / "out") == f"{header}: no trials in the manifest"


def test_manifest_row_without_trial_value(tmp_path: Path) -> None:
    fake_trial(tmp_path / "walk01")
    manifest = write_csv(tmp_path / "m.csv", "trial,subject\nwalk01,S01\n  ,S02\n")
    assert input_error(manifest, tmp_path / "out") == (
        f"{manifest}, line 3: no trial folder in the 'trial' column"
    )


def test_manifest_row_with_more_values_than_columns(tmp_path: Path) -> None:
    fake_trial(tmp_path / "walk01")
    manifest = write_csv(tmp_path / "m.csv", "trial,subject\nwalk01,S01,extra\n")
    assert input_error(manifest, tmp_path / "out") == (
        f"{manifest}, line 2: more values than the header has columns"
    )


def test_manifest_trial_folder_not_found(tmp_path: Path) -> None:
    fake_trial(tmp_path / "walk01")
    manifest = write_csv(tmp_path / "lists" / "m.csv", "trial\n../walk01\n../walk99\n")
    message = input_error(manifest, tmp_path / "out")
    assert message == f"{manifest}, line 3: trial folder {manifest.parent / '../walk99'} not found"


def test_manifest_folder_without_trial_toml(tmp_path: Path) -> None:
    (tmp_path / "photos").mkdir()
    manifest = write_csv(tmp_path / "m.csv", "trial\nphotos\n")
    assert input_error(manifest, tmp_path / "out") == (
        f"{manifest}, line 2: {tmp_path / 'photos'} is not a trial folder (no trial.toml)"
    )


def test_manifest_two_trials_with_the_same_results_folder(tmp_path: Path) -> None:
    a = fake_trial(tmp_path / "s01" / "walk01")
    b = fake_trial(tmp_path / "s02" / "walk01")
    out = tmp_path / "out"
    # by default both would write DIR/walk01
    manifest = write_csv(tmp_path / "m.csv", "trial\ns01/walk01\ns02/walk01\n")
    assert input_error(manifest, out) == (
        f"{manifest}: trials {a} and {b} would both write {out / 'walk01'} "
        "(give them different 'out' folders in a manifest)"
    )
    # the same folder spelled differently is still the same folder
    manifest = write_csv(tmp_path / "m2.csv", "trial,out\ns01/walk01,x/walk\ns02/walk01,x/../x/walk\n")
    message = input_error(manifest, out)
    assert message.startswith(f"{manifest}: trials {a} and {b} would both write ")
    # given different folders they are fine
    manifest = write_csv(tmp_path / "m3.csv", "trial,out\ns01/walk01,s01\ns02/walk01,s02\n")
    assert [e.out for e in read_batch_input(manifest, out)] == [out / "s01", out / "s02"]


# -- what a batch plans --------------------------------------------------------------------------


def entry_of(tmp_path: Path, name: str = "walk01") -> BatchEntry:
    trial = fake_trial(tmp_path / "trials" / name)
    return BatchEntry(name, trial, tmp_path / "out" / name)


def test_plan_refuses_keypoint_observations(tmp_path: Path) -> None:
    with pytest.raises(InputError) as info:
        plan_batch([entry_of(tmp_path)], AnalyzeOptions(observations="keypoints"))
    assert str(info.value) == (
        "gaitfit batch: --observations keypoints is gaitfit fit-keypoints, not an analysis"
    )
    (plan,) = plan_batch([entry_of(tmp_path, "walk02")], AnalyzeOptions(observations="contours+keypoints"))
    assert plan.work == "analyze"


def test_plan_refuses_an_init_file_and_per_trial_folders(tmp_path: Path) -> None:
    entry = entry_of(tmp_path)
    init = tmp_path / "start.toml"
    with pytest.raises(InputError) as info:
        plan_batch([entry], AnalyzeOptions(init=init))
    assert str(info.value) == f"gaitfit batch: --init {init}: only auto (a file belongs to one trial)"
    with pytest.raises(InputError, match="--keypoints and --masks are per trial"):
        plan_batch([entry], AnalyzeOptions(keypoints_dir=tmp_path / "kp"))
    with pytest.raises(InputError, match="--keypoints and --masks are per trial"):
        plan_batch([entry], AnalyzeOptions(masks_dir=tmp_path / "masks"))
    # auto (or nothing) is every trial's own start
    for init_ok in (None, "auto"):
        (plan,) = plan_batch([entry], AnalyzeOptions(init=init_ok))
        assert plan.work == "analyze"


def test_results_missing_for_no_folder_an_empty_one_or_foreign_entries(tmp_path: Path) -> None:
    entry = entry_of(tmp_path)
    options = AnalyzeOptions(jobs=1)
    assert results_state(entry, options) == "missing"  # no folder
    entry.out.mkdir(parents=True)
    assert results_state(entry, options) == "missing"  # empty
    (entry.out / "notes.txt").write_text("mine")  # not an entry an analysis writes
    (entry.out / ".gaitfit-new-0123456789ab").mkdir()  # what a killed attempt leaves
    assert results_state(entry, options) == "missing"
    (plan,) = plan_batch([entry], options)
    assert (plan.work, plan.outcome, plan.options.force) == ("analyze", None, False)


def test_results_other_for_a_stray_angles_csv_refused_unless_forced(tmp_path: Path) -> None:
    entry = entry_of(tmp_path)
    entry.out.mkdir(parents=True)
    (entry.out / "angles.csv").write_text("frame,time_s\n0,0.0\n")
    options = AnalyzeOptions(jobs=1)
    assert results_state(entry, options) == "other"

    (plan,) = plan_batch([entry], options)
    assert plan.work == "refuse"
    assert plan.outcome is not None
    assert plan.outcome.status == "failed"
    assert (plan.outcome.exit_code, plan.outcome.attempts) == (2, 0)
    assert plan.outcome.error == (
        f"{entry.out}: results exist from other inputs, options or gaitfit version; --force to replace them"
    )

    (plan,) = plan_batch([entry], options, force=True)
    assert (plan.work, plan.options.force) == ("analyze", True)


def test_results_other_for_complete_results_of_another_version(tmp_path: Path) -> None:
    entry = entry_of(tmp_path)
    entry.out.mkdir(parents=True)
    (entry.out / "angles.csv").write_text("frame,time_s\n0,0.0\n")
    (entry.out / "joints.csv").write_text("frame,time_s\n0,0.0\n")
    fit = {"software_version": gaitfit.__version__ + ".old", "inputs": {"start": "auto"}}
    (entry.out / "fit.json").write_text(json.dumps(fit))
    assert results_state(entry, AnalyzeOptions(jobs=1)) == "other"
    # and without a readable fit.json
    (entry.out / "fit.json").write_text("{not json")
    assert results_state(entry, AnalyzeOptions(jobs=1)) == "other"


def test_batch_with_nothing_to_submit_starts_no_cluster(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A batch of refused trials only writes its summary: no cluster, exit code 1."""
    entry = entry_of(tmp_path)
    entry.out.mkdir(parents=True)
    (entry.out / "angles.csv").write_text("frame\n")

    def no_cluster(*args: object) -> None:
        raise AssertionError("a cluster was started with nothing to run")

    monkeypatch.setattr(batch, "_start_cluster", no_cluster)
    plans = plan_batch([entry], AnalyzeOptions(jobs=1))
    result = run_batch(plans, tmp_path / "out")
    assert result.exit_code == 1
    assert [o.status for o in result.outcomes] == ["failed"]
    doc = json.loads(result.summary_json.read_text())
    assert doc["counts"] == {"done": 0, "reported": 0, "skipped": 0, "failed": 1}
    assert doc["cluster"] == "none"
    (row,) = doc["trials"]
    assert (row["trial"], row["status"], row["exit_code"], row["attempts"]) == ("walk01", "failed", 2, 0)
    assert "--force to replace them" in row["error"]
    lines = result.summary_csv.read_text().splitlines()
    assert lines[0].split(",")[:4] == ["trial", "trial_folder", "results", "status"]
    assert len(lines) == 2
    assert (tmp_path / "out" / "archive.sqlite").is_file()


def test_manifest_line_numbers_count_blank_lines_and_multiline_cells(tmp_path: Path) -> None:
    fake_trial(tmp_path / "walk01")
    manifest = write_csv(tmp_path / "m.csv", 'trial,tags\nwalk01,"a;\nb"\n\nwalk99,x\n')
    assert (
        input_error(manifest, tmp_path / "out")
        == f"{manifest}, line 5: trial folder {tmp_path / 'walk99'} not found"
    )


class _FakeArchive:
    """An archive that already holds an analysis with the same angles and joints, from ``there``."""

    def __init__(self, there: Path) -> None:
        self.there = there

    def add(self, results: Path, **labels: object) -> int:
        from gaitfit.store import DuplicateTrialError

        raise DuplicateTrialError(f"{results}: already archived as trial 7", 7)

    def show(self, trial_id: int) -> dict:
        assert trial_id == 7
        return {"results_path": str(self.there)}


def test_archive_duplicate_of_this_trial_is_quiet_of_another_is_reported(tmp_path: Path) -> None:
    entry = BatchEntry("walk01", tmp_path / "walk01", tmp_path / "out" / "walk01")
    entry.out.mkdir(parents=True)
    assert batch._archive(_FakeArchive(tmp_path / "out" / "walk01"), entry) is None  # a resumed batch
    other = batch._archive(_FakeArchive(tmp_path / "out" / "walk02"), entry)
    assert other == f"{entry.out}: already archived as trial 7"


class _FakeClient:
    """What run_batch asks of a client outside _run_tasks."""

    def scheduler_info(self) -> dict:
        return {"workers": {"w1": {}, "w2": {}}}

    def close(self) -> None:
        self.closed = True


def test_an_interrupted_batch_writes_its_summary_then_is_interrupted(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from gaitfit.pipeline.batch_task import TrialOutcome

    a, b = (BatchEntry(n, tmp_path / n, tmp_path / "out" / n) for n in ("walk01", "walk02"))
    client = _FakeClient()
    monkeypatch.setattr(batch, "_start_cluster", lambda *args: (client, None))

    def one_then_ctrl_c(client, plans, report, archive, progress, out) -> None:  # noqa: ANN001
        out["walk01"] = TrialOutcome(
            "walk01", str(a.trial), str(a.out), "failed", 1.0, error="x", exit_code=1
        )
        raise KeyboardInterrupt

    monkeypatch.setattr(batch, "_run_tasks", one_then_ctrl_c)
    plans = [batch.BatchPlan(e, "analyze", AnalyzeOptions(jobs=1)) for e in (a, b)]
    with pytest.raises(KeyboardInterrupt):
        run_batch(plans, tmp_path / "out")
    assert client.closed
    rows = json.loads((tmp_path / "out" / "batch.json").read_text())["trials"]
    assert [(r["trial"], r["exit_code"]) for r in rows] == [("walk01", 1), ("walk02", 130)]
    assert rows[1]["error"] == "interrupted before it finished (a re-run analyses it)"
    assert len((tmp_path / "out" / "batch.csv").read_text().splitlines()) == 3


def test_the_closing_line_counts_reported_trials_as_up_to_date(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from gaitfit.cli_batch import _print_table
    from gaitfit.pipeline.batch_task import TrialOutcome

    def outcome(name: str, status: str) -> TrialOutcome:
        return TrialOutcome(name, str(tmp_path / name), str(tmp_path / "out" / name), status, 1.0)

    outcomes = [outcome("walk01", "reported"), outcome("walk02", "skipped"), outcome("walk03", "done")]
    _print_table(batch.BatchResult(outcomes, 3.0, tmp_path / "batch.json", tmp_path / "batch.csv"))
    lines = capsys.readouterr().out.splitlines()
    assert "0 analysed" not in lines[-2]
    assert lines[-2] == "1 analysed, 2 up to date, 1 of them with their report written now, 0 failed"
    _print_table(batch.BatchResult(outcomes[:1], 3.0, tmp_path / "batch.json", tmp_path / "batch.csv"))
    assert capsys.readouterr().out.splitlines()[-2] == (
        "0 analysed, 1 up to date, 1 of them with their report written now, 0 failed"
    )
