"""A computation in a forked child: its result, the items it emits on the way, a None result."""

from __future__ import annotations

import copyreg
import multiprocessing
import os

import pytest

from gaitfit.errors import MeasurementError
from gaitfit.pipeline.forked import Computed, ForkedCall, run_here_or_forked, run_in_processes


def _work(emit):
    for i in range(3):
        emit(("step", i))
    return {"pid": os.getpid(), "value": [0.5, 1.5]}


def test_the_child_computes_and_its_items_arrive_in_order():
    items: list = []
    call = ForkedCall(_work, "the test", items.append)
    try:
        out = call.result()
    finally:
        call.close()
    assert out["value"] == [0.5, 1.5] and out["pid"] != os.getpid()
    assert items == [("step", 0), ("step", 1), ("step", 2)]


def test_a_none_result_is_a_result():
    call = ForkedCall(lambda emit: None, "the test")
    try:
        assert call.result() is None
        assert call.result() is None
    finally:
        call.close()


@pytest.mark.parametrize("fork", [False, True])
def test_here_or_forked_give_the_same(fork):
    job = run_here_or_forked(lambda emit: sorted({3, 1, 2}), "the test", fork)
    try:
        assert job.result() == [1, 2, 3]
    finally:
        job.close()
    assert isinstance(job, ForkedCall) == fork and isinstance(job, Computed) != fork


def _fails(emit):
    raise MeasurementError("trial: no frame could be fitted")


def test_the_childs_error_is_raised_here_as_here():
    job = run_here_or_forked(_fails, "the test", True)
    with pytest.raises(MeasurementError, match="^trial: no frame could be fitted$"):
        job.result()
    job.close()
    with pytest.raises(MeasurementError):  # here, the same error at once
        run_here_or_forked(_fails, "the test", False)


class _TwoArgError(Exception):
    """Pickles, but does not unpickle (its __init__ takes two arguments, its args hold one)."""

    def __init__(self, path, why):
        super().__init__(f"{path}: {why}")


def _odd_error(emit):
    raise _TwoArgError("trial", "bad")


def test_an_error_that_does_not_come_back_arrives_as_its_text(monkeypatch):
    # dask.distributed, imported by other tests in this process, registers every exception class
    # with tblib's pickling, which brings this one back whole: not the case this test is about
    monkeypatch.delitem(copyreg.dispatch_table, _TwoArgError, raising=False)
    job = run_here_or_forked(_odd_error, "the test", True)
    try:
        with pytest.raises(RuntimeError, match=r"^the test failed: _TwoArgError\('trial: bad'\)$"):
            job.result()
    finally:
        job.close()


def _logs_badly(emit):
    import logging

    log = logging.getLogger("gaitfit.test_forked")
    log.warning("%d frames", "x")  # a bad format: reported by the handler, the work goes on
    try:
        raise ZeroDivisionError("division by zero")
    except ZeroDivisionError:
        log.exception("failed here")
    return "done"


def test_a_bad_log_record_in_the_child_does_not_stop_it_and_tracebacks_arrive(caplog):
    import logging

    caplog.set_level(logging.WARNING, logger="gaitfit.test_forked")
    job = run_here_or_forked(_logs_badly, "the test", True)
    try:
        assert job.result() == "done"
    finally:
        job.close()
    failed = [r for r in caplog.records if r.getMessage() == "failed here"]
    assert len(failed) == 1 and "ZeroDivisionError: division by zero" in (failed[0].exc_text or "")


def _task(i: int, ticks: int):
    def task(tick):
        for _ in range(ticks):
            tick()
        return (i, os.getpid())

    return task


@pytest.mark.parametrize("jobs", [1, 2, 3, 8])
def test_run_in_processes_keeps_the_order_and_counts_every_tick(jobs):
    ticks: list[None] = []
    out = run_in_processes([_task(i, i + 1) for i in range(5)], lambda: ticks.append(None), jobs, "the test")
    assert [i for i, _ in out] == list(range(5))
    assert len(ticks) == 1 + 2 + 3 + 4 + 5
    pids = {pid for _, pid in out}
    assert len(pids) == min(jobs, 5) and out[-1][1] == os.getpid()  # the last run is computed here


def test_run_in_processes_raises_a_childs_error_and_stops_the_others():
    def bad(tick):
        raise MeasurementError("frame 3: no fit")

    with pytest.raises(MeasurementError, match="frame 3: no fit"):
        run_in_processes([bad, _task(1, 0), _task(2, 0)], None, 3, "the test")
    assert not multiprocessing.active_children()  # every child joined, none left running
