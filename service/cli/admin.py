"""The commands that act on the service itself, on this machine: `serve`, `worker`, `users`,
`backup` and `doctor`."""

from __future__ import annotations

import argparse
import itertools
import math
import string
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from sqlalchemy.orm import Session, sessionmaker

    from service.settings import Settings


def settings_from(args: argparse.Namespace, **extra: Any) -> Settings:
    """Settings from the environment (or the whole settings of the service that started this
    process), overridden by the flags the user gave."""
    from service.settings import settings_here

    flags = (
        "host",
        "port",
        "data_dir",
        "max_running",
        "rollout_workers",
        "experiments_per_cpu",
        "ray_address",
    )
    given = {k: getattr(args, k) for k in flags if getattr(args, k, None) is not None}
    return settings_here(**given, **{k: v for k, v in extra.items() if v is not None})


def is_loopback(host: str) -> bool:
    """Whether `host` names this machine only: localhost, 127.0.0.0/8 or ::1."""
    import ipaddress

    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False  # a host name: it may resolve to any address


def open_database(settings: Settings) -> sessionmaker[Session]:
    """A session factory on the service's database, migrated to the newest schema."""
    from service.storage.db import (
        make_engine,
        make_sessionmaker,
        prepare_data_dir,
        upgrade_to_head,
    )

    for warning in prepare_data_dir(settings.data_dir, settings.resolved_database_url):
        print(f"warning: {warning}", file=sys.stderr)
    upgrade_to_head(settings.resolved_database_url)
    return make_sessionmaker(make_engine(settings.resolved_database_url))


def users_exist(settings: Any) -> bool:
    """Is authentication on through users? Read without creating or migrating anything."""
    from sqlalchemy import inspect, make_url

    from service.storage import users
    from service.storage.db import make_engine, make_sessionmaker

    url = settings.resolved_database_url
    parsed = make_url(url)
    if parsed.get_backend_name() == "sqlite" and not Path(parsed.database or "").is_file():
        return False
    engine = make_engine(url)  # the URL as given: str() of a parsed one masks its password
    try:
        with engine.connect() as connection:
            if not inspect(connection).has_table("users"):
                return False
        with make_sessionmaker(engine)() as session:
            return users.has_users(session)
    finally:
        engine.dispose()


def cmd_serve(args: argparse.Namespace) -> int:
    from service.api.server import serve

    settings = settings_from(args, run_workers=False if args.no_workers else None)
    auth_on = settings.api_token is not None or users_exist(settings)
    if not is_loopback(settings.host) and not auth_on and not args.insecure:
        raise ValueError(
            f"refusing to listen on {settings.host} with authentication off: anyone who "
            "reaches the port could submit and cancel experiments. Add a user (`metarl "
            "users add NAME --role admin`) or set METARL_API_TOKEN, or pass --insecure if "
            "the network is yours alone"
        )
    if not is_loopback(settings.host) and settings.api_token is not None:
        refuse_weak_token(settings.api_token)
    serve(settings)
    return 0


# `secrets.token_urlsafe(32)` estimates at 174 bits or more and `token_hex(16)` (128 random
# bits) at 80 or more (the least of 100,000 draws of each); `token_hex(8)` at about 55.
MIN_TOKEN_BITS = 72
# And as long as token_hex(16): the estimate does not know words, and a short token of a few
# (`short-but-random-9f3K`, 84 bits by the estimate) is guessed from a dictionary.
MIN_TOKEN_LENGTH = 32
CHARACTER_CLASSES = (string.ascii_lowercase, string.ascii_uppercase, string.digits)


def token_bits(token: str) -> float:
    """A cautious estimate of a token's entropy in bits: a repeated unit counts once, a
    character that repeats the one before or continues a run (abc, 987, aaa) counts nothing,
    and every other character counts log2 of the alphabet it could have come from (the
    classes it uses, a-z, A-Z, 0-9 and 32 symbols), never more than log2 of the number of
    distinct characters the token holds."""
    unit = next(
        token[:n] for n in range(1, len(token) + 1) if (token[:n] * len(token)).startswith(token)
    )
    alphabet = sum(len(c) for c in CHARACTER_CLASSES if any(ch in c for ch in unit))
    alphabet += 32 if any(not any(ch in c for c in CHARACTER_CLASSES) for ch in unit) else 0
    per_character = math.log2(max(2, min(alphabet, len(set(unit)))))
    steps = [ord(b) - ord(a) for a, b in itertools.pairwise(unit)]
    surprising = 1 + sum(
        1 for i, step in enumerate(steps) if step != 0 and (i == 0 or step != steps[i - 1])
    )
    return surprising * per_character


