"""One stored run and the statistics of one run: its rows by epoch, the maximum and the last
meta-tests, the final score, the epoch it first reaches a threshold, the exploration noise
it ends with, its success per held-out class."""

from __future__ import annotations

import statistics
from dataclasses import dataclass
from typing import Any

from core.weighting.rules import WeightingConfig

PHASES = {"train": "train_success_post", "test": "test_success"}


@dataclass(frozen=True)
class Run:
    experiment_id: int
    task: str
    arm: str  # the algorithm, with its weighting options (`ExperimentSpec.arm`) or a label
    seed: int
    finished: bool
    rows: list[dict[str, Any]]  # metric rows ordered by epoch
    weighting: WeightingConfig | None = None  # the run's weighting; None for maml
    # The trained policy's mean sigma where its rows do not record it (runs recorded before
    # the policy_std column: read from the policy saved with them); else None.
    saved_policy_std: float | None = None

    @property
    def weights_by_task(self) -> bool:
        """x has one entry per train task, not per meta-batch slot."""
        return self.weighting is not None and self.weighting.by == "task"


def ema(values: list[float], coefficient: float = 0.8) -> list[float]:
    """ema_t = c * ema_{t-1} + (1 - c) * x_t, started at the first value (the paper's figures)."""
    out: list[float] = []
    for x in values:
        out.append(x if not out else coefficient * out[-1] + (1 - coefficient) * x)
    return out


def max_success(run: Run, phase: str) -> float | None:
    values = [r[PHASES[phase]] for r in run.rows if r[PHASES[phase]] is not None]
    return max(values) if values else None


def last_mean(run: Run, k: int = 3) -> float | None:
    """Mean meta-test success of the run's last k evaluations."""
    values = [r["test_success"] for r in run.rows if r["test_success"] is not None][-k:]
    return statistics.fmean(values) if values else None


def final_score(run: Run) -> float | None:
    """The final meta-test on `final_test_tasks` held-out tasks (the last epoch's row)."""
    return run.rows[-1].get("final_test_success") if run.rows else None


def final_std(run: Run) -> float | None:
    """The policy's mean exploration sigma at the end of training."""
    last = run.rows[-1].get("policy_std") if run.rows else None
    return last if last is not None else run.saved_policy_std


def first_reach(run: Run, phase: str, threshold: float) -> tuple[int | None, float | None]:
    """(env steps, wall seconds) at the first epoch whose success is >= threshold."""
    seconds = 0.0
    for r in run.rows:
        seconds += r["epoch_seconds"]
        value = r[PHASES[phase]]
        if value is not None and value >= threshold:
            return r["env_steps"], seconds
    return None, None


def held_out_by_class(run: Run) -> list[float | None] | None:
    """A task-set run's success per held-out class at its end."""
    for name in ("final_test_success_by_class", "test_success_by_class"):
        found = [r[name] for r in run.rows if r.get(name) is not None]
        if found:
            return list(found[-1])
    return None
