"""Sampling throughput: the raw environment, the paper's runner, and this project's Ray path.

    python benchmarks/throughput.py --tasks reach-v3 push-v3 door-open-v3 --rounds 2 \
        --envpool-python /path/to/venv-with-envpool/bin/python

For each task, in alternating rounds (the machine is shared; medians are quoted):
  1. limit: raw metaworld `env.step` with random actions, one process per core, summed;
  1f. the same on the fast env path (`env_backend: fast`, the default; core/envs/fast.py);
  1e. with --envpool-python: EnvPool's C++ Meta-World, as many envs as cores on as many
            threads (benchmarks/envpool_rate.py, run by that interpreter);
  2. paper: one process, one env, one policy forward per step (the paper's Runner);
  3. sampling: this project's two sampling phases of a training epoch on Ray (T tasks x K
            episodes x 500 steps each, adaptations included), on all cores;
  3b. the same with a barrier between the phases (all D_i, then all adaptations, then all
            D'_i), as before the phases were pipelined;
  3n. the same sampler with no adaptation: D'_i collected with theta, no learner call
            (--sampling-only), so 3n against 3 is what the adaptations and the learner's
            traffic cost sampling;
  4. epoch: the same plus the meta-update (no meta-test), and the learner's share of it;
  4f. the epoch on the fast env path;
  4m. the epoch on metaworld's envs with `curvature: gauss-newton` on every step (the
            default curvature: the exact update's matrix and gradient to float rounding);
  4g, 4fg. the epoch with the cheap curvature (Gauss-Newton products on every 5th
            step, `curvature: gauss-newton`, `curvature_subsample: 5`), on metaworld and on
            the fast env path;
  4d. the default epoch since 0.3.0: the fast env path and `curvature: gauss-newton`.
With --physics, the columns are measured against the physics alone instead:
  P. physics: MuJoCo's `mj_step(nstep=frame_skip)` then `mj_forward` on the task's model, the
            two calls Meta-World's `step` makes, one process per core, random actions (the
            mocap targets of the same random actions, computed before the clock starts; the
            resets every 500 steps off the clock, which every other column pays for);
  1, 1f. raw metaworld and fast `env.step`, as above;
  1b. the batched env path (core/envs/batched.py): K = 10 envs of the task stepped as one,
            one process per core;
  3d. sampling of a default epoch on Ray (the batched path where it covers the task);
  4d. the default epoch, and the meta-update's share of it;
every rate also as a ratio to P of the same round.
Columns 4 and 4f name `curvature: exact` (Pearlmutter's product, the default before 0.3.0).
Each column's actors build their envs before they are timed, as in an experiment's epochs
after the first.
Each epoch column has its own learner (its own theta, updated once a round).
Every rate is also given as a ratio to 1, the raw metaworld limit of the same round.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import statistics
import subprocess
import time
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np
import torch

from core.algo.policy import init_params, to_numpy
from core.algo.sampling import Phase, SeedKey, collect_episodes
from core.envs.tasks import Benchmark, EnvConfig, TaskRef, sample_train_tasks
from core.run.experiment import adapt_and_sample, rollout_request
from core.specs.model import ExperimentSpec

HORIZON = 500


def raw_env_steps(task_name: str, n_steps: int, seed: int, env_backend: str) -> float:
    bench = Benchmark(EnvConfig(task_name, seed, env_backend))  # type: ignore[arg-type]
    env = bench.make_env(task_name)
    rng = np.random.default_rng(seed)
    actions = rng.uniform(-1, 1, size=(n_steps, 4)).astype(np.float32)
    env.set_task(bench.task(TaskRef("train", seed % 50)))
    env.reset()
    started = time.perf_counter()
    for t in range(n_steps):
        if t % HORIZON == 0 and t:
            env.reset()
        env.step(actions[t])
    return n_steps / (time.perf_counter() - started)


def physics_steps(task_name: str, n_steps: int, seed: int, env_backend: str) -> float:
    """MuJoCo alone: the two calls of Meta-World's step on the task's model and data."""
    import mujoco

    bench = Benchmark(EnvConfig(task_name, seed, "metaworld"))
    env = bench.make_env(task_name)
    env.set_task(bench.task(TaskRef("train", seed % 50)))
    env.reset()
    rng = np.random.default_rng(seed)
    actions = rng.uniform(-1, 1, size=(n_steps, 4))
    controls = np.stack((actions[:, 3], -actions[:, 3]), axis=1)
    targets = np.empty((n_steps, 3))
    target = env.data.mocap_pos[0].copy()
    for t in range(n_steps):  # the mocap targets the same actions would set, precomputed
        if t % HORIZON == 0:
            target = env.data.mocap_pos[0].copy()
        target = np.clip(target + actions[t, :3] * env.action_scale, env.mocap_low, env.mocap_high)
        targets[t] = target
    model, data, frame_skip = env.model, env.data, env.frame_skip
    mocap, ctrl = data.mocap_pos, data.ctrl
    elapsed = 0.0
    for start in range(0, n_steps, HORIZON):
        if start:
            env.reset()  # as often as an episode resets, but off the clock: physics only
        started = time.perf_counter()
        for t in range(start, min(start + HORIZON, n_steps)):
            mocap[0] = targets[t]
            ctrl[:] = controls[t]
            mujoco.mj_step(model, data, nstep=frame_skip)
            mujoco.mj_forward(model, data)
        elapsed += time.perf_counter() - started
    return n_steps / elapsed


def batched_env_steps(task_name: str, n_steps: int, seed: int, env_backend: str) -> float:
    """K = 10 envs of one task stepped as one group on the batched path, random actions."""
    k = 10
    bench = Benchmark(EnvConfig(task_name, seed, "batched"))
    group = bench.group([bench.make_env(task_name) for _ in range(k)], task_name)
    task = bench.task(TaskRef("train", seed % 50))
    steps = max(1, n_steps // k)
    actions = np.random.default_rng(seed).uniform(-1, 1, (steps, k, 4)).astype(np.float32)
    group.reset(task)
    started = time.perf_counter()
    for t in range(steps):
        if t % HORIZON == 0 and t:
            group.reset(task)
        group.step(actions[t])
    return steps * k / (time.perf_counter() - started)


STEPPERS = {"env": raw_env_steps, "physics": physics_steps, "batched": batched_env_steps}


def limit(
    task_name: str,
    n_steps: int,
    processes: int,
    env_backend: str = "metaworld",
    stepper: str = "env",
) -> float:
    """The summed rate of one stepping loop per process, `processes` at once."""
    jobs = [(task_name, n_steps, i, env_backend) for i in range(processes)]
    with mp.get_context("spawn").Pool(processes) as pool:
        rates = pool.starmap(STEPPERS[stepper], jobs)
    return sum(rates)


def envpool_limit(python: str | None, task_name: str, n_steps: int, processes: int) -> float:
    """EnvPool's raw rate from another interpreter; NaN without one (the column shows nan)."""
    if python is None:
        return float("nan")
    script = Path(__file__).with_name("envpool_rate.py")
    command = [python, str(script), task_name, str(n_steps * processes), str(processes)]
    done = subprocess.run(command, capture_output=True, text=True, check=True)
    return float(done.stdout.split()[-1])


