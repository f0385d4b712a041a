"""A finished study replayed through the sequential design, pair by pair in seed order:
where it would have stopped, and with what answer.

The designs and margin are fixed here, before the replay is read: alpha 0.05, margin ±0.05
(success points), at most every seed the study ran; O'Brien-Fleming spending looking after
every pair (the service's default), and Pocock spending, and O'Brien-Fleming every 4 pairs,
beside it. Each comparison is one of the study's primary ones, A - B of the final meta-test
(`final_test_success`), paired by seed. The replay is post hoc: the study's own fixed
16-seed t test (its report.md) was read long before; this shows what the rule would have
saved and said, not a new finding.

    python benchmarks/sequential_replay.py [--study reach-v3-direct-2e6] [--out FILE]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from study import STUDIES, load_runs  # noqa: E402

from core.analysis.runs import final_score  # noqa: E402
from core.analysis.sequential import Design, Spending, decide, in_words  # noqa: E402
from service.api.report_pages import look_rows, markdown_table  # noqa: E402

RESULTS = ROOT / "results"

COMPARISONS = {"reach-v3-direct-2e6": (("tilted-direct", "maml"), ("uncertainty-direct", "maml"))}
DESIGNS: tuple[tuple[Spending, int], ...] = (
    ("obrien-fleming", 1),
    ("pocock", 1),
    ("obrien-fleming", 4),
)
ALPHA, MARGIN = 0.05, 0.05


def replay(study: str) -> list[str]:
    runs = {(r.arm, r.seed): r for r in load_runs(STUDIES[study], RESULTS / study) if r.finished}
    seeds = sorted({seed for _, seed in runs})
    lines = [f"# {study} replayed through the sequential design", "", __doc__.split("\n\n")[1], ""]
    lines += [f"Command: `python benchmarks/sequential_replay.py --study {study}`", ""]
    for a, b in COMPARISONS[study]:
        d = [final_score(runs[(a, s)]) - final_score(runs[(b, s)]) for s in seeds]  # type: ignore[operator]
        lines += [f"## {a} - {b} (final meta-test, seeds {seeds[0]}..{seeds[-1]} in order)", ""]
        lines += ["Per-seed differences: " + ", ".join(f"{x:+.3f}" for x in d), ""]
        for spending, every in DESIGNS:
            design = Design.planned(ALPHA, MARGIN, len(d), every, spending)
            looks = decide(design, d)
            lines += [f"### {spending}, a look every {every} pair{'s' if every > 1 else ''}", ""]
            header, *rows = look_rows(looks)
            lines += markdown_table(header, rows)
            used = f"{looks[-1].pairs} of {len(d)} pairs used"
            lines += ["", f"**{in_words((a, b), design, looks)}** ({used}).", ""]
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--study", default="reach-v3-direct-2e6", choices=sorted(COMPARISONS))
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    out = args.out or RESULTS / "sequential" / f"replay-{args.study}.md"
    text = "\n".join(replay(args.study)) + "\n"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text)
    print(text)


if __name__ == "__main__":
    main()
