"""Reading a JSON file gaitfit did not necessarily write: every way it can be bad is one InputError.

Python's :func:`json.loads` raises more than ``JSONDecodeError`` on hostile input: ``ValueError``
for an integer of more than 4 300 digits, ``RecursionError`` for arrays nested some thousand deep.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from gaitfit.errors import InputError

__all__ = ["read_json"]


def read_json(
    path: str | os.PathLike[str], *, nonfinite_as_none: bool = False, error: type[InputError] = InputError
) -> Any:  # noqa: ANN401 - whatever the file holds
    """The parsed content of a JSON file; an ``error`` naming the file when it cannot be.

    Parameters
    ----------
    path : str or os.PathLike
    nonfinite_as_none : bool
        Read ``NaN``/``Infinity`` (not JSON, but Python writes them) as None.
    error : type
        The InputError subclass to raise.

    Raises
    ------
    InputError
        (or ``error``) The file cannot be read, is not UTF-8, not JSON, or nests or counts beyond
        what can be parsed.
    """
    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise error(f"{p}: cannot read ({exc.strerror or exc})") from None
    kwargs: dict[str, Any] = {"parse_constant": lambda _: None} if nonfinite_as_none else {}
    try:
        return json.loads(data.decode("utf-8"), **kwargs)
    except UnicodeDecodeError as exc:
        raise error(f"{p}: not valid JSON (not UTF-8 text: {exc.reason})") from None
    except json.JSONDecodeError as exc:
        raise error(f"{p}: not valid JSON ({exc.msg}, line {exc.lineno} column {exc.colno})") from None
    except RecursionError:
        raise error(f"{p}: not valid JSON here (nested too deep)") from None
    except ValueError as exc:
        if "integer string conversion" in str(exc):  # Python's limit of 4 300 digits
            raise error(f"{p}: not valid JSON here (a number with more than 4300 digits)") from None
        raise error(f"{p}: not valid JSON here ({' '.join(str(exc).split())[:120]})") from None
