"""Reading a C3D file with ezc3d in a child process, so that no file can crash gaitfit.

ezc3d is a C++ library; some damaged files (one changed byte in a parameter block is enough: 5 of
200 mutated files tried) make it read out of bounds and the process dies with SIGSEGV — exit 139,
nothing printed. So the file is read in a forked child that sends back the header, parameters and
data as plain Python objects; if the child dies, the file is reported as unreadable (one line
naming it, exit 2) and gaitfit goes on. What it costs, measured: 30 ms instead of 2 ms for a small
file (the fork of a process that has numpy and friends loaded), 0.34 s instead of 0.24 s for the
12-s, 1206-frame treadmill recording of the shared data (the arrays travel pickled).

Other damaged files make ezc3d loop for ever in its parameter reader (found by bench/bench_fuzz.py)
or ask for more memory than the machine has. The child therefore gets a time limit
(:data:`TIMEOUT_S` plus :data:`TIMEOUT_S_PER_MB` per megabyte of file; the treadmill file needs a
third of a second) and an address-space limit (:data:`MEMORY_LIMIT_BYTES` above what it starts
with), and is killed beyond them: the file is reported as unreadable.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Literal

import numpy as np

from gaitfit.errors import InputError

__all__ = ["load_c3d"]

#: Seconds the reader may take for any file, and in addition per megabyte of it.
TIMEOUT_S, TIMEOUT_S_PER_MB = 20.0, 5.0
#: Bytes of address space the reading child may take beyond what it has when it starts.
MEMORY_LIMIT_BYTES = 4 << 30


def _plain(obj: Any) -> Any:  # noqa: ANN401 - any value ezc3d returns
    """ezc3d's mappings and sequences as dicts, lists and numpy arrays (they pickle)."""
    if isinstance(obj, Mapping):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, np.ndarray):
        return np.array(obj)
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    if obj is None or isinstance(obj, (bool, int, float, str, bytes, np.generic)):
        return obj
    return str(obj)


def _limit_memory(extra: int) -> None:
    """Cap this process's address space at its present size plus ``extra`` bytes (Linux)."""
    try:
        import resource

        with open("/proc/self/statm") as fh:
            size = int(fh.read().split()[0]) * os.sysconf("SC_PAGE_SIZE")
        resource.setrlimit(resource.RLIMIT_AS, (size + extra, resource.getrlimit(resource.RLIMIT_AS)[1]))
    except (OSError, ValueError, ImportError):  # no /proc, or a hard limit already lower: read as is
        pass


def _child(path: str, conn: Any) -> None:  # noqa: ANN401 - a multiprocessing connection
    try:
        _limit_memory(MEMORY_LIMIT_BYTES)
        import ezc3d

        c = ezc3d.c3d(path)
        conn.send((True, {key: _plain(c[key]) for key in ("header", "parameters", "data")}))
    except BaseException as exc:  # noqa: BLE001 - whatever ezc3d raises is the file's problem
        conn.send((False, " ".join(str(exc).split()) or type(exc).__name__))
    finally:
        conn.close()


def load_c3d(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Header, parameters and data of a C3D file as ezc3d reads them, as plain dicts and arrays.

    Parameters
    ----------
    path : str or os.PathLike
        The ``.c3d`` file.

    Returns
    -------
    dict
        ``header``, ``parameters`` (group → parameter → ``value`` …) and ``data`` (``points``
        (4, M, F), ``analogs`` …), with the keys and values of ``ezc3d.c3d``.

    Raises
    ------
    InputError
        The file is missing, ezc3d rejects it, or reading it killed the reader (a signal).
    """
    p = Path(path)
    if not p.is_file():
        raise InputError(f"{p}: no such file")
    ctx = multiprocessing.get_context("fork")
    receive, send = ctx.Pipe(duplex=False)
    child = ctx.Process(target=_child, args=(str(p), send), daemon=True)
    child.start()
    send.close()
    timeout = TIMEOUT_S + TIMEOUT_S_PER_MB * p.stat().st_size / 1e6
    try:
        if not receive.poll(timeout):
            child.kill()
            raise InputError(f"{p}: not a readable c3d file (the C3D reader was still at it after "
                             f"{timeout:.0f} s; a damaged parameter section?)")  # fmt: skip
        ok, payload = receive.recv()
    except EOFError:  # the child died before it could answer
        ok, payload = None, None
    finally:
        receive.close()
        child.join()
    if ok is None:
        code = child.exitcode or 0
        how = f"signal {signal.Signals(-code).name}" if code < 0 else f"exit code {code}"
        raise InputError(f"{p}: not a readable c3d file (the C3D reader died on it: {how})")
    if not ok:
        raise InputError(f"{p}: not a readable c3d file ({payload})")
    declared = _declared_frames(p)
    points = np.asarray(payload.get("data", {}).get("points", np.zeros((4, 0, 0))))
    read = points.shape[-1] if points.ndim == 3 else 0
    if declared is not None and read < declared:  # ezc3d reads what is there without a word
        raise InputError(f"{p}: holds {read} of the {declared} frames its header declares (cut short?)")
    return payload


def _declared_frames(path: Path) -> int | None:
    """Frames the C3D header declares (last − first + 1), or None when the header cannot say."""
    with path.open("rb") as fh:
        head = fh.read(512)
        if len(head) < 10 or head[1] != 0x50 or head[0] < 2:
            return None
        fh.seek((head[0] - 1) * 512 + 3)
        processor = fh.read(1)
    # 86: MIPS; 84 Intel and 85 DEC: little
    order: Literal["big", "little"] = "big" if processor == b"\x56" else "little"
    first = int.from_bytes(head[6:8], order)
    last = int.from_bytes(head[8:10], order)
    if first < 1 or last < first or last >= 65535:  # 16-bit fields: long trials use TRIAL:*_FIELD
        return None
    return last - first + 1
