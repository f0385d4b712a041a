"""An experiment's place in the queue: its status and its priority.

Kept apart from the tables (no SQLAlchemy here) so that the command line's REST commands can
read a status without loading the database layer.
"""

from __future__ import annotations

from enum import StrEnum


class Status(StrEnum):
    """An experiment's state: queued -> running -> succeeded | failed | cancelled.

    A running experiment goes back to queued when its pool releases it (shutdown) or its
    lease lapses; from a final state it never moves again.
    """

    QUEUED = "queued"
    RUNNING = "running"
    SUCCEEDED = "succeeded"
    FAILED = "failed"
    CANCELLED = "cancelled"

    @property
    def is_final(self) -> bool:
        return self in FINAL_STATUSES


FINAL_STATUSES = frozenset({Status.SUCCEEDED, Status.FAILED, Status.CANCELLED})

PRIORITY_RANGE = (-1000, 1000)
PRIORITY_HELP = "the queue runs higher first, equal ones in submission order"
