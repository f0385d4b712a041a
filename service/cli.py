"""`metarl`: run one experiment here, or serve / talk to the experiment service."""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from core.metrics import CSV_COLUMNS, EpochMetrics
from core.spec import ALGORITHMS, ExperimentSpec, parse_overrides


def format_validation_error(error: ValidationError) -> str:
    lines = []
    for item in error.errors():
        where = ".".join(str(p) for p in item["loc"]) or "spec"
        lines.append(f"  {where}: {item['msg']}")
    return "invalid experiment spec:\n" + "\n".join(lines)


def format_progress(m: EpochMetrics, epochs: int, seconds_so_far: float, epochs_done: int) -> str:
    eta = seconds_so_far / max(epochs_done, 1) * (epochs - m.epoch - 1)
    test = "  -  " if m.test_success is None else f"{m.test_success:.2f}"
    return (
        f"epoch {m.epoch + 1:>4}/{epochs}  steps {m.env_steps:.2e}  "
        f"success pre {m.train_success_pre:.2f} post {m.train_success_post:.2f} test {test}  "
        f"kl {m.mean_kl:.4f} ls {m.ls_step:>2}  {m.epoch_seconds:6.1f} s  "
        f"ETA {int(eta // 60)}m{int(eta % 60):02d}s"
    )


class RunRecorder:
    """metrics.csv (flushed every epoch) and TensorBoard scalars in one output folder."""

    def __init__(self, out: Path) -> None:
        from torch.utils.tensorboard import SummaryWriter

        out.mkdir(parents=True, exist_ok=True)
        self._file = (out / "metrics.csv").open("w", newline="")
        self._csv = csv.DictWriter(self._file, fieldnames=list(CSV_COLUMNS))
        self._csv.writeheader()
        self._tb = SummaryWriter(log_dir=str(out))

    def record(self, m: EpochMetrics) -> None:
        row = m.to_row()
        self._csv.writerow({k: "" if v is None else v for k, v in row.items()})
        self._file.flush()
        for name in (
            "train_success_pre",
            "train_success_post",
            "train_return_pre",
            "train_return_post",
            "test_success",
            "test_return",
            "mean_kl",
            "ls_step",
            "meta_loss",
            "epoch_seconds",
        ):
            if row[name] is not None:
                self._tb.add_scalar(name, row[name], global_step=m.env_steps)

    def close(self) -> None:
        self._file.close()
        self._tb.close()


def build_spec(args: argparse.Namespace) -> ExperimentSpec:
    fields: dict[str, Any] = parse_overrides(args.set or [])
    for name in (
        "task",
        "algorithm",
        "seed",
        "preset",
        "epochs",
        "meta_batch_size",
        "episodes_per_task",
        "max_episode_steps",
        "eval_every",
    ):
        value = getattr(args, name, None)
        if value is not None:
            fields[name] = value
    return ExperimentSpec(**fields)


def cmd_run(args: argparse.Namespace) -> int:
    import time

    spec = build_spec(args)
    out = Path(args.out)
    (out).mkdir(parents=True, exist_ok=True)
    (out / "spec.json").write_text(spec.model_dump_json(indent=2))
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


def iterate_run(spec: ExperimentSpec, args: argparse.Namespace):
    from core.envs import ML1Benchmark
    from core.experiment import run_epochs
    from core.learner import MetaLearner
    from core.sampling import LocalSampler

    learner = MetaLearner(spec)
    sampler = LocalSampler(
        ML1Benchmark(spec.task, spec.seed),
        learner.policy,
        spec.episodes_per_task,
        spec.max_episode_steps,
    )
    yield from run_epochs(spec, sampler, learner)


def add_spec_flags(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--task", required=True, help="ML1 task, e.g. reach-v3 (or the paper's reach-v2)"
    )
    p.add_argument("--algorithm", choices=ALGORITHMS, default=None)
    p.add_argument("--seed", type=int)
    p.add_argument("--preset", choices=("paper", "standard"))
    p.add_argument("--epochs", type=int)
    p.add_argument("--meta-batch-size", type=int)
    p.add_argument("--episodes-per-task", type=int)
    p.add_argument("--max-episode-steps", type=int)
    p.add_argument("--eval-every", type=int)
    p.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        help="any other spec field, e.g. --set inner_lr=0.05 (repeatable)",
    )


def make_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="metarl", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)

    run = sub.add_parser("run", help="run one experiment in this process")
    add_spec_flags(run)
    run.add_argument("--out", required=True, help="output folder for metrics.csv and TensorBoard")
    run.set_defaults(func=cmd_run)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = make_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except ValidationError as error:
        print(format_validation_error(error), file=sys.stderr)
        return 2
    except ValueError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
