"""Per-epoch metrics: one row of `metrics.csv` (and of the service's metrics table)."""

from __future__ import annotations

import csv
from dataclasses import asdict, dataclass, fields
from typing import IO, Any, get_args, get_origin, get_type_hints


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
    spsa_weights: tuple[float, ...] | None  # the weighting's x after the update; None for MAML
    sample_seconds: float
    learn_seconds: float
    test_seconds: float  # the meta-tests of this epoch, the final one included
    epoch_seconds: float
    # Added with the weighting options; rows stored before them hold None.
    mean_surrogate: float | None  # unweighted mean_i L_i: comparable across algorithms
    relative_weights: tuple[float, ...] | None  # weight of each slot's L_i in J (mean 1)
    weight_signal: tuple[float, ...] | None  # per-slot signal l_i that fed the update
    weight_signal_corr: float | None  # Pearson's r of relative_weights and weight_signal
    train_tasks: tuple[int, ...] | None  # ML1 train-task index of each slot
    final_test_success: float | None  # last epoch only: meta-test on `final_test_tasks`
    final_test_return: float | None
    # Added with the direct update: r(applied relative weights, those of the optimum at the
    # estimates before the epoch's looks); 1 where only the design is applied.
    weight_design_corr: float | None
    # Added with the task sets (ML10, ML45); None for ML1. Success of each class of the set's
    # train classes (post-adaptation, this epoch's meta-batch) or held-out classes (each
    # meta-test), in the order of core.envs.set_classes; None for a class with no task there.
    train_success_by_class: tuple[float | None, ...] | None
    test_success_by_class: tuple[float | None, ...] | None
    final_test_success_by_class: tuple[float | None, ...] | None

    def to_row(self) -> dict[str, Any]:
        """JSON-ready values: vectors as lists, missing values None."""
        row = asdict(self)
        for name in VECTOR_COLUMNS:
            if row[name] is not None:
                row[name] = list(row[name])
        return row


CSV_COLUMNS: tuple[str, ...] = tuple(f.name for f in fields(EpochMetrics))


def column_type(name: str) -> tuple[type, bool]:
    """(int, float or tuple; whether it may be None) of an EpochMetrics field: what the
    metrics table (service/storage/models.py) and every other view of a row derive."""
    hint = get_type_hints(EpochMetrics)[name]
    members = [a for a in get_args(hint) if a is not type(None)] if get_origin(hint) else [hint]
    optional = len(members) < len(get_args(hint))
    (kind,) = members
    return (tuple if get_origin(kind) is tuple else kind), optional


VECTOR_COLUMNS: frozenset[str] = frozenset(c for c in CSV_COLUMNS if column_type(c)[0] is tuple)
# What a curve can show: every number of the row but its position (epoch, env steps).
SCALAR_COLUMNS: tuple[str, ...] = tuple(
    c for c in CSV_COLUMNS if c not in VECTOR_COLUMNS and c not in ("epoch", "env_steps")
)
TIMING_COLUMNS: frozenset[str] = frozenset(
    {"sample_seconds", "learn_seconds", "test_seconds", "epoch_seconds"}
)


def csv_value(value: Any) -> Any:
    """Empty for missing values; vectors joined by ';' at full precision (repr), a missing
    entry empty."""
    if value is None:
        return ""
    if isinstance(value, list | tuple):
        return ";".join("" if v is None else repr(v) for v in value)
    return value


class CsvWriter:
    """Rows of metrics as CSV: the header first, missing values as empty fields."""

    def __init__(self, out: IO[str], columns: tuple[str, ...] = CSV_COLUMNS) -> None:
        self.columns = columns
        self._writer = csv.DictWriter(out, fieldnames=list(columns), extrasaction="ignore")
        self._writer.writeheader()

    def write(self, row: dict[str, Any]) -> None:
        self._writer.writerow({k: csv_value(row.get(k)) for k in self.columns})


def write_csv(
    rows: list[dict[str, Any]], out: IO[str], columns: tuple[str, ...] = CSV_COLUMNS
) -> None:
    writer = CsvWriter(out, columns)
    for row in rows:
        writer.write(row)


INTEGER_COLUMNS: frozenset[str] = frozenset({"epoch", "env_steps", "ls_step"})


def parse_csv_row(row: dict[str, str]) -> dict[str, Any]:
    """A `metrics.csv` row back to row values: numbers, vectors as lists, empty as None."""

    def number(text: str, name: str) -> int | float:
        return int(text) if name in INTEGER_COLUMNS or name == "train_tasks" else float(text)

    out: dict[str, Any] = {}
    for name, text in row.items():
        if text == "" or text is None:
            out[name] = None
        elif name in VECTOR_COLUMNS:
            out[name] = [None if v == "" else number(v, name) for v in text.split(";")]
        elif name in CSV_COLUMNS:
            out[name] = number(text, name)
        else:
            out[name] = text  # columns a long CSV adds (arm, task, ...)
    return out
