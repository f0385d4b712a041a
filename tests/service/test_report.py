from dataclasses import replace

import numpy as np
import pytest

from core.analysis.paired import (
    detectable_effect,
    paired_bootstrap,
    paired_t,
    seeds_for,
    sign_flip_p,
    t_power,
)
from core.analysis.report import build_report
from core.analysis.runs import Run, ema, final_score, first_reach, last_mean
from core.analysis.weights import hindsight_corr, weight_trace
from core.specs.model import ExperimentSpec
from service.api.report_pages import to_html, to_markdown


def rows(train, test, steps=100, seconds=2.0):
    return [
        {
            "epoch": i,
            "env_steps": (i + 1) * steps,
            "train_success_post": tr,
            "test_success": te,
            "epoch_seconds": seconds,
        }
        for i, (tr, te) in enumerate(zip(train, test, strict=True))
    ]


RUNS = [
    Run(1, "reach-v3", "maml", 0, True, rows([0.1, 0.4, 0.3], [None, 0.2, None])),
    Run(2, "reach-v3", "maml", 1, True, rows([0.2, 0.6, 0.5], [None, 0.4, 0.6])),
    Run(3, "reach-v3", "maml-spsa-delta", 0, True, rows([0.5, 0.7, 0.2], [0.1, None, 0.3])),
    Run(4, "reach-v3", "maml-spsa-delta", 1, True, rows([0.3, 0.9, 0.8], [None, 0.5, None])),
    Run(5, "push-v3", "maml", 0, True, rows([0.0, 0.2, 0.1], [None, 0.1, None])),
    Run(6, "push-v3", "maml-spsa-delta", 0, True, rows([0.1, 0.3, 0.4], [None, 0.2, None])),
    Run(7, "push-v3", "maml-spsa-delta", 1, False, rows([0.9, 0.9, 0.9], [0.9, 0.9, 0.9])),
]


def test_report_matches_a_hand_computed_table():
    report = build_report(RUNS, threshold=0.5)
    train, test = report.table["train"], report.table["test"]
    # max over epochs, then mean over seeds: reach maml (0.4, 0.6) -> 0.5, spsa (0.7, 0.9) -> 0.8
    assert train["maml"]["reach-v3"].mean == pytest.approx(0.5)
    assert train["maml"]["reach-v3"].std == pytest.approx(0.2 / 2**0.5)  # the sample sd
    assert train["maml-spsa-delta"]["reach-v3"].mean == pytest.approx(0.8)
    # push: the unfinished run 7 is left out: spsa = 0.4, maml = 0.2
    assert train["maml-spsa-delta"]["push-v3"].mean == pytest.approx(0.4)
    assert train["maml-spsa-delta"]["push-v3"].n_seeds == 1
    # mean over tasks, relative change against maml
    assert train["maml"]["mean"].mean == pytest.approx(0.35)
    assert train["maml-spsa-delta"]["mean"].mean == pytest.approx(0.6)
    assert report.relative_to_maml["train"]["maml-spsa-delta"] == pytest.approx(0.6 / 0.35 - 1)
    assert report.relative_to_maml["train"]["maml"] == pytest.approx(0.0)
    # test phase: only epochs with a meta-test count: reach maml maxima 0.2 and 0.6
    assert test["maml"]["reach-v3"].mean == pytest.approx((0.2 + 0.6) / 2)
    assert test["maml-spsa-delta"]["reach-v3"].mean == pytest.approx((0.3 + 0.5) / 2)
    # steps to 0.5: maml reach seed 1 at epoch 1 (200 steps); seed 0 never
    assert train["maml"]["reach-v3"].steps_to_threshold == pytest.approx(200)
    assert train["maml"]["reach-v3"].reached == 1
    # spsa reach: seed 0 at epoch 0 (100), seed 1 at epoch 1 (200) -> 150, 3 s of wall time
    assert train["maml-spsa-delta"]["reach-v3"].steps_to_threshold == pytest.approx(150)
    assert train["maml-spsa-delta"]["reach-v3"].seconds_to_threshold == pytest.approx(3.0)
    assert report.unfinished == [7]
    markdown = to_markdown(report)
    assert "| maml-spsa-delta |" in markdown and "+71.4%" in markdown and "[7]" in markdown


