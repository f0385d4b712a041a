"""Request and response bodies of the REST API."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Any, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    field_validator,
    model_validator,
)

from core.analysis.paired import Spread
from core.analysis.sequential import StoppingRule, Verdict
from core.numbers import Int
from core.specs.constraints import MAX_PAIRS, Algorithm, TaskName, cross_field_rules
from core.specs.model import SWEEP_LISTS, ExperimentSpec, Seed
from service.storage.status import PRIORITY_HELP, PRIORITY_RANGE, Status


class StatusEventOut(BaseModel):
    model_config = ConfigDict(from_attributes=True)

    at: datetime
    status: Status
    reason: str
    worker_id: str | None
    provenance: dict[str, Any] | None = Field(
        None,
        description="claims only: the commit, whether the tree was dirty, the CPU's numeric "
        "platform and the package versions of the pool that ran this attempt",
    )


TAG_PATTERN = r"^[A-Za-z0-9._:-]{1,64}$"
Tag = Annotated[str, Field(pattern=TAG_PATTERN)]
NAME_HELP = "a short name, up to 200 characters"
TAGS_HELP = "up to 20 tags, each 1-64 letters, digits or . _ : -"
NOTE_HELP = "a note, up to 4000 characters"


class LabelsOut(BaseModel):
    name: str | None = Field(description=NAME_HELP)
    tags: list[str] = Field(description=TAGS_HELP)
    note: str | None = Field(description=NOTE_HELP)


class ExperimentOut(LabelsOut):
    id: int
    status: Status
    task: str
    algorithm: str
    arm: str = Field(
        description="the algorithm with its non-default weighting options, e.g. "
        "maml-spsa-delta[tilted,by-task,return-gap]: how reports and comparisons group runs"
    )
    seed: int
    sweep_id: int | None
    owner: str | None = Field(description="the user who submitted it; null: no users then")
    spec: dict[str, Any] = Field(description="the fully resolved spec")
    epochs_done: int
    epochs_total: int
    env_steps: int
    wall_seconds: float = Field(
        description="the wall seconds of its epochs, every attempt's, summed"
    )
    best_test_success: float | None = Field(
        description="the highest meta-test success of any epoch; null before the first meta-test"
    )
    final_test_success: float | None = Field(
        description="the final meta-test's success (the last epoch's, on `final_test_tasks` "
        "held-out tasks); null until the last epoch is done"
    )
    adaptation_gain: float | None = Field(
        description="what the inner step adds: the mean over the last half of the epochs done "
        "of post- minus pre-adaptation meta-train success (the report gives its interval); "
        "null before the first epoch"
    )
    policy_std: float | None = Field(
        description="the policy's mean exploration sigma after the latest epoch (1 at the "
        "start); null for epochs recorded before 0.5"
    )
    created_at: datetime
    started_at: datetime | None
    finished_at: datetime | None
    eta_seconds: float | None
    error: str | None
    priority: int
    attempts: int = Field(
        description="claims since the last retry, less those a pool handed back on shutdown: "
        "what METARL_MAX_ATTEMPTS counts"
    )
    claims: int = Field(
        description="every start or resume of the experiment by a pool (history's 'claimed' "
        "events, each with its provenance)"
    )
    cancel_requested: bool
    history: list[StatusEventOut]
    links: dict[str, str]
    classes: dict[str, list[str]] = Field(
        description="the task's train and held-out env classes, in the order of the "
        "by-class metric columns (an ML1 task: itself in both)"
    )
    held_out_goals: int = Field(description="the held-out goals a video or an evaluation may name")


class ExperimentGroup(BaseModel):
    """The runs of one value of the grouping fields, with the spread of their results over
    the runs that have one (n counts those)."""

    key: dict[str, Any] = Field(description="the grouping fields' values")
    ids: list[int] = Field(description="its experiments, oldest first")
    sweeps: list[int] = Field(
        description="the sweeps its experiments belong to: more than one, and the group pools "
        "runs of different sweeps (group by sweep_id to keep them apart)"
    )
    final_test_success: Spread
    best_test_success: Spread
    wall_seconds: Spread


class ExperimentPage(BaseModel):
    items: list[ExperimentOut]
    total: int
    limit: int
    offset: int


DISTINCT: dict[str, Any] = {"uniqueItems": True}


MAX_COMPARED = 200  # experiments in one comparison: its page and GET /reports


class Labels(BaseModel):
    """A person's words on an experiment or a sweep: a name, tags and a note. Nothing that
    computes reads them; they may change at any time. A field left out stays as it is;
    "" clears a name or a note, [] the tags."""

    model_config = ConfigDict(extra="forbid")

    name: str | None = Field(None, max_length=200, description=NAME_HELP)
    tags: list[Tag] | None = Field(None, max_length=20, description=TAGS_HELP)
    note: str | None = Field(None, max_length=4000, description=NOTE_HELP)

    def given(self) -> dict[str, Any]:
        """The labels this body sets, "" as None."""
        labels = self.model_dump(include=set(Labels.model_fields), exclude_unset=True)
        return {k: (v or None) if k != "tags" else (v or []) for k, v in labels.items()}


class LabelsPatch(Labels):
    """A change of labels: at least one field (the schema says so too: minProperties)."""

    model_config = ConfigDict(extra="forbid", json_schema_extra={"minProperties": 1})

    @model_validator(mode="after")
    def _changes_something(self) -> LabelsPatch:
        if not self.model_fields_set:
            raise ValueError(f"nothing to change: give one of {', '.join(type(self).model_fields)}")
        return self


class ExperimentPatch(LabelsPatch):
    """The fields of an experiment that may change after it is submitted."""

    # The bounds before Int's validator, or the union's schema carries pydantic's "ge"/"le"
    # instead of minimum/maximum (as core.specs.model.MetaTestEpisodes).
    priority: (
        Annotated[int, Field(ge=PRIORITY_RANGE[0], le=PRIORITY_RANGE[1]), *Int.__metadata__] | None
    ) = Field(None, description=PRIORITY_HELP)


def _inlined(schema: Any, defs: dict[str, Any]) -> Any:
    """`schema` with each `$ref` into `defs` replaced by what it names."""
    if isinstance(schema, list):
        return [_inlined(s, defs) for s in schema]
    if not isinstance(schema, dict):
        return schema
    if "$ref" in schema:
        return _inlined(defs[schema["$ref"].rsplit("/", 1)[-1]], defs)
    return {k: _inlined(v, defs) for k, v in schema.items()}


def _settings_schema(schema: dict[str, Any]) -> None:
    """The settings are spec fields: their schema is the spec's, less the per-run fields (the
    weighting's sub-objects written out, as the spec's $defs are not the document's)."""
    spec = ExperimentSpec.model_json_schema()
    properties = _inlined(spec["properties"], spec.get("$defs", {}))
    schema["properties"] = {k: v for k, v in properties.items() if k not in SWEEP_LISTS}
    schema["additionalProperties"] = False


