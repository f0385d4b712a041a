"""The spec's fields as command-line flags (`metarl run`, `submit`, `sweep`): a flag of its
own for the common ones, typed and described as `ExperimentSpec` declares them, `--set
KEY=VALUE` for the rest. They are read from spec_flags.json, which `python -m
service.reference` writes from the spec (tests/service/test_docs.py checks it is current), so that
building them loads neither torch nor Meta-World: `submit` and `sweep` answer at once."""

from __future__ import annotations

import argparse
import functools
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

# Spec fields with a flag of their own besides the per-run ones (task, algorithm, seed);
# every other field goes through --set. A sweep takes the per-run ones from its own lists.
SPEC_FLAGS: tuple[str, ...] = (
    "preset",
    "epochs",
    "meta_batch_size",
    "episodes_per_task",
    "max_episode_steps",
    "eval_every",
)
DECLARED = Path(__file__).with_name("spec_flags.json")
TYPES: dict[str, Callable[[str], Any]] = {"int": int, "float": float, "str": str}


@functools.cache
def declared() -> dict[str, Any]:
    """What spec_flags.json holds: `per_run` (the per-run fields), `flags` (each flag's type,
    choices, whether required, help), `algorithms`, and the fields' `help` for --help."""
    found: dict[str, Any] = json.loads(DECLARED.read_text())
    return found


def spec_fields(args: argparse.Namespace) -> dict[str, Any]:
    fields: dict[str, Any] = parse_overrides(args.set or [])
    for name in (*declared()["per_run"], *SPEC_FLAGS):
        value = getattr(args, name, None)
        if value is not None:
            fields[name] = value
    return fields


def add_spec_flag(p: argparse.ArgumentParser, name: str) -> None:
    """`--meta-batch-size` for meta_batch_size: its type, choices and help from the spec."""
    flag = declared()["flags"][name]
    p.add_argument(
        "--" + name.replace("_", "-"),
        type=TYPES[flag["type"] or "str"],  # choices are strings
        choices=flag["choices"],
        required=flag["required"],
        help=flag["help"],
    )


def add_spec_flags(p: argparse.ArgumentParser, per_run: bool = True) -> None:
    """Spec flags; a sweep sets task, algorithm and seed from its own lists instead."""
    for name in (*(declared()["per_run"] if per_run else ()), *SPEC_FLAGS):
        add_spec_flag(p, name)
    p.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        help="any other spec field, e.g. --set inner_lr=0.05 or --set weighting.kind=tilted "
        "(repeatable); the fields below",
    )
    p.epilog = declared()["help"]
    p.formatter_class = argparse.RawDescriptionHelpFormatter


def parse_overrides(pairs: list[str]) -> dict[str, Any]:
    """`key=value` strings (from `--set`) to a dict; values are JSON where they parse as JSON,
    and a dotted key sets a field of a sub-object (`weighting.kind=tilted`)."""
    out: dict[str, Any] = {}
    for pair in pairs:
        key, sep, raw = pair.partition("=")
        if not sep or not key.strip():
            raise ValueError(f"expected key=value, got {pair!r}")
        try:
            value = json.loads(raw)
        except json.JSONDecodeError:
            value = raw
        *parents, name = key.strip().split(".")
        target = out
        for parent in parents:
            target = target.setdefault(parent, {})
            if not isinstance(target, dict):
                raise ValueError(f"{pair!r}: {parent} is set to a value, not an object")
        target[name] = value
    return out
