"""Every random stream of an experiment, by name.

Each draw is a pure function of the experiment seed and of where it is used (epoch, phase,
slot), never of a running generator: a resumed run, a re-run group after a dead actor and
a run split over any number of workers draw the same numbers without checkpointing any RNG
state. The salts keep the streams apart; changing one changes every result of the project
(`tests/run/test_golden.py` and `metarl doctor` fail), so they are fixed forever.

    stream                 key                                   used by
    task draw              (seed, epoch, TASK_DRAW)              the epoch's meta-batch
    held-out tasks         (seed, TEST_TASKS)                    the fixed meta-test tasks
    action noise           (seed, epoch, phase, slot)            one episode group
    SPSA perturbation      (seed, epoch, SPSA_PERTURBATION)      Delta_n of the weight update
    weight permutation     (seed, epoch, WEIGHT_PERMUTATION)     the permuted-weights control
    evaluation noise       (seed, EVALUATION_NOISE)              Meta-World's evaluator's agent
    policy initialisation  torch.Generator(seed)                 theta_0
"""

from __future__ import annotations

import numpy as np

TASK_DRAW = 0x7A5C
TEST_TASKS = 0x7E57
SPSA_PERTURBATION = 0x5B5A
WEIGHT_PERMUTATION = 0x9E3D
EVALUATION_NOISE = 0xE7A1


def task_draw(seed: int, epoch: int) -> np.random.Generator:
    return np.random.default_rng([seed, epoch, TASK_DRAW])


def test_tasks(seed: int) -> np.random.Generator:
    return np.random.default_rng([seed, TEST_TASKS])


def action_noise(seed: int, epoch: int, phase: int, slot: int) -> np.random.Generator:
    return np.random.default_rng([seed, epoch, phase, slot])


def spsa_perturbation(seed: int, epoch: int) -> np.random.Generator:
    return np.random.default_rng([seed, epoch, SPSA_PERTURBATION])


def weight_permutation(seed: int, epoch: int) -> np.random.Generator:
    return np.random.default_rng([seed, epoch, WEIGHT_PERMUTATION])


def evaluation_noise(seed: int) -> np.random.Generator:
    """One running stream: Meta-World's evaluator steps its envs itself, in its own order."""
    return np.random.default_rng([seed, EVALUATION_NOISE])
