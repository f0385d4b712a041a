"""The weighting study: every arm x seed of a study, run through the service, into results/.

    python benchmarks/study.py                      # the default study, reach-v3-2e6
    python benchmarks/study.py --url http://host:8000 --seeds 0 1 2 3 4 5 6
    python benchmarks/study.py --report-only        # rebuild report and curves from results/
    python benchmarks/study.py --study S --versus tilted-permuted  # paired against that arm

Whatever of the study is already in results/<study>/runs/ is skipped, so the study can be
spread over many sessions: kill it at any time and start it again. Each finished run is
written there at once (its metrics CSV as the service serves it, its experiment with every
claim's provenance, and its trained policy), then the
study's long CSV, its report (Markdown and HTML) and its curves (SVG) are rebuilt from
every finished run, and STUDY.md records the command, versions and what is missing.
Without --url the script starts `metarl serve` on a free port with its data in
runs/study/<study>/ (an interrupted run resumes from its checkpoint there).

A pre-registered study (one with results/<study>/PLAN.md) runs from one frozen commit only:
the commit that last changed its PLAN.md, with a clean tree. Run it from a worktree there:

    git worktree add ../frozen $(git log -1 --format=%H -- results/<study>/PLAN.md)
    cd ../frozen && python benchmarks/study.py --study <study> --results ../main/results \
        --commit

A suite (`--suite paper-budget`) runs several studies from one service, in its order.

`--commit` commits each recorded run, with the study's outputs, to the repository that holds
--results, as soon as it is written (only those paths: whatever else is staged there stays).
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import os
import shlex
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
# This checkout's code, even where the installed package is an editable install of another
# one: a study run from a frozen worktree must not pick up edits made meanwhile (its service
# and Ray workers follow from here: LocalService runs them on the checkout it comes from).
sys.path.insert(0, str(ROOT))

from core.algo.policy import from_numpy, log_std, read_policy_file  # noqa: E402
from core.analysis.report import build_report  # noqa: E402
from core.analysis.runs import Run  # noqa: E402
from core.run.metrics import CSV_COLUMNS, parse_csv_row, write_csv  # noqa: E402
from core.specs.model import ExperimentSpec  # noqa: E402
from core.specs.presets import TINY_FIELDS  # noqa: E402
from core.specs.upgrade import EARLIER_DEFAULTS  # noqa: E402
from service.api.report_pages import to_html, to_markdown  # noqa: E402
from service.cli.client import ApiClient  # noqa: E402
from service.cli.local import LocalService  # noqa: E402
from workers.versions import bit_deciding_versions  # noqa: E402


@dataclass(frozen=True)
class Study:
    name: str  # its folder under results/
    common: dict[str, Any]
    arms: dict[str, dict[str, Any]]  # arm name -> spec fields; "maml" is the baseline
    seeds: tuple[int, ...]
    pre_registered: bool = False  # runs only from the commit of its PLAN.md
    arm_seeds: dict[str, tuple[int, ...]] = field(default_factory=dict)  # an arm on fewer seeds
    plan: str = ""  # the folder under results/ whose PLAN.md registers it; "": its own
    # A sequential study: one sweep of its two arms (algorithms, nothing else) with this
    # stopping rule, run by the service seed by seed until answered (`run_sequential`).
    stopping_rule: dict[str, Any] | None = None

    def runs(self) -> list[tuple[str, int]]:
        """(arm, seed) of every run of the study, seed-major: paired sets complete first."""
        return [
            (arm, seed)
            for seed in self.seeds
            for arm in self.arms
            if seed in self.arm_seeds.get(arm, self.seeds)
        ]

    @property
    def plan_path(self) -> str:
        return f"results/{self.plan or self.name}/PLAN.md"


DIFFICULTY = {"by": "task", "signal": "return-gap"}  # weights by task, fed by the return gap
# maml; the paper's two algorithms; the two new weightings; the permuted control.
WEIGHTING_ARMS: dict[str, dict[str, Any]] = {
    "maml": {"algorithm": "maml"},
    "paper-delta": {"algorithm": "maml-spsa-delta"},
    "paper-track": {"algorithm": "maml-spsa-track"},
    "uncertainty": {
        "algorithm": "maml-spsa-delta",
        "weighting": {"kind": "uncertainty", **DIFFICULTY},
    },
    "tilted": {"algorithm": "maml-spsa-delta", "weighting": {"kind": "tilted", **DIFFICULTY}},
    "tilted-permuted": {
        "algorithm": "maml-spsa-delta",
        "weighting": {"kind": "tilted", "permute": True, **DIFFICULTY},
    },
}
CHEAP_CURVATURE_FIELDS = {"curvature": "gauss-newton", "curvature_subsample": 5}
CHEAP_CURVATURE = {"algorithm": "maml", **CHEAP_CURVATURE_FIELDS}
# The direct update on the return gap (the most repeatable signal measured on reach-v3 by
# benchmarks/signals.py), k = 1, tau 0.25 and floor 1e-2, written out: PLAN.md says why.
DIRECT = {**DIFFICULTY, "update": "direct", "prior_looks": 1.0}
TILTED_DIRECT = {**DIRECT, "kind": "tilted", "temperature": 0.25}
# 20 epochs x 10 tasks x 2 phases x 10 episodes x 500 steps = 2e6 env steps a run;
# meta-test every 5 epochs on 10 held-out tasks, then on all 50 after the last epoch.
STUDY_2E6 = dict(
    preset="standard",
    epochs=20,
    eval_every=5,
    weighting={"warmup_epochs": 5},
    final_test_tasks=50,
)
# The paper-budget studies' path, today's defaults written out so that a later default
# changes nothing there: the batched env path and the exact curvature (J^T F J on every
# step).
BATCHED_EXACT = dict(env_backend="batched", curvature="gauss-newton", curvature_subsample=1)
# The paper's protocol on ML1 (10 tasks x 10 episodes x 500 steps, 1e5 env steps an epoch),
# meta-tests every 20 epochs on 10 held-out goals, the final one on all 50.
PAPER_BUDGET = dict(
    preset="standard", eval_every=20, n_test_tasks=10, final_test_tasks=50, **BATCHED_EXACT
)
# Meta-World+'s MAML-TRPO on ML10 (rainx0r/metaworld-algorithms, maml_trpo_ml10.py): a
# meta-batch of 20, 10 episodes of 500 steps, 1.5e7 env steps (75 epochs of 2e5), a
# meta-test every 1e6 steps (5 epochs); for the final one, 3 episodes after the 10 that
# adapt, on 40 held-out goals in all (8 a class: `final_test_tasks` counts a task set's
# held-out tasks in all; theirs is 40 a class, results/paper-budget/PLAN.md, Deviations).
ML10_METAWORLD_PLUS = dict(
    preset="standard",
    epochs=75,
    meta_batch_size=20,
    eval_every=5,
    n_test_tasks=10,
    final_test_tasks=40,
    final_test_episodes=3,
    **BATCHED_EXACT,
)
# Meta-World+'s MAML-TRPO ML10 example as it is today (rainx0r/metaworld-algorithms at
# 30c9991, results/ml10-peer/PLAN.md): a 2 x 512 tanh policy, 2e7 env steps (100 epochs of
# 2e5), every 1e6 steps a meta-test on all 200 held-out goals scored with the mean action and
# with 3 sampled episodes, the final one the same; its TRPO and inner-step constants, today's
# defaults here, written out so that a later default changes nothing.
ML10_PEER = dict(
    preset="standard",
    hidden_sizes=[512, 512],
    output_tanh=False,
    epochs=100,
    meta_batch_size=20,
    episodes_per_task=10,
    inner_lr=0.1,
    max_kl=0.01,
    cg_iters=10,
    cg_damping=1e-5,
    backtrack_ratio=0.8,
    ls_max_steps=15,
    discount=0.99,
    gae_lambda=1.0,
    eval_every=5,
    n_test_tasks=200,
    test_episodes=3,
    test_actions="both",
    final_test_tasks=200,
    final_test_episodes=3,
    **BATCHED_EXACT,
)
# The first two studies ran with the defaults before 0.3.0 (metaworld's envs, the exact
# curvature), named so that today's defaults do not change what they mean.
STUDIES = {
    "reach-v3-2e6": Study(
        name="reach-v3-2e6",
        common=dict(task="reach-v3", **EARLIER_DEFAULTS, **STUDY_2E6),
        # And maml with the opt-in cheap curvature (Gauss-Newton on every 5th step): its
        # effect on learning, paired with maml's seeds like every weighting arm.
        arms={**WEIGHTING_ARMS, "maml-gn5": CHEAP_CURVATURE},
        seeds=(0, 1, 2, 3, 4),
    ),
    # Push steps at ~45 % of reach's rate; every arm runs on the fast env path (equal in
    # distribution to metaworld's, ~3x its raw step rate on push), so a run costs less.
    "push-v3-2e6": Study(
        name="push-v3-2e6",
        common=dict(task="push-v3", **{**EARLIER_DEFAULTS, "env_backend": "fast"}, **STUDY_2E6),
        arms=WEIGHTING_ARMS,
        seeds=(0, 1, 2, 3, 4),
    ),
    # Pre-registered (results/reach-v3-direct-2e6/PLAN.md): weights that apply their design,
    # 16 paired seeds (80 % power for +0.03 at the first study's inert spread), every arm on
    # the cheapest configuration shown to learn like the exact one.
    "reach-v3-direct-2e6": Study(
        name="reach-v3-direct-2e6",
        common=dict(task="reach-v3", env_backend="fast", **CHEAP_CURVATURE_FIELDS, **STUDY_2E6),
        arms={
            "maml": {"algorithm": "maml"},
            "tilted-direct": {"algorithm": "maml-spsa-delta", "weighting": TILTED_DIRECT},
            "uncertainty-direct": {
                "algorithm": "maml-spsa-delta",
                "weighting": {**DIRECT, "kind": "uncertainty", "floor": 0.01},
            },
            "tilted-direct-permuted": {
                "algorithm": "maml-spsa-delta",
                "weighting": {**TILTED_DIRECT, "permute": True},
            },
        },
        seeds=tuple(range(16)),
        pre_registered=True,
    ),
    # Pre-registered (results/paper-budget/PLAN.md): the paper's claims at the paper's budget,
    # and this MAML on ML10 at Meta-World+'s. Three studies, one plan, one frozen commit.
    "paper-budget/pick-place-v3-600": Study(
        name="paper-budget/pick-place-v3-600",
        common=dict(task="pick-place-v3", epochs=600, **PAPER_BUDGET),
        arms={"maml": {"algorithm": "maml"}, "paper-delta": {"algorithm": "maml-spsa-delta"}},
        seeds=(0, 1),
        pre_registered=True,
        arm_seeds={"paper-delta": (0,)},  # paired with maml's first seed
        plan="paper-budget",
    ),
    "paper-budget/push-v3-1200": Study(
        name="paper-budget/push-v3-1200",
        common=dict(task="push-v3", epochs=1200, **PAPER_BUDGET),
        arms={"maml": {"algorithm": "maml"}},
        seeds=(0,),
        pre_registered=True,
        plan="paper-budget",
    ),
    "paper-budget/ml10-1.5e7": Study(
        name="paper-budget/ml10-1.5e7",
        common=dict(task="ML10", **ML10_METAWORLD_PLUS),
        arms={"maml": {"algorithm": "maml"}},
        seeds=(0, 1, 2),
        pre_registered=True,
        plan="paper-budget",
    ),
    # Pre-registered (results/ml10-peer/PLAN.md): this MAML at Meta-World+'s current ML10
    # settings, beside its own MAML-TRPO (benchmarks/peer_ml10.py runs that one).
    "ml10-peer/ours": Study(
        name="ml10-peer/ours",
        common=dict(task="ML10", **ML10_PEER),
        arms={"maml": {"algorithm": "maml"}},
        seeds=(0, 1, 2),
        pre_registered=True,
        plan="ml10-peer",
    ),
    # Pre-registered (results/reach-v3-sequential/PLAN.md): the paper's SPSA-Delta against
    # maml, one sequential sweep that stops once its stopping rule answers (issue #52).
    "reach-v3-sequential": Study(
        name="reach-v3-sequential",
        common=dict(task="reach-v3", env_backend="batched", **CHEAP_CURVATURE_FIELDS, **STUDY_2E6),
        arms={"maml": {"algorithm": "maml"}, "paper-delta": {"algorithm": "maml-spsa-delta"}},
        seeds=tuple(range(100, 116)),
        pre_registered=True,
        stopping_rule={
            "arms": ["maml-spsa-delta", "maml"],
            "statistic": "final_test_success",
            "alpha": 0.05,
            "margin": 0.05,
            "max_pairs": 16,
            "look_every": 1,
            "spending": "obrien-fleming",
        },
    ),
    # Seconds long: checks the script itself (tests/studies/test_study.py), and its sequential mode.
    "smoke-sequential": Study(
        name="smoke-sequential",
        common=dict(
            task="reach-v3",
            **{**TINY_FIELDS, "final_test_tasks": 3},
            weighting={"warmup_epochs": 1},
        ),
        arms={"maml": {"algorithm": "maml"}, "delta": {"algorithm": "maml-spsa-delta"}},
        seeds=(0, 1),
        stopping_rule={"arms": ["maml-spsa-delta", "maml"], "margin": 0.5, "spending": "pocock"},
    ),
    "smoke": Study(
        name="smoke",
        common=dict(
            task="reach-v3",
            **{**TINY_FIELDS, "final_test_tasks": 3},
            weighting={"warmup_epochs": 1},
        ),
        arms={
            "maml": {"algorithm": "maml"},
            "tilted": {
                "algorithm": "maml-spsa-delta",
                "weighting": {"kind": "tilted", **DIFFICULTY},
            },
        },
        seeds=(0, 1),
    ),
}


# A suite runs several studies from one service, its runs in this order: (study, arm, seed).
# paper-budget: ML10's first seed (the cheapest run, and the one number held against the
# field's), then pick-place's pair and its second maml seed, ML10's other seeds, push last
# (the longest run). PLAN.md says why.
SUITES: dict[str, tuple[tuple[str, str, int], ...]] = {
    "paper-budget": (
        ("paper-budget/ml10-1.5e7", "maml", 0),
        ("paper-budget/pick-place-v3-600", "maml", 0),
        ("paper-budget/pick-place-v3-600", "paper-delta", 0),
        ("paper-budget/pick-place-v3-600", "maml", 1),
        ("paper-budget/ml10-1.5e7", "maml", 1),
        ("paper-budget/ml10-1.5e7", "maml", 2),
        ("paper-budget/push-v3-1200", "maml", 0),
    ),
}


def run_name(arm: str, seed: int) -> str:
    return f"{arm}-s{seed}"


def spec_of(study: Study, arm: str, seed: int) -> ExperimentSpec:
    """The arm's fields over the study's common ones, its weighting's over theirs."""
    common, own = study.common, study.arms[arm]
    weighting = {**common.get("weighting", {}), **own.get("weighting", {})}
    return ExperimentSpec(**{**common, **own, "weighting": weighting}, seed=seed)


