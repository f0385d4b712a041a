"""Each `metarl` command: its help line, the function that runs it, and its arguments.

The arguments are added only to the command being run (`main.make_parser`), so the spec's
flags, which load the spec, cost nothing to a REST command.
"""

from __future__ import annotations

import argparse
import json
import re
from collections.abc import Callable

from service.storage.status import PRIORITY_HELP

EPOCH_HELP = "the policy after this epoch (default: the latest; kept after each meta-test)"


def user_name(text: str) -> str:
    """1-64 characters of letters, digits, '.', '_', '-' (it appears in URLs and the CSV)."""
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


def run_arguments(p: argparse.ArgumentParser) -> None:
    from service.cli.spec_flags import add_spec_flags

    add_spec_flags(p)
    p.add_argument("--out", required=True, help="output folder for metrics.csv and TensorBoard")
    p.add_argument(
        "--rollout-workers",
        type=int,
        default=None,
        help="rollout actors (default: the CPUs Ray has)",
    )
    p.add_argument(
        "--ray-address",
        default=None,
        help="join this Ray cluster (default: $RAY_ADDRESS, else a local Ray)",
    )
    p.add_argument(
        "--in-process",
        action="store_true",
        help="no Ray: sample and learn in this process (debugging)",
    )


def pool_arguments(p: argparse.ArgumentParser) -> None:
    """The worker pool's flags, shared by `serve` (whose child is a pool) and `worker`."""
    from service.settings import Settings

    def described(field: str) -> str | None:
        return Settings.model_fields[field].description

    p.add_argument("--data-dir", default=None, help="default $METARL_DATA_DIR or ./data")
    p.add_argument("--max-running", default=None, help=described("max_running"))
    p.add_argument("--rollout-workers", type=int, default=None, help=described("rollout_workers"))
    p.add_argument(
        "--experiments-per-cpu", type=int, default=None, help=described("experiments_per_cpu")
    )
    p.add_argument("--ray-address", default=None, help="default $RAY_ADDRESS, else local")


def serve_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--host", default=None, help="default $METARL_HOST or 127.0.0.1")
    p.add_argument("--port", type=int, default=None, help="default $METARL_PORT or 8000")
    pool_arguments(p)
    p.add_argument(
        "--no-workers", action="store_true", help="API only; run `metarl worker` elsewhere"
    )
    p.add_argument(
        "--insecure",
        action="store_true",
        help="listen on a non-loopback address without METARL_API_TOKEN",
    )


def worker_arguments(p: argparse.ArgumentParser) -> None:
    pool_arguments(p)
    p.add_argument("--worker-id", default=None, help="default: a new random id")


def backup_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", help="the copy to write (must not exist)")
    p.add_argument("--data-dir", default=None, help="default $METARL_DATA_DIR or ./data")


def doctor_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--lock", default=None, help="default $METARL_LOCK_FILE or the checkout's")
    p.add_argument(
        "--skip-golden", action="store_true", help="only the packages (the golden run takes ~10 s)"
    )


def users_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--data-dir", default=None, help="default $METARL_DATA_DIR or ./data")
    users_sub = p.add_subparsers(dest="users_command", required=True)
    add = users_sub.add_parser("add", help="a new user; prints its key once, on the last line")
    add.add_argument("name", type=user_name)
    add.add_argument("--role", choices=["read", "submit", "admin"], required=True)
    for name, help_text in (
        ("revoke", "the user's key stops working; their experiments stay theirs"),
        ("rotate", "a new key for the user (the old one stops working); printed once"),
    ):
        users_sub.add_parser(name, help=help_text).add_argument("name", type=user_name)
    users_sub.add_parser("list", help="name, role, state (no keys: they are not stored)")


def add_label_flags(p: argparse.ArgumentParser, what: str) -> None:
    p.add_argument("--name", default=None, help=f"the {what}'s name (up to 200 characters)")
    p.add_argument(
        "--tag",
        action="append",
        default=None,
        help=f"a tag of the {what} (repeatable; letters, digits, . _ : -)",
    )
    p.add_argument("--note", default=None, help=f"a note on the {what} (up to 4000 characters)")


