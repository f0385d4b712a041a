"""EnvPool's raw Meta-World rate, for `throughput.py --envpool-python` (run in a venv with
envpool installed; imports nothing of this project):

    /path/to/envpool-venv/bin/python benchmarks/envpool_rate.py reach-v3 20000 2

Prints env steps per second of `processes` envs stepped with random actions on as many
threads (EnvPool's C++ port of Meta-World v3; it draws a new goal at every reset).
"""

import sys
import time

import envpool
import numpy as np


def envpool_id(task: str) -> str:
    """reach-v3 -> MetaWorld/Reach-v3, peg-insert-side-v3 -> MetaWorld/PegInsertSide-v3."""
    words = task.removesuffix("-v3").split("-")
    return "MetaWorld/" + "".join(w.capitalize() for w in words) + "-v3"


def main() -> None:
    task, steps, threads = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
    env = envpool.make(
        envpool_id(task), env_type="gymnasium", num_envs=threads, batch_size=threads,
        num_threads=threads,
    )  # fmt: skip
    env.reset()
    actions = np.random.default_rng(0).uniform(-1, 1, (steps // threads, threads, 4))
    started = time.perf_counter()
    for action in actions:
        env.step(action.astype(np.float32))
    print((steps // threads) * threads / (time.perf_counter() - started))


if __name__ == "__main__":
    main()