def load_runs(study: Study, out: Path) -> list[Run]:
    """Every finished run of the study found in results/, grouped by arm."""
    runs: list[Run] = []
    for arm, seed in study.runs():
        path = out / "runs" / f"{run_name(arm, seed)}.csv"
        if path.exists():
            rows = [parse_csv_row(r) for r in csv.DictReader(path.open())]
            spec = spec_of(study, arm, seed)
            finished = len(rows) == spec.epochs
            weights = spec.weighting_config() if spec.uses_spsa else None
            saved = saved_policy_std(path.with_suffix(".pt")) if finished else None
            runs.append(Run(len(runs), spec.task, arm, seed, finished, rows, weights, saved))
    return runs


def saved_policy_std(path: Path) -> float | None:
    """The mean sigma of a run's saved policy (for rows recorded before policy_std)."""
    if not path.exists():
        return None
    theta, _ = read_policy_file(path.read_bytes())
    return float(log_std(from_numpy(theta)).exp().mean())


def git(*args: str) -> str:
    return subprocess.run(["git", *args], capture_output=True, text=True, cwd=ROOT).stdout.strip()


# What decides a run's numbers: a study's frozen commit must hold these unchanged.
CODE_PATHS = ("core", "workers", "service", "migrations", "benchmarks", "pyproject.toml")


