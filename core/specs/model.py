"""The experiment spec: everything that determines a run, typed and validated once.

Defaults are the `standard` preset (garage / Meta-World+ MAML-TRPO values). Naming
`preset: paper` switches every field the user did not set to the values the paper states.
See docs/ALGORITHM.md, "Presets".
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import (
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    ValidationInfo,
    field_validator,
    model_validator,
)

from core.algo.advantages import AdvantageConfig, Scaling
from core.algo.maml import InnerStep
from core.algo.policy import PolicyConfig, Reduction
from core.algo.sampling import SamplerConfig
from core.algo.trpo import Curvature, TrpoConfig
from core.envs.rewards import CLASSES as BATCHED_CLASSES
from core.envs.tasks import (
    TASK_SETS,
    EnvBackend,
    EnvConfig,
    batched_covers,
    default_backend,
    n_tasks,
    set_classes,
)
from core.numbers import Bool, Float, Int, json_number
from core.specs.constraints import Algorithm, TaskName, canonical_task_name, cross_field_rules
from core.specs.presets import (
    DEFAULT_EPOCHS,
    MAX_EPOCHS,
    PAPER_EPOCHS,
    PRESETS,
    TASK_SET_META_BATCH,
    TASK_SET_STEPS_PER_CLASS,
)
from core.specs.upgrade import FLAT_FIELDS, upgrade
from core.weighting.rules import WeightingConfig
from core.weighting.schema import PaperWeighting, Weighting

ALGORITHMS: tuple[str, ...] = ("maml", "maml-spsa-delta", "maml-spsa-track")

# The fields each run of a sweep takes from the sweep's own lists (and `metarl submit` from
# flags of their own), with the name of that list; every other field is a shared setting.
SWEEP_LISTS: dict[str, str] = {"task": "tasks", "algorithm": "algorithms", "seed": "seeds"}
PresetName = Literal["paper", "standard"]
# The most held-out tasks of any task: ML10's and ML45's 5 held-out classes x 50 goals.
MAX_HELD_OUT = max(n_tasks(task, "test") for task in TASK_SETS)
# How the periodic meta-tests' adapted policies act (core/run/experiment.py, PERIODIC_PHASES).
TestActions = Literal["sampled", "mean", "both"]


# An optional count of meta-test episodes; the bounds go before the validator, or the
# OpenAPI schema of the union carries pydantic's "ge"/"le" instead of minimum/maximum.
MetaTestEpisodes = Annotated[int, Field(ge=1, le=50), BeforeValidator(json_number)]
# One definition of a valid seed, for a spec and for each seed of a sweep.
Seed = Annotated[int, Field(ge=0, le=2**31 - 1), BeforeValidator(json_number)]
HiddenSize = Annotated[int, Field(ge=1, le=1024), BeforeValidator(json_number)]


def task_set_epochs(task: str, data: dict[str, Any]) -> int:
    """The epochs that spend TASK_SET_STEPS_PER_CLASS per train class: at least one, and at
    most MAX_EPOCHS (a tiny epoch would need more; the request stays valid)."""
    fields = ExperimentSpec.model_fields
    per_epoch = 2
    for name in ("meta_batch_size", "episodes_per_task", "max_episode_steps"):
        value = data.get(name, fields[name].default)
        per_epoch *= value if isinstance(value, int) and value > 0 else fields[name].default
    total = TASK_SET_STEPS_PER_CLASS * len(set_classes(task, "train"))
    return min(MAX_EPOCHS, max(1, -(-total // per_epoch)))


class ExperimentSpec(BaseModel):
    """One experiment: task, algorithm, seed and every hyper-parameter of docs/ALGORITHM.md."""

    model_config = ConfigDict(
        extra="forbid",
        frozen=True,
        json_schema_extra=lambda schema: schema.update(allOf=cross_field_rules()),
    )

    task: TaskName = Field(
        description="an ML1 task, e.g. reach-v3 (the paper's -v2 names work), or a task set: "
        "ML10 or ML45 (meta-train on its train classes, meta-test on its held-out classes)"
    )
    algorithm: Algorithm = Field(
        "maml",
        description="maml, or the paper's maml-spsa-delta / -track (a weighted multi-task loss)",
    )
    seed: Seed = Field(
        0,
        description="the seed of the initial policy, goals, task draws and noise",
    )
    preset: PresetName = Field(
        "standard",
        description="fills every field you do not set: standard (garage / Meta-World+) or paper",
    )

    # Experiment size.
    epochs: Int = Field(
        DEFAULT_EPOCHS,
        ge=1,
        le=MAX_EPOCHS,
        description="meta-iterations (default 600, push 1200 with the paper preset; a task "
        "set: those that spend 2e6 env steps per train class)",
    )
    meta_batch_size: Int = Field(
        10,
        ge=1,
        le=50,
        description="tasks per epoch (T); a task set: the slots go round its train classes "
        "(default 20 for ML10, 45 for ML45)",
    )
    episodes_per_task: Int = Field(10, ge=1, le=100, description="episodes per task (K)")
    max_episode_steps: Int = Field(
        500, ge=1, le=500, description="steps of an episode (Meta-World's horizon is 500)"
    )
    eval_every: Int = Field(10, ge=0, le=100_000, description="meta-test period; 0 = never")
    n_test_tasks: Int = Field(
        10,
        ge=1,
        le=MAX_HELD_OUT,
        description="held-out tasks of each meta-test, in all (a task set: spread evenly over "
        "its held-out classes); at most the task's held-out goals (50 a class)",
    )
    final_test_tasks: Int = Field(
        50,
        ge=0,
        le=MAX_HELD_OUT,
        description="held-out tasks of the final meta-test after the last epoch, in all (all "
        "50 of ML1's by default: the score a reviewer accepts; on a task set spread evenly "
        "over its held-out classes, 10 of each of ML10's 5 by default, and 250 for all of "
        "them); 0 = none",
    )
    test_episodes: MetaTestEpisodes | None = Field(
        None,
        description="episodes after adaptation per held-out task in the periodic meta-tests "
        "(the K before them adapt, as in training); unset: K. 3 is Meta-World's protocol: "
        "35 % fewer meta-test env steps at K = 10, for a noisier score (docs/ALGORITHM.md)",
    )
    final_test_episodes: MetaTestEpisodes | None = Field(
        None,
        description="the same for the final meta-test; unset: K. A study's primary score "
        "should keep K: 3 episodes add as much noise as ~1.7x fewer seeds (docs/ALGORITHM.md)",
    )
    test_actions: TestActions = Field(
        "sampled",
        description="how the periodic meta-tests' adapted policies act: sampled, as in "
        "training (test_* columns); mean, the mean action, one episode a task (Meta-World+'s "
        "protocol; *_mean_action columns); or both. The final meta-test scores both",
    )

    # Policy.
    hidden_sizes: tuple[HiddenSize, ...] = Field(
        (128, 128),
        min_length=1,
        max_length=4,
        description="hidden layer widths of the Gaussian MLP policy",
    )
    output_tanh: Bool = Field(False, description="a tanh on the action means (the authors' code)")
    log_prob_reduction: Reduction = Field(
        "sum",
        description="log-density over action dims: sum (exact) or mean (authors' code)",
    )

    # Advantages.
    discount: Float = Field(0.99, gt=0.0, le=1.0, description="gamma of the returns and GAE")
    gae_lambda: Float = Field(
        1.0, ge=0.0, le=1.0, description="lambda of GAE (1: Monte Carlo returns minus the baseline)"
    )
    normalize_advantages: Bool = Field(
        True, description="centre and scale the advantages per task batch"
    )
    advantage_scaling: Scaling = Field(
        "std",
        description="how normalised advantages are scaled after centring: divided by their "
        "std, or by their variance (garage's and Meta-World+'s MAML-TRPO)",
    )

    # Inner (adaptation) step.
    inner_lr: Float = Field(
        0.1,
        gt=0.0,
        le=10.0,
        description="step size of the adaptation step theta' = theta - inner_lr * grad",
    )
    inner_steps: Int = Field(1, ge=1, le=5, description="adaptation steps")
    first_order: Bool = Field(
        False, description="first-order MAML: no gradient through the adaptation step"
    )

    # TRPO meta-optimizer.
    meta_lr: Float = Field(
        1.0,
        gt=0.0,
        le=10.0,
        description="scales every TRPO step (the paper's 1e-3 leaves the policy almost unchanged)",
    )
    max_kl: Float = Field(
        0.01, gt=0.0, le=1.0, description="trust region: mean KL allowed per meta-update"
    )
    backtrack_ratio: Float = Field(0.8, gt=0.0, lt=1.0, description="line-search shrink factor")
    ls_max_steps: Int = Field(15, ge=1, le=100, description="line-search tries")
    cg_iters: Int = Field(10, ge=1, le=100, description="conjugate-gradient iterations")
    cg_damping: Float = Field(
        1e-5, ge=0.0, le=1.0, description="damping added to the KL's Hessian in CG"
    )
    curvature: Curvature = Field(
        "gauss-newton",
        description="how CG multiplies by the KL's Hessian H: gauss-newton multiplies by its "
        "exact form at the current theta, J^T F J, written out by hand with the "
        "meta-gradient; exact applies Pearlmutter's trick through the "
        "adaptation step, the same matrix to float rounding at 1.9x the update's cost "
        "(docs/ALGORITHM.md, step 6)",
    )
    curvature_subsample: Int = Field(
        1,
        ge=1,
        le=100,
        description="estimate the curvature on every k-th step (OpenAI baselines' TRPO uses "
        "5); gauss-newton only, the exact product ignores it",
    )

    env_backend: EnvBackend = Field(
        "fast",
        description="batched, fast or metaworld; by default batched where it covers every "
        "class of the task (the 15 classes of ML10), else fast. Batched steps a group's K "
        "episodes as arrays over K, fast runs Meta-World's own envs faster; both replay its "
        "episodes to 1e-12 with the same success flags (docs/API.md)",
    )
    # Batched: core/envs/batched.py; fast: core/envs/fast.py. A stored spec keeps the
    # backend it ran with (core/specs/upgrade.py).

    # Multi-task weights (SPSA variants only; core/weighting/schema.py).
    weighting: Weighting = Field(
        default_factory=PaperWeighting,
        description="the weighted meta-loss of maml-spsa-delta and -track (ignored by maml): "
        "its kind (paper: w of F(w; L); uncertainty: softmax(-ln w^2), easy tasks up; "
        "tilted: softmax(eta), hard tasks up), how its weights are indexed, fed and moved, "
        "and the kind's knobs",
    )

    @model_validator(mode="before")
    @classmethod
    def _fill_from_preset(cls, data: Any) -> Any:
        if not isinstance(data, dict):
            return data
        moved = [k for k in data if k in FLAT_FIELDS and not isinstance(data[k], dict)]
        if moved:
            raise ValueError(
                "0.4.0 moved the weighting's fields into its sub-object: "
                + ", ".join(f"{k} is weighting.{FLAT_FIELDS[k]}" for k in moved)
            )
        preset = data.get("preset", "standard")
        values = PRESETS.get(preset) if isinstance(preset, str) else None
        if values is None:
            return data  # the Literal check on `preset` reports it
        filled = {**values, **data}
        if not isinstance(data.get("task"), str):
            return filled
        try:
            task = canonical_task_name(data["task"])
        except ValueError:
            return filled  # the task validator reports it
        filled.setdefault("env_backend", default_backend(task))
        if task in TASK_SETS:
            filled.setdefault("meta_batch_size", TASK_SET_META_BATCH[task])
            filled.setdefault("epochs", task_set_epochs(task, filled))
        elif "epochs" not in data:
            filled["epochs"] = PAPER_EPOCHS.get(task, DEFAULT_EPOCHS)
        return filled

    @field_validator("task")
    @classmethod
    def _known_task(cls, value: str) -> str:
        return canonical_task_name(value)

    @field_validator("n_test_tasks", "final_test_tasks")
    @classmethod
    def _held_out_goals_exist(cls, value: int, info: ValidationInfo) -> int:
        task = info.data.get("task")
        if isinstance(task, str) and value > (held_out := n_tasks(task, "test")):
            raise ValueError(f"{task} has {held_out} held-out tasks, not {value}")
        return value

    @field_validator("env_backend")
    @classmethod
    def _batched_covers_the_task(cls, value: str, info: ValidationInfo) -> str:
        task = info.data.get("task")
        if value == "batched" and isinstance(task, str) and not batched_covers(task):
            raise ValueError(
                f"the batched env path does not cover every class of {task}; it covers "
                f"{', '.join(sorted(BATCHED_CLASSES))}. Use fast"
            )
        return value

    @field_validator("weighting")
    @classmethod
    def _weighting_fits(cls, value: Weighting, info: ValidationInfo) -> Weighting:
        """The rules between the weighting and the task or algorithm (WEIGHTING_RULES)."""
        track = info.data.get("algorithm") == "maml-spsa-track"
        if track and value.by == "task":
            raise ValueError(
                "maml-spsa-track compares with the previous epoch's signal of the same slot, "
                "so it needs weighting.by 'slot'; use maml-spsa-delta with weights by task"
            )
        if track and value.update != "spsa":
            raise ValueError(
                f"weighting.update {value.update!r} takes no SPSA comparison, so Delta and "
                "Track are the same; use maml-spsa-delta"
            )
        if value.by == "class" and info.data.get("task") not in TASK_SETS:
            raise ValueError(
                f"weights by class need a task set ({', '.join(TASK_SETS)}); an ML1 task has "
                "one class"
            )
        return value

    @property
    def uses_spsa(self) -> bool:
        return self.algorithm != "maml"

    @property
    def arm(self) -> str:
        """The algorithm with its non-default weighting options: how reports group runs."""
        if not self.uses_spsa:
            return self.algorithm
        w = self.weighting
        options = [
            w.kind if w.kind != "paper" else "",
            "by-task" if w.by == "task" else "",
            w.signal if w.signal != "surrogate" else "",
            "permuted" if w.permute else "",
            w.update if w.update != "spsa" else "",
        ]
        options = [o for o in options if o]
        return self.algorithm + (f"[{','.join(options)}]" if options else "")

    @classmethod
    def from_stored(cls, stored: dict[str, Any]) -> ExperimentSpec:
        """A spec as stored by any release, through the upgrader's steps (core/specs/upgrade.py),
        so an old run resumes and reports as it ran."""
        return cls.model_validate(upgrade(stored))

    def policy_config(self) -> PolicyConfig:
        return PolicyConfig(
            hidden_sizes=tuple(self.hidden_sizes),
            output_tanh=self.output_tanh,
            log_prob_reduction=self.log_prob_reduction,
        )

    def env_config(self) -> EnvConfig:
        return EnvConfig(task=self.task, seed=self.seed, backend=self.env_backend)

    def sampler_config(self) -> SamplerConfig:
        return SamplerConfig(
            self.env_config(), self.policy_config(), self.episodes_per_task, self.max_episode_steps
        )

    def inner_step(self) -> InnerStep:
        return InnerStep(lr=self.inner_lr, steps=self.inner_steps, first_order=self.first_order)

    def advantage_config(self) -> AdvantageConfig:
        scaling = self.advantage_scaling if self.normalize_advantages else None
        return AdvantageConfig(self.discount, self.gae_lambda, scaling)

    def trpo_config(self) -> TrpoConfig:
        return TrpoConfig(
            max_kl=self.max_kl,
            step_scale=self.meta_lr,
            backtrack_ratio=self.backtrack_ratio,
            line_search_steps=self.ls_max_steps,
            cg_iters=self.cg_iters,
            cg_damping=self.cg_damping,
            curvature=self.curvature,
            curvature_subsample=self.curvature_subsample,
        )

    @property
    def weight_entries(self) -> int:
        """The size of the weighting's x: slots, the set's train tasks or train classes."""
        if self.weighting.by == "slot":
            return self.meta_batch_size
        if self.weighting.by == "task":
            return n_tasks(self.task, "train")
        return len(set_classes(self.task, "train"))

    def weighting_config(self) -> WeightingConfig:
        w = self.weighting
        return WeightingConfig(
            rule=w.rule(),
            by=w.by,
            entries=self.weight_entries,
            signal=w.signal,
            update=w.update,
            variant="delta" if self.algorithm == "maml-spsa-delta" else "track",
            warmup_epochs=w.warmup_epochs,
            permute=w.permute,
            gain=w.gain,
            prior_looks=w.prior_looks,
        )

    @property
    def env_steps_per_epoch(self) -> int:
        """Training env steps of one epoch: T tasks x 2 phases x K episodes x H steps."""
        return self.meta_batch_size * 2 * self.episodes_per_task * self.max_episode_steps

    def evaluates_at(self, epoch: int) -> bool:
        """Meta-test after every `eval_every`-th epoch and after the last one."""
        if self.eval_every == 0:
            return False
        return (epoch + 1) % self.eval_every == 0 or epoch == self.epochs - 1
