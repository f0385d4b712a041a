"""Golden metrics: a seconds-long run of each paper algorithm must give the recorded numbers
(core/golden.py says what they pin and how to record them again, on purpose)."""

import pytest

from core.golden import golden_rows, recorded
from core.spec import ALGORITHMS


@pytest.mark.parametrize("algorithm", ALGORITHMS)
def test_the_golden_metrics_hold(algorithm):
    expected = recorded()[algorithm]
    assert golden_rows(algorithm, list(expected[0])) == expected
