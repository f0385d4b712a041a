"""An experiment's learner state and kept policies: stored as .npz blobs (no pickle), read
back to resume it and to serve a policy."""

from __future__ import annotations

import io
from typing import Any

import numpy as np
from sqlalchemy import delete, select
from sqlalchemy.orm import Session

from core.run.metrics import EpochMetrics
from service.storage.models import Checkpoint, MetricRow, PolicySnapshot


def keeps_policy(metrics: EpochMetrics) -> bool:
    """An epoch whose policy is kept: one that was meta-tested (its score is known)."""
    return metrics.test_success is not None or metrics.final_test_success is not None


def policy_at(session: Session, experiment_id: int, epoch: int | None) -> tuple[int, Any] | None:
    """(epoch, theta) of the latest checkpoint, or of `epoch` if its policy was kept."""
    checkpoint = session.get(Checkpoint, experiment_id)
    if checkpoint is not None and epoch in (None, checkpoint.epoch):
        return checkpoint.epoch, decode_state(checkpoint.state)["theta"]
    if epoch is None:
        return None
    snapshot = session.get(PolicySnapshot, (experiment_id, epoch))
    return None if snapshot is None else (epoch, decode_state(snapshot.theta))


def kept_policy_epochs(session: Session, experiment_id: int) -> list[int]:
    epochs = session.scalars(
        select(PolicySnapshot.epoch).where(PolicySnapshot.experiment_id == experiment_id)
    ).all()
    checkpoint = session.get(Checkpoint, experiment_id)
    return sorted(set(epochs) | ({checkpoint.epoch} if checkpoint else set()))


def resume_point(session: Session, experiment_id: int) -> tuple[dict[str, Any] | None, int]:
    """The last checkpoint and the next epoch; rows after it are deleted (they will be re-run)."""
    checkpoint = session.get(Checkpoint, experiment_id)
    last = -1 if checkpoint is None else checkpoint.epoch
    for table in (MetricRow, PolicySnapshot):
        columns = table.__table__.c
        session.execute(
            delete(table).where(columns.experiment_id == experiment_id, columns.epoch > last)
        )
    session.commit()
    return (None if checkpoint is None else decode_state(checkpoint.state)), last + 1


def encode_state(state: dict[str, Any]) -> bytes:
    """The learner state as an .npz (no pickle): nested dicts become '/'-joined keys."""
    flat: dict[str, np.ndarray] = {}

    def walk(prefix: str, value: Any) -> None:
        if isinstance(value, dict):
            for k, v in value.items():
                walk(f"{prefix}{k}/", v)
        elif value is not None:
            flat[prefix.rstrip("/")] = np.asarray(value)

    walk("", state)
    buffer = io.BytesIO()
    np.savez(buffer, allow_pickle=False, **flat)
    return buffer.getvalue()


def decode_state(blob: bytes) -> dict[str, Any]:
    state: dict[str, Any] = {}
    with np.load(io.BytesIO(blob), allow_pickle=False) as data:
        for key in data.files:
            *parents, leaf = key.split("/")
            node = state
            for p in parents:
                node = node.setdefault(p, {})
            node[leaf] = data[key]
    return state