def plan_commit(study: Study) -> str:
    """The commit that last changed the study's PLAN.md: the code every run must come from."""
    return git("log", "-1", "--format=%H", "--", study.plan_path)


def check_frozen(study: Study) -> str | None:
    """Why this checkout may not run the pre-registered study; None where it may."""
    frozen = plan_commit(study)
    if not frozen:
        return f"{study.name} is pre-registered but {study.plan_path} is not committed"
    head = git("rev-parse", "HEAD")
    if head != frozen:
        return (
            f"{study.name} runs from its plan's commit {frozen[:12]} only, this checkout is at "
            f"{head[:12]}: git worktree add ../frozen {frozen[:12]} and run it from there"
        )
    if git("status", "--porcelain", "--", *CODE_PATHS):
        return f"{study.name}: this checkout has uncommitted changes in {', '.join(CODE_PATHS)}"
    return None


def claims_of(experiment: dict[str, Any]) -> list[dict[str, Any] | None]:
    """The provenance of each claim of an experiment (None: recorded before provenance)."""
    return [e.get("provenance") for e in experiment["history"] if e["reason"] == "claimed"]


def code_of(claim: dict[str, Any] | None) -> str:
    if claim is None:
        return "unrecorded"
    return f"{(claim['commit'] or 'no git')[:12]}{'+dirty' if claim['dirty'] else ''}"