def refuse_weak_token(token: str) -> None:
    """An admin key that a network will see must be random: no whitespace, MIN_TOKEN_LENGTH
    characters or more, and an estimated MIN_TOKEN_BITS bits of entropy (`token_bits`)."""
    bits = token_bits(token)
    short = len(token) < MIN_TOKEN_LENGTH
    if any(c.isspace() for c in token) or short or bits < MIN_TOKEN_BITS:
        raise ValueError(
            "refusing METARL_API_TOKEN on a non-loopback address: it must be random, "
            f"{MIN_TOKEN_LENGTH} characters or more and about {MIN_TOKEN_BITS} bits without "
            f"spaces (this one has {len(token)} and estimates at {bits:.0f}: repeats and runs "
            "count nothing); make one with `python3 -c "
            "'import secrets; print(secrets.token_urlsafe(32))'`"
        )


def cmd_users(args: argparse.Namespace) -> int:
    """Users and their keys, written straight into the service's database (the first user
    can only be made this way: it is what turns authentication on)."""
    from service.storage import users
    from service.storage.models import Role

    with open_database(settings_from(args))() as session:
        try:
            if args.users_command == "add":
                key = users.add_user(session, args.name, Role(args.role))
                print(f"added {args.name} ({args.role}); its key, shown only this once:")
                print(key)
            elif args.users_command == "rotate":
                key = users.rotate_key(session, args.name)
                print(f"{args.name} has a new key; the old one no longer works:")
                print(key)
            elif args.users_command == "revoke":
                users.revoke_user(session, args.name)
                print(f"revoked {args.name}: its key no longer works (rotate gives a new one)")
            else:
                for user in users.list_users(session):
                    state = f"revoked {user.revoked_at:%Y-%m-%d}" if user.revoked_at else "active"
                    print(f"{user.name}\t{user.role}\t{state}\tsince {user.created_at:%Y-%m-%d}")
        except users.UserError as error:
            print(f"error: {error}", file=sys.stderr)
            return 2
    return 0


def cmd_worker(args: argparse.Namespace) -> int:
    import logging

    from service.execution.process import run_worker

    logging.basicConfig(
        level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s"
    )
    return run_worker(settings_from(args), args.worker_id)


def cmd_backup(args: argparse.Namespace) -> int:
    import sqlite3

    from service.storage.db import backup_sqlite

    try:
        backup_sqlite(settings_from(args).resolved_database_url, Path(args.file))
    except (ValueError, OSError, sqlite3.Error) as error:
        print(f"backup failed: {error}", file=sys.stderr)
        return 2
    print(f"wrote {args.file}")
    return 0


def cmd_doctor(args: argparse.Namespace) -> int:
    """Will numbers made here match the recorded ones? The packages against the lock, then
    (unless skipped) the golden run. Exit 1 if either says no."""
    from service import environment, provenance
    from workers.versions import bit_deciding_versions

    print(f"metarl {provenance.release()}")
    print(", ".join(f"{name} {v}" for name, v in bit_deciding_versions().items()))
    lock = Path(args.lock) if args.lock else environment.lock_file()
    if not lock.is_file():
        print(f"FAIL: no lock file at {lock}")
        return 1
    locked = environment.locked_versions(lock)
    found = environment.drift(locked, environment.installed_versions())
    failures = [d for d in found if not d.extra]
    as_locked = len(locked) - len(failures)
    print(f"{lock}: {as_locked} of {len(locked)} locked packages installed as locked")
    for d in found:
        print(f"  {'warning' if d.extra else 'FAIL'}: {d.describe()}")
    golden_ok = True
    if not args.skip_golden:
        import time

        from core.run.golden import VARIANT_RUNS, first_difference, golden_runs, recorded

        platform_runs = recorded() or {}
        for run in golden_runs():
            if run in VARIANT_RUNS and run not in platform_runs:
                print(f"golden run {run}: not recorded for this platform (not checked)")
                continue
            started = time.perf_counter()
            difference = first_difference(run)
            seconds = time.perf_counter() - started
            verdict = "reproduces" if difference is None else f"FAIL: {difference}"
            print(f"golden run {run}: {verdict} ({seconds:.0f} s)")
            golden_ok = golden_ok and difference is None
    if failures or not golden_ok:
        print(
            "FAILED: numbers made here may differ from the recorded ones; install the lock "
            "(./dev, or pip install --require-hashes -r requirements.lock)"
        )
        return 1
    print(
        "ok: this machine has the locked packages"
        + ("" if args.skip_golden else " and reproduces the golden run bit for bit")
    )
    return 0
