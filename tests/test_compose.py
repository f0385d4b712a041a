"""docker-compose.yml cannot run here (no Docker engine): check its shape and its commands."""

import os
import re
import shutil
from pathlib import Path

import yaml

from service.cli import make_parser
from tests.conftest import ROOT


def test_compose_file_parses_and_wires_the_services():
    compose = yaml.safe_load((ROOT / "docker-compose.yml").read_text())
    services = compose["services"]
    assert {"api", "worker", "ray-head", "ray-worker", "postgres"} <= set(services)
    assert services["postgres"]["profiles"] == ["postgres"]
    for name in ("api", "worker", "ray-head", "ray-worker"):
        assert services[name]["shm_size"] and services[name]["image"] == "metarl:latest"
    assert services["worker"]["environment"]["RAY_ADDRESS"] == "ray-head:6379"
    assert "--no-workers" in services["api"]["command"]  # training runs in `worker` only
    for name in ("api", "worker"):
        assert "DATABASE_URL" in services[name]["environment"]
        assert "metarl-data:/data" in services[name]["volumes"]
    assert (ROOT / "Dockerfile").exists()


def test_every_command_in_compose_exists():
    compose = yaml.safe_load((ROOT / "docker-compose.yml").read_text())
    parser = make_parser()
    for name, service in compose["services"].items():
        command = service.get("command")
        if command is None:
            continue
        program, *args = command
        if program == "metarl":
            parser.parse_args(args)  # exits (fails the test) on an unknown command or flag
        else:
            assert program == "ray", name
            assert (
                shutil.which("ray") or (Path(__import__("sys").executable).parent / "ray").exists()
            )
            assert args[0] == "start" and "--block" in args


def compose_defaults(environment: dict[str, str]) -> dict[str, str]:
    """The environment as compose sets it when the host sets none of the `${VAR:-default}`s."""
    return {k: re.sub(r"\$\{\w+:-([^}]*)\}", r"\1", str(v)) for k, v in environment.items()}


def test_the_compose_environment_gives_valid_settings_when_the_host_sets_nothing(monkeypatch):
    from service.settings import Settings

    services = yaml.safe_load((ROOT / "docker-compose.yml").read_text())["services"]
    for name in ("api", "worker"):
        for variable in list(os.environ):
            if variable.startswith("METARL_") or variable in ("DATABASE_URL", "RAY_ADDRESS"):
                monkeypatch.delenv(variable)
        for variable, value in compose_defaults(services[name]["environment"]).items():
            monkeypatch.setenv(variable, value)
        settings = Settings()  # empty strings are unset: no token demanded, SQLite on /data
        assert settings.api_token is None and settings.database_url is None, name
    assert settings.max_running == "auto" and settings.rollout_workers is None
