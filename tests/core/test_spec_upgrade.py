"""The upgrader: a stored spec of any release in today's shape, by numbered steps."""

import pytest

from core.specs.model import ExperimentSpec
from core.specs.upgrade import (
    EARLIER_DEFAULTS,
    SPEC_VERSION,
    STEPS,
    VERSION_KEY,
    stamped,
    upgrade,
)

TODAY = ExperimentSpec(
    task="reach-v3", algorithm="maml-spsa-delta", weighting={"kind": "tilted", "temperature": 0.5}
).model_dump(mode="json")


def test_every_step_leaves_a_spec_in_todays_shape_as_it_is():
    for step in STEPS:
        assert step(TODAY) == TODAY, step.__name__
    assert upgrade(TODAY) == TODAY  # no stamp: every step, none of which changes it
    assert upgrade(stamped(TODAY)) == TODAY  # the stamp is the storage's, not the spec's
    assert stamped(TODAY)[VERSION_KEY] == SPEC_VERSION == len(STEPS)


def test_a_spec_without_a_stamp_takes_every_step():
    flat = {"task": "reach-v3", "algorithm": "maml-spsa-delta", "weighting": "tilted"}
    flat |= {"tilt_temperature": 0.5, "spsa_warmup_epochs": 3, "spsa_alpha": 0.2}
    spec = ExperimentSpec.from_stored(flat)
    # step 1: the defaults of the release that stored it; step 2: the weighting nested,
    # the paper kind's knob (spsa_alpha) dropped, since a tilted run never read it
    assert (spec.env_backend, spec.curvature) == tuple(EARLIER_DEFAULTS.values())
    weighting = spec.weighting.model_dump()
    assert (weighting["kind"], weighting["temperature"], weighting["warmup_epochs"]) == (
        "tilted",
        0.5,
        3,
    )
    assert "alpha" not in weighting


def test_a_stamped_spec_takes_only_the_steps_after_its_version():
    # Stamped at version 1 (after step 1): a field it lacks keeps today's default.
    partial = {"task": "reach-v3", VERSION_KEY: 1}
    assert "env_backend" not in upgrade(partial)
    assert upgrade({"task": "reach-v3", VERSION_KEY: 0})["curvature"] == "exact"
    for bad in (SPEC_VERSION + 1, -1, "2"):
        with pytest.raises(ValueError, match=f"{VERSION_KEY} .*knows 0 to {SPEC_VERSION}"):
            upgrade({"task": "reach-v3", VERSION_KEY: bad})
