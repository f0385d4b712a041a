"""`metarl run` and `metarl evaluate`: an experiment, or a trained policy's score, computed in
this process (and its local Ray), with no service."""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import time
from collections.abc import Iterator
from pathlib import Path

from core.run.metrics import SCALAR_COLUMNS, CsvWriter, EpochMetrics
from core.specs.model import ExperimentSpec
from service.cli.remote import client
from service.cli.spec_flags import spec_fields
from service.files import PRIVATE_FILE, open_private, write_private


def format_progress(m: EpochMetrics, epochs: int, seconds_so_far: float, epochs_done: int) -> str:
    """One line per epoch, numbered from 0 as metrics.csv numbers it: a progress bar, success
    before/after adaptation and at meta-test; after the last, the final meta-test's score."""
    eta = seconds_so_far / max(epochs_done, 1) * (epochs - m.epoch - 1)
    filled = round(20 * (m.epoch + 1) / epochs)
    test = "  -  " if m.test_success is None else f"{m.test_success:.2f}"
    final = ""
    if m.final_test_success is not None:
        mean = m.final_test_success_mean_action
        final = f"\nfinal meta-test: success {m.final_test_success:.3f} (sampled actions)" + (
            "" if mean is None else f", {mean:.3f} (mean action)"
        )
    return (
        f"[{'#' * filled}{'.' * (20 - filled)}] epoch {m.epoch:>4} of 0-{epochs - 1}  "
        f"steps {m.env_steps:.2e}  success pre {m.train_success_pre:.2f} "
        f"post {m.train_success_post:.2f} test {test}  kl {m.mean_kl:.4f} ls {m.ls_step:>2}  "
        f"{m.epoch_seconds:6.1f} s  ETA {int(eta // 60)}m{int(eta % 60):02d}s{final}"
    )


class RunRecorder:
    """metrics.csv (flushed every epoch) and TensorBoard scalars in one output folder."""

    def __init__(self, out: Path) -> None:
        from torch.utils.tensorboard import SummaryWriter

        self._file = os.fdopen(open_private(out / "metrics.csv"), "w", newline="")
        self._csv = CsvWriter(self._file)
        self._tb = SummaryWriter(log_dir=str(out))
        # TensorBoard opens its event file with the process's umask: made the owner's here.
        for event_file in out.glob("events.out.tfevents.*"):
            event_file.chmod(PRIVATE_FILE)

    def record(self, m: EpochMetrics) -> None:
        row = m.to_row()
        self._csv.write(row)
        self._file.flush()
        for name in SCALAR_COLUMNS:
            if row[name] is not None:
                self._tb.add_scalar(name, row[name], global_step=m.env_steps)

    def close(self) -> None:
        self._file.close()
        self._tb.close()


def build_spec(args: argparse.Namespace) -> ExperimentSpec:
    return ExperimentSpec(**spec_fields(args))


def cmd_run(args: argparse.Namespace) -> int:
    spec = build_spec(args)
    out = Path(args.out)
    write_private(out / "spec.json", spec.model_dump_json(indent=2))
    recorder = RunRecorder(out)
    started = time.perf_counter()
    try:
        for done, m in enumerate(iterate_run(spec, args), start=1):
            recorder.record(m)
            print(format_progress(m, spec.epochs, time.perf_counter() - started, done), flush=True)
    finally:
        recorder.close()
    print(f"wrote {out / 'metrics.csv'}")
    return 0


def iterate_run(spec: ExperimentSpec, args: argparse.Namespace) -> Iterator[EpochMetrics]:
    if args.in_process:
        from core.run.experiment import run_in_process

        yield from run_in_process(spec)
        return

    import ray

    from workers.cluster import connect_ray
    from workers.runner import ExperimentRunner

    connect_ray(args.ray_address)
    try:
        with ExperimentRunner(spec, rollout_workers=args.rollout_workers) as runner:
            yield from runner.epochs()
    finally:
        ray.shutdown()


def cmd_evaluate(args: argparse.Namespace) -> int:
    from core.algo.policy import read_policy_file
    from core.run.evaluation import metaworld_score, per_goal_score

    if args.policy:
        data = Path(args.policy).read_bytes()
    else:
        data = client(args).policy(args.id, args.epoch)
    theta, about = read_policy_file(data)
    spec = ExperimentSpec.model_validate(about["spec"])
    print(
        f"experiment {about['experiment_id']} after epoch {about['epoch']}: {spec.task}, "
        f"{spec.algorithm}, seed {spec.seed}; one inner step on {spec.episodes_per_task} "
        "adaptation episodes per goal",
        flush=True,
    )
    metaworld = metaworld_score(spec, theta, args.rounds, args.envs, args.evaluation_episodes)
    print(
        f"Meta-World's metalearning_evaluation ({args.rounds} rounds x {args.envs} envs, "
        f"{args.evaluation_episodes} episodes each): success {metaworld.success:.3f}, "
        f"return {metaworld.mean_return:.1f}",
        flush=True,
    )
    per_goal = per_goal_score(spec, theta)
    print(
        f"per-goal count ({per_goal.goals} test goals once): first episode after adaptation "
        f"{per_goal.first_episode_success:.3f}, mean of {spec.episodes_per_task} episodes "
        f"{per_goal.mean_success:.3f}"
    )
    if args.json:
        result = {
            "experiment_id": about["experiment_id"],
            "epoch": about["epoch"],
            "metaworld": dataclasses.asdict(metaworld),
            "per_goal": dataclasses.asdict(per_goal),
        }
        write_private(Path(args.json), json.dumps(result, indent=2) + "\n")
        print(f"wrote {args.json}")
    return 0
