"""`metarl`: run one experiment here, or serve / talk to the experiment service."""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

from pydantic import ValidationError

from core.metrics import SCALAR_COLUMNS, CsvWriter, EpochMetrics
from core.spec import ALGORITHMS, ExperimentSpec, parse_overrides
from service.api.schemas import PRIORITY_HELP
from service.cli.client import ApiError
from service.storage.models import Status
from workers.versions import ClusterRefusedError

if TYPE_CHECKING:
    from sqlalchemy.orm import Session, sessionmaker

    from service.cli.client import ApiClient
    from service.settings import Settings


def format_validation_error(error: ValidationError) -> str:
    lines = []
    for item in error.errors():
        where = ".".join(str(p) for p in item["loc"]) or "spec"
        lines.append(f"  {where}: {item['msg']}")
    what = {"ExperimentSpec": "experiment spec", "Settings": "settings"}.get(
        error.title, error.title
    )
    return f"invalid {what}:\n" + "\n".join(lines)


EPOCH_HELP = "the policy after this epoch (default: the latest; kept after each meta-test)"


def user_name(text: str) -> str:
    """1-64 characters of letters, digits, '.', '_', '-' (it appears in URLs and the CSV)."""
    import re

    if not re.fullmatch(r"[A-Za-z0-9._-]{1,64}", text):
        raise argparse.ArgumentTypeError(
            f"{text!r}: a user name is 1-64 letters, digits, '.', '_' or '-'"
        )
    return text


