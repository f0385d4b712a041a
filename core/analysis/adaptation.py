"""The adaptation gain: what MAML's inner step adds, and how sure we are of it.

Every epoch records the meta-train success and return before adaptation (theta, on D_i) and
after it (theta'_i, on D'_i) on the same sampled tasks. Their difference

    g_t = success_post_t - success_pre_t        (and the same for the return)

is what meta-learning buys at epoch t; a policy whose g_t sits at 0 is a multi-task policy,
however high its post-adaptation success. This module summarises g_t over a window of
training (by default its second half, where the policy has left its start) by its mean and a
circular block bootstrap interval: consecutive epochs share most of theta, so g_t is serially
correlated and resampling single epochs would give too narrow an interval. Blocks of
ceil(sqrt(n)) consecutive epochs (wrapping at the window's end) keep that correlation within
a block; longer blocks than the n^(1/3) that minimises the mean's error, chosen so as to err
wide rather than narrow.

On a task set the same is done per train class, over the epochs whose meta-batch held it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from core.analysis.paired import Interval

WINDOW = 0.5  # the share of a run's epochs, its last, that the gain is summarised over
RESAMPLES = 10_000


def block_bootstrap(
    values: Sequence[float],
    block: int | None = None,
    resamples: int = RESAMPLES,
    level: float = 0.95,
    seed: int = 0,
) -> Interval | None:
    """The mean of a series and its circular block bootstrap percentile interval: each
    resample strings together random blocks of `block` consecutive values (ceil(sqrt(n))
    unset), wrapping round the end, cut to the series' length. None for an empty series."""
    x = np.asarray(values, dtype=float)
    n = len(x)
    if n == 0:
        return None
    length = block if block is not None else math.ceil(math.sqrt(n))
    starts = np.random.default_rng(seed).integers(0, n, size=(resamples, math.ceil(n / length)))
    picks = (starts[:, :, None] + np.arange(length)).reshape(resamples, -1)[:, :n] % n
    means = x[picks].mean(axis=1)
    tail = (1 - level) / 2
    low, high = np.quantile(means, [tail, 1 - tail])
    return Interval(float(x.mean()), float(low), float(high), n)


def window_rows(rows: Sequence[dict[str, Any]], window: float = WINDOW) -> list[dict[str, Any]]:
    """The last `window` share of a run's epochs (at least one)."""
    start = len(rows) - max(1, math.ceil(len(rows) * window)) if rows else 0
    return list(rows[start:])


def gains(rows: Sequence[dict[str, Any]], measure: str) -> list[float]:
    """g_t = <measure>_post - <measure>_pre of each row that has both (measure:
    train_success or train_return)."""
    pairs = [(r.get(f"{measure}_pre"), r.get(f"{measure}_post")) for r in rows]
    return [post - pre for pre, post in pairs if pre is not None and post is not None]


def class_gains(rows: Sequence[dict[str, Any]]) -> list[list[float]] | None:
    """Per train class, the g_t of the epochs whose meta-batch held it; None without the
    columns (an ML1 task, or rows recorded before `train_success_pre_by_class`)."""
    paired = [
        (r["train_success_pre_by_class"], r["train_success_by_class"])
        for r in rows
        if r.get("train_success_pre_by_class") and r.get("train_success_by_class")
    ]
    if not paired:
        return None
    out: list[list[float]] = [[] for _ in paired[0][0]]
    for pre, post in paired:
        for c, (before, after) in enumerate(zip(pre, post, strict=True)):
            if before is not None and after is not None:
                out[c].append(after - before)
    return out


@dataclass(frozen=True)
class AdaptationGain:
    """One run's gain over its window: epochs [first_epoch, last_epoch]."""

    first_epoch: int
    last_epoch: int
    success: Interval
    mean_return: Interval
    success_by_class: tuple[Interval | None, ...] | None  # per train class; task sets only


def adaptation_gain(
    rows: Sequence[dict[str, Any]], window: float = WINDOW
) -> AdaptationGain | None:
    """The gain of a run's metric rows (in epoch order) over their last `window` share;
    None before the first epoch, or where no row of the window has both success rates."""
    kept = window_rows(rows, window)
    success = block_bootstrap(gains(kept, "train_success"))
    mean_return = block_bootstrap(gains(kept, "train_return"))
    if success is None or mean_return is None:
        return None
    by_class = class_gains(kept)
    return AdaptationGain(
        kept[0]["epoch"],
        kept[-1]["epoch"],
        success,
        mean_return,
        None if by_class is None else tuple(block_bootstrap(g) for g in by_class),
    )
