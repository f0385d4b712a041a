"""The values a spec takes where the request sets none: the two presets, the epochs, the task
sets' Meta-World+ settings, and the tiny spec of the tests.
See docs/ALGORITHM.md, "Presets"."""

from __future__ import annotations

from typing import Any

# Values that differ between the presets; everything else is shared.
PRESETS: dict[str, dict[str, Any]] = {
    "standard": {
        "meta_lr": 1.0,
        "backtrack_ratio": 0.8,
        "max_kl": 0.01,
        "inner_lr": 0.1,
        "hidden_sizes": (128, 128),
    },
    "paper": {
        "meta_lr": 1e-3,
        "backtrack_ratio": 0.5,
        "max_kl": 0.01,
        "inner_lr": 1e-4,
        "hidden_sizes": (128,),
    },
}
# A seconds-long experiment on a real Meta-World task, the one the golden run, the smoke
# study, the chaos benchmark and the tests start from (each changes what it needs).
TINY_FIELDS: dict[str, Any] = dict(
    epochs=2,
    meta_batch_size=2,
    episodes_per_task=1,
    max_episode_steps=30,
    eval_every=1,
    n_test_tasks=2,
    final_test_tasks=2,
    hidden_sizes=[16],
)
PAPER_EPOCHS = {"push-v3": 1200}  # the paper trains push twice as long; all else 600
DEFAULT_EPOCHS = 600
MAX_EPOCHS = 100_000
# Meta-World+'s settings for the task sets: a meta-batch of 20 (ML10) or 45 (ML45), and
# 2e6 training env steps per train class, hence the epochs that spend them.
TASK_SET_META_BATCH = {"ML10": 20, "ML45": 45}
TASK_SET_STEPS_PER_CLASS = 2_000_000
