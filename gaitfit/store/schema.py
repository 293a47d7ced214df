"""Tables of the results archive (SQLAlchemy 2.0 ORM) and their schema version.

``trials``
    one row per archived analysis: who and when (subject, session, added_at), where it came from
    (results_path, trial_name, software_version), the content hash that recognises the same
    analysis again, every parameter of :data:`gaitfit.store.params.PARAMETERS` as a real column,
    and the full JSON documents (``spatiotemporal``, ``scores``, ``fit``) for ``show``.
``trial_tags``
    (trial_id, tag): any number of free-text tags per trial.
``schema_version``
    one row with the version number of these tables (:data:`SCHEMA_VERSION`). A database with a
    higher number was written by a newer gaitfit and is refused; a lower one is migrated by
    :data:`MIGRATIONS` where a migration exists, else refused.
"""

from __future__ import annotations

from collections.abc import Callable
from datetime import datetime
from typing import Any

from sqlalchemy import JSON, Connection, DateTime, Double, ForeignKey, Integer, String, Text
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column, relationship

__all__ = ["MIGRATIONS", "SCHEMA_VERSION", "Base", "SchemaVersion", "Trial", "TrialTag"]

#: Version of the tables defined here; raise it with every change and add a migration.
SCHEMA_VERSION = 1

#: ``MIGRATIONS[v]`` upgrades a database from schema version ``v`` to ``v + 1`` in one transaction.
MIGRATIONS: dict[int, Callable[[Connection], None]] = {}


class Base(DeclarativeBase):
    """Declarative base of the archive's tables."""


class SchemaVersion(Base):
    """The single row holding the schema version of the database."""

    __tablename__ = "schema_version"

    version: Mapped[int] = mapped_column(Integer, primary_key=True)


class TrialTag(Base):
    """One tag of one trial."""

    __tablename__ = "trial_tags"

    trial_id: Mapped[int] = mapped_column(ForeignKey("trials.id", ondelete="CASCADE"), primary_key=True)
    tag: Mapped[str] = mapped_column(String(128), primary_key=True, index=True)

    trial: Mapped[Trial] = relationship(back_populates="tags")


class Trial(Base):
    """One archived analysis (a results folder, DESIGN §5)."""

    __tablename__ = "trials"

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    subject: Mapped[str | None] = mapped_column(String(128), index=True)
    session: Mapped[str | None] = mapped_column(String(128), index=True)
    added_at: Mapped[datetime] = mapped_column(DateTime)  # UTC, stored without a zone
    results_path: Mapped[str] = mapped_column(Text)
    trial_name: Mapped[str] = mapped_column(String(255))
    software_version: Mapped[str | None] = mapped_column(String(64))
    content_hash: Mapped[str] = mapped_column(String(64), unique=True)

    # Parameters (gaitfit.store.params.PARAMETERS): one real column each, for filters and sorting.
    cadence_steps_per_min: Mapped[float | None] = mapped_column(Double)
    speed_m_s: Mapped[float | None] = mapped_column(Double)
    stride_length_m: Mapped[float | None] = mapped_column(Double)
    step_length_l_m: Mapped[float | None] = mapped_column(Double)
    step_length_r_m: Mapped[float | None] = mapped_column(Double)
    step_width_m: Mapped[float | None] = mapped_column(Double)
    stance_pct: Mapped[float | None] = mapped_column(Double)
    swing_pct: Mapped[float | None] = mapped_column(Double)
    double_support_l_pct: Mapped[float | None] = mapped_column(Double)
    double_support_r_pct: Mapped[float | None] = mapped_column(Double)
    stance_l_pct: Mapped[float | None] = mapped_column(Double)
    stance_r_pct: Mapped[float | None] = mapped_column(Double)
    swing_l_pct: Mapped[float | None] = mapped_column(Double)
    swing_r_pct: Mapped[float | None] = mapped_column(Double)
    stride_length_l_m: Mapped[float | None] = mapped_column(Double)
    stride_length_r_m: Mapped[float | None] = mapped_column(Double)
    stride_time_l_s: Mapped[float | None] = mapped_column(Double)
    stride_time_r_s: Mapped[float | None] = mapped_column(Double)
    n_strides_l: Mapped[int | None] = mapped_column(Integer)
    n_strides_r: Mapped[int | None] = mapped_column(Integer)
    gps_deg: Mapped[float | None] = mapped_column(Double)
    gps_l_deg: Mapped[float | None] = mapped_column(Double)
    gps_r_deg: Mapped[float | None] = mapped_column(Double)
    fps: Mapped[float | None] = mapped_column(Double)
    n_frames: Mapped[int | None] = mapped_column(Integer)
    n_frames_fitted: Mapped[int | None] = mapped_column(Integer)
    sigma0: Mapped[float | None] = mapped_column(Double)
    residual_rms_px: Mapped[float | None] = mapped_column(Double)
    stride_period_s: Mapped[float | None] = mapped_column(Double)

    # The full documents, for ``show``.
    spatiotemporal: Mapped[dict[str, Any]] = mapped_column(JSON)
    scores: Mapped[dict[str, Any] | None] = mapped_column(JSON)
    fit: Mapped[dict[str, Any]] = mapped_column(JSON)

    tags: Mapped[list[TrialTag]] = relationship(
        back_populates="trial", cascade="all, delete-orphan", order_by=TrialTag.tag, lazy="selectin"
    )
