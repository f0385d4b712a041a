"""Imports run one way, down the floors: core <- workers <- service; inside core the ground
(the package, numbers, streams, machine) <- envs <- algo <- weighting <- spec <- analysis
<- run; inside service storage <- execution <- api <- cli (settings, provenance and
environment on the ground floor of service). Read from the source with ast, lazy imports
inside functions included."""

import ast

from tests.conftest import ROOT

# A module may import its own floor and any floor below it, never one above.
FLOORS = [
    ("core", "core.numbers", "core.streams", "core.machine"),
    ("core.envs",),
    ("core.algo",),
    ("core.weighting",),
    ("core.specs",),
    ("core.analysis",),
    ("core.run",),
    ("workers",),
    (
        "service.settings",
        "service.provenance",
        "service.environment",
        "service.files",
        "service.storage",
    ),
    ("service.execution",),
    ("service.api",),
    ("service.cli", "service.client", "service.reference"),  # the edges: clients and tools
]


def floor(module: str) -> int | None:
    """The floor of the longest prefix that names the module (core.envs.tasks: core.envs);
    `core` names only the package itself, so a new room of core must be given a floor."""
    matches = [
        (len(prefix), level)
        for level, prefixes in enumerate(FLOORS)
        for prefix in prefixes
        if module == prefix or (module.startswith(prefix + ".") and prefix != "core")
    ]
    return max(matches)[1] if matches else None


def imports(path) -> set[str]:
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.add(node.module)
            found |= {f"{node.module}.{alias.name}" for alias in node.names}
    return found


def test_no_import_runs_back_up_the_floors():
    upward = []
    for package in ("core", "workers", "service"):
        for path in sorted((ROOT / package).rglob("*.py")):
            parts = path.relative_to(ROOT).with_suffix("").parts
            module = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
            if module == "service":
                continue  # the package's empty __init__
            here = floor(module)
            assert here is not None, f"{module} is on no floor: add it to FLOORS"
            for imported in imports(path):
                there = floor(imported)
                if there is not None and there > here:
                    upward.append(f"{module} imports {imported}")
    assert upward == []