def positive_int(text: str) -> int:
    """An argparse type: a whole number >= 1 (argparse turns the error into a usage message)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a whole number: {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


def format_progress(m: EpochMetrics, epochs: int, seconds_so_far: float, epochs_done: int) -> str:
    """One line per epoch: a progress bar, success before/after adaptation and at meta-test."""
    eta = seconds_so_far / max(epochs_done, 1) * (epochs - m.epoch - 1)
    filled = round(20 * (m.epoch + 1) / epochs)
    test = "  -  " if m.test_success is None else f"{m.test_success:.2f}"
    return (
        f"[{'#' * filled}{'.' * (20 - filled)}] epoch {m.epoch + 1:>4}/{epochs}  "
        f"steps {m.env_steps:.2e}  success pre {m.train_success_pre:.2f} "
        f"post {m.train_success_post:.2f} test {test}  kl {m.mean_kl:.4f} ls {m.ls_step:>2}  "
        f"{m.epoch_seconds:6.1f} s  ETA {int(eta // 60)}m{int(eta % 60):02d}s"
    )


class RunRecorder:
    """metrics.csv (flushed every epoch) and TensorBoard scalars in one output folder."""

    def __init__(self, out: Path) -> None:
        from torch.utils.tensorboard import SummaryWriter

        out.mkdir(parents=True, exist_ok=True)
        self._file = (out / "metrics.csv").open("w", newline="")
        self._csv = CsvWriter(self._file)
        self._tb = SummaryWriter(log_dir=str(out))

    def record(self, m: EpochMetrics) -> None:
        row = m.to_row()
        self._csv.write(row)
        self._file.flush()
        for name in SCALAR_COLUMNS:
            if row[name] is not None:
                self._tb.add_scalar(name, row[name], global_step=m.env_steps)

    def close(self) -> None:
        self._file.close()
        self._tb.close()


def build_spec(args: argparse.Namespace) -> ExperimentSpec:
    return ExperimentSpec(**spec_fields(args))


def cmd_run(args: argparse.Namespace) -> int:
    import time

    spec = build_spec(args)
    out = Path(args.out)
    (out).mkdir(parents=True, exist_ok=True)
    (out / "spec.json").write_text(spec.model_dump_json(indent=2))
    recorder = RunRecorder(out)
    started = time.perf_counter()
    try:
        for done, m in enumerate(iterate_run(spec, args), start=1):
            recorder.record(m)
            print(format_progress(m, spec.epochs, time.perf_counter() - started, done), flush=True)
    finally:
        recorder.close()
    print(f"wrote {out / 'metrics.csv'}")
    return 0


def iterate_run(spec: ExperimentSpec, args: argparse.Namespace) -> Iterator[EpochMetrics]:
    if args.in_process:
        from core.experiment import run_in_process

        yield from run_in_process(spec)
        return

    import ray

    from workers.cluster import connect_ray
    from workers.runner import ExperimentRunner

    connect_ray(args.ray_address)
    try:
        with ExperimentRunner(spec, rollout_workers=args.rollout_workers) as runner:
            yield from runner.epochs()
    finally:
        ray.shutdown()


# -- the service ---------------------------------------------------------------------------


def settings_from(args: argparse.Namespace, **extra: Any) -> Settings:
    """Settings from the environment (or the whole settings of the service that started this
    process), overridden by the flags the user gave."""
    from service.settings import settings_here

    flags = ("host", "port", "data_dir", "max_running", "rollout_workers", "ray_address")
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

    from service.storage import store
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
            return store.has_users(session)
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


MIN_TOKEN_CHARACTERS = 32


def refuse_weak_token(token: str) -> None:
    """An admin key that a network will see must be long and random-looking: 32 characters
    or more, no whitespace, and not a few characters repeated."""
    if (
        len(token) < MIN_TOKEN_CHARACTERS
        or any(c.isspace() for c in token)
        or len(set(token)) < MIN_TOKEN_CHARACTERS // 4
    ):
        raise ValueError(
            f"refusing METARL_API_TOKEN on a non-loopback address: it must be at least "
            f"{MIN_TOKEN_CHARACTERS} random-looking characters without spaces (it has "
            f"{len(token)}); make one with `python3 -c 'import secrets; "
            "print(secrets.token_urlsafe(32))'`"
        )


def cmd_users(args: argparse.Namespace) -> int:
    """Users and their keys, written straight into the service's database (the first user
    can only be made this way: it is what turns authentication on)."""
    from service.storage import store
    from service.storage.models import Role

    with open_database(settings_from(args))() as session:
        try:
            if args.users_command == "add":
                key = store.add_user(session, args.name, Role(args.role))
                print(f"added {args.name} ({args.role}); its key, shown only this once:")
                print(key)
            elif args.users_command == "rotate":
                key = store.rotate_key(session, args.name)
                print(f"{args.name} has a new key; the old one no longer works:")
                print(key)
            elif args.users_command == "revoke":
                store.revoke_user(session, args.name)
                print(f"revoked {args.name}: its key no longer works (rotate gives a new one)")
            else:
                for user in store.list_users(session):
                    state = f"revoked {user.revoked_at:%Y-%m-%d}" if user.revoked_at else "active"
                    print(f"{user.name}\t{user.role}\t{state}\tsince {user.created_at:%Y-%m-%d}")
        except store.UserError as error:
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

        from core.golden import VARIANT_RUNS, first_difference, golden_runs, recorded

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


def client_token(args: argparse.Namespace) -> str | None:
    """The key: --token-file, --token (with a warning), $METARL_TOKEN, $METARL_API_TOKEN."""
    if args.token_file is not None:
        try:
            return Path(args.token_file).read_text().strip() or None
        except OSError as error:
            raise ValueError(f"cannot read --token-file {args.token_file}: {error}") from error
    if args.token is not None:
        print(
            "warning: a key given with --token is visible to other users in `ps` and stays in "
            "the shell's history; use --token-file or $METARL_TOKEN",
            file=sys.stderr,
        )
        return str(args.token)
    return os.environ.get("METARL_TOKEN") or os.environ.get("METARL_API_TOKEN")


def client(args: argparse.Namespace) -> ApiClient:
    from service.cli.client import ApiClient

    return ApiClient(args.url, client_token(args))


def print_experiment(e: dict[str, Any]) -> None:
    eta = "" if e.get("eta_seconds") is None else f"  ETA {e['eta_seconds'] / 60:.1f} min"
    priority = f"  priority {e['priority']}" if e.get("priority") else ""
    owner = f"  ({e['owner']})" if e.get("owner") else ""
    print(
        f"experiment {e['id']}: {e['status']}  {e['task']} {e['algorithm']} seed {e['seed']}  "
        f"epoch {e['epochs_done']}/{e['epochs_total']}  steps {e['env_steps']:.2e}"
        f"{eta}{priority}{owner}"
    )
    if e.get("error"):
        print(f"  error: {e['error']}")


# Spec fields with a flag of their own, typed and described by ExperimentSpec; every other
# field goes through --set. A sweep takes the per-run ones from its own lists.
PER_RUN_FLAGS = ("task", "algorithm", "seed")
SPEC_FLAGS: tuple[str, ...] = (
    "preset",
    "epochs",
    "meta_batch_size",
    "episodes_per_task",
    "max_episode_steps",
    "eval_every",
)


def spec_fields(args: argparse.Namespace) -> dict[str, Any]:
    fields: dict[str, Any] = parse_overrides(args.set or [])
    for name in (*PER_RUN_FLAGS, *SPEC_FLAGS):
        value = getattr(args, name, None)
        if value is not None:
            fields[name] = value
    return fields


def cmd_submit(args: argparse.Namespace) -> int:
    experiment = client(args).submit(spec_fields(args), args.idempotency_key, args.priority)
    print_experiment(experiment)
    return 0


def cmd_priority(args: argparse.Namespace) -> int:
    print_experiment(client(args).set_priority(args.id, args.priority))
    return 0


def cmd_sweep(args: argparse.Namespace) -> int:
    body = {
        "tasks": args.tasks,
        "algorithms": args.algorithms,
        "seeds": args.seeds,
        "settings": spec_fields(args),
        "priority": args.priority,
    }
    sweep = client(args).sweep(body)
    print(
        f"sweep {sweep['id']}: {len(sweep['experiments'])} experiments "
        f"({', '.join(str(e['id']) for e in sweep['experiments'])})"
    )
    return 0


def cmd_status(args: argparse.Namespace) -> int:
    import time

    api = client(args)
    while True:
        experiment = api.experiment(args.id)
        print_experiment(experiment)
        status = Status(experiment["status"])
        if not args.watch or status.is_final:
            return 0 if status != Status.FAILED else 1
        time.sleep(args.interval)


def cmd_list(args: argparse.Namespace) -> int:
    page = client(args).experiments(
        status=args.status,
        task=args.task,
        algorithm=args.algorithm,
        sweep=args.sweep,
        owner=args.owner,
        limit=args.limit,
    )
    for experiment in page["items"]:
        print_experiment(experiment)
    print(f"({len(page['items'])} of {page['total']})")
    return 0


def cmd_results(args: argparse.Namespace) -> int:
    import json

    api = client(args)
    if args.sweep:
        text = api.sweep_csv(args.id)
    elif args.csv:
        text = api.metrics_csv(args.id)
    else:
        text = json.dumps(api.metrics(args.id), indent=2)
    if args.out:
        Path(args.out).write_text(text)
        print(f"wrote {args.out}")
    else:
        sys.stdout.write(text if text.endswith("\n") else text + "\n")
    return 0


def cmd_policy(args: argparse.Namespace) -> int:
    Path(args.out).write_bytes(client(args).policy(args.id, args.epoch))
    print(f"wrote {args.out} (load it with torch.load(path, weights_only=True))")
    return 0


def cmd_video(args: argparse.Namespace) -> int:
    Path(args.out).write_bytes(client(args).video(args.id, args.epoch, args.goal))
    print(f"wrote {args.out}: goal {args.goal}, before and after adaptation")
    return 0


def cmd_evaluate(args: argparse.Namespace) -> int:
    import json

    from core.evaluation import metaworld_score, per_goal_score
    from core.policy import read_policy_file

    if args.policy:
        data = Path(args.policy).read_bytes()
    else:
        data = client(args).policy(args.id, args.epoch)
    theta, about = read_policy_file(data)
    spec = ExperimentSpec.model_validate(about["spec"])
    print(
        f"experiment {about['experiment_id']} after epoch {about['epoch']}: {spec.task}, "
        f"{spec.algorithm}, seed {spec.seed}; one inner step on {spec.episodes_per_task} "
        "adaptation episodes per goal",
        flush=True,
    )
    metaworld = metaworld_score(spec, theta, args.rounds, args.envs, args.evaluation_episodes)
    print(
        f"Meta-World's metalearning_evaluation ({args.rounds} rounds x {args.envs} envs, "
        f"{args.evaluation_episodes} episodes each): success {metaworld.success:.3f}, "
        f"return {metaworld.mean_return:.1f}",
        flush=True,
    )
    per_goal = per_goal_score(spec, theta)
    print(
        f"per-goal count ({per_goal.goals} test goals once): first episode after adaptation "
        f"{per_goal.first_episode_success:.3f}, mean of {spec.episodes_per_task} episodes "
        f"{per_goal.mean_success:.3f}"
    )
    if args.json:
        result = {
            "experiment_id": about["experiment_id"],
            "epoch": about["epoch"],
            "metaworld": dataclasses.asdict(metaworld),
            "per_goal": dataclasses.asdict(per_goal),
        }
        Path(args.json).write_text(json.dumps(result, indent=2) + "\n")
        print(f"wrote {args.json}")
    return 0


def cmd_cancel(args: argparse.Namespace) -> int:
    print_experiment(client(args).cancel(args.id))
    return 0


def cmd_retry(args: argparse.Namespace) -> int:
    print_experiment(client(args).retry(args.id))
    return 0


def add_client_flags(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--url", default=None, help="the service (default $METARL_URL or http://127.0.0.1:8000)"
    )
    p.add_argument(
        "--token-file",
        default=None,
        help="a file holding your key (default: $METARL_TOKEN, then $METARL_API_TOKEN)",
    )
    p.add_argument(
        "--token",
        default=None,
        help="your key on the command line, where `ps` and the shell's history see it: "
        "prefer --token-file or $METARL_TOKEN",
    )


def add_spec_flag(p: argparse.ArgumentParser, name: str) -> None:
    """`--meta-batch-size` for meta_batch_size: its type, choices and help from the spec."""
    from typing import Literal, get_args, get_origin

    field = ExperimentSpec.model_fields[name]
    literal = get_origin(field.annotation) is Literal
    parse = None if literal else cast(Callable[[str], Any], field.annotation)
    p.add_argument(
        "--" + name.replace("_", "-"),
        type=parse,  # type: ignore[arg-type]  # None: argparse keeps the string
        choices=get_args(field.annotation) if literal else None,
        required=field.is_required(),
        help=field.description,
    )


def add_spec_flags(p: argparse.ArgumentParser, per_run: bool = True) -> None:
    """Spec flags; a sweep sets task, algorithm and seed from its own lists instead."""
    for name in (*(PER_RUN_FLAGS if per_run else ()), *SPEC_FLAGS):
        add_spec_flag(p, name)
    p.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        help="any other spec field, e.g. --set inner_lr=0.05 (repeatable); the fields below",
    )
    p.epilog = spec_field_help()
    p.formatter_class = argparse.RawDescriptionHelpFormatter


def spec_field_help() -> str:
    """Every spec field with its default and description, for --help."""
    lines = ["spec fields (--set KEY=VALUE; defaults of the standard preset):"]
    for name, field in ExperimentSpec.model_fields.items():
        default = "required" if field.is_required() else f"default {field.default!r}"
        lines.append(f"  {name} ({default}): {field.description}")
    return "\n".join(lines)


class PrintVersion(argparse.Action):
    """`--version`: the release and its commit, read (two git calls) only when asked, not on
    every parse."""

    def __init__(self, option_strings: list[str], dest: str, **kwargs: Any) -> None:
        super().__init__(option_strings, dest, nargs=0, help="the release and its commit")

    def __call__(self, parser: argparse.ArgumentParser, *args: Any) -> None:
        from service.provenance import release

        print(f"metarl {release()}")  # to stdout, as argparse's own version action does
        parser.exit()


def make_parser() -> argparse.ArgumentParser:
    from service.settings import Settings

    max_running_help = Settings.model_fields["max_running"].description
    parser = argparse.ArgumentParser(prog="metarl", description=__doc__)
    parser.add_argument("--version", action=PrintVersion)
    sub = parser.add_subparsers(dest="command", required=True)

    run = sub.add_parser("run", help="run one experiment in this process")
    add_spec_flags(run)
    run.add_argument("--out", required=True, help="output folder for metrics.csv and TensorBoard")
    run.add_argument(
        "--rollout-workers",
        type=int,
        default=None,
        help="rollout actors (default: the CPUs Ray has)",
    )
    run.add_argument(
        "--ray-address",
        default=None,
        help="join this Ray cluster (default: $RAY_ADDRESS, else a local Ray)",
    )
    run.add_argument(
        "--in-process",
        action="store_true",
        help="no Ray: sample and learn in this process (debugging)",
    )
    run.set_defaults(func=cmd_run)

    serve = sub.add_parser("serve", help="start the service: API, worker pool, local Ray")
    serve.add_argument("--host", default=None, help="default $METARL_HOST or 127.0.0.1")
    serve.add_argument("--port", type=int, default=None, help="default $METARL_PORT or 8000")
    serve.add_argument("--data-dir", default=None, help="default $METARL_DATA_DIR or ./data")
    serve.add_argument("--max-running", default=None, help=max_running_help)
    serve.add_argument("--rollout-workers", type=int, default=None)
    serve.add_argument("--ray-address", default=None, help="default $RAY_ADDRESS, else local")
    serve.add_argument(
        "--no-workers", action="store_true", help="API only; run `metarl worker` elsewhere"
    )
    serve.add_argument(
        "--insecure",
        action="store_true",
        help="listen on a non-loopback address without METARL_API_TOKEN",
    )
    serve.set_defaults(func=cmd_serve)

    worker = sub.add_parser(
        "worker", help="a worker pool without the API (any number, on any machine)"
    )
    worker.add_argument("--data-dir", default=None, help="default $METARL_DATA_DIR or ./data")
    worker.add_argument("--max-running", default=None, help=max_running_help)
    worker.add_argument("--rollout-workers", type=int, default=None)
    worker.add_argument("--ray-address", default=None, help="default $RAY_ADDRESS, else local")
    worker.add_argument("--worker-id", default=None, help="default: a new random id")
    worker.set_defaults(func=cmd_worker)

    backup = sub.add_parser(
        "backup", help="a consistent copy of the live SQLite database (PostgreSQL: pg_dump)"
    )
    backup.add_argument("file", help="the copy to write (must not exist)")
    backup.add_argument("--data-dir", default=None, help="default $METARL_DATA_DIR or ./data")
    backup.set_defaults(func=cmd_backup)

    doctor = sub.add_parser(
        "doctor", help="will numbers made here match? packages against the lock, the golden run"
    )
    doctor.add_argument("--lock", default=None, help="default $METARL_LOCK_FILE or the checkout's")
    doctor.add_argument(
        "--skip-golden", action="store_true", help="only the packages (the golden run takes ~10 s)"
    )
    doctor.set_defaults(func=cmd_doctor)

    users = sub.add_parser("users", help="users and their keys (on the service's database)")
    users.add_argument("--data-dir", default=None, help="default $METARL_DATA_DIR or ./data")
    users_sub = users.add_subparsers(dest="users_command", required=True)
    add = users_sub.add_parser("add", help="a new user; prints its key once, on the last line")
    add.add_argument("name", type=user_name)
    add.add_argument("--role", choices=["read", "submit", "admin"], required=True)
    for command, help_text in (
        ("revoke", "the user's key stops working; their experiments stay theirs"),
        ("rotate", "a new key for the user (the old one stops working); printed once"),
    ):
        users_sub.add_parser(command, help=help_text).add_argument("name", type=user_name)
    users_sub.add_parser("list", help="name, role, state (no keys: they are not stored)")
    users.set_defaults(func=cmd_users)

    submit = sub.add_parser("submit", help="queue one experiment")
    add_spec_flags(submit)
    submit.add_argument("--idempotency-key", default=None)
    submit.add_argument("--priority", type=int, default=0, help=PRIORITY_HELP)
    add_client_flags(submit)
    submit.set_defaults(func=cmd_submit)

    sweep = sub.add_parser("sweep", help="queue tasks x algorithms x seeds")
    sweep.add_argument("--tasks", nargs="+", required=True)
    sweep.add_argument("--algorithms", nargs="+", required=True, choices=ALGORITHMS)
    sweep.add_argument("--seeds", nargs="+", type=int, required=True)
    add_spec_flags(sweep, per_run=False)
    sweep.add_argument("--priority", type=int, default=0, help=f"of each run: {PRIORITY_HELP}")
    add_client_flags(sweep)
    sweep.set_defaults(func=cmd_sweep)

    status = sub.add_parser("status", help="one experiment's status")
    status.add_argument("id", type=int)
    status.add_argument("--watch", action="store_true", help="follow it until it ends")
    status.add_argument("--interval", type=float, default=5.0)
    add_client_flags(status)
    status.set_defaults(func=cmd_status)

    listing = sub.add_parser("list", help="list experiments")
    listing.add_argument("--status", default=None)
    listing.add_argument("--task", default=None)
    listing.add_argument("--algorithm", default=None)
    listing.add_argument("--sweep", type=int, default=None)
    listing.add_argument("--owner", default=None, help="only this user's experiments")
    listing.add_argument("--limit", type=int, default=50)
    add_client_flags(listing)
    listing.set_defaults(func=cmd_list)

    results = sub.add_parser("results", help="an experiment's (or a sweep's) metrics")
    results.add_argument("id", type=int)
    results.add_argument("--csv", action="store_true", help="CSV instead of JSON")
    results.add_argument("--sweep", action="store_true", help="ID is a sweep: long-format CSV")
    results.add_argument("--out", default=None, help="write to this file")
    add_client_flags(results)
    results.set_defaults(func=cmd_results)

    policy = sub.add_parser("policy", help="download an experiment's trained policy (.pt)")
    policy.add_argument("id", type=int)
    policy.add_argument("--out", required=True)
    policy.add_argument("--epoch", type=int, default=None, help=EPOCH_HELP)
    add_client_flags(policy)
    policy.set_defaults(func=cmd_policy)

    video = sub.add_parser(
        "video", help="a GIF of the policy before and after adaptation on a held-out goal"
    )
    video.add_argument("id", type=int)
    video.add_argument("--out", required=True)
    video.add_argument("--epoch", type=int, default=None, help=EPOCH_HELP)
    video.add_argument("--goal", type=int, default=0, help="ML1 test goal, 0-49 (default 0)")
    add_client_flags(video)
    video.set_defaults(func=cmd_video)

    evaluate = sub.add_parser(
        "evaluate",
        help="score a trained policy on the ML1 test goals: Meta-World's evaluator and a "
        "per-goal count (runs here, in this process)",
    )
    source = evaluate.add_mutually_exclusive_group(required=True)
    source.add_argument("id", type=int, nargs="?", help="an experiment of the service")
    source.add_argument("--policy", help="a policy file (`metarl policy ID --out FILE`)")
    evaluate.add_argument("--rounds", type=positive_int, default=10, help="Meta-World's num_evals")
    evaluate.add_argument(
        "--envs",
        type=int,
        default=10,
        choices=[1, 2, 5, 10, 25, 50],
        help="Meta-World's vector envs (they share out the 50 test goals)",
    )
    evaluate.add_argument("--evaluation-episodes", type=positive_int, default=3)
    evaluate.add_argument("--epoch", type=int, default=None, help=EPOCH_HELP)
    evaluate.add_argument("--json", help="also write the scores to this file")
    add_client_flags(evaluate)
    evaluate.set_defaults(func=cmd_evaluate)

    cancel = sub.add_parser("cancel", help="cancel a queued or running experiment")
    cancel.add_argument("id", type=int)
    add_client_flags(cancel)
    cancel.set_defaults(func=cmd_cancel)

    priority = sub.add_parser("priority", help="move an experiment in the queue")
    priority.add_argument("id", type=int)
    priority.add_argument("priority", type=int, help=PRIORITY_HELP)
    add_client_flags(priority)
    priority.set_defaults(func=cmd_priority)

    retry = sub.add_parser("retry", help="queue a failed or cancelled experiment again")
    retry.add_argument("id", type=int)
    add_client_flags(retry)
    retry.set_defaults(func=cmd_retry)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = make_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except ValidationError as error:
        print(format_validation_error(error), file=sys.stderr)
        return 2
    except ApiError as error:
        print(error.describe(), file=sys.stderr)
        return 1
    except ValueError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    except ClusterRefusedError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
