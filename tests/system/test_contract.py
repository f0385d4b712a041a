"""The API keeps its OpenAPI contract: Schemathesis against a live server finds no failure.

Every declared operation gets 60 generated examples (examples, coverage and fuzzing phases,
fixed seed), with authentication on and an admin's key, checked for server errors,
undeclared status codes and content types, schema-valid requests that are refused and
schema-violating ones that are accepted. The
stateful phase is off: it chains operations through links that this API does not declare.
"""

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from tests.system.conftest import Server

pytestmark = [pytest.mark.subprocess]


def test_schemathesis_finds_no_contract_failure(tmp_path):
    program = shutil.which("schemathesis") or str(Path(sys.executable).parent / "schemathesis")
    # One worker: schemathesis' workers are threads, and CPython 3.11's ast.parse keeps its
    # recursion counter per interpreter, so two threads parsing at once raise a spurious
    # "AST constructor recursion depth mismatch" (python/cpython#106905).
    options = ["--max-examples", "60", "--workers", "1", "--seed", "0"]
    options += ["--phases", "examples,coverage,fuzzing"]
    # Authentication on, reads included: every operation is checked as an admin sees it.
    options += ["--header", "Authorization: Bearer contract-admin-key"]
    env = {"METARL_API_TOKEN": "contract-admin-key", "METARL_READ_AUTH": "true"}
    # Refusals are what fuzzing sends most: under the default limit most answers would be
    # 429 and the logic behind them untested.
    env["METARL_REFUSAL_LIMIT_PER_MINUTE"] = "1000000"
    server = Server(tmp_path, {"METARL_RUN_WORKERS": "false", **env}).start()
    try:
        result = subprocess.run(
            [program, "run", f"{server.url}/openapi.json", *options],
            capture_output=True,
            text=True,
            timeout=900,
            cwd=tmp_path,  # its example cache (.schemathesis/) stays out of the repository
        )
    finally:
        server.stop()
    assert result.returncode == 0, result.stdout[-6000:]
