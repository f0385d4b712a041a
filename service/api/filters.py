"""The runs table's `group_by` fields and `where` terms: what a term may name (any spec field,
a weighting's as `weighting.kind`, or a result), its JSON Schema, so that a term the schema
admits is one the API accepts, and a term read into a `Comparison` or refused with a 422."""

from __future__ import annotations

import json
import math
import re
from types import UnionType
from typing import Annotated, Any, Literal, Union, get_args, get_origin

from fastapi.exceptions import RequestValidationError
from pydantic import StringConstraints, WithJsonSchema

from core.specs.model import ExperimentSpec
from core.weighting.schema import KINDS
from service.storage.results import RESULT_FIELDS, Comparison

# What a group of the runs table can be keyed by, besides any spec field (the resolved spec's).
GROUP_FIELDS = ("task", "algorithm", "arm", "seed", "status", "owner", "sweep_id")
# The spec fields a runs table groups by: each field, and each field of the weighting object.
SPEC_GROUP_FIELDS: tuple[str, ...] = (
    *ExperimentSpec.model_fields,
    *dict.fromkeys(f"weighting.{n}" for kind in KINDS.values() for n in kind.model_fields),
)
GroupField = Annotated[
    str, WithJsonSchema({"type": "string", "enum": [*GROUP_FIELDS, *SPEC_GROUP_FIELDS]})
]


def value_kind(annotation: Any) -> Literal["number", "text", "bool"] | None:
    """What a spec field's values are, for a `where` term to compare: None for a list or an
    object, which it cannot."""
    members = [a for a in get_args(annotation) if a is not type(None)]
    if get_origin(annotation) in (Union, UnionType):
        if len(members) != 1:
            return None
        annotation = members[0]
    if get_origin(annotation) is Annotated:
        annotation = get_args(annotation)[0]
    if annotation is bool:
        return "bool"
    if annotation in (int, float):
        return "number"
    literal = get_origin(annotation) is Literal
    if annotation is str or (literal and all(isinstance(a, str) for a in get_args(annotation))):
        return "text"
    return None


SPEC_FIELD_KINDS: dict[str, Literal["number", "text", "bool"] | None] = {
    **{name: value_kind(f.annotation) for name, f in ExperimentSpec.model_fields.items()},
    **{
        f"weighting.{name}": value_kind(f.annotation)
        for kind in KINDS.values()
        for name, f in kind.model_fields.items()
    },
}


# A `where` term's values, as the API reads them: a JSON number of at most 15 digits and a
# 2-digit exponent (finite, and within what SQL binds), true or false, or text.
WHERE_VALUES = {
    "number": r"-?(0|[1-9][0-9]{0,14})(\.[0-9]{1,15})?([eE][+-]?[0-9]{1,2})?",
    "bool": "(true|false)",
    "text": ".+",
}
WHERE_OPERATORS = {"number": "(<=|>=|!=|=|<|>)", "bool": "(!=|=)", "text": "(!=|=)"}


def where_schema() -> dict[str, Any]:
    """The JSON Schema of one `where` term: per kind of field, its fields, operators and
    values, so that a term the schema admits is one the API accepts."""
    fields = {
        kind: sorted([*(n for n, k in SPEC_FIELD_KINDS.items() if k == kind)])
        + (list(RESULT_FIELDS) if kind == "number" else [])
        for kind in WHERE_VALUES
    }
    return {
        "type": "string",
        "maxLength": 200,
        "anyOf": [
            {
                "pattern": f"^ *({'|'.join(re.escape(f) for f in fields[kind])}) *"
                f"{WHERE_OPERATORS[kind]} *{WHERE_VALUES[kind]}$"
            }
            for kind in WHERE_VALUES
        ],
    }


WhereTerm = Annotated[str, StringConstraints(max_length=200), WithJsonSchema(where_schema())]


WHERE_TERM = re.compile(r"^\s*([A-Za-z_][A-Za-z0-9_.]*)\s*(<=|>=|!=|=|<|>)\s*(.+?)\s*$")
WHERE_HELP = (
    "`FIELD OP VALUE`, OP one of = != < <= > >=; FIELD any spec field (a weighting's as "
    "weighting.kind) or a result: " + ", ".join(RESULT_FIELDS) + ". VALUE a number, true, "
    "false, or text (order operators take numbers). Repeat the parameter: every one must hold"
)


def comparison(term: str) -> Comparison:
    """A `where` term read, or a 422 that names the term and what is wrong with it."""
    found = WHERE_TERM.match(term)
    if found is None:
        raise where_refused(term, f"{term!r} is not FIELD OP VALUE (OP one of = != < <= > >=)")
    field, op, text = found.groups()
    if field not in SPEC_FIELD_KINDS and field not in RESULT_FIELDS:
        results = ", ".join(RESULT_FIELDS)
        raise where_refused(term, f"{field!r} is neither a spec field nor a result ({results})")
    kind = "number" if field in RESULT_FIELDS else SPEC_FIELD_KINDS[field]
    if kind is None:
        raise where_refused(term, f"{field} holds a list or an object: it cannot be compared")
    try:
        value = json.loads(text) if kind != "text" else text
    except ValueError:
        value = text
    if kind == "number":
        if not (isinstance(value, int | float) and not isinstance(value, bool)):
            raise where_refused(term, f"{field} is a number: compare it with one, not {text}")
        value = float(value)  # an integer beyond 64 bits would not bind
        if not math.isfinite(value):
            raise where_refused(term, f"{field} is a number: compare it with a finite one")
    if kind == "bool" and not isinstance(value, bool):
        raise where_refused(term, f"{field} is true or false, not {text}")
    if kind != "number" and op not in ("=", "!="):
        raise where_refused(term, f"{field} is not a number: compare it with = or !=")
    return Comparison(field, op, value)


def where_refused(term: str, message: str) -> RequestValidationError:
    error = {"loc": ("query", "where"), "type": "value_error", "msg": message, "input": term}
    return RequestValidationError([error])
