"""Per-epoch metrics: one row of `metrics.csv` (and of the service's metrics table)."""

from __future__ import annotations

import csv
from dataclasses import asdict, dataclass, fields
from typing import IO, Any


@dataclass(frozen=True)
class EpochMetrics:
    epoch: int
    env_steps: int  # cumulative training env steps (meta-test steps not counted)
    train_success_pre: float
    train_success_post: float
    train_return_pre: float
    train_return_post: float
    test_success: float | None  # None on epochs without meta-test
    test_return: float | None
    mean_kl: float
    ls_step: int  # accepted line-search index, -1 if none
    meta_loss: float
    spsa_weights: tuple[float, ...] | None  # None for MAML
    sample_seconds: float
    learn_seconds: float
    test_seconds: float
    epoch_seconds: float

    def to_row(self) -> dict[str, Any]:
        """Flat, JSON- and CSV-ready values: weights joined by ';', missing values None."""
        row = asdict(self)
        weights = row["spsa_weights"]
        row["spsa_weights"] = None if weights is None else ";".join(f"{w:.6g}" for w in weights)
        return row


CSV_COLUMNS: tuple[str, ...] = tuple(f.name for f in fields(EpochMetrics))
TIMING_COLUMNS: frozenset[str] = frozenset(
    {"sample_seconds", "learn_seconds", "test_seconds", "epoch_seconds"}
)


class CsvWriter:
    """Rows of metrics as CSV: the header first, missing values as empty fields."""

    def __init__(self, out: IO[str], columns: tuple[str, ...] = CSV_COLUMNS) -> None:
        self.columns = columns
        self._writer = csv.DictWriter(out, fieldnames=list(columns), extrasaction="ignore")
        self._writer.writeheader()

    def write(self, row: dict[str, Any]) -> None:
        self._writer.writerow({k: "" if row.get(k) is None else row[k] for k in self.columns})


def write_csv(
    rows: list[dict[str, Any]], out: IO[str], columns: tuple[str, ...] = CSV_COLUMNS
) -> None:
    writer = CsvWriter(out, columns)
    for row in rows:
        writer.write(row)