def cpu_of(claim: dict[str, Any] | None) -> str:
    """The CPU platform a claim names; `not recorded` for one from before claims named it."""
    return (claim or {}).get("cpu") or "not recorded"


def recorded_experiments(out: Path) -> dict[str, dict[str, Any]]:
    """{run: its experiment, as recorded} for every run recorded in results/."""
    return {
        path.stem: json.loads(path.read_text())["experiment"]
        for path in sorted((out / "runs").glob("*.json"))
    }


def claims_by_run(experiments: dict[str, dict[str, Any]]) -> dict[str, list[dict[str, Any] | None]]:
    """{run: the provenance of each of its claims}."""
    return {name: claims_of(e) for name, e in experiments.items()}


def platforms_by_seed(
    claims: dict[str, list[dict[str, Any] | None]], study: Study
) -> dict[int, dict[str, list[str]]]:
    """{seed: {run: the CPU platforms its claims name}} for the seeds whose arms' claims name
    more than one platform (`not recorded`, a claim from before claims named it, counts as
    one of its own): arms of a seed are paired, and only on one platform run bit for bit."""
    spread: dict[int, dict[str, list[str]]] = {}
    for seed in study.seeds:
        runs = {
            name: sorted({cpu_of(c) for c in claims[name]})
            for arm, arm_seed in study.runs()
            if arm_seed == seed and (name := run_name(arm, seed)) in claims
        }
        if len({platform for platforms in runs.values() for platform in platforms}) > 1:
            spread[seed] = runs
    return spread


def claim_endings(experiment: dict[str, Any]) -> list[str]:
    """Why each claim of an experiment ended, in order: the reason of the status change that
    followed it (`finished 20 epochs`, `lease of worker ... expired; will resume ...`)."""
    history = experiment["history"]
    return [
        history[i + 1]["reason"] if i + 1 < len(history) else "still running"
        for i, event in enumerate(history)
        if event["reason"] == "claimed"
    ]


def resume_lines(experiments: dict[str, dict[str, Any]]) -> list[str]:
    """A table of the recorded runs claimed more than once: each claim's end and CPU."""
    rows = []
    for name, experiment in experiments.items():
        claims = claims_of(experiment)
        if len(claims) > 1:
            cpus = " / ".join(cpu_of(c) for c in claims)
            ends = " / ".join(claim_endings(experiment))
            rows.append(f"| {name} | {len(claims)} | {ends} | {cpus} |")
    if not rows:
        return ["Runs resumed (claimed more than once): none", ""]
    return [
        f"Runs resumed (claimed more than once; each claim counts as an attempt here): {len(rows)}",
        "",
        "| run | claims | how each claim ended | CPU platform of each claim |",
        "|---|---|---|---|",
        *rows,
        "",
    ]


