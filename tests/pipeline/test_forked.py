"""A computation in a forked child: its result, the items it emits on the way, a None result."""

from __future__ import annotations

import os

import pytest

from gaitfit.errors import MeasurementError
from gaitfit.pipeline.forked import Computed, ForkedCall, run_here_or_forked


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