def paper_runner(spec: ExperimentSpec, episodes: int) -> float:
    """One env, one forward per step: the same code path with K = 1."""
    torch.set_num_threads(1)
    bench = Benchmark(spec.env_config())
    env = bench.make_env(spec.task)
    policy = spec.policy_config()
    params = to_numpy(init_params(policy, spec.seed))
    started = time.perf_counter()
    for e in range(episodes):
        seed = SeedKey(spec.seed, 0, Phase.TRAIN_PRE, e)
        group = bench.group([env], spec.task)
        collect_episodes(group, bench.task(TaskRef("train", e)), policy, params, seed, HORIZON)
    return episodes * HORIZON / (time.perf_counter() - started)


def ray_epoch(
    spec: ExperimentSpec, sampler, learner, epoch: int, update: bool = True
) -> tuple[float, float, float]:
    """One training epoch on the real path: (env steps, sampling seconds, meta-update seconds).

    Sampling covers both phases and the adaptations between them, as an epoch runs them.
    Without `update` the meta-update is skipped (0 seconds) and theta stays as it is.
    """
    tasks = sample_train_tasks(spec.task, spec.meta_batch_size, spec.seed, epoch)
    started = time.perf_counter()
    phases = (Phase.TRAIN_PRE, Phase.TRAIN_POST)
    pre, post = adapt_and_sample(spec, sampler, learner, tasks, epoch, phases)
    sampled = learned = time.perf_counter()
    if update:
        learner.meta_update(post, epoch, [t.index for t in tasks])
        learned = time.perf_counter()
    steps = sum(b.n_steps for b in pre + post)
    return steps, sampled - started, learned - sampled


