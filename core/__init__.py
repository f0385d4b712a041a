"""The paper's algorithms: pure functions over tensors, one module per idea."""

import os

# Before torch loads OpenMP: threads that wait at a barrier sleep instead of spinning. On a
# busy machine (rollout actors, the API and the learner sharing the cores) a spinning
# thread steals the core its partner needs, and a meta-update took 6-20x longer
# (benchmarks/learner_load.py). Scheduling only: the work split, hence every bit, is the same.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