def platform_spread(seed: int, runs: dict[str, list[str]]) -> str:
    """`14 (maml-s14: not recorded, tilted-s14: AuthenticAMD AVX2)`."""
    named = ", ".join(f"{run}: {' + '.join(platforms)}" for run, platforms in runs.items())
    return f"{seed} ({named})"


def mixed_code(
    claims: dict[str, list[dict[str, Any] | None]],
) -> tuple[dict[str, list[str]], list[str]]:
    """({run: its codes} for the runs whose claims did not all run one clean commit, the runs
    recorded before claims carried provenance)."""
    mixed, unrecorded = {}, []
    for name, run_claims in claims.items():
        codes = sorted({code_of(c) for c in run_claims})
        if codes == ["unrecorded"]:
            unrecorded.append(name)
        elif len(codes) > 1 or any(c.endswith("+dirty") or c == "unrecorded" for c in codes):
            mixed[name] = codes
    return mixed, unrecorded


def write_versus(study: Study, out: Path, baseline: str) -> Path:
    """The report with `baseline` in maml's place in every paired comparison (a study's
    control, say): report-vs-<baseline>.md, beside report.md, and nothing else rewritten."""
    path = out / f"report-vs-{baseline}.md"
    path.write_text(to_markdown(build_report(load_runs(study, out), baseline=baseline)) + "\n")
    return path


def write_outputs(study: Study, out: Path) -> None:
    from service.api.plots import render

    runs = load_runs(study, out)
    long = [{"arm": r.arm, "seed": r.seed, **row} for r in runs for row in r.rows]
    with (out / "sweep.csv").open("w", newline="") as f:
        write_csv(long, f, ("arm", "seed", *CSV_COLUMNS))
    report = build_report(runs, baseline="maml")
    (out / "report.md").write_text(to_markdown(report) + "\n")
    (out / "report.html").write_text(to_html(report, f"study {study.name}", curves="curves.svg"))
    (out / "curves.svg").write_bytes(render(runs, "svg", f"study {study.name}"))

    done = {(r.arm, r.seed) for r in runs if r.finished}
    missing = [run_name(a, s) for a, s in expected_runs(study, out) if (a, s) not in done]
    installed = bit_deciding_versions()
    python, cpu = installed.pop("python"), installed.pop("cpu")
    versions = ", ".join(f"{p} {v}" for p, v in installed.items())
    state = "finished" if not missing else f"UNFINISHED: {len(missing)} runs missing"
    code = (
        f"every run from the plan's commit {plan_commit(study)}"
        if study.pre_registered
        else f"written by commit {git('rev-parse', 'HEAD')}"
    )
    experiments = recorded_experiments(out)
    claims = claims_by_run(experiments)
    mixed, unrecorded = mixed_code(claims)
    spread = platforms_by_seed(claims, study)
    lines = [
        f"# Study {study.name} ({state})",
        "",
        f"Command: `{study_command(study)}`",
        "",
        f"Code: {code}; each run's claims record theirs in runs/*.json. This summary was "
        f"written with {versions}; Python {python}, on a {cpu} CPU",
        "",
        "Seeds whose arms' claims ran on more than one CPU platform: "
        + ("; ".join(platform_spread(seed, runs) for seed, runs in spread.items()) or "none"),
        "",
        "Runs whose claims did not all run one clean commit: "
        + (
            "; ".join(f"{name} ({', '.join(codes)})" for name, codes in mixed.items())
            if mixed
            else "none"
        ),
        "",
        *(
            [
                f"Runs recorded before claims carried their code ({len(unrecorded)}): their "
                "JSON's `commit` is the one checked out when the run was recorded, not "
                "necessarily the one that ran it",
                "",
            ]
            if unrecorded
            else []
        ),
        *resume_lines(experiments),
        f"Common spec fields: `{json.dumps(study.common)}`",
        "",
        "| arm | spec fields | seeds finished |",
        "|---|---|---|",
    ]
    for arm, fields in study.arms.items():
        seeds = [s for a, s in study.runs() if a == arm and (a, s) in done]
        lines.append(f"| {arm} | `{json.dumps(fields)}` | {seeds} |")
    lines += ["", f"Missing: {', '.join(missing) or 'none'}", ""]
    if (answer := sequential_answer(study, out)) is not None:
        lines += [
            f"Stopping rule `{json.dumps(study.stopping_rule)}`, {answer['state']}: "
            f"{answer['summary']}. Runs of later seeds were cancelled by the rule and are not "
            "missing (SEQUENTIAL.md, looks.svg)",
            "",
        ]
    (out / "STUDY.md").write_text("\n".join(lines))


def sequential_answer(study: Study, out: Path) -> dict[str, Any] | None:
    """A sequential study's sweep state as last written (sequential.json), if any."""
    path = out / "sequential.json"
    if study.stopping_rule is None or not path.exists():
        return None
    state: dict[str, Any] = json.loads(path.read_text())
    return state