def barrier_sampling(spec: ExperimentSpec, sampler, learner, epoch: int) -> float:
    """Env steps per second of both phases, each task's D'_i only after every D_j is in."""
    tasks = sample_train_tasks(spec.task, spec.meta_batch_size, spec.seed, epoch)
    started = time.perf_counter()
    theta = learner.policy_params()
    pre = sampler.sample(
        [rollout_request(spec, t, theta, epoch, Phase.TRAIN_PRE, i) for i, t in enumerate(tasks)]
    )
    adapted = learner.adapt(pre)
    post = sampler.sample(
        [
            rollout_request(spec, t, p, epoch, Phase.TRAIN_POST, i)
            for i, (t, p) in enumerate(zip(tasks, adapted, strict=True))
        ]
    )
    return sum(b.n_steps for b in pre + post) / (time.perf_counter() - started)


def unadapted_sampling(spec: ExperimentSpec, sampler, learner, epoch: int) -> float:
    """Env steps per second of both phases through the same sampler, D'_i collected with
    theta instead of theta'_i: the learner is asked for theta once and for nothing else."""
    tasks = sample_train_tasks(spec.task, spec.meta_batch_size, spec.seed, epoch)
    started = time.perf_counter()
    theta = learner.policy_params()
    pre = [rollout_request(spec, t, theta, epoch, Phase.TRAIN_PRE, i) for i, t in enumerate(tasks)]
    pre_batches, post_batches = sampler.sample_then(
        pre,
        lambda i, _: rollout_request(spec, tasks[i], theta, epoch, Phase.TRAIN_POST, i),
    )
    return sum(b.n_steps for b in pre_batches + post_batches) / (time.perf_counter() - started)


def pipelined_sampling(spec: ExperimentSpec, sampler, learner, epoch: int) -> float:
    """Env steps per second of both phases as an epoch samples them (column 3)."""
    steps, sample_s, _ = ray_epoch(spec, sampler, learner, epoch, update=False)
    return steps / sample_s


SAMPLING_VARIANTS = {"3": pipelined_sampling, "3b": barrier_sampling, "3n": unadapted_sampling}


