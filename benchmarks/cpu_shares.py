"""Where a running experiment's CPU goes, phase by phase: a passive look from /proc.

    python benchmarks/cpu_shares.py --seconds 120

Run it beside any experiment on this node (a study, `metarl run`, the service's worker). Every
`--interval` seconds it reads the CPU time of the rollout actors, the learner actor and every
other process, and sorts each interval by what the rollout actors did: sampling (they used
more than `--sampling-above` cores together, half a core by default, so that a phase's end,
one actor still busy, counts) or not (the meta-update, start-up). It prints, per kind, the
mean cores each group used; for the sampling intervals, the shares of the node's cores that
went to the rollout actors, to the learner (the adaptations made during sampling), to
everything else (Ray's daemons, the service) and to nobody (actors that wait: a phase's last
group, an adaptation not yet made). Then the series, `rollouts/learner` in % of one core.

It reads only /proc, so it takes no measurable CPU from what it watches.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from pathlib import Path

ROLLOUT, LEARNER = "ray::RolloutWorker", "ray::LearnerActor"


def cpu_ticks() -> dict[int, tuple[str, int]]:
    """Every process's command line (the start of it) and its user + system clock ticks."""
    out: dict[int, tuple[str, int]] = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
            command = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode()
        except OSError:  # the process ended between listing and reading
            continue
        # The fields after the command name, which may hold spaces.
        fields = stat[stat.rindex(")") + 2 :].split()
        out[int(entry.name)] = (command, int(fields[11]) + int(fields[12]))
    return out


def cores_used(
    before: dict[int, tuple[str, int]], after: dict[int, tuple[str, int]], seconds: float
) -> dict[str, float]:
    """Cores used over the interval by the rollout actors, the learner and everything else."""
    tick = os.sysconf("SC_CLK_TCK")
    used = {"rollouts": 0.0, "learner": 0.0, "other": 0.0}
    for pid, (command, ticks) in after.items():
        if pid not in before:
            continue
        cores = (ticks - before[pid][1]) / tick / seconds
        group = "rollouts" if ROLLOUT in command else "learner" if LEARNER in command else "other"
        used[group] += cores
    return used


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--seconds", type=float, default=120)
    p.add_argument("--interval", type=float, default=1.0)
    p.add_argument(
        "--sampling-above", type=float, default=0.5, help="rollout cores that mark sampling"
    )
    args = p.parse_args()
    cores = len(os.sched_getaffinity(0))
    series: list[dict[str, float]] = []
    before = cpu_ticks()
    started = time.monotonic()
    while time.monotonic() - started < args.seconds:
        time.sleep(args.interval)
        after = cpu_ticks()
        series.append(cores_used(before, after, args.interval))
        before = after
    kinds = {
        "sampling": [s for s in series if s["rollouts"] > args.sampling_above],
        "not sampling": [s for s in series if s["rollouts"] <= args.sampling_above],
    }
    means = {
        kind: {g: statistics.fmean(s[g] for s in intervals) for g in intervals[0]}
        for kind, intervals in kinds.items()
        if intervals
    }
    print(f"{len(series)} intervals of {args.interval} s on {cores} cores")
    for kind, used in means.items():
        shown = ", ".join(f"{g} {c:.2f}" for g, c in used.items())
        print(f"{kind}: {len(kinds[kind])} intervals; cores used: {shown}")
    if "sampling" in means:
        share = {g: c / cores for g, c in means["sampling"].items()}
        print(
            f"sampling, shares of the node's cores: rollout actors {share['rollouts']:.1%}, "
            f"learner {share['learner']:.1%}, everything else {share['other']:.1%}, "
            f"unused {1 - sum(share.values()):.1%}"
        )
    print(" ".join(f"{s['rollouts'] * 100:.0f}/{s['learner'] * 100:.0f}" for s in series))


if __name__ == "__main__":
    main()
