"""The ml10-peer study's summary: results/ml10-peer/SUMMARY.md, from its files alone.

It reads this MAML's recorded runs (results/ml10-peer/ours/runs/) and the peer's parsed logs
(results/ml10-peer/peer/s<seed>/evaluations.csv and train.csv, `benchmarks/peer_ml10.py`)
and writes the statistics results/ml10-peer/PLAN.md fixed before the first run: the final
mean-action meta-test of both and the verdict on "within the peer's range", the maxima over
training, ours sampled, every statistic per held-out class, and the adaptation gain. It
writes nothing until ours' three seeds are finished and the peer's seed 1 has its final
evaluation (no interim look). Written on 2026-12-25, before any run of the study finished.

    python benchmarks/ml10_peer.py [--results results]
"""

from __future__ import annotations

import argparse
import csv
import math
import statistics
import subprocess
import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from peer_ml10 import ITERATIONS  # noqa: E402
from study import STUDIES, load_runs  # noqa: E402

from core.analysis.adaptation import adaptation_gain  # noqa: E402
from core.analysis.paired import spread  # noqa: E402
from core.analysis.paper_claims import ML10_PUBLISHED  # noqa: E402
from core.analysis.runs import Run, final_std  # noqa: E402
from core.envs.tasks import set_classes  # noqa: E402
from service.api.report_pages import fmt, markdown_table, spread_cell  # noqa: E402

OURS = "ml10-peer/ours"
PEER_SEEDS = (1, 2)  # seed 1 planned, seed 2 if time allowed
GOALS = 200  # each final evaluation's held-out goals


def peer_files(results: Path, seed: int) -> tuple[list[dict[str, str]], list[dict[str, str]]]:
    """(evaluations, train rows) of a peer seed; empty where not recorded."""
    folder = results / "ml10-peer" / "peer" / f"s{seed}"

    def rows(name: str) -> list[dict[str, str]]:
        path = folder / name
        return list(csv.DictReader(path.open())) if path.exists() else []

    return rows("evaluations.csv"), rows("train.csv")


def finished_peer(results: Path) -> dict[int, tuple[list[dict[str, str]], list[dict[str, str]]]]:
    """The peer seeds with their final evaluation (iteration ITERATIONS)."""
    found = {seed: peer_files(results, seed) for seed in PEER_SEEDS}
    return {
        seed: files
        for seed, files in found.items()
        if any(int(e["iteration"]) == ITERATIONS for e in files[0])
    }


def missing(ours: list[Run], peer: dict[int, Any]) -> list[str]:
    done = {r.seed for r in ours if r.finished}
    out = [f"ours maml-s{s}" for s in STUDIES[OURS].seeds if s not in done]
    return out + ([] if 1 in peer else ["peer s1 (its final evaluation)"])


def within_range(ours: list[float], peer: list[float]) -> tuple[str, float, float, float]:
    """PLAN.md's rule: (verdict, d, s, margin). d = mean(ours) - mean(peer); s = the larger of
    our seeds' sample sd and one 200-goal evaluation's binomial sd at the pooled mean;
    within when |d| <= 2 s sqrt(1/n_o + 1/n_p)."""
    d = statistics.fmean(ours) - statistics.fmean(peer)
    p = statistics.fmean(ours + peer)
    binomial = math.sqrt(p * (1 - p) / GOALS)
    s = max(statistics.stdev(ours) if len(ours) > 1 else 0.0, binomial)
    margin = 2 * s * math.sqrt(1 / len(ours) + 1 / len(peer))
    verdict = "within the peer's range" if abs(d) <= margin else ("below" if d < 0 else "above")
    return verdict, d, s, margin


def ours_statistics(run: Run) -> dict[str, float | None]:
    rows = run.rows
    mean_tests = [
        r["test_success_mean_action"] for r in rows if r.get("test_success_mean_action") is not None
    ]
    sampled_tests = [r["test_success"] for r in rows if r.get("test_success") is not None]
    last = rows[-1]
    return {
        "final, mean action (primary)": last.get("final_test_success_mean_action"),
        "max over training, mean action": max(mean_tests, default=None),
        "final, sampled (3 episodes)": last.get("final_test_success"),
        "max over training, sampled": max(sampled_tests, default=None),
    }


def peer_statistics(evaluations: list[dict[str, str]]) -> dict[str, float | None]:
    periodic = [e for e in evaluations if int(e["iteration"]) < ITERATIONS]
    final = next(e for e in evaluations if int(e["iteration"]) == ITERATIONS)
    return {
        "final, mean action (primary)": float(final["per_goal_success"]),
        "max over training, mean action": max(
            (float(e["per_goal_success"]) for e in periodic), default=None
        ),
        "final, its own evaluator": float(final["evaluator_success"]),
        "max over training, its own evaluator": max(
            (float(e["evaluator_success"]) for e in periodic), default=None
        ),
    }


def peer_rows(train: list[dict[str, str]]) -> list[dict[str, Any]]:
    """The peer's train lines as metric rows: inner step 0 before adaptation, 1 after."""
    by_iteration: dict[int, dict[str, Any]] = {}
    for row in train:
        step = "pre" if row["inner_step"] == "0" else "post"
        target = by_iteration.setdefault(int(row["iteration"]), {"epoch": int(row["iteration"])})
        target[f"train_success_{step}"] = float(row["success"])
        target[f"train_return_{step}"] = float(row["mean_return"])
    return [by_iteration[i] for i in sorted(by_iteration)]


