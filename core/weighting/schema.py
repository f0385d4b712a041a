"""The spec's weighting: one sub-object per kind, told apart by `kind` (docs/ALGORITHM.md).

    weighting: {kind: tilted, temperature: 0.5, update: direct, by: task}

Every kind shares how its x is indexed (`by`), what feeds it (`signal`), how it moves
(`update`), the warm-up, the permutation control, the gain `gain` of the gradient update
(and of the softmax kinds' SPSA) and the direct estimate's prior `prior_looks`; each kind
adds the knobs of its rule in core/weighting/rules.py, under the names the rule gives them. A
sub-object without `kind` is the paper's.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Discriminator, Field, Tag

from core.numbers import Bool, Float, Int
from core.weighting.rules import (
    PaperRule,
    Rule,
    Signal,
    TiltedRule,
    UncertaintyRule,
    Update,
    WeightsBy,
)
from core.weighting.spsa import Schedule, SpsaConfig


class SharedWeighting(BaseModel):
    """What every kind of weighting shares."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    # Each kind narrows it to its literal; declared here so that it comes first.
    kind: str = Field(
        "paper",
        description="paper: w of F(w; L); uncertainty: softmax(-ln w^2), easy tasks up; "
        "tilted: softmax(eta), hard tasks up",
    )
    by: WeightsBy = Field(
        "slot",
        description="one weight per meta-batch slot (the paper), per train task, or per "
        "train class of a task set",
    )
    signal: Signal = Field(
        "surrogate",
        description="what feeds the weight update: the per-task surrogate loss (the paper), "
        "the post-adaptation return gap 1 - R'/R_max, or the failure rate",
    )
    update: Update = Field(
        "spsa",
        description="how the weights move: spsa (the paper's random perturbations), gradient "
        "(the exact gradient of the same measurement M), or direct: each task's running, "
        "shrunk estimate of its signal, and the weighting's optimum at it applied as it is "
        "(maml-spsa-delta; docs/ALGORITHM.md, 'The direct and gradient updates')",
    )
    warmup_epochs: Int = Field(
        50,
        ge=0,
        le=100_000,
        description="epochs of plain MAML before the weights act (the paper: 50)",
    )
    permute: Bool = Field(
        False, description="control: apply a random permutation of the weights each epoch"
    )
    gain: Float = Field(
        0.5,
        gt=0.0,
        le=100.0,
        description="a: the gradient update's step, and SPSA's constant gain of the softmax kinds",
    )
    prior_looks: Float = Field(
        1.0,
        ge=0.0,
        le=100.0,
        description="direct: k, how many looks at the average task each task's estimate "
        "starts with (its pull toward the mean while a task has few looks)",
    )


class PaperWeighting(SharedWeighting):
    """The paper's w of F(w; L): SPSA with decaying gains, w clipped below, ||w|| = 1 every N."""

    kind: Literal["paper"] = "paper"
    alpha: Float = Field(
        0.25, gt=0.0, le=100.0, description="SPSA gain alpha of alpha_n = alpha / n^alpha_decay"
    )
    alpha_decay: Float = Field(1 / 6, ge=0.0, le=2.0, description="decay exponent of alpha_n")
    beta: Float = Field(
        15.0, gt=0.0, le=100.0, description="perturbation beta of beta_n = beta / n^beta_decay"
    )
    beta_decay: Float = Field(1 / 24, ge=0.0, le=2.0, description="decay exponent of beta_n")
    schedule: Schedule = Field("decaying", description="decaying or constant alpha_n, beta_n")
    normalize_every: Int = Field(
        100, ge=0, le=100_000, description="w <- w / ||w|| every N SPSA steps; 0 = never"
    )
    min_weight: Float = Field(0.1, gt=0.0, le=10.0, description="w is clipped below at this value")

    def rule(self) -> Rule:
        fields = set(SpsaConfig.__dataclass_fields__)
        return PaperRule(SpsaConfig(**self.model_dump(include=fields)))


class UncertaintyWeighting(SharedWeighting):
    """softmax(-ln w^2): the easy tasks up."""

    kind: Literal["uncertainty"]
    perturbation: Float = Field(0.15, gt=0.0, le=10.0, description="SPSA's perturbation c")
    floor: Float = Field(1e-2, gt=0.0, lt=1.0, description="the w^2 floor (s >= ln floor)")

    def rule(self) -> Rule:
        return UncertaintyRule(self.gain, self.perturbation, self.floor)


class TiltedWeighting(SharedWeighting):
    """softmax(eta): the hard tasks up."""

    kind: Literal["tilted"]
    perturbation: Float = Field(0.15, gt=0.0, le=10.0, description="SPSA's perturbation c")
    temperature: Float = Field(0.25, gt=0.0, le=100.0, description="tau of p ~ exp(l / tau)")
    tilt_clip: Float = Field(4.0, gt=0.0, le=100.0, description="the bound on |eta|")

    def rule(self) -> Rule:
        return TiltedRule(self.gain, self.perturbation, self.temperature, self.tilt_clip)


def _kind_of(value: Any) -> str:
    """The sub-object's kind; the paper's where it names none."""
    if isinstance(value, dict):
        return str(value.get("kind", "paper"))
    return str(getattr(value, "kind", "paper"))


Weighting = Annotated[
    Annotated[PaperWeighting, Tag("paper")]
    | Annotated[UncertaintyWeighting, Tag("uncertainty")]
    | Annotated[TiltedWeighting, Tag("tilted")],
    Discriminator(_kind_of),
]

KINDS: dict[str, type[SharedWeighting]] = {
    "paper": PaperWeighting,
    "uncertainty": UncertaintyWeighting,
    "tilted": TiltedWeighting,
}
