"""The service from a notebook: submit experiments and sweeps, and read runs and metrics as
pandas DataFrames (`pip install 'metarl[notebook]'` for pandas).

    from service.client import Client

    client = Client("http://127.0.0.1:8000", token="mrl_...")  # token: METARL_API_TOKEN
    client.submit(task="reach-v3", algorithm="maml", seed=0, epochs=20)
    client.sweep(tasks=["reach-v3"], algorithms=["maml", "maml-spsa-delta"], seeds=[0, 1],
                 settings={"epochs": 20})
    runs = client.runs(task="reach-v3", status="succeeded")  # one row per experiment
    metrics = client.metrics(runs["id"])  # one row per experiment and epoch

`runs` has the experiment's fields and its resolved spec's, one column each (`spec.` before
a spec field whose name the experiment already uses). `metrics` has the columns of an
experiment's metrics.csv, `experiment_id` first: the same values as the CSV, parsed.
"""

from __future__ import annotations

import io
from collections.abc import Iterable
from typing import TYPE_CHECKING, Any

from service.cli.client import ApiClient

if TYPE_CHECKING:
    import pandas as pd


def _pandas() -> Any:
    try:
        import pandas
    except ImportError:
        raise ImportError(
            "the notebook client's DataFrames need pandas: pip install 'metarl[notebook]'"
        ) from None
    return pandas


class Client:
    """A notebook's handle on one service (its URL and, where it wants one, a key)."""

    def __init__(self, url: str | None = None, token: str | None = None, timeout: float = 30):
        self.api = ApiClient(url, token, timeout)

    def submit(
        self,
        priority: int = 0,
        idempotency_key: str | None = None,
        name: str | None = None,
        tags: list[str] | None = None,
        note: str | None = None,
        **spec: Any,
    ) -> int:
        """Queue one experiment (the spec's fields as keywords), with a name, tags and a
        note where given; its id."""
        labels = {"name": name, "tags": tags, "note": note}
        made = self.api.submit(spec, idempotency_key, priority, labels)
        return int(made["id"])

    def sweep(
        self,
        tasks: list[str],
        algorithms: list[str],
        seeds: list[int],
        settings: dict[str, Any] | None = None,
        priority: int = 0,
        name: str | None = None,
        tags: list[str] | None = None,
        note: str | None = None,
        stopping_rule: dict[str, Any] | None = None,
    ) -> list[int]:
        """Queue tasks x algorithms x seeds (with `settings` for every run), the sweep named,
        tagged and annotated where given, stopped by its `stopping_rule` where given (a
        sequential sweep, docs/API.md); their ids."""
        body = dict(tasks=tasks, algorithms=algorithms, seeds=seeds, priority=priority)
        given = dict(name=name, tags=tags, note=note, stopping_rule=stopping_rule)
        body |= {k: v for k, v in given.items() if v is not None}
        made = self.api.sweep({**body, "settings": settings or {}})
        return [int(e["id"]) for e in made["experiments"]]

    def runs(self, **filters: Any) -> pd.DataFrame:
        """The experiments the filters match (those of GET /experiments: status, task,
        algorithm, sweep, owner, tag, and `where`, a list of terms such as
        `["inner_lr=0.05", "final_test_success>0.5"]`), oldest first, one row each."""
        rows = []
        for experiment in self.api.all_experiments(**filters):
            row = {k: v for k, v in experiment.items() if k not in ("spec", "history", "links")}
            for field, value in experiment["spec"].items():
                row[f"spec.{field}" if field in row else field] = value
            rows.append(row)
        frame = _pandas().DataFrame(rows)
        for column in ("created_at", "started_at", "finished_at"):
            if column in frame:
                frame[column] = _pandas().to_datetime(frame[column], utc=True, format="ISO8601")
        return frame

    def metrics(self, ids: int | Iterable[int]) -> pd.DataFrame:
        """The metric rows of one experiment or several, stacked: `experiment_id` and the
        metrics.csv columns."""
        pandas = _pandas()
        wanted = [ids] if isinstance(ids, int) else [int(i) for i in ids]
        frames = []
        for experiment_id in wanted:
            frame = pandas.read_csv(io.StringIO(self.api.metrics_csv(experiment_id)))
            frame.insert(0, "experiment_id", experiment_id)
            frames.append(frame)
        return pandas.concat(frames, ignore_index=True) if frames else pandas.DataFrame()