def expected_runs(study: Study, out: Path) -> list[tuple[str, int]]:
    """The runs the study needs: a stopped sequential study's up to the pair that answered."""
    state = sequential_answer(study, out)
    if state is None or state["state"] != "stopped":
        return study.runs()
    used = study.seeds[: state["looks"][-1]["pairs"]]
    return [(arm, seed) for arm, seed in study.runs() if seed in used]


# The run most worth continuing: done, then under way, then one to retry from its checkpoint.
ADOPTION_ORDER = ("succeeded", "running", "queued", "failed")


def adopt(candidates: list[dict[str, Any]], spec: ExperimentSpec) -> dict[str, Any] | None:
    """The experiment among `candidates` with exactly this resolved spec, not cancelled.

    Idempotency keys expire (a day by default) and a study spans sessions, so the study
    looks for its runs by what they are before it submits anything.
    """
    # Both resolved by today's spec, a stored one with the defaults of its day: a run stored
    # before a field was added matches where it ran what the study asks for.
    found = [
        e
        for e in candidates
        if e["status"] in ADOPTION_ORDER and ExperimentSpec.from_stored(e["spec"]) == spec
    ]
    # The newest of a status: an older copy is a leftover of an earlier study session.
    found.sort(key=lambda e: (ADOPTION_ORDER.index(e["status"]), -e["id"]))
    return found[0] if found else None


def commit_recorded(out: Path, message: str) -> None:
    """Commit the study's folder, and nothing else, in the repository that holds it."""
    for attempt in range(20):  # another git command may hold the index for a moment
        added = subprocess.run(["git", "add", "--", "."], cwd=out, capture_output=True, text=True)
        done = added.returncode == 0 and (
            subprocess.run(
                ["git", "commit", "-q", "-m", message, "--", "."],
                cwd=out,
                capture_output=True,
                text=True,
            ).returncode
            == 0
        )
        if done:
            return
        time.sleep(1 + attempt)
    print(f"could not commit {out}: commit it by hand", flush=True)


def run_study(
    queue: list[tuple[Study, str, int]],
    results: Path,
    api: ApiClient,
    poll: float,
    retries: int,
    commit: bool = False,
) -> None:
    """Submit (or adopt) every run of `queue` not yet in results/, in its order, and record
    each as it finishes."""
    pending: dict[int, tuple[Study, str, int]] = {}
    retried: dict[int, int] = {}
    listed: dict[tuple[str, str], list[dict[str, Any]]] = {}  # (task, algorithm) -> experiments
    for study, arm, seed in queue:
        if (results / study.name / "runs" / f"{run_name(arm, seed)}.csv").exists():
            continue
        spec = spec_of(study, arm, seed)
        pair = (spec.task, spec.algorithm)
        if pair not in listed:  # one listing per pair, not one per run
            listed[pair] = api.all_experiments(task=spec.task, algorithm=spec.algorithm)
        experiment = adopt(listed[pair], spec)
        if experiment is None:
            # One key per run: the service compares the resolved specs, so a default added
            # by a later release is the same request, and a changed study gets a 409.
            key = f"{study.name}/{run_name(arm, seed)}"
            experiment = api.submit(spec.model_dump(mode="json"), idempotency_key=key)
        pending[experiment["id"]] = (study, arm, seed)
        print(
            f"{study.name}/{run_name(arm, seed)}: experiment {experiment['id']} "
            f"({experiment['status']})",
            flush=True,
        )
    while pending:
        for experiment_id, (study, arm, seed) in list(pending.items()):
            e = api.experiment(experiment_id)
            if e["status"] in ("queued", "running"):
                continue
            if e["status"] == "succeeded" or not retried_again(api, e, retried, retries):
                del pending[experiment_id]
                if e["status"] == "succeeded":
                    record_run(study, arm, seed, e, api, results, commit)
        time.sleep(poll)


def retried_again(
    api: ApiClient, experiment: dict[str, Any], retried: dict[int, int], retries: int
) -> bool:
    """A failed or cancelled run retried (it resumes from its checkpoint), `retries` times
    at most in this invocation; False once they are spent."""
    name = f"experiment {experiment['id']} (seed {experiment['seed']})"
    if retried.get(experiment["id"], 0) < retries:
        retried[experiment["id"]] = retried.get(experiment["id"], 0) + 1
        api.retry(experiment["id"])
        print(f"{name}: {experiment['status']} ({experiment['error']}); retried", flush=True)
        return True
    print(f"{name}: {experiment['status']} ({experiment['error']}); not recorded", flush=True)
    return False


