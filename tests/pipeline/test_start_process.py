"""The keypoint start's child process: boxes as they come, its result, its logs and its errors."""

from __future__ import annotations

import logging
import os
import threading

import pytest

from gaitfit.errors import InputError
from gaitfit.pipeline.start_process import ReadyStart, StartProcess


def _boxes(f: int) -> list:
    return [(f, f + 1, f + 10, f + 20), None]


def _compute(on_boxes):
    logging.getLogger("gaitfit.test_child").info("fitted %d frames", 5)
    for f in (0, 1, 2, 4):  # frame 3 has no state
        on_boxes(f, _boxes(f))
    return {"x": [1.5, 2.5]}


def test_the_child_sends_every_frames_boxes_then_its_result_and_logs(caplog):
    caplog.set_level(logging.INFO, logger="gaitfit.test_child")
    p = StartProcess(_compute)
    try:
        got: dict[int, list | None] = {}
        threads = [threading.Thread(target=lambda f=f: got.__setitem__(f, p.boxes(f))) for f in (4, 0, 2, 1)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        assert got == {f: _boxes(f) for f in (0, 1, 2, 4)}
        assert p.boxes(3) is None  # none came for it before the result
        assert p.result() == {"x": [1.5, 2.5]}
        assert p.result() == {"x": [1.5, 2.5]}  # asked again: the same
    finally:
        p.close()
    records = [r for r in caplog.records if r.name == "gaitfit.test_child"]
    assert [r.getMessage() for r in records] == ["fitted 5 frames"]
    assert records[0].process != os.getpid()


def _bad_input(on_boxes):
    on_boxes(0, _boxes(0))
    raise InputError("trial/keypoints/cam1: not an OpenPose file")


def test_an_error_in_the_child_is_raised_here_as_the_same_error():
    p = StartProcess(_bad_input)
    try:
        assert p.boxes(0) == _boxes(0)
        with pytest.raises(InputError, match=r"^trial/keypoints/cam1: not an OpenPose file$"):
            p.boxes(1)
        with pytest.raises(InputError, match="not an OpenPose file"):
            p.result()
    finally:
        p.close()


def _dies(on_boxes):
    on_boxes(0, _boxes(0))
    os._exit(7)


def test_a_child_that_dies_is_reported_with_its_exit_code():
    p = StartProcess(_dies)
    try:
        died = r"^the keypoint start: its process ended without a result \(exit code 7\)$"
        with pytest.raises(RuntimeError, match=died):
            p.result()
    finally:
        p.close()


class _Unpicklable(Exception):
    def __reduce__(self):
        raise TypeError("no")


def _unpicklable(on_boxes):
    raise _Unpicklable("odd")


def test_an_error_that_does_not_pickle_still_arrives_with_its_text():
    p = StartProcess(_unpicklable)
    try:
        with pytest.raises(RuntimeError, match=r"the keypoint start failed: _Unpicklable\('odd'\)"):
            p.result()
    finally:
        p.close()


def test_a_ready_start_gives_its_boxes_or_none():
    assert ReadyStart("s", None).boxes(0) is None and not ReadyStart("s", None).tracked
    r = ReadyStart("s", {0: _boxes(0)})
    assert r.tracked and r.boxes(0) == _boxes(0) and r.boxes(1) is None and r.result() == "s"
