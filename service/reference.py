"""docs/SPEC.md and docs/METRICS.md, written from their one declaration each: the spec's
fields (core/spec.py) and the metric row's columns (core/metrics.py).

    python -m service.reference           # write both
    python -m service.reference --check   # exit 1 if either differs from what it would write

`tests/test_docs.py` runs the check in CI, so the tables cannot drift from the code.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

from core.metrics import COLUMN_MEANINGS, CSV_COLUMNS, column_type
from core.spec import ExperimentSpec

DOCS = Path(__file__).resolve().parents[1] / "docs"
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
        "Every field of `ExperimentSpec` (core/spec.py), in its order. The defaults are the "
        "`standard` preset's; `preset: paper` changes those the paper states (docs/API.md, "
        "docs/ALGORITHM.md). The server enforces each bound below with a 422 that names the "
        "field; the rules between fields are in the meanings and in docs/API.md.",
        "",
        "| field | values | default | meaning |",
        "|---|---|---|---|",
    ]
    for name, field in ExperimentSpec.model_fields.items():
        prop = schema["properties"][name]
        default = "required" if field.is_required() else f"`{field.get_default()!r}`"
        meaning = cell(field.description or "")
        lines.append(f"| `{name}` | {cell(schema_type(prop))} | {cell(default)} | {meaning} |")
    return "\n".join(lines) + "\n"


def metrics_page() -> str:
    lines = [
        "# The metric row, column by column",
        "",
        GENERATED,
        "",
        "One row per epoch: `metrics.csv` (`metarl run`), `GET /experiments/{id}/metrics` and "
        "its `.csv`, and the `metrics` table all have these columns, in this order "
        "(`core.metrics.EpochMetrics`). In the CSV an empty cell is a missing value and a "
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


PAGES = {"SPEC.md": spec_page, "METRICS.md": metrics_page}


def stale() -> list[str]:
    """The pages that differ from what they would be written as."""
    return [name for name, page in PAGES.items() if (DOCS / name).read_text() != page()]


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
        (DOCS / name).write_text(page())
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
