"""One shape for a metric row: the ORM table, the API model and the CSV all follow EpochMetrics."""

import types
import typing
from dataclasses import fields

from core.metrics import CSV_COLUMNS, VECTOR_COLUMNS, EpochMetrics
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
