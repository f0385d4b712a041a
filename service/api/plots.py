"""Success-rate curves as in the paper's figures: EMA 0.8, one panel per task, one colour per
algorithm, the mean over seeds with a band for the spread (min to max)."""

from __future__ import annotations

import io
from collections.abc import Mapping, Sequence

import matplotlib
import numpy as np
from matplotlib.figure import Figure

from core.analysis.runs import PHASES, Run, ema
from core.analysis.sequential import Design, Look

COLOURS = {"maml": "tab:blue", "maml-spsa-delta": "tab:orange", "maml-spsa-track": "tab:green"}
OTHER_COLOURS = ("tab:red", "tab:purple", "tab:brown", "tab:pink", "tab:olive", "tab:cyan")


def colour(arm: str) -> str:
    """The paper's three arms keep their colours; other arms take one by their name."""
    if arm in COLOURS:
        return COLOURS[arm]
    return OTHER_COLOURS[sum(map(ord, arm)) % len(OTHER_COLOURS)]


STYLES = {"train": "-", "test": "--"}
# The same runs give the same bytes: SVG element ids from a fixed salt, and no date
# (committed study curves change only when their numbers do).
matplotlib.rcParams["svg.hashsalt"] = "metarl"
METADATA = {"svg": {"Date": None}, "png": {}}


def _curve(run: Run, phase: str) -> tuple[np.ndarray, np.ndarray]:
    points = [(r["env_steps"], r[PHASES[phase]]) for r in run.rows if r[PHASES[phase]] is not None]
    if not points:
        return np.empty(0), np.empty(0)
    steps, values = zip(*points, strict=True)
    return np.asarray(steps, float), np.asarray(ema(list(values)))


def render(
    runs: list[Run],
    fmt: str,
    title: str,
    levels: Mapping[str, Sequence[tuple[str, float]]] | None = None,
    shared_steps: bool = False,
) -> bytes:
    """SVG or PNG bytes; an empty figure with a note when there is nothing to draw yet.

    `levels`: per task, published (label, success) drawn as dotted horizontal lines;
    `shared_steps`: every panel on one env-steps scale, so budgets compare by eye."""
    tasks = sorted({r.task for r in runs}) or ["(no metrics yet)"]
    # Figure, not pyplot: requests render in parallel threads and pyplot is global state.
    fig = Figure(figsize=(5 * len(tasks), 3.6))
    axes = fig.subplots(1, len(tasks), squeeze=False, sharex=shared_steps)
    for ax, task in zip(axes[0], tasks, strict=True):
        for arm in sorted({r.arm for r in runs if r.task == task}):
            group = [r for r in runs if r.task == task and r.arm == arm]
            for phase in PHASES:
                curves = [c for c in (_curve(r, phase) for r in group) if c[0].size]
                if not curves:
                    continue
                n = min(c[0].size for c in curves)  # runs still training are shorter
                steps = curves[0][0][:n]
                values = np.stack([c[1][:n] for c in curves])
                ax.plot(
                    steps,
                    values.mean(0),
                    STYLES[phase],
                    color=colour(arm),
                    label=f"{arm} {phase} (n={len(curves)})",
                )
                if len(curves) > 1:
                    ax.fill_between(
                        steps, values.min(0), values.max(0), alpha=0.2, color=colour(arm)
                    )
        # Labels alternate between the left and the right end: close levels stay readable.
        for i, (label, value) in enumerate((levels or {}).get(task, ())):
            ax.axhline(value, linestyle=":", color="grey", linewidth=1)
            x, align = (0.01, "left") if i % 2 == 0 else (0.99, "right")
            ax.annotate(label, (x, value), xycoords=("axes fraction", "data"), fontsize=6, ha=align)
        ax.set_title(task)
        ax.set_xlabel("env steps")
        ax.set_ylabel("success rate (EMA 0.8)")
        ax.set_ylim(-0.02, 1.02)
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7, loc="lower right")
        else:
            ax.text(0.5, 0.5, "no metrics yet", ha="center", va="center", transform=ax.transAxes)
    fig.suptitle(title)
    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format=fmt, metadata=METADATA[fmt])
    return buffer.getvalue()


def render_looks(
    arms: tuple[str, str], design: Design, looks: list[Look], fmt: str, title: str
) -> bytes:
    """A sequential sweep's looks: the repeated interval of A - B at each (bars, clipped
    where unbounded), the margin, and where the mean would have had to be to stop: beyond
    the dashed lines for a difference, inside the dotted ones for equivalence."""
    fig = Figure(figsize=(6, 3.6))
    ax = fig.subplots()
    m = design.margin
    half = np.array([k.high - k.mean for k in looks], dtype=float)
    # The scale of the narrower intervals: the early, very wide ones are clipped.
    narrow = [abs(v) for k in looks if k.high - k.mean <= 4 * m for v in (k.low, k.high)]
    limit = min(1.0, max([3 * m, *narrow]) * 1.2)
    ax.axhline(0, color="black", linewidth=0.8)
    for sign in (1, -1):
        ax.axhline(sign * m, color="grey", linestyle=":", linewidth=1)
    if looks:
        pairs = [k.pairs for k in looks]
        means = np.array([k.mean for k in looks])
        low, high = np.clip(means - half, -limit, limit), np.clip(means + half, -limit, limit)
        ax.vlines(pairs, low, high, color=colour(arms[0]), linewidth=2, label="repeated interval")
        ax.plot(pairs, means, "o", color=colour(arms[0]), label=f"{arms[0]} - {arms[1]}")
        stop = np.clip(half, 0, limit)
        ax.plot(pairs, stop, "--", color="tab:red", linewidth=1, label="difference beyond")
        ax.plot(pairs, -stop, "--", color="tab:red", linewidth=1)
        equivalent = np.where(half < m, m - half, np.nan)
        ax.plot(pairs, equivalent, ":_", color="tab:green", label="equivalent inside")
        ax.plot(pairs, -equivalent, ":_", color="tab:green")
    else:
        ax.text(0.5, 0.5, "no look yet", ha="center", va="center", transform=ax.transAxes)
    ax.set_xlim(0, design.looks[-1] + 1)
    ax.set_xticks(list(design.looks))
    ax.tick_params(axis="x", labelsize=7)
    ax.set_ylim(-limit, limit)
    ax.set_xlabel("pairs (planned looks ticked)")
    ax.set_ylabel(f"difference, ±{m:g} margin dotted")
    ax.grid(alpha=0.3)
    if looks:
        ax.legend(fontsize=7, loc="upper right")
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format=fmt, metadata=METADATA[fmt])
    return buffer.getvalue()
