"""Service settings: typed, read once from the environment (METARL_*) and the command line."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Annotated, Literal

from pydantic import AliasChoices, Field, field_validator
from pydantic_settings import BaseSettings, NoDecode, SettingsConfigDict

# The service's settings, whole, as JSON, for the worker process it starts: a setting given in
# code (the lease time in a test, say) reaches the worker as it is, not re-read from METARL_*.
WHOLE_SETTINGS = "METARL_SETTINGS_JSON"


class Settings(BaseSettings):
    # An empty variable is an unset one (compose passes `${VAR:-}` through as "").
    model_config = SettingsConfigDict(
        env_prefix="METARL_", extra="ignore", populate_by_name=True, env_ignore_empty=True
    )

    data_dir: Path = Field(Path("data"), description="SQLite file, checkpoints, logs")
    database_url: str | None = Field(
        None,
        validation_alias=AliasChoices("DATABASE_URL", "METARL_DATABASE_URL"),
        description="any SQLAlchemy URL; default: sqlite file in data_dir",
    )
    host: str = "127.0.0.1"
    allowed_hosts: Annotated[list[str], NoDecode] = Field(
        default_factory=list,
        description="host names the service answers to besides its loopback names and "
        "--host (comma-separated): the names clients reach it by on a network",
    )
    port: int = Field(8000, ge=1, le=65535)
    access_log: bool = Field(False, description="log every request (costs CPU under polling)")

    # Worker pool.
    run_workers: bool = Field(
        True, description="serve: run a worker process beside the API, restarted if it dies"
    )
    max_running: Literal["auto"] | Annotated[int, Field(ge=0, le=1024)] = Field(
        "auto",
        description="experiments run at once; auto: as many as the Ray cluster can place",
    )
    rollout_workers: int | None = Field(
        None,
        ge=1,
        le=1024,
        description="rollout actors per experiment; default: all CPUs",
    )
    experiments_per_cpu: int = Field(
        1,
        ge=1,
        le=8,
        description="experiments whose rollout actors share each CPU, so that one "
        "experiment's meta-update may run while another samples; 1: a CPU each "
        "(docs/PERFORMANCE.md: on a 2-core machine sharing was slower)",
    )
    ray_address: str | None = Field(
        None, validation_alias=AliasChoices("RAY_ADDRESS", "METARL_RAY_ADDRESS")
    )
    ray_num_cpus: int | None = Field(None, ge=1, description="CPUs of a local Ray")
    poll_seconds: float = Field(1.0, gt=0, le=60)
    lease_seconds: float = Field(
        120.0,
        gt=0,
        description="a running experiment without a heartbeat for this long goes back to the queue",
    )
    heartbeat_seconds: float = Field(10.0, gt=0)
    max_attempts: int = Field(3, ge=1, le=100)
    idempotency_key_hours: float = Field(
        24.0, gt=0, description="how long an Idempotency-Key names its experiment"
    )
    checkpoint_every: int = Field(1, ge=1, le=10_000, description="epochs between checkpoints")

    # Limits.
    max_body_bytes: int = Field(64 * 1024, ge=1024)
    max_sweep_size: int = Field(500, ge=1)
    max_queued: int = Field(10_000, ge=1)
    api_token: str | None = Field(
        None, description="an admin key (with or without users): authentication is on"
    )
    read_auth: bool = Field(False, description="reads need a key too (while authentication is on)")
    user_quota: int | None = Field(
        None, ge=1, description="queued and running experiments per user at most (429 past it)"
    )
    # About 0.7 kB a row: the default log stays near 70 MB.
    audit_max_rows: int | None = Field(
        100_000, ge=1, description="the audit log keeps the newest this many rows"
    )
    audit_max_days: float | None = Field(
        90, gt=0, description="the audit log keeps the rows of this many days (unset: all)"
    )
    rate_limit_per_minute: int | None = Field(
        None,
        ge=1,
        description="writes and refused requests a minute per key's user, or per client "
        "address without a valid key; past it, 429 with Retry-After (unset: no limit)",
    )
    refusal_limit_per_minute: int | None = Field(
        60,
        ge=1,
        description="refused requests a minute per key's user, or per client address "
        "without a valid key; past it, 429 with Retry-After, not audited (unset: no limit)",
    )
    max_user_priority: int = Field(
        10,
        ge=-1000,
        le=1000,
        description="the highest priority a non-admin may give (403 above it, while "
        "authentication is on)",
    )

    @field_validator("allowed_hosts", mode="before")
    @classmethod
    def _comma_separated(cls, value: object) -> object:
        if isinstance(value, str):
            return [name.strip() for name in value.split(",") if name.strip()]
        return value

    @property
    def service_hosts(self) -> list[str]:
        """The names a request's Host may give: --host (unless a wildcard) and the allowed."""
        wildcard = self.host in ("0.0.0.0", "::", "")
        return [*([] if wildcard else [self.host]), *self.allowed_hosts]

    @property
    def runs_experiments(self) -> bool:
        return self.run_workers and self.max_running != 0

    @property
    def resolved_database_url(self) -> str:
        if self.database_url:
            return self.database_url
        return f"sqlite:///{(self.data_dir / 'metarl.sqlite').resolve()}"


def settings_here(**given: object) -> Settings:
    """This process's settings: its parent's whole where a service started it
    (WHOLE_SETTINGS), else the environment's; `given` (flags) over either."""
    # Taken out of the environment: what this process starts (Ray's workers) needs none of it.
    whole = os.environ.pop(WHOLE_SETTINGS, None)
    if whole is None:
        return Settings(**given)  # type: ignore[arg-type]
    return Settings.model_validate({**Settings.model_validate_json(whole).model_dump(), **given})
