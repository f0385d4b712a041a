"""The unit tier: core/ alone, in process (no service, no Ray, no subprocess); `./dev test fast`
runs it. tests/run/ (whole tiny runs) shares its tiny spec."""

from core.specs.model import ExperimentSpec
from core.specs.presets import TINY_FIELDS


def tiny_spec(**overrides) -> ExperimentSpec:
    """TINY_FIELDS with 50-step episodes and SPSA active from the first epoch."""
    weighting = {"warmup_epochs": 0, **overrides.pop("weighting", {})}
    values = {**TINY_FIELDS, "task": "reach-v3", "max_episode_steps": 50, "weighting": weighting}
    values.update(overrides)
    return ExperimentSpec(**values)
