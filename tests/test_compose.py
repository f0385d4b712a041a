"""docker-compose.yml cannot run here (no Docker engine): check its shape and its commands."""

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
