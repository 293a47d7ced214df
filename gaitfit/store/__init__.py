"""Results archive (SPEC R11.5): finished analyses in a database (SQLite by default, any SQLAlchemy URL).

See :class:`Archive` and ``docs/archive.md``.
"""

from gaitfit.store.archive import (
    SORT_KEYS,
    Archive,
    Comparison,
    ComparisonRow,
    default_archive_path,
    default_url,
)
from gaitfit.store.errors import ArchiveDatabaseError, ArchiveError, DuplicateTrialError, TrialNotFoundError
from gaitfit.store.folder import ResultsFolder, content_hash, read_results_folder
from gaitfit.store.params import PARAMETER_NAMES, PARAMETERS, Parameter, parse_where
from gaitfit.store.schema import SCHEMA_VERSION

__all__ = [
    "PARAMETERS",
    "PARAMETER_NAMES",
    "SCHEMA_VERSION",
    "SORT_KEYS",
    "Archive",
    "ArchiveDatabaseError",
    "ArchiveError",
    "Comparison",
    "ComparisonRow",
    "DuplicateTrialError",
    "Parameter",
    "ResultsFolder",
    "TrialNotFoundError",
    "content_hash",
    "default_archive_path",
    "default_url",
    "parse_where",
    "read_results_folder",
]