def test_first_reach_and_ema():
    run = RUNS[1]
    assert first_reach(run, "train", 0.55) == (200, 4.0)
    assert first_reach(run, "train", 0.95) == (None, None)
    assert ema([1.0, 0.0, 0.0]) == pytest.approx([1.0, 0.8, 0.64])


def evaluated(seed, tests, final, arm="maml"):
    run_rows = rows([0.0] * len(tests), tests)
    run_rows[-1]["final_test_success"] = final
    return Run(seed, "reach-v3", arm, seed, True, run_rows)


def test_paired_bootstrap_by_hand():
    # Two seeds: resampled means are d1, (d1+d2)/2, d2 with probabilities 1/4, 1/2, 1/4, so the
    # 2.5 % and 97.5 % quantiles are d1 and d2.
    interval = paired_bootstrap([-0.1, 0.3])
    assert (interval.mean, interval.low, interval.high, interval.n) == pytest.approx(
        (0.1, -0.1, 0.3, 2)
    )
    # [0, 0, 0, 3]: the mean is 3k/4 with k ~ Binomial(4, 1/4) threes drawn. P(k = 0) = 0.32
    # puts the lower bound at 0; P(k >= 3) = 0.051 > 0.025 > P(k = 4) = 0.004 puts the upper
    # bound at k = 3, i.e. 2.25.
    interval = paired_bootstrap([0.0, 0.0, 0.0, 3.0])
    assert (interval.mean, interval.low, interval.high) == pytest.approx((0.75, 0.0, 2.25))
    assert paired_bootstrap([]) is None


def test_last_mean_final_score_and_the_evaluation_section():
    runs = [
        evaluated(0, [0.2, None, 0.4, 0.6, 0.5], 0.45),
        evaluated(1, [0.1, 0.3, None, 0.2, 0.4], 0.30),
        evaluated(0, [0.5, 0.9, 0.1, 0.3, 0.2], 0.40, arm="tilted"),
        evaluated(1, [0.2, 0.2, 0.2, 0.2, 0.2], 0.50, arm="tilted"),
        evaluated(2, [0.9, 0.9, 0.9, 0.9, 0.9], 0.90, arm="tilted"),  # no maml seed 2: unpaired
    ]
    assert last_mean(runs[0]) == pytest.approx((0.4 + 0.6 + 0.5) / 3)
    assert last_mean(runs[1]) == pytest.approx((0.3 + 0.2 + 0.4) / 3)
    assert final_score(runs[0]) == 0.45
    report = build_report(runs)
    evaluation = report.evaluation["reach-v3"]
    assert evaluation["last3"]["maml"].mean == pytest.approx((0.5 + 0.3) / 2)
    assert evaluation["max"]["tilted"].n_seeds == 3
    # paired over seeds 0 and 1 only: final 0.40-0.45 and 0.50-0.30 -> mean +0.075
    final = evaluation["final"]["tilted"].versus_baseline
    assert final.n == 2 and final.mean == pytest.approx(0.075)
    b = final.bootstrap
    assert (b.low, b.high) == pytest.approx((-0.05, 0.2))
    # d = (-0.05, +0.2): sd = 0.25 / sqrt(2), so the t interval is 0.075 +- 12.706 * 0.125
    assert final.sd == pytest.approx(0.25 / 2**0.5)
    assert (final.t_low, final.t_high) == pytest.approx((0.075 - 1.588, 0.075 + 1.588), abs=1e-3)
    assert final.sign_flip_p == 1.0  # (+-0.05, +-0.2): |mean| >= 0.075 for all 4 sign pairs
    # last3: tilted (0.2, 0.2) against maml (0.5, 0.3): -0.3, -0.1
    assert evaluation["last3"]["tilted"].versus_baseline.mean == pytest.approx(-0.2)
    assert evaluation["final"]["maml"].versus_baseline is None
    markdown, page = to_markdown(report), to_html(report, "study")
    assert "+0.075 [-1.513, +1.663] (n=2) p=0.656, sign-flip p=1.000" in markdown
    assert "bootstrap [-0.050, +0.200]" in markdown and page.count("<table>") == 3


