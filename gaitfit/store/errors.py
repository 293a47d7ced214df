"""Errors of the results archive; all are input errors (exit code 2) with a one-line message."""

from __future__ import annotations

from gaitfit.errors import InputError

__all__ = ["ArchiveDatabaseError", "ArchiveError", "DuplicateTrialError", "TrialNotFoundError"]


class ArchiveError(InputError):
    """A results archive operation failed because of its input (exit code 2)."""


class ArchiveDatabaseError(ArchiveError):
    """The database cannot be opened or read: corrupt file, unreachable server, unknown schema."""


class DuplicateTrialError(ArchiveError):
    """The trial is already in the archive; ``existing_id`` is the id it has there."""

    def __init__(self, message: str, existing_id: int) -> None:
        super().__init__(message)
        self.existing_id = existing_id


class TrialNotFoundError(ArchiveError):
    """No trial with the given id is in the archive."""
