"""A paired comparison that looks after each new pair and stops when it is answered.

Two arms run seed by seed; seed i gives one difference d_i = score(arm A) - score(arm B).
The design looks at planned numbers of pairs n_1 < ... < n_K = N and at look k forms the
repeated confidence interval (Jennison & Turnbull 1989, "Interim analyses: the repeated
confidence interval approach", JRSS B 51:305-361)

    RCI_k = d̄_k ± c_k s_k / sqrt(n_k)        (d̄_k, s_k: mean and sample sd of d_1..d_{n_k})

whose bounds c_1..c_K hold the chance that any of the K intervals misses the true mean
difference mu at alpha:  P(|T_k| > c_k for some k) = alpha,  T_k = sqrt(n_k)(d̄_k - mu)/s_k.

How alpha is spent over the looks is an alpha-spending function of the information fraction
t = n / N (Lan & DeMets 1983, Biometrika 70:659-663):

    O'Brien-Fleming type   alpha(t) = 2 - 2 Phi(z_{1-alpha/2} / sqrt t)
    Pocock type            alpha(t) = alpha ln(1 + (e - 1) t)

and c_k is set so that the intervals' first miss falls at look k with chance
alpha(t_k) - alpha(t_{k-1}). The variance is unknown, so the bounds are on the t scale:
under normal differences the joint law of (T_1, ..., T_K) depends on neither mu nor sigma,
so the bounds are quantiles of simulated standard normal paths (`bounds`), exact up to
Monte Carlo error (about 0.0005 on alpha at the 200,000 paths used), for any n_1 >= 2.

At each look the design decides (`decide`):
  - difference: the interval excludes 0 (the chance of this when mu = 0 is at most alpha);
  - equivalent: the interval lies inside (-margin, +margin) (when |mu| >= margin the chance
    is at most alpha / 2: the interval would have to miss mu on one side);
  - no verdict: the last look, and neither;
  - otherwise go on. A look whose differences have no spread (s_k = 0, e.g. both arms at 0
    on every seed) decides nothing: its interval is not defined.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from enum import StrEnum
from typing import Annotated, Literal

import numpy as np
from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, field_validator
from scipy import stats

from core.numbers import Float, Int, json_number
from core.specs.constraints import MAX_PAIRS, Algorithm

Spending = Literal["obrien-fleming", "pocock"]
PairCount = Annotated[int, Field(ge=2, le=MAX_PAIRS), BeforeValidator(json_number)]
Statistic = Literal["final_test_success", "final_test_success_mean_action"]
BOUND_PATHS = 200_000  # simulated null paths behind each set of bounds
BOUND_SEED = 20261225


class Verdict(StrEnum):
    GO_ON = "go on"
    DIFFERENCE = "difference"
    EQUIVALENT = "equivalent"
    NO_VERDICT = "no verdict"


def spent(t: float, alpha: float, spending: Spending) -> float:
    """alpha(t): the error spent by information fraction t in (0, 1] (Lan & DeMets 1983)."""
    if spending == "pocock":
        return alpha * math.log(1 + (math.e - 1) * t)
    return float(2 * stats.norm.sf(stats.norm.isf(alpha / 2) / math.sqrt(t)))


def looks(max_pairs: int, look_every: int) -> tuple[int, ...]:
    """The numbers of pairs at which the design looks: every `look_every` pairs from the
    second on (one pair has no sd), and always at `max_pairs`."""
    planned = [n for n in range(look_every, max_pairs + 1, look_every) if n >= 2]
    return tuple(sorted({*planned, max_pairs}))


@functools.lru_cache(maxsize=64)
def bounds(
    alpha: float, looks: tuple[int, ...], spending: Spending, paths: int = BOUND_PATHS
) -> tuple[float, ...]:
    """c_1..c_K on |T_k| (math.inf where the look's share of alpha is below one path):
    simulated null paths of T_k, the first look's bound their 1 - alpha(t_1) quantile, each
    later one the value that the share alpha(t_k) - alpha(t_{k-1}) of all paths, among
    those no earlier bound stopped, exceeds. Seeded: the same design gets the same bounds."""
    rng = np.random.default_rng(BOUND_SEED)
    n = np.asarray(looks)
    t = np.empty((paths, len(looks)))
    for start in range(0, paths, 20_000):  # in chunks: paths x N normals at once is large
        d = rng.standard_normal((min(20_000, paths - start), looks[-1]))
        total, squares = np.cumsum(d, axis=1)[:, n - 1], np.cumsum(d * d, axis=1)[:, n - 1]
        mean = total / n
        sd = np.sqrt((squares - n * mean**2) / (n - 1))
        t[start : start + len(d)] = np.abs(np.sqrt(n) * mean / sd)
    alive = np.ones(paths, dtype=bool)
    result, before = [], 0.0
    for k, pairs in enumerate(looks):
        now = spent(pairs / looks[-1], alpha, spending)
        crossing = round((now - before) * paths)
        before = now
        if crossing == 0:
            result.append(math.inf)
            continue
        ranked = np.sort(t[alive, k])[::-1]
        c = float(ranked[crossing]) if crossing < len(ranked) else 0.0
        result.append(c)
        alive &= t[:, k] <= c
    return tuple(result)


@dataclass(frozen=True)
class Design:
    """The planned looks, their bounds, and the margin of equivalence."""

    alpha: float
    margin: float
    looks: tuple[int, ...]
    bounds: tuple[float, ...]

    @classmethod
    def planned(
        cls, alpha: float, margin: float, max_pairs: int, look_every: int, spending: Spending
    ) -> Design:
        at = looks(max_pairs, look_every)
        return cls(alpha, margin, at, bounds(alpha, at, spending))


class StoppingRule(BaseModel):
    """A sweep's sequential design, fixed when the sweep is created: which arms, which score,
    the error rate, the margin of equivalence, how many pairs at most and how often to look."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    # A list, not a tuple: JSON Schema's prefixItems is beyond what the contract test's
    # generator reads.
    arms: list[Algorithm] = Field(
        min_length=2,
        max_length=2,
        description="the two algorithms compared, [A, B]: each seed's difference is A - B",
        json_schema_extra={"uniqueItems": True},
    )
    statistic: Statistic = Field(
        "final_test_success",
        description="each run's score: its final meta-test success (sampled actions, or the "
        "mean action)",
    )
    alpha: Float = Field(
        0.05,
        gt=0,
        le=0.5,
        description="the chance that any look's interval misses the true difference: at most "
        "alpha of wrongly declaring a difference, alpha / 2 of wrongly declaring equivalence",
    )
    margin: Float = Field(
        gt=0, le=1, description="equivalent: the interval inside (-margin, +margin)"
    )
    max_pairs: Annotated[int, Field(ge=2, le=MAX_PAIRS), BeforeValidator(json_number)] | None = (
        Field(
            None,
            description="the largest number of pairs (the sweep's first max_pairs seeds); unset: "
            "every seed. Reached without an answer: no verdict",
        )
    )
    look_every: Int = Field(1, ge=1, le=100, description="pairs between looks")
    spending: Spending = Field(
        "obrien-fleming",
        description="how alpha is spent over the looks (Lan & DeMets 1983): O'Brien-Fleming "
        "type (little early, wide early intervals) or Pocock type (evenly)",
    )

    @field_validator("arms")
    @classmethod
    def _two_arms(cls, value: list[str]) -> list[str]:
        if value[0] == value[1]:
            raise ValueError("the two arms must differ")
        return value

    @property
    def pair(self) -> tuple[str, str]:
        """(A, B)."""
        return self.arms[0], self.arms[1]

    def design(self, seeds: int) -> Design:
        pairs = seeds if self.max_pairs is None else self.max_pairs
        return Design.planned(self.alpha, self.margin, pairs, self.look_every, self.spending)


@dataclass(frozen=True)
class Look:
    """The repeated confidence interval after `pairs` pairs, and what it decided."""

    pairs: int
    mean: float
    sd: float
    low: float
    high: float
    bound: float
    verdict: Verdict


VERDICTS = (Verdict.GO_ON, Verdict.DIFFERENCE, Verdict.EQUIVALENT, Verdict.NO_VERDICT)


def look_at(design: Design, k: int, differences: np.ndarray) -> tuple[np.ndarray, ...]:
    """Look k over many studies at once (rows of `differences`, in seed order): each one's
    mean, sd, interval and verdict (an index into VERDICTS)."""
    pairs, c = design.looks[k], design.bounds[k]
    d = differences[:, :pairs]
    mean, sd = d.mean(axis=1), d.std(axis=1, ddof=1)
    with np.errstate(invalid="ignore"):  # c = inf at a look that cannot stop
        half = np.where(sd > 0, c * sd / math.sqrt(pairs), np.inf)
    low, high = mean - half, mean + half
    difference = (low > 0) | (high < 0)
    equivalent = ~difference & (low > -design.margin) & (high < design.margin)
    last = k == len(design.looks) - 1
    verdict = np.where(difference, 1, np.where(equivalent, 2, 3 if last else 0))
    return mean, sd, low, high, verdict


def decide(design: Design, differences: list[float]) -> list[Look]:
    """Every look the differences (in seed order) reach, up to and including the one that
    stops; the last Look's verdict is the design's answer so far (GO_ON: not yet)."""
    d = np.asarray(differences, dtype=float)[None, :]
    done: list[Look] = []
    for k, pairs in enumerate(design.looks):
        if pairs > d.shape[1]:
            break
        mean, sd, low, high, verdict = (float(v[0]) for v in look_at(design, k, d))
        done.append(Look(pairs, mean, sd, low, high, design.bounds[k], VERDICTS[int(verdict)]))
        if done[-1].verdict != Verdict.GO_ON:
            break
    return done


def simulate(design: Design, differences: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """`decide` over many studies (rows of `differences`, N columns each), for the
    simulation of the design's error rates (benchmarks/sequential_design.py): each study's
    verdict (an index into VERDICTS) and the pairs it used."""
    verdict = np.zeros(len(differences), dtype=int)
    used = np.full(len(differences), design.looks[-1])
    for k, pairs in enumerate(design.looks):
        open_ = verdict == 0
        decided = look_at(design, k, differences)[-1]
        verdict[open_] = decided[open_]
        used[open_ & (decided != 0)] = pairs
    return verdict, used


def interval_text(look: Look) -> str | None:
    """A look's repeated interval as `[low, high]`; None where it is unbounded (a look that
    cannot stop)."""
    if not math.isfinite(look.high - look.low):
        return None
    return f"[{look.low:+.4f}, {look.high:+.4f}]"


def in_words(arms: tuple[str, str], design: Design, looks: list[Look]) -> str:
    """The design's answer so far about arms (A, B), as a sentence."""
    a, b = arms
    level = f"{1 - design.alpha:.0%}"
    if not looks:
        return f"No look yet: the first is after {design.looks[0]} pairs"
    last = looks[-1]
    where = (
        f"after {last.pairs} pairs, {a} - {b} = {last.mean:+.3f}, {level} repeated interval "
        + (interval_text(last) or "unbounded")
    )
    if last.verdict == Verdict.DIFFERENCE:
        better = a if last.mean > 0 else b
        inside = " (inside the margin)" if max(-last.low, last.high) < design.margin else ""
        return f"Stopped {where}: it excludes 0, {better} scores higher{inside}"
    if last.verdict == Verdict.EQUIVALENT:
        return f"Stopped {where}: inside ±{design.margin:g}, equivalent within the margin"
    if last.verdict == Verdict.NO_VERDICT:
        return (
            f"Stopped {where}, the largest number of pairs: it holds 0 and reaches beyond "
            f"±{design.margin:g}, no verdict"
        )
    return f"Goes on {where} (look {len(looks)} of {len(design.looks)})"
