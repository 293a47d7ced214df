"""Outputs published as one unit: a results folder or a trial folder is never half old, half new.

A run writes its complete output into a staging folder inside the destination
(:func:`staging`), and :func:`publish` then swaps it in: the entries gaitfit owns in the
destination (files and folders such as ``overlays/``) are moved into a backup folder, the new
entries are moved in, and the backup is deleted. Every move is an :func:`os.replace` within one
file system. If a move fails, what was moved is moved back; SIGINT and SIGTERM arriving during the
swap are held until it is done. So after a failure or an interrupt the destination holds either
the complete earlier set or the complete new one, and entries gaitfit does not own are left alone.
(A power cut or SIGKILL during the swap, a few milliseconds, can leave ``.gaitfit-old-*`` beside a
partial set; the earlier entries are then in that folder.)
"""

from __future__ import annotations

import contextlib
import os
import secrets
import shutil
import signal
import threading
from collections.abc import Iterable, Iterator
from pathlib import Path
from types import FrameType

from gaitfit.errors import InputError

__all__ = ["deferred_signals", "existing_outputs", "publish", "staging"]

_PREFIX_NEW, _PREFIX_OLD = ".gaitfit-new-", ".gaitfit-old-"


def existing_outputs(folder: Path, owned: Iterable[str]) -> list[str]:
    """The entries of ``owned`` that exist in ``folder`` (files, folders or links)."""
    return [name for name in owned if os.path.lexists(folder / name)]


@contextlib.contextmanager
def staging(dest: str | os.PathLike[str]) -> Iterator[Path]:
    """A new, empty staging folder inside ``dest`` (created with its parents); removed on exit.

    Raises
    ------
    InputError
        ``dest`` exists and is not a folder, or cannot be created or written to.
    """
    folder = Path(dest)
    if folder.exists() and not folder.is_dir():
        raise InputError(f"{folder}: exists and is not a folder")
    try:
        folder.mkdir(parents=True, exist_ok=True)
        stage = folder / f"{_PREFIX_NEW}{secrets.token_hex(6)}"
        stage.mkdir()
    except OSError as exc:
        raise InputError(f"{folder}: cannot write there ({exc.strerror or exc})") from None
    try:
        yield stage
    finally:
        shutil.rmtree(stage, ignore_errors=True)


@contextlib.contextmanager
def deferred_signals(signums: tuple[int, ...] = (signal.SIGINT, signal.SIGTERM)) -> Iterator[None]:
    """Hold SIGINT/SIGTERM until the block is done, then deliver the first one that came.

    Only in the main thread (where Python runs signal handlers); elsewhere a no-op.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    received: list[int] = []

    def hold(signum: int, frame: FrameType | None) -> None:
        received.append(signum)

    previous = {s: signal.signal(s, hold) for s in signums}
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
        if received:
            signal.raise_signal(received[0])


def publish(staged: Path, dest: Path, owned: Iterable[str]) -> None:
    """Swap the entries of ``staged`` into ``dest`` as one unit, replacing gaitfit's earlier ones.

    Parameters
    ----------
    staged : Path
        A folder inside ``dest`` (:func:`staging`) holding the complete new set.
    dest : Path
        The destination folder.
    owned : iterable of str
        Every entry name gaitfit writes or removes in ``dest``: the earlier ones go, whether or not
        the new set has them (a folder never mixes two runs). Each entry of ``staged`` must be one.

    Raises
    ------
    ValueError
        ``staged`` holds an entry not in ``owned``.
    OSError
        A move failed; ``dest`` then holds its earlier entries again.
    """
    owned = tuple(dict.fromkeys(owned))
    new = sorted(p.name for p in staged.iterdir())
    stray = [n for n in new if n not in owned]
    if stray:
        raise ValueError(f"staged entry {stray[0]!r} is not one of the outputs {owned}")
    with deferred_signals():
        backup = dest / f"{_PREFIX_OLD}{secrets.token_hex(6)}"
        backup.mkdir()
        moved_old: list[str] = []
        moved_new: list[str] = []
        try:
            for name in existing_outputs(dest, owned):
                os.replace(dest / name, backup / name)
                moved_old.append(name)
            for name in new:
                os.replace(staged / name, dest / name)
                moved_new.append(name)
        except BaseException:
            for name in reversed(moved_new):
                with contextlib.suppress(OSError):
                    os.replace(dest / name, staged / name)
            for name in reversed(moved_old):
                with contextlib.suppress(OSError):
                    os.replace(backup / name, dest / name)
            with contextlib.suppress(OSError):
                backup.rmdir()
            raise
        shutil.rmtree(backup, ignore_errors=True)
