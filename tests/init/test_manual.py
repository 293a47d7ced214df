"""Heel strikes marked by the user (ch. 9.4.1, R9.5 c): the TOML file and the phase it gives."""

from __future__ import annotations

import numpy as np
import pytest

from gaitfit.errors import InputError
from gaitfit.init.manual import manual_phase, read_heel_strikes


def write(tmp_path, text: str):
    p = tmp_path / "hs.toml"
    p.write_text(text, encoding="utf-8")
    return p


def test_phase_is_integer_at_right_and_half_at_left_heel_strikes(tmp_path):
    p = write(tmp_path, "[phase]\nright_heel_strikes = [10, 37.5]\nleft_heel_strikes = [24]\n")
    th = manual_phase(p, 60, 25.0)
    t = np.arange(60.0)
    assert np.interp(10, t, th) == pytest.approx(0.0) and np.interp(24, t, th) == pytest.approx(0.5)
    assert th[37] == pytest.approx(0.5 + 0.5 * 13 / 13.5)  # the sub-frame mark at 37.5
    # linear between the marks, and on at the marks' mean rate beyond them
    assert th[17] == pytest.approx(0.5 * 7 / 14)
    rate = 1.0 / 27.5
    assert th[0] == pytest.approx(-10 * rate) and th[59] == pytest.approx(1.0 + (59 - 37.5) * rate)
    assert np.all(np.diff(th) > 0)


def test_left_first_and_a_missed_mark(tmp_path):
    # left, right, then a right again (the left between not marked): that is a whole stride
    p = write(tmp_path, "[phase]\nleft_heel_strikes = [5]\nright_heel_strikes = [18, 45]\n")
    th = manual_phase(p, 50, 25.0)
    assert th[5] == pytest.approx(0.5) and th[18] == pytest.approx(1.0) and th[45] == pytest.approx(2.0)


def test_one_mark_needs_the_stride_time(tmp_path):
    p = write(tmp_path, "[phase]\nright_heel_strikes = [12]\nstride_s = 1.2\n")
    th = manual_phase(p, 40, 25.0)
    assert th[12] == pytest.approx(0.0) and th[42 - 12] == pytest.approx(18 / 30)
    p = write(tmp_path, "[phase]\nright_heel_strikes = [12]\n")
    with pytest.raises(InputError, match="one heel strike marked; mark another or give"):
        manual_phase(p, 40, 25.0)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[phase\n", "not valid TOML"),
        ("[other]\nx = 1\n", r"no \[phase\] table"),
        ("[phase]\n", "marks no heel strike"),
        ("[phase]\nright_heel_strikes = [1, 'a']\n", "right_heel_strikes must be a list of frame numbers"),
        ("[phase]\nright_heel_strikes = 3\n", "must be a list"),
        ("[phase]\nright_heel_strikes = [3]\nstride_s = -1\n", "stride_s must be a stride time > 0"),
        ("[phase]\nright_heel_strikes = [3]\nstride = 1\n", "unknown key 'stride'"),
    ],
)
def test_bad_files_name_the_file_and_the_problem(tmp_path, text, message):
    p = write(tmp_path, text)
    with pytest.raises(InputError, match=message) as err:
        read_heel_strikes(p)
    assert str(p) in str(err.value)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[phase]\nright_heel_strikes = [3, 70]\n", "frame 70 is outside the frames 0–59"),
        ("[phase]\nright_heel_strikes = [3, 30]\nleft_heel_strikes = [30]\n", "two heel strikes on frame 30"),
        ("[phase]\nright_heel_strikes = [3, 6]\n", "imply a stride of 0.12 s"),
    ],
)
def test_marks_that_cannot_be_a_walk(tmp_path, text, message):
    with pytest.raises(InputError, match=message):
        manual_phase(write(tmp_path, text), 60, 25.0)


def test_a_missing_file(tmp_path):
    with pytest.raises(InputError, match="cannot read"):
        read_heel_strikes(tmp_path / "nowhere.toml")