class SweepIn(Labels):
    """tasks x algorithms x seeds, each with the same shared spec settings; the sweep's
    own name, tags and note."""

    model_config = ConfigDict(
        json_schema_extra=lambda schema: schema.update(allOf=cross_field_rules(sweep=True))
    )

    tasks: list[TaskName] = Field(min_length=1, max_length=50, json_schema_extra=DISTINCT)
    algorithms: list[Algorithm] = Field(min_length=1, max_length=3, json_schema_extra=DISTINCT)
    seeds: list[Seed] = Field(min_length=1, max_length=MAX_PAIRS, json_schema_extra=DISTINCT)
    settings: dict[str, Any] = Field(
        default_factory=dict,
        description="any spec field but task, algorithm and seed",
        json_schema_extra=_settings_schema,
    )
    priority: Int = Field(
        0, ge=PRIORITY_RANGE[0], le=PRIORITY_RANGE[1], description=f"of each run: {PRIORITY_HELP}"
    )
    stopping_rule: StoppingRule | None = Field(
        None,
        description="a sequential paired comparison of the sweep's two algorithms on its one "
        "task: pairs run seed by seed in the order of `seeds`, and after each look the sweep "
        "stops once the answer is known (docs/ALGORITHM.md, Sequential sweeps). Fixed when "
        "the sweep is created",
    )

    @field_validator("tasks", "algorithms", "seeds")
    @classmethod
    def _distinct(cls, values: list) -> list:
        if len(set(values)) != len(values):
            raise ValueError("values must be distinct")
        return values