def summary_lines(ours: list[Run], peer: dict[int, Any]) -> list[str]:
    ours = sorted((r for r in ours if r.finished), key=lambda r: r.seed)
    mine = {r.seed: ours_statistics(r) for r in ours}
    theirs = {seed: peer_statistics(files[0]) for seed, files in sorted(peer.items())}
    primary = "final, mean action (primary)"
    ours_primary = [v for s in mine.values() if (v := s[primary]) is not None]
    peer_primary = [v for s in theirs.values() if (v := s[primary]) is not None]
    verdict, d, s, margin = within_range(ours_primary, peer_primary)

    names = list(dict.fromkeys([*next(iter(mine.values())), *next(iter(theirs.values()))]))
    header = [
        "statistic",
        *(f"ours s{k}" for k in mine),
        "ours",
        *(f"peer s{k}" for k in theirs),
        "peer",
    ]
    table = []
    for name in names:
        ours_values = [stats.get(name) for stats in mine.values()]
        peer_values = [stats.get(name) for stats in theirs.values()]
        ours_cells = [*map(fmt, ours_values), spread_cell(spread(ours_values))]
        table.append([name, *ours_cells, *map(fmt, peer_values), spread_cell(spread(peer_values))])

    classes = list(set_classes("ML10", "test"))
    class_rows = []
    for r in ours:
        by_class = r.rows[-1].get("final_test_success_by_class_mean_action") or [None] * len(
            classes
        )
        class_rows.append([f"ours s{r.seed}", *map(fmt, by_class)])
    for seed, (evaluations, _) in sorted(peer.items()):
        final = next(e for e in evaluations if int(e["iteration"]) == ITERATIONS)
        named = dict(
            zip(
                final["classes"].split(";"),
                final["per_goal_success_by_class"].split(";"),
                strict=True,
            )
        )
        evaluator = dict(
            zip(
                final["classes"].split(";"),
                final["evaluator_success_by_class"].split(";"),
                strict=True,
            )
        )
        class_rows.append(
            [f"peer s{seed}", *(fmt(float(named[c])) if c in named else "-" for c in classes)]
        )
        class_rows.append(
            [
                f"peer s{seed}, its evaluator",
                *(fmt(float(evaluator[c])) if c in evaluator else "-" for c in classes),
            ]
        )

    gains = []
    for r in ours:
        gain = adaptation_gain(r.rows)
        gains.append([f"ours s{r.seed}", *gain_cells(gain), fmt(final_std(r))])
    for seed, (_, train) in sorted(peer.items()):
        gains.append([f"peer s{seed}", *gain_cells(adaptation_gain(peer_rows(train))), "-"])

    published = [
        [name, fmt(p.train.value), fmt(p.test.value), p.statistic, p.train.source]
        for name, p in ML10_PUBLISHED.items()
    ]
    return [
        "## The final mean-action meta-test: within the peer's range?",
        "",
        f"Ours {fmt(statistics.fmean(ours_primary))} over {len(ours_primary)} seeds, the peer "
        f"{fmt(statistics.fmean(peer_primary))} over {len(peer_primary)}: d = {d:+.3f}, "
        f"s = {s:.3f}, margin 2 s sqrt(1/n_o + 1/n_p) = {margin:.3f}. **Ours is {verdict}.**",
        "",
        "## Every statistic, per seed",
        "",
        "Mean ± sample sd over seeds. Ours: 200 held-out goals, each once (mean action: one "
        "episode; sampled: 3). The peer's mean-action figures are its per-goal count (each goal "
        "once, the mean of its first 3 mode episodes); its own evaluator's counts the first "
        "3 episodes to finish in each class.",
        "",
        *markdown_table(header, table),
        "",
        "## Per held-out class, the final meta-test",
        "",
        *markdown_table(["run", *classes], class_rows),
        "",
        "## What the inner step adds",
        "",
        "Post- minus pre-adaptation success (and return) on the training tasks over the second "
        "half of training, with a 95 % circular block bootstrap interval "
        "(core/analysis/adaptation.py); "
        "the peer's from its logged inner-step lines.",
        "",
        *markdown_table(["run", "success gain", "return gain", "final sigma"], gains),
        "",
        "## Published numbers, beside (other protocols: no verdict)",
        "",
        *markdown_table(["published", "meta-train", "meta-test", "statistic", "from"], published),
        "",
    ]


def gain_cells(gain: Any) -> list[str]:
    if gain is None:
        return ["-", "-"]
    s, r = gain.success, gain.mean_return
    return [
        f"{s.mean:+.3f} [{s.low:+.3f}, {s.high:+.3f}]",
        f"{r.mean:+.1f} [{r.low:+.1f}, {r.high:+.1f}]",
    ]


def write_summary(results: Path) -> Path:
    study = STUDIES[OURS]
    ours = load_runs(study, results / study.name)
    peer = finished_peer(results)
    if gaps := missing(ours, peer):
        sys.exit(f"not written: {len(gaps)} runs of the plan are not recorded: {gaps}")
    commit = subprocess.run(
        ["git", "rev-parse", "HEAD"], capture_output=True, text=True, cwd=ROOT
    ).stdout.strip()
    lines = [
        "# The ml10-peer study: summary",
        "",
        f"Written by `python benchmarks/ml10_peer.py` at commit {commit} from the files under "
        "this folder; PLAN.md fixed every statistic here before the first run.",
        "",
        *summary_lines(ours, peer),
    ]
    path = results / "ml10-peer" / "SUMMARY.md"
    path.write_text("\n".join(lines))
    return path


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--results", type=Path, default=ROOT / "results")
    print(f"wrote {write_summary(p.parse_args().results)}")


if __name__ == "__main__":
    main()
