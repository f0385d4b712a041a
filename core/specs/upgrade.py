"""Any stored spec, of any release, in today's shape: explicit numbered steps, as Alembic's
revisions are for the tables.

A stored spec says which steps it has had (`spec_version`, stamped when it is stored);
one without the key predates the stamp and takes every step, each of which leaves a spec
already in its shape as it is. A change to the spec's shape adds a step at the end and
never edits one, so an experiment stored by any release resumes, and reports, as it ran.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from core.weighting.schema import KINDS

VERSION_KEY = "spec_version"

# Fields whose default has changed, with their first one: a stored spec that lacks one
# was written before the field existed, so it ran with this.
EARLIER_DEFAULTS: dict[str, Any] = {"env_backend": "metaworld", "curvature": "exact"}

# Each flat weighting field of step 2's input, and its name in the weighting's sub-object.
FLAT_FIELDS: dict[str, str] = {
    "weighting": "kind",
    "weights_by": "by",
    "weight_signal": "signal",
    "weight_update": "update",
    "weight_permutation": "permute",
    "weight_gain": "gain",
    "weight_prior_looks": "prior_looks",
    "weight_perturbation": "perturbation",
    "tilt_temperature": "temperature",
    "tilt_clip": "tilt_clip",
    "uncertainty_floor": "floor",
    "spsa_warmup_epochs": "warmup_epochs",
    "spsa_alpha": "alpha",
    "spsa_alpha_decay": "alpha_decay",
    "spsa_beta": "beta",
    "spsa_beta_decay": "beta_decay",
    "spsa_schedule": "schedule",
    "spsa_normalize_every": "normalize_every",
    "spsa_min_weight": "min_weight",
}


def fill_earlier_defaults(spec: dict[str, Any]) -> dict[str, Any]:
    """Step 1: a field the stored spec lacks takes the default it had when it was added
    (the stored spec is whole from 0.2.0 on; 0.1.0 stored what it was given)."""
    return {**EARLIER_DEFAULTS, **spec}


def nest_flat_fields(spec: dict[str, Any]) -> dict[str, Any]:
    """Step 2: the weighting's flat spec fields (`weighting: tilted`, `tilt_temperature`,
    `spsa_alpha`, ... up to 0.3.x) as its sub-object; the knobs of other kinds, which the run
    never read, dropped. A spec without them is returned as is."""
    if not any(k in spec for k in FLAT_FIELDS) or isinstance(spec.get("weighting"), dict):
        return spec
    flat = {FLAT_FIELDS[k]: v for k, v in spec.items() if k in FLAT_FIELDS}
    kind = KINDS.get(flat.setdefault("kind", "paper"))
    taken = set(kind.model_fields) if kind is not None else set(flat)
    rest = {k: v for k, v in spec.items() if k not in FLAT_FIELDS}
    return {**rest, "weighting": {k: v for k, v in flat.items() if k in taken}}


STEPS: tuple[Callable[[dict[str, Any]], dict[str, Any]], ...] = (
    fill_earlier_defaults,
    nest_flat_fields,
)
SPEC_VERSION = len(STEPS)


def upgrade(stored: dict[str, Any]) -> dict[str, Any]:
    """The stored spec in today's shape, without its stamp: every step after its version."""
    version = stored.get(VERSION_KEY, 0)
    if not isinstance(version, int) or not 0 <= version <= SPEC_VERSION:
        raise ValueError(f"{VERSION_KEY} {version!r}: this release knows 0 to {SPEC_VERSION}")
    spec = {k: v for k, v in stored.items() if k != VERSION_KEY}
    for step in STEPS[version:]:
        spec = step(spec)
    return spec


def stamped(spec: dict[str, Any]) -> dict[str, Any]:
    """A spec in today's shape (a dump of ExperimentSpec), as it is stored."""
    return {**spec, VERSION_KEY: SPEC_VERSION}
