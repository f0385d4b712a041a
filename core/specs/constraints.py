"""What a spec may name, and the rules between its fields as JSON Schema: the task names the
API accepts (the paper's -v2 names too), and the cross-field rules that the spec's validators
enforce, stated in the OpenAPI document so that a body the schema accepts is accepted."""

from __future__ import annotations

import itertools
from typing import Annotated, Any, Literal, get_args

from metaworld.env_dict import ALL_V3_ENVIRONMENTS
from pydantic import WithJsonSchema

from core.envs.tasks import GOALS_PER_CLASS, TASK_SETS, batched_covers

ML1_TASKS: tuple[str, ...] = tuple(sorted(ALL_V3_ENVIRONMENTS))

# The task names the API accepts, published as an enum (the validator maps -v2 onto -v3).
TASK_NAMES: tuple[str, ...] = (
    ML1_TASKS + tuple(t[: -len("-v3")] + "-v2" for t in ML1_TASKS) + tuple(TASK_SETS)
)
TaskName = Annotated[str, WithJsonSchema({"type": "string", "enum": list(TASK_NAMES)})]
Algorithm = Literal["maml", "maml-spsa-delta", "maml-spsa-track"]
MAX_PAIRS = 100  # of a sequential sweep: as many as a sweep's seeds


def canonical_task_name(name: str) -> str:
    """Map the paper's `-v2` names onto metaworld 3's `-v3` tasks; reject unknown names."""
    if name in TASK_SETS:
        return name
    if name.endswith("-v2"):
        name = name[: -len("-v2")] + "-v3"
    if name not in ML1_TASKS:
        raise ValueError(
            f"unknown task {name!r}; valid: an ML1 task ({', '.join(ML1_TASKS)}) or a task "
            f"set ({', '.join(TASK_SETS)})"
        )
    return name


def cross_field_rules(sweep: bool = False) -> list[dict[str, Any]]:
    """The rules between fields that the validators enforce, as JSON Schema for the OpenAPI
    document: of a spec, or of a sweep (its task and algorithm lists, its settings).

    - weights by class need a task set, and an ML1 task's meta-tests at most its 50 goals;
    - maml-spsa-track weights by slot and moves them by SPSA;
    - the batched env path only for the tasks it covers.
    """
    batched = [t for t in TASK_NAMES if batched_covers(canonical_task_name(t))]
    by_class = {"properties": {"weighting": {"properties": {"by": {"not": {"const": "class"}}}}}}
    # An ML1 task has one class's held-out goals; a task set's bound is the field's own.
    one_class = {
        "properties": {
            "n_test_tasks": {"maximum": GOALS_PER_CLASS},
            "final_test_tasks": {"maximum": GOALS_PER_CLASS},
        }
    }
    ml1 = {"allOf": [by_class, one_class]}
    track = {
        "properties": {
            "weighting": {
                "properties": {"by": {"not": {"const": "task"}}, "update": {"const": "spsa"}}
            }
        }
    }
    uses_batched = {
        "properties": {"env_backend": {"const": "batched"}},
        "required": ["env_backend"],
    }
    if not sweep:
        return [
            {"if": {"properties": {"task": {"enum": list(TASK_SETS)}}}, "else": ml1},
            {
                "if": {
                    "properties": {"algorithm": {"const": "maml-spsa-track"}},
                    "required": ["algorithm"],
                },
                "then": track,
            },
            {"if": uses_batched, "then": {"properties": {"task": {"enum": batched}}}},
        ]

    def settings(schema: dict[str, Any]) -> dict[str, Any]:
        return {"properties": {"settings": schema}}

    return [
        {
            "if": {"properties": {"tasks": {"items": {"enum": list(TASK_SETS)}}}},
            "else": settings(ml1),
        },
        {
            "if": {
                "properties": {"algorithms": {"contains": {"const": "maml-spsa-track"}}},
                "required": ["algorithms"],
            },
            "then": settings(track),
        },
        {
            "if": {**settings(uses_batched), "required": ["settings"]},
            "then": {"properties": {"tasks": {"items": {"enum": batched}}}},
        },
        {
            "if": {
                "properties": {"stopping_rule": {"type": "object"}},
                "required": ["stopping_rule"],
            },
            "then": {"allOf": stopping_rule_fits()},
        },
    ]


def stopping_rule_fits() -> list[dict[str, Any]]:
    """A sweep's stopping rule against its lists: one task; its arms are the sweep's two
    algorithms; a final meta-test to score; at least max_pairs seeds (an alternative a value:
    JSON Schema cannot compare a number with a list's length)."""
    rule_and_lists: list[dict[str, Any]] = [
        {"properties": {"tasks": {"maxItems": 1}, "seeds": {"minItems": 2}}},
        {"properties": {"settings": {"properties": {"final_test_tasks": {"minimum": 1}}}}},
        {
            "anyOf": [
                {
                    "properties": {
                        "algorithms": {"items": {"enum": pair}, "minItems": 2},
                        "stopping_rule": {"properties": {"arms": {"items": {"enum": pair}}}},
                    }
                }
                for pair in (list(p) for p in itertools.combinations(get_args(Algorithm), 2))
            ]
        },
    ]
    # max_pairs unset (null or absent), or at most m with at least m seeds, for some m: one
    # alternative a value, as an anyOf (nested if/then clauses multiply when canonicalised).
    unset = {"properties": {"stopping_rule": {"properties": {"max_pairs": {"type": "null"}}}}}
    seeds_cover_pairs: dict[str, Any] = {
        "anyOf": [unset]
        + [
            {
                "properties": {
                    "stopping_rule": {"properties": {"max_pairs": {"maximum": m}}},
                    "seeds": {"minItems": m},
                }
            }
            for m in range(2, MAX_PAIRS + 1)
        ]
    }
    return [*rule_and_lists, seeds_cover_pairs]