def submit_arguments(p: argparse.ArgumentParser) -> None:
    from service.cli.spec_flags import add_spec_flags

    add_spec_flags(p)
    p.add_argument("--idempotency-key", default=None)
    p.add_argument("--priority", type=int, default=0, help=PRIORITY_HELP)
    add_label_flags(p, "experiment")
    add_client_flags(p)


def json_object(text: str) -> dict:
    """A flag's JSON object; anything else is a usage error, not a traceback."""
    try:
        value = json.loads(text)
    except json.JSONDecodeError as error:
        raise argparse.ArgumentTypeError(f"not JSON: {error}") from None
    if not isinstance(value, dict):
        raise argparse.ArgumentTypeError("a JSON object is needed, e.g. '{\"margin\": 0.05}'")
    return value


def cancel_arguments(p: argparse.ArgumentParser) -> None:
    id_arguments(p)
    p.add_argument("--sweep", action="store_true", help="ID is a sweep: cancel all its runs")


def sweep_arguments(p: argparse.ArgumentParser) -> None:
    from service.cli.spec_flags import add_spec_flags, declared

    p.add_argument("--tasks", nargs="+", required=True)
    p.add_argument("--algorithms", nargs="+", required=True, choices=declared()["algorithms"])
    p.add_argument("--seeds", nargs="+", type=int, required=True)
    add_spec_flags(p, per_run=False)
    p.add_argument("--priority", type=int, default=0, help=f"of each run: {PRIORITY_HELP}")
    p.add_argument(
        "--stopping-rule",
        type=json_object,
        default=None,
        metavar="JSON",
        help='a sequential sweep: e.g. \'{"arms": ["maml-spsa-delta", "maml"], "margin": 0.05}\' '
        "(pairs run seed by seed; it stops once answered: docs/ALGORITHM.md)",
    )
    add_label_flags(p, "sweep")
    add_client_flags(p)


def label_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("id", type=int)
    p.add_argument("--sweep", action="store_true", help="ID is a sweep")
    add_label_flags(p, "experiment or sweep")
    add_client_flags(p)


def status_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("id", type=int)
    p.add_argument("--watch", action="store_true", help="follow it until it ends")
    p.add_argument("--interval", type=float, default=5.0)
    add_client_flags(p)


def list_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--status", default=None)
    p.add_argument("--task", default=None)
    p.add_argument("--algorithm", default=None)
    p.add_argument("--sweep", type=int, default=None)
    p.add_argument("--owner", default=None, help="only this user's experiments")
    p.add_argument("--tag", default=None, help="only the experiments with this tag")
    p.add_argument(
        "--where",
        action="append",
        metavar="'FIELD OP VALUE'",
        help="only those where it holds (repeat: all must): any spec field, a weighting's as "
        "weighting.kind, or a result (final_test_success, best_test_success, adaptation_gain, "
        "policy_std, epochs_done, env_steps, wall_seconds); OP one of = != < <= > >=, e.g. "
        "--where 'inner_lr=0.05' --where 'final_test_success>0.5'",
    )
    p.add_argument("--limit", type=int, default=50)
    p.add_argument(
        "--sort",
        default="id",
        help="the column to sort by: id, created_at, finished_at, task, algorithm, seed, status, "
        "priority, epochs_done, env_steps, wall_seconds, best_test_success, final_test_success, "
        "adaptation_gain, policy_std",
    )
    p.add_argument("--desc", action="store_true", help="highest (newest) first")
    p.add_argument(
        "--group-by",
        nargs="+",
        metavar="FIELD",
        help="one line per group instead, with the mean ± sd of its results: task, algorithm, "
        "arm, seed, status, owner, sweep_id or any spec field",
    )
    add_client_flags(p)


def results_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("id", type=int)
    shape = p.add_mutually_exclusive_group()
    shape.add_argument("--csv", action="store_true", help="every column, as CSV")
    shape.add_argument("--json", action="store_true", help="every column, as JSON")
    p.add_argument("--sweep", action="store_true", help="ID is a sweep: long-format CSV")
    p.add_argument("--out", default=None, help="write to this file")
    add_client_flags(p)


