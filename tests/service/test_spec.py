import pytest
from pydantic import ValidationError

from core.specs.constraints import ML1_TASKS
from core.specs.model import ExperimentSpec
from core.specs.upgrade import FLAT_FIELDS
from core.weighting.schema import KINDS
from service.cli.spec_flags import parse_overrides


def test_every_ml1_task_is_accepted_and_v2_names_alias_v3():
    assert len(ML1_TASKS) == 50
    for name in ("reach-v3", "push-v3", "pick-place-v3"):
        assert ExperimentSpec(task=name).task == name
    assert ExperimentSpec(task="pick-place-v2").task == "pick-place-v3"


def test_unknown_task_is_rejected_with_the_valid_names():
    with pytest.raises(ValidationError) as err:
        ExperimentSpec(task="fly-v3")
    message = str(err.value)
    assert "fly-v3" in message and "reach-v3" in message and "window-open-v3" in message


def test_presets_fill_unset_fields_and_overrides_win():
    standard = ExperimentSpec(task="reach-v3")
    assert (standard.meta_lr, standard.inner_lr, standard.hidden_sizes) == (1.0, 0.1, (128, 128))
    paper = ExperimentSpec(task="reach-v3", preset="paper")
    assert (paper.meta_lr, paper.inner_lr, paper.hidden_sizes) == (1e-3, 1e-4, (128,))
    assert paper.backtrack_ratio == 0.5 and paper.epochs == 600
    assert ExperimentSpec(task="push-v2", preset="paper").epochs == 1200
    overridden = ExperimentSpec(task="reach-v3", preset="paper", inner_lr=0.05, epochs=3)
    assert overridden.inner_lr == 0.05 and overridden.epochs == 3 and overridden.meta_lr == 1e-3


@pytest.mark.parametrize(
    "field,value",
    [
        ("epochs", 0),
        ("epochs", 10**9),
        ("max_episode_steps", 501),
        ("meta_batch_size", -1),
        ("algorithm", "ppo"),
        ("bogus_field", 1),
        ("hidden_sizes", []),
        ("discount", 1.5),
    ],
)
def test_bad_fields_are_rejected_by_name(field, value):
    with pytest.raises(ValidationError) as err:
        ExperimentSpec(task="reach-v3", **{field: value})
    assert field in str(err.value)


def test_spec_round_trips_through_json():
    spec = ExperimentSpec(task="reach-v3", algorithm="maml-spsa-track", seed=3, hidden_sizes=(8, 8))
    assert ExperimentSpec.model_validate_json(spec.model_dump_json()) == spec


def test_parse_overrides_reads_json_values():
    pairs = ["inner_lr=0.5", "hidden_sizes=[8,8]", "weighting.kind=tilted", "weighting.gain=2"]
    assert parse_overrides(pairs) == {
        "inner_lr": 0.5,
        "hidden_sizes": [8, 8],
        "weighting": {"kind": "tilted", "gain": 2},
    }
    with pytest.raises(ValueError):
        parse_overrides(["no_equals_sign"])
    with pytest.raises(ValueError, match="not an object"):
        parse_overrides(["epochs=3", "epochs.x=1"])


def test_every_spec_field_is_described_in_the_schema_and_in_run_help():
    from service.cli.main import make_parser

    help_text = make_parser()._subparsers._group_actions[0].choices["run"].format_help()
    for name, field in ExperimentSpec.model_fields.items():
        assert field.description, name
        assert f"  {name} (" in help_text, name
    schema = ExperimentSpec.model_json_schema()["properties"]
    assert all(schema[name].get("description") for name in ExperimentSpec.model_fields)
    for kind in KINDS.values():
        for name, field in kind.model_fields.items():
            assert field.description or name == "kind", (kind, name)
            assert f"  weighting.{name} (" in help_text, name


