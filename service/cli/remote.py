"""The commands that talk to a running service over its REST API: submit, sweep, label,
status, list, results, policy, video, cancel, priority, retry. They load no torch, Meta-World or
Ray (`submit` and `sweep` load the spec for their flags only)."""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

from service.cli.client import ApiClient
from service.files import write_private
from service.storage.status import Status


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
    return ApiClient(args.url, client_token(args))


def labels_given(args: argparse.Namespace) -> dict[str, Any]:
    """--name, --tag (repeated) and --note, those the user gave."""
    found = {"name": args.name, "tags": args.tag, "note": args.note}
    return {k: v for k, v in found.items() if v is not None}


def labels_text(e: dict[str, Any]) -> str:
    name = f"  {e['name']!r}" if e.get("name") else ""
    tags = "  " + " ".join(f"#{t}" for t in e["tags"]) if e.get("tags") else ""
    return name + tags


def print_experiment(e: dict[str, Any]) -> None:
    eta = "" if e.get("eta_seconds") is None else f"  ETA {e['eta_seconds'] / 60:.1f} min"
    priority = f"  priority {e['priority']}" if e.get("priority") else ""
    owner = f"  ({e['owner']})" if e.get("owner") else ""
    scores = "".join(
        f"  {what} {e[key]:.3f}"
        for what, key in (("best", "best_test_success"), ("final", "final_test_success"))
        if e.get(key) is not None
    )
    print(
        f"experiment {e['id']}: {e['status']}  {e['task']} {e['algorithm']} seed {e['seed']}  "
        f"epoch {e['epochs_done']}/{e['epochs_total']}  steps {e['env_steps']:.2e}"
        f"{scores}{eta}{priority}{owner}{labels_text(e)}"
    )
    if e.get("note"):
        print(f"  note: {e['note']}")
    if e.get("error"):
        print(f"  error: {e['error']}")


def cmd_submit(args: argparse.Namespace) -> int:
    from service.cli.spec_flags import spec_fields

    experiment = client(args).submit(
        spec_fields(args), args.idempotency_key, args.priority, labels_given(args)
    )
    print_experiment(experiment)
    return 0


def cmd_priority(args: argparse.Namespace) -> int:
    print_experiment(client(args).set_priority(args.id, args.priority))
    return 0


def cmd_sweep(args: argparse.Namespace) -> int:
    from service.cli.spec_flags import spec_fields

    body = {
        "tasks": args.tasks,
        "algorithms": args.algorithms,
        "seeds": args.seeds,
        "settings": spec_fields(args),
        "priority": args.priority,
        **labels_given(args),
    }
    if args.stopping_rule is not None:
        body["stopping_rule"] = args.stopping_rule
    sweep = client(args).sweep(body)
    print(
        f"sweep {sweep['id']}: {len(sweep['experiments'])} experiments "
        f"({', '.join(str(e['id']) for e in sweep['experiments'])})"
    )
    if sweep["sequential"] is not None:
        print(f"  stopping rule: {sweep['sequential']['summary']}")
    return 0


def cmd_label(args: argparse.Namespace) -> int:
    """Name, tag or annotate an experiment (or, with --sweep, a sweep)."""
    changes = labels_given(args)
    if not changes:
        raise ValueError(
            "give --name, --tag or --note (--name '' clears a name, --tag '' the tags)"
        )
    if changes.get("tags") == [""]:
        changes["tags"] = []
    api = client(args)
    if args.sweep:
        sweep = api.change_sweep(args.id, changes)
        print(f"sweep {sweep['id']}:{labels_text(sweep) or ' no name or tags'}")
        if sweep.get("note"):
            print(f"  note: {sweep['note']}")
    else:
        print_experiment(api.change(args.id, changes))
    return 0


def cmd_status(args: argparse.Namespace) -> int:
    api = client(args)
    while True:
        experiment = api.experiment(args.id)
        print_experiment(experiment)
        status = Status(experiment["status"])
        if not args.watch or status.is_final:
            return 0 if status != Status.FAILED else 1
        time.sleep(args.interval)


def figure(value: float | None, pattern: str = "{:.3f}") -> str:
    return "-" if value is None else pattern.format(value)


# What `metarl results ID` prints by default: an epoch's progress, success and optimisation.
RESULT_COLUMNS = (
    "epoch",
    "env_steps",
    "train_success_pre",
    "train_success_post",
    "test_success",
    "final_test_success",
    "mean_kl",
    "ls_step",
    "epoch_seconds",
)


def fmt_cell(value: Any) -> str:
    if value is None:
        return "-"
    return f"{value:.3f}" if isinstance(value, float) else str(value)


