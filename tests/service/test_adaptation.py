"""The adaptation gain: the block bootstrap, the window, per class, and the runs table's
figure against the report's."""

import dataclasses
import math
import statistics

import numpy as np
import pytest

from core.analysis.adaptation import adaptation_gain, block_bootstrap, class_gains, window_rows
from core.analysis.paired import paired_bootstrap
from core.analysis.report import build_report
from core.analysis.runs import Run
from service.api.report_pages import to_markdown
from tests.service.conftest import SPEC, client_for, epoch_zero


def ar1(n: int, phi: float, rng: np.random.Generator) -> np.ndarray:
    """x_t = phi x_{t-1} + e_t, stationary, mean 0."""
    x = np.empty(n)
    x[0] = rng.normal() / math.sqrt(1 - phi**2)
    for t in range(1, n):
        x[t] = phi * x[t - 1] + rng.normal()
    return x


def test_the_block_interval_covers_a_correlated_mean_where_resampling_epochs_does_not():
    """On AR(1) series with phi 0.5 (n 300, the second half of a 600-epoch run), the block
    bootstrap's 95 % interval holds the true mean 0 far more often (about 0.90) than a
    bootstrap of single epochs (about 0.73), whose interval ignores the correlation."""
    rng = np.random.default_rng(7)
    block_hits = iid_hits = 0
    reps = 150
    for rep in range(reps):
        x = ar1(300, 0.5, rng).tolist()
        block = block_bootstrap(x, resamples=1000, seed=rep)
        iid = paired_bootstrap(x, resamples=1000, seed=rep)
        assert block is not None and iid is not None
        block_hits += block.low <= 0 <= block.high
        iid_hits += iid.low <= 0 <= iid.high
        assert block.mean == pytest.approx(statistics.fmean(x))
    assert block_hits / reps >= 0.85
    assert iid_hits / reps <= 0.8


def test_the_block_bootstrap_of_a_constant_is_the_constant_and_of_nothing_none():
    interval = block_bootstrap([0.25] * 40)
    assert interval is not None
    assert (interval.mean, interval.low, interval.high, interval.n) == pytest.approx(
        (0.25, 0.25, 0.25, 40)
    )
    assert block_bootstrap([]) is None


def rows_of(pre: list[float], post: list[float], **columns: list) -> list[dict]:
    return [
        {
            "epoch": t,
            "train_success_pre": a,
            "train_success_post": b,
            "train_return_pre": 10 * a,
            "train_return_post": 10 * b,
            **{name: values[t] for name, values in columns.items()},
        }
        for t, (a, b) in enumerate(zip(pre, post, strict=True))
    ]


def test_the_gain_is_taken_over_the_last_half_of_the_epochs():
    """600 epochs: 300-599; 75: the last 38 (37-74); one: itself. The first half's gain,
    large here, is not in it."""
    assert [r["epoch"] for r in window_rows(rows_of([0.0] * 600, [0.0] * 600))][::299] == [
        300,
        599,
    ]
    assert window_rows(rows_of([0.0] * 75, [0.0] * 75))[0]["epoch"] == 37
    assert len(window_rows(rows_of([0.1], [0.2]))) == 1
    pre = [0.1] * 10
    post = [0.9] * 5 + [0.1, 0.2, 0.1, 0.2, 0.1]
    gain = adaptation_gain(rows_of(pre, post))
    assert gain is not None
    assert (gain.first_epoch, gain.last_epoch) == (5, 9)
    assert gain.success.mean == pytest.approx(0.04)
    assert gain.mean_return.mean == pytest.approx(0.4)
    assert gain.success_by_class is None  # an ML1 run: no classes


def test_per_class_gains_count_only_the_epochs_whose_batch_held_the_class():
    pre_by_class = [(0.0, None), (0.5, 0.2), (0.1, None)]
    post_by_class = [(0.5, None), (0.5, 0.6), (0.2, None)]
    rows = rows_of(
        [0.0] * 3,
        [0.0] * 3,
        train_success_pre_by_class=pre_by_class,
        train_success_by_class=post_by_class,
    )
    first, second = class_gains(rows) or []
    assert first == pytest.approx([0.5, 0.0, 0.1]) and second == pytest.approx([0.4])
    old = rows_of([0.0] * 3, [0.0] * 3, train_success_by_class=post_by_class)
    assert class_gains(old) is None  # recorded before the pre column: no per-class gain


def test_the_report_gives_each_run_its_gain_and_final_sigma_and_the_spread_over_seeds():
    runs = [
        Run(
            seed,
            "reach-v3",
            "maml",
            seed,
            True,
            [
                {**epoch_zero().to_row(), **r, "policy_std": 1.0 - 0.1 * seed}
                for r in rows_of([0.2] * 4, [0.2 + gain] * 4)
            ],
        )
        for seed, gain in ((0, 0.1), (1, 0.3))
    ]
    report = build_report(runs)
    assert [a.gain.success.mean for a in report.adaptation if a.gain] == pytest.approx([0.1, 0.3])
    assert [a.final_std for a in report.adaptation] == pytest.approx([1.0, 0.9])
    cells = report.adaptation_over_seeds["reach-v3"]["maml"]
    assert cells["success_gain"] == pytest.approx((0.2, statistics.stdev([0.1, 0.3]), 2))
    text = to_markdown(report)
    assert "### Adaptation gain" in text and "+0.300 [+0.300, +0.300]" in text


def test_the_runs_table_gives_the_reports_gain_and_the_last_sigma(tmp_path, database_url):
    """Five epochs recorded with known pre and post success: the runs table's gain is the
    mean over the last three (ceil(5 / 2)), the report's too, and its sigma the last epoch's;
    sorted by gain, missing values last. On SQLite and PostgreSQL."""
    from service.storage import queue, results
    from service.storage.db import make_engine, make_sessionmaker

    pre = [0.5, 0.0, 0.2, 0.1, 0.3]
    post = [0.0, 0.9, 0.4, 0.1, 0.6]  # gains -0.5, 0.9 | 0.2, 0.0, 0.3
    with client_for(tmp_path, database_url=database_url) as api:
        created = api.post("/experiments", json=SPEC).json()
        empty = api.post("/experiments", json={**SPEC, "seed": 1}).json()
        sessions = make_sessionmaker(make_engine(database_url))
        with sessions() as session:
            assert queue.claim_next(session, "w", 60).id == created["id"]
            for epoch, (a, b) in enumerate(zip(pre, post, strict=True)):
                row = dataclasses.replace(
                    epoch_zero(),
                    epoch=epoch,
                    train_success_pre=a,
                    train_success_post=b,
                    policy_std=1.0 - 0.01 * epoch,
                )
                results.record_epoch(session, created["id"], "w", row, 60, None)
        got = api.get(f"/experiments/{created['id']}").json()
        assert got["adaptation_gain"] == pytest.approx(statistics.fmean([0.2, 0.0, 0.3]))
        assert got["policy_std"] == pytest.approx(0.96)
        metrics = api.get(f"/experiments/{created['id']}/metrics").json()
        gain = adaptation_gain(metrics)
        assert gain is not None and gain.success.mean == pytest.approx(got["adaptation_gain"])
        ordered = api.get("/experiments", params={"sort": "adaptation_gain"}).json()["items"]
        assert [e["id"] for e in ordered] == [created["id"], empty["id"]]
        assert ordered[1]["adaptation_gain"] is None and ordered[1]["policy_std"] is None