class LookOut(BaseModel):
    """One look of a sequential sweep: its repeated confidence interval for A - B."""

    pairs: int
    mean: float
    sd: float
    low: float | None = Field(description="null: unbounded (a look that cannot stop)")
    high: float | None
    bound: float | None = Field(description="c_k on |t|; null: this look cannot stop")
    verdict: Verdict


class SequentialOut(BaseModel):
    """Where a sweep with a stopping rule stands."""

    rule: StoppingRule
    state: Literal["running", "stopped"]
    verdict: Verdict = Field(description="go on while running; else the answer that stopped it")
    summary: str = Field(description="the answer so far, in words")
    planned_looks: list[int] = Field(description="the numbers of pairs it looks at")
    bounds: list[float | None] = Field(description="each planned look's c_k; null: cannot stop")
    looks: list[LookOut] = Field(description="the looks made, up to the one that stopped it")
    differences: list[float] = Field(description="A - B of each complete pair, in seed order")
    waiting_for: str | None = Field(description="the run the next pair needs, while running")


class SweepSummary(LabelsOut):
    id: int
    owner: str | None
    created_at: datetime
    counts: dict[str, int]
    links: dict[str, str]
    request: dict[str, Any] = Field(
        description="what was asked: its tasks, algorithms and seeds, the settings every run "
        "shares, the priority, and a sequential sweep's stopping rule"
    )
    sequential: SequentialOut | None = Field(
        None, description="a sweep with a stopping rule: its looks and answer; else null"
    )


class SweepOut(SweepSummary):
    experiments: list[ExperimentOut]


class AuditEntryOut(BaseModel):
    model_config = ConfigDict(from_attributes=True)

    id: int
    at: datetime
    actor: str | None = Field(description="the key's user; null: no valid key")
    method: str
    path: str
    status_code: int
    address: str | None


class AuditPage(BaseModel):
    items: list[AuditEntryOut]
    total: int
    limit: int
    offset: int


class Health(BaseModel):
    """Whether the service is up; the rest is null to a caller without a key where reads need
    one (METARL_READ_AUTH): the queue and the versions are the service's business."""

    status: str
    database: str | None = None
    worker_pool: str | None = None
    ray: str | None = Field(
        None, description="up, or recovering (the pool restarts or rejoins Ray); null: no pool"
    )
    queued: int | None = None
    running: int | None = None
    version: str | None = Field(
        None, description="the release, and the commit where the service runs one"
    )
    versions: dict[str, str | None] | None = Field(
        None,
        description="Python, the CPU's numeric platform (`cpu`) and the packages that decide "
        "a run's bits, as installed here",
    )
    lock: str | None = Field(
        None,
        description="matches, or differs (N packages), or no lock file: the installed "
        "packages against requirements.lock (`metarl doctor` lists them)",
    )


ERRORS = {
    400: "the body could not be parsed",
    401: "a valid bearer key is required (authentication is on: a user exists or "
    "METARL_API_TOKEN is set)",
    403: "the key's role does not allow this, or the experiment belongs to someone else",
    404: "no such experiment or sweep",
    409: "the request conflicts with the resource's state or an Idempotency-Key",
    413: "the body is over METARL_MAX_BODY_BYTES",
    429: "the caller sent too many writes (METARL_RATE_LIMIT_PER_MINUTE) or too many refused "
    "requests (METARL_REFUSAL_LIMIT_PER_MINUTE) this minute, with Retry-After; on a submit, "
    "also: the queue is full (METARL_MAX_QUEUED), or the caller's quota of queued and "
    "running experiments is (METARL_USER_QUOTA)",
}


def error_responses(*codes: int) -> dict[int | str, dict[str, Any]]:
    """The refusals an operation can answer with, for the OpenAPI document."""
    return {code: {"description": ERRORS[code]} for code in codes}