def record_run(
    study: Study,
    arm: str,
    seed: int,
    e: dict[str, Any],
    api: ApiClient,
    results: Path,
    commit: bool,
) -> None:
    """A finished run into results/<study>/runs/ (its metrics CSV, its experiment with every
    claim's provenance, its trained policy), then the study's outputs rebuilt."""
    name = f"{study.name}/{run_name(arm, seed)}"
    out = results / study.name
    text = api.metrics_csv(e["id"])
    assert len(list(csv.DictReader(io.StringIO(text)))) == e["epochs_total"]
    (out / "runs").mkdir(parents=True, exist_ok=True)
    # Each claim's provenance is in e["history"]; "code" sums it up per claim.
    meta = {"experiment": e, "code": [code_of(c) for c in claims_of(e)]}
    (out / "runs" / f"{run_name(arm, seed)}.json").write_text(json.dumps(meta, indent=1))
    (out / "runs" / f"{run_name(arm, seed)}.csv").write_text(text)
    # The trained policy (torch.load-able), to evaluate it again from the files alone.
    (out / "runs" / f"{run_name(arm, seed)}.pt").write_bytes(api.policy(e["id"]))
    print(f"recorded {name} (experiment {e['id']})", flush=True)
    try:
        if study.stopping_rule is None:  # a sequential study's, once it has stopped
            write_outputs(study, out)
    except Exception as error:  # the run is on disk; --report-only rebuilds the rest
        print(f"the report was not rebuilt ({error!r}); run --report-only", flush=True)
    if commit:
        commit_recorded(out, f"study {study.name}: {run_name(arm, seed)} recorded")


def sequential_sweep(study: Study, api: ApiClient) -> dict[str, Any]:
    """The study's sweep: the one named after it (a study spans sessions), else a new one.
    One of that name asking for something else is refused: the study changed."""
    assert study.stopping_rule is not None
    settings = {k: v for k, v in study.common.items() if k != "task"}
    body = {
        "name": study.name,
        "tasks": [study.common["task"]],
        "algorithms": [fields["algorithm"] for fields in study.arms.values()],
        "seeds": list(study.seeds),
        "settings": settings,
        "stopping_rule": study.stopping_rule,
    }
    for sweep in api.sweeps():
        if sweep["name"] == study.name:
            asked = {k: sweep["request"][k] for k in ("tasks", "algorithms", "seeds", "settings")}
            if asked != {k: body[k] for k in asked}:
                sys.exit(f"sweep {sweep['id']} named {study.name} asks for something else")
            print(f"{study.name}: sweep {sweep['id']}", flush=True)
            return api.sweep_status(sweep["id"])
    made = api.sweep(body)
    print(f"{study.name}: sweep {made['id']} created", flush=True)
    return made


def run_sequential(
    study: Study, results: Path, api: ApiClient, poll: float, retries: int, commit: bool
) -> None:
    """A sequential study: its sweep runs pair by pair until its rule answers; each run is
    recorded as it succeeds, a failed one retried. Only the service reads the looks while
    the sweep runs: this prints how many pairs are complete, never an interval, and writes
    the looks and the answer (sequential.json, SEQUENTIAL.md: the sweep's report, looks.svg)
    once the sweep has stopped."""
    out = results / study.name
    arm_of = {fields["algorithm"]: arm for arm, fields in study.arms.items()}
    sweep_id = sequential_sweep(study, api)["id"]
    retried: dict[int, int] = {}
    given_up: set[int] = set()
    pairs_done = -1
    while True:
        sweep = api.sweep_status(sweep_id)
        stopped = sweep["sequential"]["state"] == "stopped"
        for e in sweep["experiments"]:
            arm = arm_of[e["algorithm"]]
            if (out / "runs" / f"{run_name(arm, e['seed'])}.csv").exists():
                continue
            if e["status"] == "succeeded":
                record_run(study, arm, e["seed"], e, api, results, commit)
                continue
            unfinished = e["status"] == "failed" or (e["status"] == "cancelled" and not stopped)
            if not unfinished or e["id"] in given_up:
                continue
            if not retried_again(api, e, retried, retries):
                given_up.add(e["id"])
        if len(sweep["sequential"]["differences"]) != pairs_done:
            pairs_done = len(sweep["sequential"]["differences"])
            print(f"{study.name}: {pairs_done} pairs complete", flush=True)
        active = [e for e in sweep["experiments"] if e["status"] in ("queued", "running")]
        if stopped and not active:
            state = sweep["sequential"]
            (out / "sequential.json").write_text(json.dumps(state, indent=1) + "\n")
            (out / "SEQUENTIAL.md").write_text(api.sweep_report(sweep_id))
            (out / "looks.svg").write_bytes(api.sweep_looks(sweep_id))
            write_outputs(study, out)
            print(f"{study.name}: {state['summary']}", flush=True)
            if commit:
                commit_recorded(out, f"study {study.name}: stopped, {state['verdict']}")
            return
        if not active and given_up:
            return
        time.sleep(poll)


def suite_of(study: Study) -> str | None:
    return next(
        (suite for suite, runs in SUITES.items() if any(run[0] == study.name for run in runs)),
        None,
    )


def study_command(study: Study) -> str:
    """The command that runs (or resumes) the study: its suite's, where it belongs to one."""
    suite = suite_of(study)
    which = ["--suite", suite] if suite else ["--study", study.name]
    return shlex.join(["python", "benchmarks/study.py", *which])


