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


PRODUCT = {"core", "workers", "service"}
# Each tier of tests/ may import these of the project (and of tests/, the tiers named): the
# unit tier loads core alone, so `./dev test fast` never starts the service or Ray.
TEST_TIERS = {
    "core": ({"core"}, {"tests.conftest", "tests.core"}),
    "run": ({"core"}, {"tests.conftest", "tests.core"}),
    "service": (PRODUCT, {"tests.conftest", "tests.service"}),
    "system": (PRODUCT, {"tests.conftest", "tests.core", "tests.service", "tests.system"}),
    "studies": (PRODUCT, {"tests.conftest", "tests.core", "tests.service", "tests.system"}),
}


def test_each_test_tier_imports_only_the_layers_it_tests():
    assert {p.name for p in (ROOT / "tests").iterdir() if (p / "__init__.py").exists()} == set(
        TEST_TIERS
    )
    assert sorted(p.name for p in (ROOT / "tests").glob("test_*.py")) == []  # every test in a tier
    outside = []
    for tier, (packages, helpers) in TEST_TIERS.items():
        for path in sorted((ROOT / "tests" / tier).rglob("*.py")):
            for imported in imports(path):
                top = imported.split(".")[0]
                if top == "tests":
                    allowed = any(imported.startswith(h) for h in helpers)
                else:
                    allowed = top in packages or top not in PRODUCT
                if not allowed:
                    outside.append(f"tests/{tier}/{path.name} imports {imported}")
    assert outside == []
