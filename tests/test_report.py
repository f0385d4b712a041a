import pytest

from core.report import Run, build_report, ema, first_reach, to_markdown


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
    assert train["maml"]["reach-v3"].std == pytest.approx(0.1)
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