def policy_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("id", type=int)
    p.add_argument("--out", required=True)
    p.add_argument("--epoch", type=int, default=None, help=EPOCH_HELP)
    add_client_flags(p)


def video_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("id", type=int)
    p.add_argument("--out", required=True)
    p.add_argument("--epoch", type=int, default=None, help=EPOCH_HELP)
    p.add_argument("--goal", type=int, default=0, help="ML1 test goal, 0-49 (default 0)")
    add_client_flags(p)


def evaluate_arguments(p: argparse.ArgumentParser) -> None:
    source = p.add_mutually_exclusive_group(required=True)
    source.add_argument("id", type=int, nargs="?", help="an experiment of the service")
    source.add_argument("--policy", help="a policy file (`metarl policy ID --out FILE`)")
    p.add_argument("--rounds", type=positive_int, default=10, help="Meta-World's num_evals")
    p.add_argument(
        "--envs",
        type=int,
        default=10,
        choices=[1, 2, 5, 10, 25, 50],
        help="Meta-World's vector envs (they share out the 50 test goals)",
    )
    p.add_argument("--evaluation-episodes", type=positive_int, default=3)
    p.add_argument("--epoch", type=int, default=None, help=EPOCH_HELP)
    p.add_argument("--json", help="also write the scores to this file")
    add_client_flags(p)


def id_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("id", type=int)
    add_client_flags(p)


def priority_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("id", type=int)
    p.add_argument("priority", type=int, help=PRIORITY_HELP)
    add_client_flags(p)


# Each command: its help line, where its function lives, and what adds its arguments.
COMMANDS: dict[str, tuple[str, str, Callable[[argparse.ArgumentParser], None]]] = {
    "run": ("run one experiment in this process", "run:cmd_run", run_arguments),
    "serve": (
        "start the service: API, worker pool, local Ray",
        "admin:cmd_serve",
        serve_arguments,
    ),
    "worker": (
        "a worker pool without the API (any number, on any machine)",
        "admin:cmd_worker",
        worker_arguments,
    ),
    "backup": (
        "a consistent copy of the live SQLite database (PostgreSQL: pg_dump)",
        "admin:cmd_backup",
        backup_arguments,
    ),
    "doctor": (
        "will numbers made here match? packages against the lock, the golden run",
        "admin:cmd_doctor",
        doctor_arguments,
    ),
    "users": (
        "users and their keys (on the service's database)",
        "admin:cmd_users",
        users_arguments,
    ),
    "submit": ("queue one experiment", "remote:cmd_submit", submit_arguments),
    "sweep": ("queue tasks x algorithms x seeds", "remote:cmd_sweep", sweep_arguments),
    "label": (
        "name, tag or annotate an experiment or a sweep",
        "remote:cmd_label",
        label_arguments,
    ),
    "status": ("one experiment's status", "remote:cmd_status", status_arguments),
    "list": ("list experiments", "remote:cmd_list", list_arguments),
    "results": (
        "an experiment's (or a sweep's) metrics",
        "remote:cmd_results",
        results_arguments,
    ),
    "policy": (
        "download an experiment's trained policy (.pt)",
        "remote:cmd_policy",
        policy_arguments,
    ),
    "video": (
        "a GIF of the policy before and after adaptation on a held-out goal",
        "remote:cmd_video",
        video_arguments,
    ),
    "evaluate": (
        "score a trained policy on the ML1 test goals: Meta-World's evaluator and a "
        "per-goal count (runs here, in this process)",
        "run:cmd_evaluate",
        evaluate_arguments,
    ),
    "cancel": (
        "cancel a queued or running experiment, or every run of a sweep",
        "remote:cmd_cancel",
        cancel_arguments,
    ),
    "priority": ("move an experiment in the queue", "remote:cmd_priority", priority_arguments),
    "retry": ("queue a failed or cancelled experiment again", "remote:cmd_retry", id_arguments),
}
