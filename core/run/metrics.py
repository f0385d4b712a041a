"""Per-epoch metrics: one row of `metrics.csv` (and of the service's metrics table)."""

from __future__ import annotations

import csv
from dataclasses import asdict, dataclass, fields
from typing import IO, Annotated, Any, get_args, get_origin, get_type_hints


# Each column with what it holds: the one declaration the CSV, the metrics table, the API's
# rows and docs/METRICS.md (service/reference.py) follow. Columns added after 0.1.0 hold None
# in rows stored before them.
@dataclass(frozen=True)
class EpochMetrics:
    epoch: Annotated[int, "the meta-iteration, from 0"]
    env_steps: Annotated[int, "cumulative training env steps (meta-test steps not counted)"]
    train_success_pre: Annotated[float, "meta-train success before adaptation"]
    train_success_post: Annotated[float, "meta-train success after the adaptation step"]
    train_return_pre: Annotated[float, "mean meta-train episode return before adaptation"]
    train_return_post: Annotated[float, "mean meta-train episode return after adaptation"]
    test_success: Annotated[
        float | None,
        "meta-test success on held-out tasks after adaptation; empty on epochs without a meta-test",
    ]
    test_return: Annotated[float | None, "mean meta-test episode return after adaptation"]
    mean_kl: Annotated[float, "mean KL of the accepted meta-update"]
    ls_step: Annotated[int, "the accepted line-search index, -1 if none"]
    meta_loss: Annotated[float, "the objective the line search minimised (weighted for SPSA)"]
    spsa_weights: Annotated[
        tuple[float, ...] | None, "the weighting's x after the update, every entry; empty for maml"
    ]
    sample_seconds: Annotated[float, "wall seconds sampling the epoch's episodes"]
    learn_seconds: Annotated[float, "wall seconds of the meta-update"]
    test_seconds: Annotated[float, "wall seconds of this epoch's meta-tests, the final one too"]
    epoch_seconds: Annotated[float, "wall seconds of the whole epoch"]
    mean_surrogate: Annotated[
        float | None,
        "the unweighted mean_i L_i at the accepted theta: comparable across algorithms",
    ]
    relative_weights: Annotated[
        tuple[float, ...] | None,
        "the weight of each slot's L_i in J as applied (mean 1; uniform in the warm-up)",
    ]
    weight_signal: Annotated[tuple[float, ...] | None, "each slot's signal l_i that fed the update"]
    weight_signal_corr: Annotated[float | None, "Pearson's r of relative_weights and weight_signal"]
    train_tasks: Annotated[tuple[int, ...] | None, "the train-task index of each slot"]
    final_test_success: Annotated[
        float | None, "last epoch only: meta-test success on `final_test_tasks` held-out tasks"
    ]
    final_test_return: Annotated[float | None, "last epoch only: its mean episode return"]
    weight_design_corr: Annotated[
        float | None,
        "r(applied relative weights, those of the optimum at the estimates before "
        "the epoch's looks); 1 where only the design is applied",
    ]
    train_success_by_class: Annotated[
        tuple[float | None, ...] | None,
        "task sets only: post-adaptation success of each "
        "train class in this epoch's meta-batch, in the order of the experiment's `classes`",
    ]
    test_success_by_class: Annotated[
        tuple[float | None, ...] | None, "task sets only: each held-out class's meta-test success"
    ]
    final_test_success_by_class: Annotated[
        tuple[float | None, ...] | None, "task sets only: each held-out class's final success"
    ]
    train_success_pre_by_class: Annotated[
        tuple[float | None, ...] | None,
        "task sets only: each train class's success before adaptation, as train_success_by_class",
    ]
    policy_std: Annotated[
        float | None, "the policy's exploration noise after the update: the mean of sigma"
    ]
    test_success_mean_action: Annotated[
        float | None,
        "meta-test success after adaptation acting with the mean action, one episode a task "
        "(Meta-World+'s protocol); only with `test_actions` mean or both",
    ]
    test_return_mean_action: Annotated[float | None, "its episode return"]
    test_success_by_class_mean_action: Annotated[
        tuple[float | None, ...] | None, "task sets only: each held-out class's success with it"
    ]
    final_test_success_mean_action: Annotated[
        float | None,
        "last epoch only: the final meta-test's adapted policies acting with the mean action, "
        "one episode a task (Meta-World+'s protocol)",
    ]
    final_test_return_mean_action: Annotated[float | None, "its episode return"]
    final_test_success_by_class_mean_action: Annotated[
        tuple[float | None, ...] | None, "task sets only: each held-out class's success with it"
    ]

    def to_row(self) -> dict[str, Any]:
        """JSON-ready values: vectors as lists, missing values None."""
        row = asdict(self)
        for name in VECTOR_COLUMNS:
            if row[name] is not None:
                row[name] = list(row[name])
        return row


CSV_COLUMNS: tuple[str, ...] = tuple(f.name for f in fields(EpochMetrics))
COLUMN_MEANINGS: dict[str, str] = {
    name: hint.__metadata__[0]
    for name, hint in get_type_hints(EpochMetrics, include_extras=True).items()
}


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