def print_table(header: list[str], rows: list[list[str]]) -> None:
    """Left-aligned columns as wide as their widest cell."""
    widths = [max(len(r[i]) for r in (header, *rows)) for i in range(len(header))]
    for row in (header, *rows):
        print("  ".join(c.ljust(w) for c, w in zip(row, widths, strict=True)).rstrip())


def run_row(e: dict[str, Any]) -> list[str]:
    return [
        str(e["id"]),
        e["status"],
        e["task"],
        e["arm"],
        str(e["seed"]),
        f"{e['epochs_done']}/{e['epochs_total']}",
        f"{e['env_steps']:.2e}",
        figure(e["best_test_success"]),
        figure(e["final_test_success"]),
        "-" if e["adaptation_gain"] is None else f"{e['adaptation_gain']:+.3f}",
        f"{e['wall_seconds'] / 60:.1f}",
        (e["name"] or "") + "".join(f" #{t}" for t in e["tags"]),
    ]


RUN_HEADER = [
    "id",
    "status",
    "task",
    "arm",
    "seed",
    "epochs",
    "steps",
    "best",
    "final",
    "gain",
    "min",
    "name",
]


def spread_text(spread: dict[str, Any]) -> str:
    """mean ± sd (n), where n counts the runs that have a value."""
    if spread["n"] == 0:
        return "- (0)"
    sd = "" if spread["sd"] is None else f" ± {spread['sd']:.3f}"
    return f"{spread['mean']:.3f}{sd} ({spread['n']})"


def cmd_list(args: argparse.Namespace) -> int:
    """The runs table: one line per experiment, or per group with the spread of its results."""
    api = client(args)
    filters = {
        "status": args.status,
        "task": args.task,
        "algorithm": args.algorithm,
        "sweep": args.sweep,
        "owner": args.owner,
        "tag": args.tag,
        "where": args.where,
    }
    if args.group_by:
        groups = api.groups(group_by=args.group_by, **filters)
        header = [*args.group_by, "runs", "sweeps", "final: mean ± sd (n)", "best: mean ± sd (n)"]
        print_table(
            header,
            [
                [
                    *(str(g["key"][f]) for f in args.group_by),
                    str(len(g["ids"])),
                    ",".join(map(str, g["sweeps"])) or "-",
                    spread_text(g["final_test_success"]),
                    spread_text(g["best_test_success"]),
                ]
                for g in groups
            ],
        )
        if any(len(g["sweeps"]) > 1 for g in groups):
            print("(a group with several sweeps pools their runs: --group-by sweep_id parts them)")
        return 0
    order = "desc" if args.desc else "asc"
    page = api.experiments(**filters, sort=args.sort, order=order, limit=args.limit)
    print_table(RUN_HEADER, [run_row(e) for e in page["items"]])
    if args.sweep is not None and (state := api.sweep_status(args.sweep)["sequential"]):
        print(f"sweep {args.sweep}, {state['state']}: {state['summary']}")
    print(
        f"({len(page['items'])} of {page['total']}; best: highest meta-test success, final: "
        "the last epoch's final meta-test, gain: post- minus pre-adaptation meta-train "
        "success over the last half of the epochs done, min: wall minutes of its epochs)"
    )
    return 0


def cmd_results(args: argparse.Namespace) -> int:
    api = client(args)
    if args.sweep:
        text = api.sweep_csv(args.id)
    elif args.csv:
        text = api.metrics_csv(args.id)
    elif args.json:
        text = json.dumps(api.metrics(args.id), indent=2)
    else:
        rows = [[fmt_cell(r.get(c)) for c in RESULT_COLUMNS] for r in api.metrics(args.id)]
        print_table(list(RESULT_COLUMNS), rows)
        print("(every column: --csv or --json)")
        return 0
    if args.out:
        write_private(Path(args.out), text)
        print(f"wrote {args.out}")
    else:
        sys.stdout.write(text if text.endswith("\n") else text + "\n")
    return 0


def cmd_policy(args: argparse.Namespace) -> int:
    write_private(Path(args.out), client(args).policy(args.id, args.epoch))
    print(f"wrote {args.out} (load it with torch.load(path, weights_only=True))")
    return 0


def cmd_video(args: argparse.Namespace) -> int:
    write_private(Path(args.out), client(args).video(args.id, args.epoch, args.goal))
    print(f"wrote {args.out}: goal {args.goal}, before and after adaptation")
    return 0


def cmd_cancel(args: argparse.Namespace) -> int:
    if args.sweep:
        sweep = client(args).cancel_sweep(args.id)
        counts = ", ".join(f"{n} {status}" for status, n in sorted(sweep["counts"].items()))
        print(f"sweep {sweep['id']}: {counts} (running ones stop after their epoch)")
        return 0
    print_experiment(client(args).cancel(args.id))
    return 0


def cmd_retry(args: argparse.Namespace) -> int:
    print_experiment(client(args).retry(args.id))
    return 0
