"""docs/SPEC.md, docs/METRICS.md and the CLI's spec flags (service/cli/spec_flags.json),
written from their one declaration each: the spec's fields (core/specs/model.py) and the metric
row's columns (core/run/metrics.py).

    python -m service.reference           # write them
    python -m service.reference --check   # exit 1 if any differs from what it would write

`tests/service/test_docs.py` runs the check in CI, so the tables cannot drift from the code.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any, Literal, get_args, get_origin

from pydantic.fields import FieldInfo

from core.run.metrics import COLUMN_MEANINGS, CSV_COLUMNS, column_type
from core.specs.constraints import Algorithm
from core.specs.model import SWEEP_LISTS, ExperimentSpec
from core.weighting.schema import KINDS, SharedWeighting
from service.cli.spec_flags import SPEC_FLAGS

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
GENERATED = (
    "<!-- Written by `python -m service.reference`; edit the declaration, not this file. -->"
)


def cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def schema_type(prop: dict[str, Any]) -> str:
    """`reach-v3, ...` for an enum, `integer 1-100` for a bounded number, and so on."""
    if "enum" in prop:
        values = [str(v) for v in prop["enum"]]
        shown = values if len(values) <= 8 else [*values[:3], f"... ({len(values)} values)"]
        return ", ".join(f"`{v}`" for v in shown)
    if "anyOf" in prop:
        return " or ".join(schema_type(p) for p in prop["anyOf"])
    if "oneOf" in prop:
        return "object (below)"
    kind = str(prop.get("type", "any"))
    if kind == "array":
        return f"list of {schema_type(prop.get('items', {}))}"
    low = prop.get("minimum", prop.get("exclusiveMinimum"))
    high = prop.get("maximum", prop.get("exclusiveMaximum"))
    if low is not None or high is not None:
        lower = "(" if "exclusiveMinimum" in prop else "["
        upper = ")" if "exclusiveMaximum" in prop else "]"
        kind += f" {lower}{'' if low is None else low}, {'' if high is None else high}{upper}"
    return kind


def spec_page() -> str:
    schema = ExperimentSpec.model_json_schema()
    lines = [
        "# The experiment spec, field by field",
        "",
        GENERATED,
        "",
        "Every field of `ExperimentSpec` (core/specs/model.py), in its order. The defaults are the "
        "`standard` preset's; `preset: paper` changes those the paper states (docs/API.md, "
        "docs/ALGORITHM.md). The server enforces each bound below with a 422 that names the "
        "field. The rules between fields, which the OpenAPI schema states too "
        "(`core.specs.constraints.cross_field_rules`): weights by class need a task set; "
        "maml-spsa-track weights by slot and moves them by SPSA; the batched env path runs "
        "only the tasks it covers.",
        "",
        "| field | values | default | meaning |",
        "|---|---|---|---|",
    ]
    for name, field in ExperimentSpec.model_fields.items():
        prop = schema["properties"][name]
        default = "required" if field.is_required() else f"`{field.get_default()!r}`"
        if field.default_factory is not None:
            default = "the paper's"
        meaning = cell(field.description or "")
        lines.append(f"| `{name}` | {cell(schema_type(prop))} | {cell(default)} | {meaning} |")
    lines += [
        "",
        "## The weighting",
        "",
        "`weighting` is one object, of the kind its `kind` names (the paper's where it names "
        "none; core/weighting/schema.py): every kind takes the fields marked *all*, and each "
        "kind the knobs of its rule. `metarl` sets one with `--set weighting.kind=tilted`. "
        "Specs stored before 0.4.0 had these as flat fields (`weights_by`, `tilt_temperature`, "
        "`spsa_alpha`, ...); they load as this object.",
        "",
        "| field | kinds | values | default | meaning |",
        "|---|---|---|---|---|",
    ]
    for name, (kinds, field, prop) in weighting_fields().items():
        default = "required" if field.is_required() else f"`{field.get_default()!r}`"
        lines.append(
            f"| `weighting.{name}` | {kinds} | {cell(schema_type(prop))} | {cell(default)} "
            f"| {cell(field.description or '')} |"
        )
    return "\n".join(lines) + "\n"


def weighting_fields() -> dict[str, tuple[str, FieldInfo, dict[str, Any]]]:
    """Each field of the weighting's kinds: the kinds that take it (all, or their names),
    its declaration and its schema; `kind` first, the shared fields next."""
    taking: dict[str, list[str]] = {}
    for kind, model in KINDS.items():
        for name in model.model_fields:
            taking.setdefault(name, []).append(kind)
    fields: dict[str, tuple[str, FieldInfo, dict[str, Any]]] = {}
    for name, kinds in sorted(taking.items(), key=lambda item: -len(item[1])):
        model = KINDS[kinds[0]]
        prop = model.model_json_schema()["properties"][name]
        shown = "all" if len(kinds) == len(KINDS) else ", ".join(kinds)
        field = model.model_fields[name]
        if name == "kind":
            field, prop = SharedWeighting.model_fields[name], {"enum": list(KINDS)}
        fields[name] = (shown, field, prop)
    return fields


def metrics_page() -> str:
    lines = [
        "# The metric row, column by column",
        "",
        GENERATED,
        "",
        "One row per epoch: `metrics.csv` (`metarl run`), `GET /experiments/{id}/metrics` and "
        "its `.csv`, and the `metrics` table all have these columns, in this order "
        "(`core.run.metrics.EpochMetrics`). In the CSV an empty cell is a missing value and a "
        "vector's entries are joined by `;`.",
        "",
        "| column | type | may be empty | meaning |",
        "|---|---|---|---|",
    ]
    for name in CSV_COLUMNS:
        kind, optional = column_type(name)
        shown = "vector" if kind is tuple else kind.__name__
        empty = "yes" if optional else "no"
        lines.append(f"| `{name}` | {shown} | {empty} | {cell(COLUMN_MEANINGS[name])} |")
    return "\n".join(lines) + "\n"


def flag_type(annotation: Any) -> tuple[str | None, list[str] | None]:
    """(the flag's type name, its choices) for a spec field's annotation: a Literal's values
    are choices; int, float and str, bare, Annotated or optional, are types."""
    if get_origin(annotation) is Literal:
        return None, [str(v) for v in get_args(annotation)]
    while get_origin(annotation) is not None and get_origin(annotation) is not Literal:
        inner = [a for a in get_args(annotation) if a is not type(None)]
        annotation = inner[0]
    if get_origin(annotation) is Literal:
        return None, [str(v) for v in get_args(annotation)]
    return {int: "int", float: "float", str: "str"}[annotation], None


def spec_flags_file() -> str:
    """service/cli/spec_flags.json: what the CLI's spec flags need of the spec, so that
    building them imports neither the spec nor torch."""
    fields = ExperimentSpec.model_fields
    flags = {}
    for name in (*SWEEP_LISTS, *SPEC_FLAGS):
        kind, choices = flag_type(fields[name].annotation)
        flags[name] = {
            "type": kind,
            "choices": choices,
            "required": fields[name].is_required(),
            "help": fields[name].description,
        }
    declared = {
        "generated": GENERATED,
        "per_run": list(SWEEP_LISTS),
        "algorithms": list(get_args(Algorithm)),
        "flags": flags,
        "help": spec_field_help(),
    }
    return json.dumps(declared, indent=1) + "\n"


def spec_field_help() -> str:
    """Every spec field with its default and description, for --help."""
    lines = ["spec fields (--set KEY=VALUE; defaults of the standard preset):"]
    for name, field in ExperimentSpec.model_fields.items():
        default = "required" if field.is_required() else f"default {field.get_default()!r}"
        if field.default_factory is not None:
            default = "below"
        lines.append(f"  {name} ({default}): {field.description}")
    lines.append("the weighting (--set weighting.KEY=VALUE; the kinds that take each):")
    for name, (kinds, field, _) in weighting_fields().items():
        lines.append(
            f"  weighting.{name} ({kinds}, default {field.default!r}): {field.description}"
        )
    return "\n".join(lines)


# Each generated file, by its path in the repository, and what writes it.
PAGES = {
    "docs/SPEC.md": spec_page,
    "docs/METRICS.md": metrics_page,
    "service/cli/spec_flags.json": spec_flags_file,
}


def stale() -> list[str]:
    """The generated files that differ from what they would be written as."""
    return [name for name, page in PAGES.items() if (ROOT / name).read_text() != page()]


def main(argv: list[str]) -> int:
    if argv == ["--check"]:
        if out_of_date := stale():
            print(f"out of date: {', '.join(out_of_date)}; run python -m service.reference")
            return 1
        return 0
    if argv:
        print(__doc__)
        return 2
    for name, page in PAGES.items():
        (ROOT / name).write_text(page())
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
