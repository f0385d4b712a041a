"""Golden metrics: a seconds-long run of each paper algorithm must give the recorded numbers
(core/golden.py says what they pin and how to record them again, on purpose)."""

import pytest

from core.golden import UNNAMED, golden_rows, recorded, records
from core.machine import numeric_platform
from core.spec import ALGORITHMS


@pytest.mark.parametrize("algorithm", ALGORITHMS)
def test_the_golden_metrics_hold(algorithm):
    rows = recorded()  # this platform's record, else the unnamed one
    assert rows is not None, f"none for {numeric_platform()}: python -m core.golden --record"
    expected = rows[algorithm]
    assert golden_rows(algorithm, list(expected[0])) == expected


def test_every_platforms_record_has_every_algorithm_and_the_same_columns():
    platforms = records()
    assert UNNAMED in platforms
    columns = {tuple(rows[a][0]) for rows in platforms.values() for a in ALGORITHMS}
    assert len(columns) == 1
    assert all(set(rows) == set(ALGORITHMS) for rows in platforms.values())
