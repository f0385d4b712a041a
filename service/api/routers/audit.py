"""/audit: every write request, allowed or refused, newest first; admins only."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query

from service.api.deps import Admin, SessionDep
from service.api.schemas import AuditEntryOut, AuditPage, error_responses
from service.storage.audit import page_of_audit

router = APIRouter(prefix="/audit", tags=["audit"], responses=error_responses(400, 401, 403, 429))


@router.get("", response_model=AuditPage)
def read_audit_log(
    session: SessionDep,
    caller: Admin,
    actor: Annotated[str | None, Query(max_length=64, description="one user's writes")] = None,
    limit: Annotated[int, Query(ge=1, le=500)] = 50,
    offset: Annotated[int, Query(ge=0, le=2**62)] = 0,
) -> AuditPage:
    total, entries = page_of_audit(session, actor, limit, offset)
    items = [AuditEntryOut.model_validate(e) for e in entries]
    return AuditPage(items=items, total=total, limit=limit, offset=offset)
