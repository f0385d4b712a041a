"""How long a `metarl` command takes, wall clock, from start to exit.

    python benchmarks/cli_latency.py [--rounds 5]

Starts `metarl serve --no-workers` on a fresh data directory, queues one experiment, then
runs each command `--rounds` times as a new process (the installed console script's code,
`python -m service.cli`) and prints the median, min and max seconds of each. No REST
command loads torch, Meta-World or Ray: `submit` and `sweep` take their spec flags from
service/cli/spec_flags.json (tests/system/test_service.py checks the import log).
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from service.cli.local import LocalService  # noqa: E402


def seconds(args: list[str], refused: bool = False) -> float:
    """Wall seconds of one command; it must succeed (or, `refused`, exit 1 with a message)."""
    started = time.perf_counter()
    done = subprocess.run(
        [sys.executable, "-m", "service.cli", *args], capture_output=True, text=True, cwd=ROOT
    )
    elapsed = time.perf_counter() - started
    if done.returncode != (1 if refused else 0):
        raise RuntimeError(f"metarl {' '.join(args)} failed: {done.stderr[-2000:]}")
    return elapsed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=5)
    rounds = parser.parse_args().rounds
    with tempfile.TemporaryDirectory() as data:
        service = LocalService(Path(data), serve_args=("--no-workers",)).start()
        try:
            url = ["--url", service.url]
            seconds(["submit", "--task", "reach-v3", "--epochs", "1", *url])
            commands = {
                "--version": ["--version"],
                "list": ["list", *url],
                "list --group-by task arm": ["list", "--group-by", "task", "arm", *url],
                "status 1": ["status", "1", *url],
                "results 1 --csv": ["results", "1", "--csv", *url],
                "submit --help": ["submit", "--help"],
                "submit (a refused spec)": ["submit", "--task", "nope-v3", *url],
                "sweep --help": ["sweep", "--help"],
            }
            print(f"metarl commands, wall seconds over {rounds} rounds (median, min, max)")
            for name, args in commands.items():
                times = [seconds(args, refused="refused" in name) for _ in range(rounds)]
                print(
                    f"  {name:32s} {statistics.median(times):6.2f}  "
                    f"{min(times):6.2f}  {max(times):6.2f}"
                )
        finally:
            service.stop()


if __name__ == "__main__":
    main()
