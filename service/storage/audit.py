"""The audit log: one row per write, opened as it arrives and closed with its answer."""

from __future__ import annotations

import secrets
from datetime import timedelta

from sqlalchemy import delete, func, select, update
from sqlalchemy.orm import Session

from service.storage.models import AuditEntry, utcnow
from service.storage.users import API_TOKEN_ACTOR, user_by_key


def open_write(
    session: Session,
    *,
    actor: str | None,
    method: str,
    path: str,
    address: str | None,
    retention: tuple[int | None, float | None] = (None, None),
) -> int:
    """The audit row of a write as it arrives, before any handler, so rows are in request
    order; its answer is filled in by `close_write` (0 until then: never answered). Rows
    past the retention (the newest N, the last D days) go as new ones come."""
    entry = AuditEntry(actor=actor, method=method, path=path, status_code=0, address=address)
    session.add(entry)
    session.flush()
    max_rows, max_days = retention
    if max_rows is not None:
        session.execute(delete(AuditEntry).where(AuditEntry.id <= entry.id - max_rows))
    if max_days is not None:
        cutoff = utcnow() - timedelta(days=max_days)
        session.execute(delete(AuditEntry).where(AuditEntry.at < cutoff))
    session.commit()
    return entry.id


def close_write(session: Session, entry_id: int, status_code: int) -> None:
    session.execute(
        update(AuditEntry).where(AuditEntry.id == entry_id).values(status_code=status_code)
    )
    session.commit()


def actor_of(session: Session, key: str, api_token: str | None) -> str | None:
    """The name a valid key acts as (the audit log's actor); None for any other."""
    if api_token is not None and secrets.compare_digest(key.encode(), api_token.encode()):
        return API_TOKEN_ACTOR
    user = user_by_key(session, key)
    return None if user is None else user.name


def page_of_audit(
    session: Session, actor: str | None, limit: int, offset: int
) -> tuple[int, list[AuditEntry]]:
    """(how many, one page newest first) of the audit log, one actor's where given."""
    conditions = [] if actor is None else [AuditEntry.actor == actor]
    total = session.scalar(select(func.count()).select_from(AuditEntry).where(*conditions)) or 0
    entries = session.scalars(
        select(AuditEntry)
        .where(*conditions)
        .order_by(AuditEntry.id.desc())
        .limit(limit)
        .offset(offset)
    )
    return total, list(entries)
