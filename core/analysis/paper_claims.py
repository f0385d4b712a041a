"""The paper's claims and the field's published MAML numbers, and a run held against them.

Published levels are data, each with where it comes from. On pick-place a measured statistic
is set beside the paper's level by `verdict`: within `TOLERANCE` it "matches", otherwise it
"misses" by its gap. 0.10 is about two binomial sds of a 10-goal x 10-episode meta-test at
0.57 (sqrt(0.57 * 0.43 / 100) = 0.05), the tolerance results/paper-budget/PLAN.md fixed for
that question. ML10's published numbers come from other protocols and no tolerance was fixed
for them: each seed is set beside them by `below_on_every_seed`, with its gap.

Per run (`summarise`): the maximum over training of the meta-test and of the post-adaptation
meta-train success (the paper's Table I statistic, biased upwards: the maximum of noisy
evaluations rises with their number, which is why `meta_tests` is kept beside it), the last
epoch's meta-train success and the final meta-test on every held-out goal (unbiased), and
per held-out class where the task is a set.

The paper's "2 times less time" (`time_to_reach`): the env steps and wall seconds until each
run's periodic meta-test first reaches a threshold, and the treated / baseline ratios.
"""

from __future__ import annotations

from dataclasses import dataclass

from core.analysis.runs import Run, first_reach, held_out_by_class, max_success

TOLERANCE = 0.10


@dataclass(frozen=True)
class Level:
    """A published success rate (0-1), or None where the source gives no number."""

    value: float | None
    source: str


# Shakah, "Multi-Task Reinforcement Meta-Learning in Neural Networks": its Table I is the
# maximum success over training, averaged over 5 runs and over reach, push and pick-place.
PAPER_TABLE_ONE = {
    ("maml", "train"): Level(0.76, "the paper, Table I (mean of reach, push, pick-place)"),
    ("maml", "test"): Level(0.75, "the paper, Table I (mean of reach, push, pick-place)"),
    ("maml-spsa-delta", "train"): Level(0.84, "the paper, Table I"),
    ("maml-spsa-delta", "test"): Level(0.83, "the paper, Table I"),
    ("maml-spsa-track", "train"): Level(0.80, "the paper, Table I"),
    ("maml-spsa-track", "test"): Level(0.79, "the paper, Table I"),
}
# Per task, meta-test: the paper gives SPSA-Delta's and SPSA-Track's pick-place levels in its
# text, and maml's follows from SPSA-Delta's +3 %. Push has only relative gains.
PAPER_TEST_LEVELS = {
    ("pick-place-v3", "maml"): Level(0.57, "the paper: SPSA-Delta's 60 % less its +3 %"),
    ("pick-place-v3", "maml-spsa-delta"): Level(0.60, "the paper's text (pick-place test)"),
    ("pick-place-v3", "maml-spsa-track"): Level(0.59, "the paper's text (pick-place test)"),
}
# SPSA-Delta over MAML, (train, test), as the paper states them ("+17 %", ...), in points of
# success rate: the paper's Table I gives 84 - 76 = its "8 %" and 80 - 76 = its "4 %".
PAPER_GAINS = {"push-v3": (0.17, 0.21), "pick-place-v3": (0.08, 0.03)}


@dataclass(frozen=True)
class Published:
    """A published ML10 result: (meta-train, meta-test) and the statistic both are."""

    train: Level
    test: Level
    statistic: str  # "max": the maximum over training; "final": at the end of training


NOT_AT_HAND = "McLean et al. 2025 (Meta-World+): not at hand offline"
ML10_PUBLISHED = {
    "Meta-World MAML": Published(
        Level(0.444, "Yu et al., Meta-World (revised), Table 1"),
        Level(0.316, "Yu et al., Meta-World (revised), Table 1"),
        "max",
    ),
    "Meta-World RL2": Published(
        Level(0.869, "Yu et al., Meta-World (revised), Table 1"),
        Level(0.358, "Yu et al., Meta-World (revised), Table 1"),
        "max",
    ),
    "Atamuradov MAML-TRPO": Published(
        Level(0.210, "Atamuradov 2025, arXiv 2511.12383, abstract"),
        Level(0.132, "Atamuradov 2025, arXiv 2511.12383, abstract"),
        "final",
    ),
    "Meta-World+ MAML-TRPO": Published(Level(None, NOT_AT_HAND), Level(None, NOT_AT_HAND), "-"),
}


def below_on_every_seed(measured: list[float | None], level: Level) -> str:
    """How many seeds fall below a published level, with each seed's gap: '3 of 3 below
    (-0.10, -0.06, -0.08)'; no tolerance: each seed's number against the level."""
    if level.value is None:
        return "no published number"
    gaps = [m - level.value for m in measured if m is not None]
    if not gaps:
        return "no measurement"
    below = sum(g < 0 for g in gaps)
    return f"{below} of {len(gaps)} below ({', '.join(f'{g:+.2f}' for g in gaps)})"


def verdict(measured: float | None, level: Level, tolerance: float = TOLERANCE) -> str:
    """'matches (+0.03)', 'misses (-0.21)', or why there is nothing to compare."""
    if level.value is None:
        return "no published number"
    if measured is None:
        return "no measurement"
    gap = measured - level.value
    return f"{'matches' if abs(gap) <= tolerance else 'misses'} ({gap:+.2f})"


@dataclass(frozen=True)
class RunSummary:
    arm: str
    seed: int
    max_train: float | None  # max over epochs of train_success_post (the paper's statistic)
    max_test: float | None  # max over the periodic meta-tests (the paper's statistic)
    meta_tests: int  # how many periodic meta-tests the maximum is over
    last_train: float | None  # the last epoch's post-adaptation meta-train success
    final_test: float | None  # the final meta-test on every held-out goal
    final_by_class: list[float | None] | None  # a task set's final success per held-out class


def summarise(run: Run) -> RunSummary:
    return RunSummary(
        run.arm,
        run.seed,
        max_success(run, "train"),
        max_success(run, "test"),
        sum(r["test_success"] is not None for r in run.rows),
        run.rows[-1]["train_success_post"] if run.rows else None,
        run.rows[-1].get("final_test_success") if run.rows else None,
        held_out_by_class(run),
    )


@dataclass(frozen=True)
class Reach:
    """When each of a pair of runs first reaches `threshold` on its periodic meta-tests."""

    threshold: float
    baseline: tuple[int | None, float | None]  # (env steps, wall seconds); None: never
    treated: tuple[int | None, float | None]

    @property
    def steps_ratio(self) -> float | None:
        """treated / baseline env steps: below 1, the treated run got there sooner."""
        return _ratio(self.treated[0], self.baseline[0])

    @property
    def seconds_ratio(self) -> float | None:
        return _ratio(self.treated[1], self.baseline[1])


def _ratio(top: float | None, bottom: float | None) -> float | None:
    return None if top is None or not bottom else top / bottom


def time_to_reach(baseline: Run, treated: Run, threshold: float) -> Reach:
    return Reach(
        threshold,
        first_reach(baseline, "test", threshold),
        first_reach(treated, "test", threshold),
    )


def shared_threshold(baseline: Run, treated: Run, share: float = 0.9) -> float | None:
    """`share` of the lower of the pair's two meta-test maxima: a level both runs reach."""
    first, second = max_success(baseline, "test"), max_success(treated, "test")
    return None if first is None or second is None else share * min(first, second)