def sampling_only(tasks: list[str], rounds: int, steps: int, cpus: int) -> None:
    """Columns 1, 3, 3b and 3n on metaworld's envs, on one warm sampler and learner per
    task; each round times the raw limit, then the three in a rotated order."""
    from workers.learner import RemoteLearner
    from workers.rollout import RaySampler

    print(
        f"{'task':<16}{'1 limit':>9}{'3 sample':>10}{'3b':>7}{'3n':>7}"
        f"{'3/1':>6}{'3b/1':>6}{'3n/1':>6}{'3/3n':>6}   ({rounds} rounds, medians)"
    )
    for task in tasks:
        spec = ExperimentSpec(task=task, env_backend="metaworld")
        learner, sampler = RemoteLearner(spec), RaySampler(spec.sampler_config(), cpus)
        sampler.prepare(TaskRef("train", 0))
        figures: dict[str, list[float]] = defaultdict(list)
        names = list(SAMPLING_VARIANTS)
        for r in range(rounds):
            figures["1"].append(limit(task, steps, cpus))
            for name in names[r % 3 :] + names[: r % 3]:
                figures[name].append(SAMPLING_VARIANTS[name](spec, sampler, learner, r))
        sampler.shutdown()
        learner.shutdown()
        m = {name: statistics.median(values) for name, values in figures.items()}
        per_round = [a / b for a, b in zip(figures["3"], figures["3n"], strict=True)]
        print(
            f"{task:<16}{m['1']:>9.0f}{m['3']:>10.0f}{m['3b']:>7.0f}{m['3n']:>7.0f}"
            f"{m['3'] / m['1']:>6.2f}{m['3b'] / m['1']:>6.2f}{m['3n'] / m['1']:>6.2f}"
            f"{statistics.median(per_round):>6.2f}",
            flush=True,
        )
        print("  3/3n by round: " + " ".join(f"{x:.3f}" for x in per_round))


def raw_only(
    tasks: list[str], rounds: int, steps: int, processes: int, envpool: str | None
) -> None:
    print(
        f"{'task':<28}{'1 limit':>9}{'1f fast':>9}{'1e pool':>9}{'1f/1':>6}{'1e/1':>6}"
        f"   ({rounds} rounds, medians)"
    )
    for task in tasks:
        rates: dict[str, list[float]] = defaultdict(list)
        for r in range(rounds):
            for backend in ("metaworld", "fast") if r % 2 == 0 else ("fast", "metaworld"):
                rates[backend].append(limit(task, steps, processes, backend))
            rates["envpool"].append(envpool_limit(envpool, task, steps, processes))
        base, fast, pool = (statistics.median(rates[b]) for b in ("metaworld", "fast", "envpool"))
        print(
            f"{task:<28}{base:>9.0f}{fast:>9.0f}{pool:>9.0f}{fast / base:>6.2f}{pool / base:>6.2f}",
            flush=True,
        )


