"""The reference pages written from the declarations (service/reference.py) are current."""

from core.run.metrics import COLUMN_MEANINGS, CSV_COLUMNS
from core.specs.model import ExperimentSpec
from service.reference import DOCS, PAGES, stale


def test_the_spec_and_metric_pages_are_what_their_declarations_write():
    assert stale() == [], "run python -m service.reference and commit docs/"
    spec, metrics = (DOCS / "SPEC.md").read_text(), (DOCS / "METRICS.md").read_text()
    assert all(f"| `{name}` |" in spec for name in ExperimentSpec.model_fields)
    assert all(f"| `{name}` |" in metrics for name in CSV_COLUMNS)
    assert set(COLUMN_MEANINGS) == set(CSV_COLUMNS) and all(COLUMN_MEANINGS.values())
    assert set(PAGES) == {"docs/SPEC.md", "docs/METRICS.md", "service/cli/spec_flags.json"}