def suite_queue(suite: str) -> list[tuple[Study, str, int]]:
    """The suite's runs in its order."""
    return [(STUDIES[name], arm, seed) for name, arm, seed in SUITES[suite]]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--study", choices=sorted(STUDIES), default="reach-v3-2e6")
    p.add_argument("--suite", choices=sorted(SUITES), help="run a suite's studies, in its order")
    p.add_argument("--seeds", type=int, nargs="+", help="default: the study's own")
    p.add_argument("--arms", nargs="+", help="default: every arm of the study")
    p.add_argument("--url", help="a running service; default: start one here")
    p.add_argument("--results", type=Path, default=ROOT / "results")
    p.add_argument(
        "--data", type=Path, help="the started service's data; default runs/study/NAME (or SUITE)"
    )
    p.add_argument("--report-only", action="store_true")
    p.add_argument(
        "--versus", metavar="ARM", help="only write report-vs-ARM.md: every arm paired against ARM"
    )
    p.add_argument("--poll", type=float, default=10.0)
    p.add_argument("--retries", type=int, default=2, help="per failed run, in this invocation")
    p.add_argument("--commit", action="store_true", help="commit each recorded run (git)")
    p.add_argument(
        "--resume-point",
        type=Path,
        help="a database copy to resume from where --data has none, written again (less the "
        "kept policies) when the service stops; committed with --commit",
    )
    args = p.parse_args()

    if args.suite:
        if args.seeds or args.arms or args.versus:
            p.error("--suite runs its own arms and seeds; name --study for --seeds/--arms/--versus")
        queue = suite_queue(args.suite)
        studies = list({study.name: study for study, _, _ in queue}.values())
    else:
        study = STUDIES[args.study]
        if args.seeds:
            study = replace(study, seeds=tuple(args.seeds))
        if args.arms:
            unknown = set(args.arms) - set(study.arms)
            if unknown:
                p.error(f"unknown arms {sorted(unknown)}; the study has {sorted(study.arms)}")
            study = replace(study, arms={a: study.arms[a] for a in args.arms})
        if args.versus:
            if args.versus not in study.arms:
                p.error(
                    f"--versus: unknown arm {args.versus!r}; the study has {sorted(study.arms)}"
                )
            print(f"wrote {write_versus(study, args.results / study.name, args.versus)}")
            return
        queue = [(study, arm, seed) for arm, seed in study.runs()]
        studies = [study]
    for study in studies:
        (args.results / study.name).mkdir(parents=True, exist_ok=True)
    if args.report_only:
        for study in studies:
            write_outputs(study, args.results / study.name)
        return
    for study in studies:
        if study.pre_registered and (refusal := check_frozen(study)):
            sys.exit(refusal)

    server = None
    url = args.url
    if url is None:
        data = args.data or ROOT / "runs" / "study" / (args.suite or studies[0].name)
        if args.resume_point is not None:
            restore_resume_point(data, args.resume_point)
        try:
            server = LocalService(data, own_ray=False).start(timeout=300)
        except RuntimeError as error:
            sys.exit(str(error))
        url = server.url
        print(f"service at {url} (data in {data})", flush=True)
    try:
        if studies[0].stopping_rule is not None:
            run_sequential(
                studies[0], args.results, ApiClient(url), args.poll, args.retries, args.commit
            )
        else:
            run_study(queue, args.results, ApiClient(url), args.poll, args.retries, args.commit)
    finally:
        if server is not None:
            server.stop(timeout=600)  # graceful: the running epoch is checkpointed first
            if args.resume_point is not None:
                save_resume_point(server.data_dir, args.resume_point)
                if args.commit:
                    name = args.suite or studies[0].name
                    commit_recorded(args.resume_point.parent, f"study: the resume point of {name}")
    for study in studies:
        if study.stopping_rule is None or sequential_answer(study, args.results / study.name):
            write_outputs(study, args.results / study.name)  # a sequential one's once stopped
            print(f"wrote {args.results / study.name}")


def save_resume_point(data: Path, target: Path) -> None:
    """The service's database, for a fresh machine to resume from: a consistent copy (SQLite's
    backup API), less the kept policies (a finished run's is in its runs/*.pt; a resume needs
    the checkpoints only), vacuumed."""
    import sqlite3

    from service.storage.db import backup_sqlite

    target.parent.mkdir(parents=True, exist_ok=True)
    partial = target.with_name(target.name + ".partial")
    partial.unlink(missing_ok=True)
    backup_sqlite(f"sqlite:///{data / 'metarl.sqlite'}", partial)
    db = sqlite3.connect(partial)
    with db:
        db.execute("DELETE FROM policy_snapshots")
    db.execute("VACUUM")
    db.close()
    partial.replace(target)


def restore_resume_point(data: Path, source: Path) -> None:
    """A fresh machine's data from the resume point; a surviving database is kept."""
    if source.exists() and not (data / "metarl.sqlite").exists():
        data.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(source, data / "metarl.sqlite")
        print(f"resumed from {source}", flush=True)


def stop_on_sigterm(signum: int, frame: object) -> None:
    sys.exit(128 + signum)  # unwinds through main's finally: the service stops gracefully


if __name__ == "__main__":
    os.environ.setdefault("PYTHONUNBUFFERED", "1")
    signal.signal(signal.SIGTERM, stop_on_sigterm)
    main()
