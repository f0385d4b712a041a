"""The service in process: the app over a real database (SQLite; PostgreSQL where a test takes
`database_url`), with no workers and no Ray."""

import os

import pytest
from fastapi.testclient import TestClient

from core.run.metrics import VECTOR_COLUMNS, EpochMetrics
from core.specs.presets import TINY_FIELDS
from service.api.app import create_app
from service.settings import Settings

SPEC = {"task": "reach-v3", **TINY_FIELDS}

LOOPBACK = "http://127.0.0.1"  # a name the service answers to (not TestClient's testserver)


def client_for(tmp_path, **settings) -> TestClient:
    app = create_app(Settings(data_dir=tmp_path, run_workers=False, **settings))
    return TestClient(app, base_url=LOOPBACK)


def epoch_zero() -> EpochMetrics:
    """A metric row for epoch 0 (its values do not matter here)."""
    row = {name: 0.0 for name in EpochMetrics.__dataclass_fields__}
    row.update(epoch=0, env_steps=1, ls_step=0, **dict.fromkeys(VECTOR_COLUMNS))
    return EpochMetrics(**row)


@pytest.fixture(scope="session")
def postgres_server():
    """One PostgreSQL server for the session; in CI its absence is a failure, not a skip."""
    from tests.service.postgres import binaries, temporary_server

    if binaries() is None:
        if os.environ.get("CI"):
            pytest.fail("PostgreSQL is not installed; .ci/run installs Debian's postgresql")
        pytest.skip("PostgreSQL binaries not found (apt-get install -y postgresql)")
    with temporary_server() as url:
        yield url


@pytest.fixture(params=["sqlite", "postgresql"])
def database_url(request, tmp_path) -> str:
    """The same test on both databases the service supports: a fresh one each time."""
    if request.param == "sqlite":
        return f"sqlite:///{tmp_path / 'metarl.sqlite'}"
    from tests.service.postgres import new_database

    return new_database(request.getfixturevalue("postgres_server"))