def against_physics(tasks: list[str], rounds: int, steps: int, cpus: int) -> None:
    """Columns P, 1, 1f, 1b, 3d and 4d, each also as a ratio to P of the same round."""
    from workers.learner import RemoteLearner
    from workers.rollout import RaySampler

    raw = {
        "P": ("metaworld", "physics"),
        "1": ("metaworld", "env"),
        "1f": ("fast", "env"),
        "1b": ("batched", "batched"),
    }
    print(
        f"{'task':<18}{'P':>7}{'1':>7}{'1f':>7}{'1b':>7}{'3d':>7}{'4d':>7}"
        f"{'1/P':>6}{'1f/P':>6}{'1b/P':>6}{'3d/P':>6}{'4d/P':>6}{'learn':>7}{'epoch s':>8}"
        f"   ({rounds} rounds, medians of per-round ratios)"
    )
    for task in tasks:
        spec = ExperimentSpec(task=task)  # the defaults: batched where it covers the task
        learner, sampler = RemoteLearner(spec), RaySampler(spec.sampler_config(), cpus)
        sampler.prepare(TaskRef("train", 0))
        figures: dict[str, list[float]] = defaultdict(list)
        names = list(raw)
        for r in range(rounds):
            for name in names[r % 4 :] + names[: r % 4]:  # rotated, so none always goes first
                backend, stepper = raw[name]
                figures[name].append(limit(task, steps, cpus, backend, stepper))
            env_steps, sample_s, learn_s = ray_epoch(spec, sampler, learner, r)
            figures["3d"].append(env_steps / sample_s)
            figures["4d"].append(env_steps / (sample_s + learn_s))
            figures["learn"].append(learn_s / (sample_s + learn_s))
            figures["epoch s"].append(sample_s + learn_s)
        sampler.shutdown()
        learner.shutdown()
        m = {name: statistics.median(values) for name, values in figures.items()}
        ratio = {
            name: statistics.median(a / p for a, p in zip(figures[name], figures["P"], strict=True))
            for name in ("1", "1f", "1b", "3d", "4d")
        }
        print(
            f"{task:<18}{m['P']:>7.0f}{m['1']:>7.0f}{m['1f']:>7.0f}{m['1b']:>7.0f}"
            f"{m['3d']:>7.0f}{m['4d']:>7.0f}"
            + "".join(f"{ratio[n]:>6.2f}" for n in ("1", "1f", "1b", "3d", "4d"))
            + f"{m['learn']:>7.2f}{m['epoch s']:>8.1f}",
            flush=True,
        )
        print("  by round, 1b/P: " + " ".join(
            f"{a / p:.3f}" for a, p in zip(figures["1b"], figures["P"], strict=True)
        ) + "; 3d/P: " + " ".join(
            f"{a / p:.3f}" for a, p in zip(figures["3d"], figures["P"], strict=True)
        ))  # fmt: skip


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--tasks", nargs="+", default=["reach-v3", "push-v3"])
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--raw-steps", type=int, default=10_000, help="per process, per round")
    p.add_argument("--paper-episodes", type=int, default=10)
    p.add_argument("--cpus", type=int, default=None, help="default: all cores")
    p.add_argument("--raw-only", action="store_true", help="only 1, 1f, 1e (no Ray, no epochs)")
    p.add_argument(
        "--sampling-only", action="store_true", help="only 1, 3, 3b, 3n on metaworld's envs"
    )
    p.add_argument("--envpool-python", help="an interpreter with envpool installed (column 1e)")
    p.add_argument(
        "--physics", action="store_true", help="only P, 1, 1f, 1b, 3d, 4d, as ratios to P"
    )
    args = p.parse_args()
    if args.raw_only:
        cpus = args.cpus or mp.cpu_count()
        raw_only(args.tasks, args.rounds, args.raw_steps, cpus, args.envpool_python)
        return

    import ray

    from workers.cluster import cluster_cpus, connect_ray
    from workers.learner import RemoteLearner
    from workers.rollout import RaySampler

    connect_ray(num_cpus=args.cpus)
    cpus = cluster_cpus()
    if args.sampling_only:
        sampling_only(args.tasks, args.rounds, args.raw_steps, cpus)
        ray.shutdown()
        return
    if args.physics:
        against_physics(args.tasks, args.rounds, args.raw_steps, cpus)
        ray.shutdown()
        return
    print(f"cores used: {cpus}; {args.rounds} alternating rounds, medians\n")
    header = (
        f"{'task':<16}{'1 limit':>9}{'1f fast':>9}{'1e pool':>9}{'2 paper':>9}{'3 sample':>10}"
        f"{'3b':>7}{'4 epoch':>9}{'4f fast':>9}{'1f/1':>6}{'1e/1':>6}{'3b/1':>6}{'3/1':>6}"
        f"{'4/1':>6}{'4f/1':>6}{'4m/1':>6}{'4g/1':>6}{'4fg/1':>6}{'4d/1':>6}"
        f"{'learn':>7}{'learn m':>8}{'learn g':>8}{'learn d':>8}{'epoch s':>9}"
    )
    lines = []
    for task in args.tasks:
        # T=10, K=10, 500 steps.
        cheap: dict[str, Any] = {"curvature": "gauss-newton", "curvature_subsample": 5}
        columns: dict[str, dict[str, Any]] = {
            "metaworld": {"env_backend": "metaworld", "curvature": "exact"},
            "fast": {"env_backend": "fast", "curvature": "exact"},
            "metaworld gn": {"env_backend": "metaworld", "curvature": "gauss-newton"},
            "metaworld gn5": {"env_backend": "metaworld", **cheap},
            "fast gn5": {"env_backend": "fast", **cheap},
            "default": {},  # the fast env path and the gauss-newton curvature, since 0.3.0
        }
        specs = {name: ExperimentSpec(task=task, **fields) for name, fields in columns.items()}
        learners = {name: RemoteLearner(spec) for name, spec in specs.items()}
        figures: dict[str, list[float]] = defaultdict(list)
        for r in range(args.rounds):
            figures["limit"].append(limit(task, args.raw_steps, cpus))
            figures["fast limit"].append(limit(task, args.raw_steps, cpus, "fast"))
            pool = envpool_limit(args.envpool_python, task, args.raw_steps, cpus)
            figures["envpool limit"].append(pool)
            figures["paper"].append(paper_runner(specs["metaworld"], args.paper_episodes))
            # Odd rounds run the columns in reverse order, so no column always goes first.
            for name in list(specs) if r % 2 == 0 else reversed(specs):
                spec, learner = specs[name], learners[name]
                # One column's actors at a time: each holds a core.
                sampler = RaySampler(spec.sampler_config(), cpus)
                sampler.prepare(TaskRef("train", 0))  # the actors up, their envs built (not timed)
                # The barrier variant before the epoch in even rounds, after it in odd ones.
                if name == "metaworld" and r % 2 == 0:
                    figures["barrier sample"].append(barrier_sampling(spec, sampler, learner, r))
                steps, sample_s, learn_s = ray_epoch(spec, sampler, learner, r)
                if name == "metaworld" and r % 2 == 1:
                    figures["barrier sample"].append(barrier_sampling(spec, sampler, learner, r))
                sampler.shutdown()
                figures[f"{name} sample"].append(steps / sample_s)
                figures[f"{name} epoch"].append(steps / (sample_s + learn_s))
                figures[f"{name} share"].append(learn_s / (sample_s + learn_s))
                figures[f"{name} seconds"].append(sample_s + learn_s)
        for learner in learners.values():
            learner.shutdown()
        m = {name: statistics.median(values) for name, values in figures.items()}
        base = m["limit"]
        lines.append(
            f"{task:<16}{base:>9.0f}{m['fast limit']:>9.0f}{m['envpool limit']:>9.0f}"
            f"{m['paper']:>9.0f}{m['metaworld sample']:>10.0f}{m['barrier sample']:>7.0f}"
            f"{m['metaworld epoch']:>9.0f}{m['fast epoch']:>9.0f}"
            f"{m['fast limit'] / base:>6.2f}{m['envpool limit'] / base:>6.2f}"
            f"{m['barrier sample'] / base:>6.2f}"
            f"{m['metaworld sample'] / base:>6.2f}"
            f"{m['metaworld epoch'] / base:>6.2f}{m['fast epoch'] / base:>6.2f}"
            f"{m['metaworld gn epoch'] / base:>6.2f}{m['metaworld gn5 epoch'] / base:>6.2f}"
            f"{m['fast gn5 epoch'] / base:>6.2f}"
            f"{m['default epoch'] / base:>6.2f}"
            f"{m['metaworld share']:>7.2f}{m['metaworld gn share']:>8.2f}"
            f"{m['metaworld gn5 share']:>8.2f}"
            f"{m['default share']:>8.2f}"
            f"{m['metaworld seconds']:>9.1f}"
        )
        print(header, *lines, sep="\n", flush=True)
        print()
    ray.shutdown()
    print("env steps per second; 'epoch s' = two sampling phases + one meta-update (no meta-test)")
    print("'learn', 'learn m', 'learn g' = the meta-update's share of a metaworld epoch:")
    print("exact, gauss-newton and gauss-newton on every 5th step;")
    print("'learn d' = its share of a default epoch (fast env path, gauss-newton curvature)")
    print("rounds are epochs 0, 1, ... of one run, on actors whose envs are built beforehand")


if __name__ == "__main__":
    main()
