"""Outputs published as one unit: the complete old set or the complete new one, never a mix."""

from __future__ import annotations

import os
import signal

import pytest

from gaitfit.errors import InputError
from gaitfit.io import publish as pub
from gaitfit.io.publish import deferred_signals, publish, staging

OWNED = ("angles.csv", "fit.json", "report.html", "overlays")


def _snapshot(folder) -> dict[str, bytes]:
    return {
        str(p.relative_to(folder)): p.read_bytes()
        for p in sorted(folder.rglob("*"))
        if p.is_file() and not p.relative_to(folder).parts[0].startswith(".gaitfit-")
    }


def _old_run(out) -> None:
    out.mkdir()
    (out / "angles.csv").write_text("old angles")
    (out / "fit.json").write_text("old fit")
    (out / "report.html").write_text("old report")
    (out / "overlays").mkdir()
    (out / "overlays" / "cam0_000099.png").write_bytes(b"old overlay")
    (out / "notes.txt").write_text("the user's own file")


def _new_run(stage) -> None:
    (stage / "angles.csv").write_text("new angles")
    (stage / "fit.json").write_text("new fit")
    (stage / "overlays").mkdir()
    (stage / "overlays" / "cam0_000000.png").write_bytes(b"new overlay")


def test_the_new_set_replaces_the_old_one_whole(tmp_path):
    out = tmp_path / "res"
    _old_run(out)
    with staging(out) as stage:
        assert stage.parent == out and stage.name.startswith(".gaitfit-new-")
        _new_run(stage)
        publish(stage, out, OWNED)
    assert _snapshot(out) == {
        "angles.csv": b"new angles", "fit.json": b"new fit", "notes.txt": b"the user's own file",
        "overlays/cam0_000000.png": b"new overlay",
    }  # fmt: skip
    assert sorted(p.name for p in out.iterdir()) == ["angles.csv", "fit.json", "notes.txt", "overlays"]


@pytest.mark.parametrize("fail_at", [1, 3, 5, 6])
def test_a_move_that_fails_half_way_leaves_the_old_set(tmp_path, monkeypatch, fail_at):
    out = tmp_path / "res"
    _old_run(out)
    before = _snapshot(out)
    calls = {"n": 0}
    real = os.replace

    def flaky(a, b):
        calls["n"] += 1
        if calls["n"] == fail_at:
            raise OSError(28, "No space left on device")
        real(a, b)

    monkeypatch.setattr(pub.os, "replace", flaky)
    with pytest.raises(OSError, match="No space"), staging(out) as stage:
        _new_run(stage)
        publish(stage, out, OWNED)
    monkeypatch.undo()
    assert _snapshot(out) == before
    assert [p.name for p in out.iterdir() if p.name.startswith(".gaitfit-")] == []


def test_an_interrupt_during_the_swap_waits_for_it(tmp_path):
    out = tmp_path / "res"
    _old_run(out)
    real = os.replace
    sent = {"done": False}

    def replace_and_interrupt(a, b):
        real(a, b)
        if not sent["done"]:  # Ctrl-C after the first move
            sent["done"] = True
            signal.raise_signal(signal.SIGINT)

    pub.os.replace = replace_and_interrupt
    try:
        with pytest.raises(KeyboardInterrupt), staging(out) as stage:
            _new_run(stage)
            publish(stage, out, OWNED)
    finally:
        pub.os.replace = real
    # the interrupt came after the swap: the new set is complete
    assert _snapshot(out)["angles.csv"] == b"new angles" and "report.html" not in _snapshot(out)
    assert _snapshot(out)["overlays/cam0_000000.png"] == b"new overlay"


def test_deferred_signals_deliver_after_the_block():
    order = []
    with pytest.raises(KeyboardInterrupt), deferred_signals():
        signal.raise_signal(signal.SIGINT)
        order.append("after the signal, still inside")
    assert order == ["after the signal, still inside"]


def test_a_stray_entry_and_an_unwritable_folder_are_refused(tmp_path):
    out = tmp_path / "res"
    with staging(out) as stage:
        (stage / "mystery.bin").write_bytes(b"")
        with pytest.raises(ValueError, match="mystery.bin"):
            publish(stage, out, OWNED)
    (tmp_path / "file").write_text("")
    with pytest.raises(InputError, match="exists and is not a folder"), staging(tmp_path / "file"):
        pass
    if os.geteuid() != 0:  # root writes anywhere
        locked = tmp_path / "locked"
        locked.mkdir(mode=0o500)
        with pytest.raises(InputError, match="cannot write there"), staging(locked / "res"):
            pass
