"""The memory of a rollout actor's envs: RSS as it builds K envs of each class of a task set.

    python benchmarks/env_memory.py --task ML10 --backend batched

An actor keeps the K envs of up to `core.envs.tasks.CLASSES_KEPT` classes; this builds them as an
actor meets them (train classes, then held-out ones), resets each group once, and prints
the process's resident memory after each class.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from core.envs.tasks import GOALS_PER_CLASS, Benchmark, EnvConfig, EpisodeEnvs, TaskRef, set_classes


def resident_mb() -> float:
    status = Path("/proc/self/status").read_text()
    return int(status.split("VmRSS:")[1].split()[0]) / 1024


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--task", default="ML10")
    p.add_argument("--backend", default="batched", choices=["metaworld", "fast", "batched"])
    p.add_argument("--episodes", type=int, default=10, help="K, the envs of a class")
    args = p.parse_args()
    print(f"before the benchmark: {resident_mb():.0f} MB")
    envs = EpisodeEnvs(Benchmark(EnvConfig(args.task, 0, args.backend)), args.episodes)
    print(f"benchmark built: {resident_mb():.0f} MB; classes kept: {envs.classes_kept}")
    for split in ("train", "test"):
        for c, name in enumerate(set_classes(args.task, split)):
            group, task = envs.for_task(TaskRef(split, c * GOALS_PER_CLASS))
            group.reset(task)
            print(f"{split:>5} {name:<28} {resident_mb():6.0f} MB", flush=True)


if __name__ == "__main__":
    main()