def test_the_paired_tests_and_the_power_by_hand():
    # Five seeds all better: the sign-flip test's smallest p, 2 / 2^5, cannot reach 0.05.
    assert sign_flip_p([0.01, 0.02, 0.03, 0.04, 0.05]) == pytest.approx(2 / 32)
    assert sign_flip_p([0.1, -0.1, 0.0]) == 1.0
    low, high, p = paired_t([0.1, 0.2, 0.3])  # mean 0.2, sd 0.1, t = 0.2 / (0.1 / sqrt 3)
    assert (low, high) == pytest.approx(
        (0.2 - 4.303 * 0.1 / 3**0.5, 0.2 + 4.303 * 0.1 / 3**0.5), abs=1e-4
    )
    assert p == pytest.approx(0.0742, abs=1e-4)  # t = 3.464 on 2 degrees of freedom
    # The reach-v3-2e6 inert arms' pooled sd of the final score's differences, 0.040: five
    # seeds find 0.067 at 80 % power, +0.03 needs 16 seeds and +0.05 eight.
    assert detectable_effect(5, 0.040) == pytest.approx(0.067, abs=0.001)
    assert seeds_for(0.03, 0.040) == 16 and seeds_for(0.05, 0.040) == 8
    assert t_power(16, 0.03, 0.040) == pytest.approx(0.80, abs=0.01)


def weighted(seed, weights, corrs, arm="tilted", finished=True):
    run_rows = rows([0.0] * len(weights), [None] * len(weights))
    for row, w, c in zip(run_rows, weights, corrs, strict=True):
        row["relative_weights"], row["weight_signal_corr"] = w, c
    return Run(seed, "reach-v3", arm, seed, finished, run_rows)


def test_the_weights_section_gives_each_runs_weight_range_and_mean_correlation():
    uniform = [1.0, 1.0, 1.0]
    runs = [
        evaluated(0, [0.5, 0.5, 0.5], 0.5),  # maml: no weights, no line
        weighted(1, [uniform, [0.8, 1.0, 1.2], [0.6, 1.1, 1.3]], [None, 0.5, -0.1]),
        weighted(0, [uniform, uniform, [0.9, 0.95, 1.15]], [None, None, 0.3]),
        weighted(2, [uniform, [0.1, 1.0, 1.9], uniform], [None, 0.9, None], finished=False),
    ]
    report = build_report(runs)
    assert [(t.arm, t.seed) for t in report.weights] == [("tilted", 0), ("tilted", 1)]
    seed0, seed1 = report.weights
    assert (seed1.low, seed1.high, seed1.epochs_with_corr) == (0.6, 1.3, 2)
    assert seed1.mean_corr == pytest.approx(0.2)  # the warm-up's undefined r left out
    assert (seed0.low, seed0.high, seed0.mean_corr) == (0.9, 1.15, 0.3)
    markdown = to_markdown(report)
    assert "| tilted | reach-v3 | 1 | 0.600-1.300 | +0.20 | 2 |" in markdown
    assert to_html(report, "study").count("<table>") == 4


def test_the_warm_ups_weights_are_read_as_applied_uniform_whatever_an_old_run_logged():
    # Before 0.3.0 a run logged its warm-up's x as applied, though J was the plain mean.
    run = weighted(0, [[0.2, 1.0, 1.8], [0.9, 1.0, 1.1]], [0.9, 0.3])
    two_epoch_warm_up = ExperimentSpec(
        task="reach-v3",
        algorithm="maml-spsa-delta",
        weighting={"kind": "tilted", "warmup_epochs": 1},
    )
    run = replace(run, weighting=two_epoch_warm_up.weighting_config())
    trace = weight_trace(run)
    assert (trace.low, trace.high, trace.mean_corr, trace.epochs_with_corr) == (0.9, 1.1, 0.3, 1)


