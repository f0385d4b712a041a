"""Golden metrics: a seconds-long run of each paper algorithm must give the recorded numbers
(core/golden.py says what they pin and how to record them again, on purpose)."""

import pytest

from core.golden import BACKEND_RUNS, UNNAMED, golden_rows, golden_runs, recorded, records
from core.machine import numeric_platform
from core.spec import ALGORITHMS


@pytest.mark.parametrize("run", golden_runs())
def test_the_golden_metrics_hold(run):
    rows = recorded()  # this platform's record, else the unnamed one
    assert rows is not None, f"none for {numeric_platform()}: python -m core.golden --record"
    if run in BACKEND_RUNS and run not in rows:
        pytest.skip(
            f"{run} is not recorded for {numeric_platform()} (python -m core.golden --record)"
        )
    expected = rows[run]
    assert golden_rows(run, list(expected[0])) == expected


def test_every_platforms_record_has_every_algorithm_and_the_same_columns():
    platforms = records()
    assert UNNAMED in platforms
    columns = {tuple(rows[run][0]) for rows in platforms.values() for run in rows}
    assert len(columns) == 1
    assert all(set(ALGORITHMS) <= set(rows) <= set(golden_runs()) for rows in platforms.values())
    assert any(set(rows) == set(golden_runs()) for rows in platforms.values())
