"""The sequential design's error rates, power and pairs used, by simulation, beside a fixed
design of the same largest size (core/analysis/sequential.py).

Each cell simulates `--studies` studies of up to N paired differences, normal or
heavy-tailed (Student t with 3 degrees of freedom, scaled to the same sd), with a true mean
difference of 0, inside the margin, at it, or beyond it. The sequential design looks as
planned and stops at its first answer; the fixed design takes all N pairs and answers with
the 1 - alpha t interval (a difference when it excludes 0, equivalent when it lies inside
the margin). Printed: the share of studies that declare a difference, equivalence, and
nothing, and the mean number of pairs used. The Monte Carlo standard error of a share p is
sqrt(p (1 - p) / studies): 0.0015 at p = 0.05 and 20,000 studies.

    python benchmarks/sequential_design.py [--studies 20000] [--pairs 16] [--out FILE]
"""

from __future__ import annotations

import argparse
import itertools
import math
from pathlib import Path

import numpy as np
from scipy import stats

from core.analysis.sequential import Design, Spending, simulate

ALPHA, MARGIN = 0.05, 0.05
SDS = (0.05, 0.10, 0.16)  # the spread of a paired final-score difference seen here
EFFECTS = (0.0, 0.025, 0.05, 0.10)  # none, inside the margin, at it, beyond it
SHAPES = ("normal", "t3")
DESIGNS: tuple[tuple[Spending, int], ...] = (
    ("obrien-fleming", 1),
    ("pocock", 1),
    ("obrien-fleming", 4),
)


def differences(
    rng: np.random.Generator, shape: str, effect: float, sd: float, size: tuple[int, int]
) -> np.ndarray:
    if shape == "normal":
        return effect + sd * rng.standard_normal(size)
    return effect + sd * rng.standard_t(3, size) / math.sqrt(3)  # t3's variance is 3


def fixed_design(d: np.ndarray) -> tuple[float, float]:
    """Shares declaring a difference and equivalence with all N pairs' t interval."""
    n = d.shape[1]
    half = stats.t.ppf(1 - ALPHA / 2, n - 1) * d.std(axis=1, ddof=1) / math.sqrt(n)
    low, high = d.mean(axis=1) - half, d.mean(axis=1) + half
    difference = (low > 0) | (high < 0)
    equivalent = ~difference & (low > -MARGIN) & (high < MARGIN)
    return float(difference.mean()), float(equivalent.mean())


def table(studies: int, pairs: int) -> list[str]:
    rows = [
        "| design | shape | sd | effect | difference | equivalent | no verdict | pairs used "
        "| fixed: difference | fixed: equivalent |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    rng = np.random.default_rng(0)
    for (spending, every), shape, sd, effect in itertools.product(DESIGNS, SHAPES, SDS, EFFECTS):
        design = Design.planned(ALPHA, MARGIN, pairs, every, spending)
        d = differences(rng, shape, effect, sd, (studies, pairs))
        verdict, used = simulate(design, d)
        shares = [float(np.mean(verdict == v)) for v in (1, 2, 3)]
        fixed = fixed_design(d)
        rows.append(
            f"| {spending}, every {every} | {shape} | {sd:.2f} | {effect:.3f} | "
            + " | ".join(f"{s:.3f}" for s in shares)
            + f" | {used.mean():.1f} | {fixed[0]:.3f} | {fixed[1]:.3f} |"
        )
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--studies", type=int, default=20_000)
    parser.add_argument("--pairs", type=int, default=16, help="the largest number of pairs")
    parser.add_argument("--out", type=Path, default=None, help="also write the table here")
    args = parser.parse_args()
    header = [
        f"alpha {ALPHA}, margin ±{MARGIN}, at most {args.pairs} pairs, {args.studies} studies a "
        f"cell (`python benchmarks/sequential_design.py --studies {args.studies} --pairs "
        f"{args.pairs}`)",
        "",
    ]
    text = "\n".join(header + table(args.studies, args.pairs)) + "\n"
    print(text)
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text)


if __name__ == "__main__":
    main()
