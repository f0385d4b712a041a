"""A throwaway PostgreSQL server for the tests: Debian's binaries, a temporary cluster on a
loopback port, trust authentication, fsync off; one fresh database per test."""

from __future__ import annotations

import glob
import os
import shutil
import subprocess
import tempfile
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from service.cli.local import free_port


def binaries() -> Path | None:
    """Where initdb and pg_ctl are (the newest installed major version), if anywhere."""
    found = sorted(
        glob.glob("/usr/lib/postgresql/*/bin/initdb"), key=lambda p: int(p.split("/")[4])
    )
    return Path(found[-1]).parent if found else None


@contextmanager
def temporary_server(password: str | None = None) -> Iterator[str]:
    """Start a cluster; yield its base URL (no database name); stop and delete it after.
    With a password, the server asks every client for it (scram-sha-256, not trust)."""
    bin_dir = binaries()
    assert bin_dir is not None
    # PostgreSQL refuses to run as root: as root, the cluster belongs to the postgres user,
    # in a folder outside root's private pytest directories.
    as_postgres = ["runuser", "-u", "postgres", "--"] if os.geteuid() == 0 else []
    root = Path(tempfile.mkdtemp(prefix="metarl-pg-"))
    if as_postgres:
        shutil.chown(root, "postgres", "postgres")
    data, port = root / "data", free_port()

    def run(*args: object) -> None:
        command = [*as_postgres, *map(str, args)]
        subprocess.run(command, check=True, capture_output=True, text=True, timeout=120)

    auth = ["-A", "trust"]
    if password is not None:
        password_file = root / "password"
        password_file.write_text(password)
        if as_postgres:
            shutil.chown(password_file, "postgres", "postgres")
        auth = ["-A", "scram-sha-256", f"--pwfile={password_file}"]
    run(bin_dir / "initdb", "-D", data, *auth, "-U", "postgres", "--no-sync")
    options = f"-p {port} -k {root} -c listen_addresses=127.0.0.1 -c fsync=off"
    run(bin_dir / "pg_ctl", "-D", data, "-l", root / "server.log", "-w", "-o", options, "start")
    try:
        user = "postgres" if password is None else f"postgres:{password}"
        yield f"postgresql+psycopg://{user}@127.0.0.1:{port}"
    finally:
        run(bin_dir / "pg_ctl", "-D", data, "-m", "immediate", "-w", "stop")
        shutil.rmtree(root, ignore_errors=True)


def new_database(server_url: str) -> str:
    """A fresh, empty database on the server; its SQLAlchemy URL."""
    import psycopg

    name = f"metarl_{uuid.uuid4().hex[:12]}"
    plain = server_url.replace("postgresql+psycopg://", "postgresql://")
    with psycopg.connect(f"{plain}/postgres", autocommit=True) as connection:
        connection.execute(f'CREATE DATABASE "{name}"')
    return f"{server_url}/{name}"