def test_the_weights_section_says_what_the_weights_learned_from_the_epochs_that_updated_them():
    # 4 train tasks weighted by task, 2 per epoch. Epoch 0 is the warm-up (x stays uniform,
    # its signal feeds no update); in epoch 2 task 1 sits at its clip and does not move.
    epochs = [
        ([0, 3], [0.9, 0.0], [0.0, 0.0, 0.0, 0.0]),
        ([0, 1], [0.1, 0.2], [0.1, 0.2, 0.0, 0.0]),
        ([2, 1], [0.2, 0.4], [0.1, 0.2, 0.3, 0.0]),
        ([3, 2], [0.4, 0.2], [0.1, 0.2, 0.3, 0.4]),
    ]
    run_rows = rows([0.0] * 4, [None] * 4)
    for row, (tasks, signal, x) in zip(run_rows, epochs, strict=True):
        row.update(train_tasks=tasks, weight_signal=signal, spsa_weights=x)
        row.update(relative_weights=[1.0, 1.0], weight_signal_corr=None)
    tilted = ExperimentSpec(
        task="reach-v3",
        algorithm="maml-spsa-delta",
        weighting={"kind": "tilted", "by": "task", "warmup_epochs": 1},
    )
    trace = weight_trace(Run(0, "reach-v3", "tilted", 0, True, run_rows, tilted.weighting_config()))
    assert trace.moves == 1.0  # 5 moves of 4 entries would be 1.25: task 1 was clipped once
    # Fed means, tasks 0-3: 0.1, (0.2 + 0.4) / 2, (0.2 + 0.2) / 2, 0.4 against x 0.1-0.4:
    # deviations (-1.5, -0.5, 0.5, 1.5) and (-1.5, 0.5, -0.5, 1.5), r = 4 / 5.
    assert trace.learned_corr == pytest.approx(0.8)
    # every epoch's signal, warm-up included: each task's first value against its later ones
    first, later = [0.9, 0.2, 0.2, 0.0], [0.1, 0.4, 0.2, 0.4]
    assert trace.signal_repeatability == pytest.approx(np.corrcoef(first, later)[0, 1])
    # by slot: 2 entries, too few for an r
    by_slot = weight_trace(Run(0, "reach-v3", "paper", 0, True, run_rows))
    assert by_slot.learned_corr is None and by_slot.moves == 1.0
    by_task = Run(0, "reach-v3", "tilted", 0, True, run_rows, tilted.weighting_config())
    markdown = to_markdown(build_report([by_task]))
    assert "| 1.0 | +0.80 | -0.83 | - | - |" in markdown  # uniform p: no r with any optimum


def test_hindsight_compares_the_applied_weights_with_each_tasks_whole_run_signal():
    # Tasks 0-2 drawn together twice; task 2 is the hardest and task 0 the easiest on average.
    run_rows = rows([0.0] * 2, [None] * 2)
    signals = ([0.2, 0.5, 0.8], [0.4, 0.3, 0.6])
    tilted = ExperimentSpec(
        task="reach-v3",
        algorithm="maml-spsa-delta",
        weighting={"kind": "tilted", "by": "task", "warmup_epochs": 0},
    ).weighting_config()

    def hindsight(applied: list[float]) -> float | None:
        for row, signal in zip(run_rows, signals, strict=True):
            row.update(train_tasks=[0, 1, 2], weight_signal=list(signal), relative_weights=applied)
        return hindsight_corr(Run(0, "reach-v3", "tilted", 0, True, run_rows, tilted))

    # The optimum in hindsight: p ~ exp(each task's mean of its centred signals / tau).
    centred = np.array(signals) - np.array(signals).mean(axis=1, keepdims=True)
    best = np.exp(centred.mean(axis=0) / 0.25)
    best = list(3 * best / best.sum())
    assert hindsight(best) == pytest.approx(1.0)
    assert hindsight(best[::-1]) == pytest.approx(np.corrcoef(best, best[::-1])[0, 1])
    assert hindsight([1.0, 1.0, 1.0]) is None


def test_a_task_set_report_gives_each_held_out_class_over_seeds():
    def run(experiment_id: int, seed: int, final: list[float | None]) -> Run:
        ml10 = rows([0.1, 0.2], [None, 0.3])
        ml10[-1]["final_test_success_by_class"] = final
        return Run(experiment_id, "ML10", "maml", seed, True, ml10)

    runs = [run(1, 0, [0.2, None, 0.0, 1.0, 0.5]), run(2, 1, [0.4, 0.1, 0.0, 0.0, 0.5])]
    report = build_report([*runs, RUNS[0]])
    assert list(report.by_class) == ["ML10"]  # reach-v3 is one class: no such table
    cells = report.by_class["ML10"]["maml"]
    assert cells[0] == (pytest.approx(0.3), pytest.approx(np.std([0.2, 0.4], ddof=1)), 2)
    assert cells[1] == (0.1, None, 1)  # a class the first run's final meta-test missed
    markdown = to_markdown(report)
    assert "### Held-out classes, ML10" in markdown and "| arm | drawer-open-v3 |" in markdown
