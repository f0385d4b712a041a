"""docker-compose.yml cannot run here (no Docker engine): check its shape and its commands."""

import os
import re
import shutil
from pathlib import Path

import yaml

from service.cli.main import make_parser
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


def test_ray_runs_with_its_token_everywhere_and_publishes_nothing():
    services = yaml.safe_load((ROOT / "docker-compose.yml").read_text())["services"]
    for name in ("ray-head", "ray-worker", "worker"):
        environment = services[name]["environment"]
        assert environment["RAY_AUTH_MODE"] == "token", name
        assert environment["RAY_AUTH_TOKEN"].startswith("${RAY_AUTH_TOKEN:?"), name
    published = {name: s["ports"] for name, s in services.items() if "ports" in s}
    assert published == {"api": ["8000:8000"]}  # neither Ray's GCS, dashboard nor job API
    assert "--include-dashboard=false" in services["ray-head"]["command"]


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
    """The environment as compose sets it when the host sets none of the `${VAR:-default}`s
    and only the required `${VAR:?message}`s (to "required-value")."""
    filled = {k: re.sub(r"\$\{\w+:-([^}]*)\}", r"\1", str(v)) for k, v in environment.items()}
    return {k: re.sub(r"\$\{\w+:\?[^}]*\}", "required-value", v) for k, v in filled.items()}


def test_the_compose_environment_gives_valid_settings_when_the_host_sets_nothing(monkeypatch):
    from service.settings import Settings

    services = yaml.safe_load((ROOT / "docker-compose.yml").read_text())["services"]
    for name in ("api", "worker"):
        for variable in list(os.environ):
            if variable.startswith("METARL_") or variable in ("DATABASE_URL", "RAY_ADDRESS"):
                monkeypatch.delenv(variable)
        for variable, value in compose_defaults(services[name]["environment"]).items():
            monkeypatch.setenv(variable, value)
        settings = Settings()  # empty strings are unset: SQLite on /data
        assert settings.database_url is None, name
        # The published API needs its token; the pool, which publishes nothing, does not.
        assert settings.api_token == ("required-value" if name == "api" else None), name
    assert settings.max_running == "auto" and settings.rollout_workers is None


def test_serve_refuses_an_open_door_unless_told_it_is_one(tmp_path):
    from service.cli.admin import is_loopback
    from tests.system.conftest import metarl

    assert all(map(is_loopback, ["127.0.0.1", "127.8.0.1", "localhost", "::1", "[::1]"]))
    assert not any(map(is_loopback, ["0.0.0.0", "10.0.0.5", "::", "example.org"]))
    # The image's command, with no token: a message and exit 2, no traceback, nothing bound.
    refused = metarl(
        "serve", "--host", "0.0.0.0", "--data-dir", str(tmp_path), env={"METARL_API_TOKEN": ""}
    )
    assert refused.returncode == 2, refused.stderr
    assert "refusing to listen on 0.0.0.0" in refused.stderr and "--insecure" in refused.stderr
    assert "Traceback" not in refused.stderr and not list(tmp_path.iterdir())
    compose = yaml.safe_load((ROOT / "docker-compose.yml").read_text())
    assert compose["services"]["api"]["environment"]["METARL_API_TOKEN"].startswith(
        "${METARL_API_TOKEN:?"
    )  # compose refuses to start the published API without one