def test_a_spec_stored_by_an_earlier_release_resolves_to_what_it_ran():
    """0.1.0 stored specs without `env_backend` and `curvature`; they ran on metaworld's envs
    with the exact curvature, and must resume and report so under today's defaults."""
    import json
    import sqlite3
    from pathlib import Path

    fixture = Path(__file__).parents[1] / "fixtures" / "release-0.1.0.sqlite"
    with sqlite3.connect(fixture) as db:
        stored = [json.loads(s) for (s,) in db.execute("SELECT spec FROM experiments")]
    assert stored and all("env_backend" not in s and "curvature" not in s for s in stored)
    for old in stored:
        spec = ExperimentSpec.from_stored(old)
        assert (spec.env_backend, spec.curvature) == ("metaworld", "exact")
        assert spec.task == old["task"] and spec.seed == old["seed"]

    today = ExperimentSpec(task="reach-v3")
    assert (today.env_backend, today.curvature) == ("batched", "gauss-newton")
    assert ExperimentSpec.from_stored(today.model_dump(mode="json")) == today
    # A spec stored by 0.3.0 names the fast path, and keeps it.
    stored_030 = {**today.model_dump(mode="json"), "env_backend": "fast"}
    assert ExperimentSpec.from_stored(stored_030).env_backend == "fast"
    # Where the batched path does not cover the task, the default is the fast path, and
    # asking for batched is refused with the reason.
    assert ExperimentSpec(task="hammer-v3").env_backend == "fast"
    with pytest.raises(ValueError, match="does not cover every class of hammer-v3"):
        ExperimentSpec(task="hammer-v3", env_backend="batched")
    # J^T F J by hand takes any number of inner steps (J is a product of their factors).
    assert ExperimentSpec(task="reach-v3", inner_steps=3).curvature == "gauss-newton"


def test_the_flat_weighting_fields_of_stored_specs_resolve_to_the_knobs_they_ran_with():
    """Until 0.4.0 the weighting's fields were flat spec fields. Every run the studies
    recorded (by 0.2.0 and 0.3.0, in results/) loads with the kind and knobs it ran with."""
    import json
    from pathlib import Path

    results = Path(__file__).resolve().parents[2] / "results"
    stored = [
        json.loads(p.read_text())["experiment"]["spec"] for p in results.glob("*/runs/*.json")
    ]
    kinds = set()
    for old in stored:
        weighting = ExperimentSpec.from_stored(old).weighting
        kinds.add(weighting.kind)
        named = old.get("weighting", "paper")
        if isinstance(named, dict):  # recorded since 0.4.0, nested: read back as it is
            assert weighting.model_dump(mode="json") == named
            continue
        assert weighting.kind == named
        for flat, name in FLAT_FIELDS.items():
            if flat in old and name in type(weighting).model_fields:
                assert getattr(weighting, name) == old[flat], (flat, old)
    assert len(stored) > 100 and kinds == set(KINDS)
    # The flat fields are refused on a new spec, with their new names.
    with pytest.raises(ValueError, match=r"tilt_temperature is weighting\.temperature"):
        ExperimentSpec(task="reach-v3", tilt_temperature=0.5)


def test_meta_tests_take_every_held_out_task_and_no_more():
    """A task set's meta-tests may use all its held-out goals (250 on ML10, spread evenly:
    50 a class), an ML1 task's its 50; one more is refused, naming the field."""
    from core.envs.tasks import choose_test_tasks, class_index

    everything = ExperimentSpec(task="ML10", n_test_tasks=250, final_test_tasks=250)
    tasks = choose_test_tasks("ML10", everything.final_test_tasks, everything.seed)
    assert len(set(tasks)) == 250
    assert sorted(class_index(t) for t in tasks) == sorted(list(range(5)) * 50)
    with pytest.raises(ValidationError, match=r"final_test_tasks[\s\S]*equal to 250"):
        ExperimentSpec(task="ML10", final_test_tasks=251)
    with pytest.raises(ValidationError, match=r"n_test_tasks[\s\S]*has 50 held-out tasks"):
        ExperimentSpec(task="reach-v3", n_test_tasks=51)
