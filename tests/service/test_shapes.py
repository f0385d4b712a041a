"""One shape for a metric row: the ORM table, the API model and the CSV all follow EpochMetrics."""

import types
import typing
from dataclasses import fields

from core.run.metrics import CSV_COLUMNS, VECTOR_COLUMNS, EpochMetrics
from service.storage.models import MetricRow

STORAGE_ONLY = {"id", "experiment_id", "recorded_at"}


def test_the_metrics_table_has_exactly_the_dataclass_columns_with_matching_nullability():
    table = MetricRow.__table__.columns
    assert set(table.keys()) - STORAGE_ONLY == set(CSV_COLUMNS)
    for field in fields(EpochMetrics):
        hint = typing.get_type_hints(EpochMetrics)[field.name]
        optional = isinstance(hint, types.UnionType) and type(None) in typing.get_args(hint)
        assert table[field.name].nullable == optional, field.name
        is_vector = field.name in VECTOR_COLUMNS
        assert (table[field.name].type.__class__.__name__ == "JSON") == is_vector, field.name


def test_the_metrics_endpoint_declares_the_dataclass_as_its_response(tmp_path):
    from service.api.app import create_app
    from service.settings import Settings

    schema = create_app(Settings(data_dir=tmp_path, run_workers=False)).openapi()
    response = schema["paths"]["/experiments/{experiment_id}/metrics"]["get"]["responses"]["200"]
    item = response["content"]["application/json"]["schema"]["items"]["$ref"].split("/")[-1]
    assert set(schema["components"]["schemas"][item]["properties"]) == set(CSV_COLUMNS)


def test_the_learner_is_declared_once_and_its_ray_proxy_forwards_every_method():
    import inspect

    from core.run.experiment import LEARNER_METHODS, Learner
    from core.run.learner import MetaLearner
    from workers.learner import RemoteLearner

    assert {"adapt", "meta_update", "state_dict", "load_state_dict"} <= LEARNER_METHODS
    for name in LEARNER_METHODS:
        declared = list(inspect.signature(getattr(Learner, name)).parameters.values())
        implemented = list(inspect.signature(getattr(MetaLearner, name)).parameters.values())
        # The core learner takes the declared parameters, in order; any more have defaults.
        assert implemented[: len(declared)] == declared, name
        assert all(p.default is not p.empty for p in implemented[len(declared) :]), name
        # The proxy writes none of them out: each is forwarded to the actor.
        assert name not in vars(RemoteLearner), name


def test_an_update_reports_epoch_metrics_columns_under_their_names_and_types():
    """UpdateStats is the learner's part of a row, the weighting's columns one object in it:
    `run_epoch` spreads its `columns()` into EpochMetrics."""
    from core.run.learner import UpdateStats
    from core.weighting.epoch import WeightColumns

    row = typing.get_type_hints(EpochMetrics)  # Annotated's descriptions stripped
    own = typing.get_type_hints(UpdateStats)
    assert own.pop("weighting") == WeightColumns | None
    for name, hint in own.items():
        # A column may be empty where the update always gives it (rows of older releases).
        assert row[name] in (hint, hint | None), name
    for name, hint in typing.get_type_hints(WeightColumns).items():
        assert row[name] == hint | None, name  # empty for MAML
