"""The paper's algorithms: MAML-TRPO, MAML SPSA-Delta and MAML SPSA-Track on Meta-World ML1."""

import os

# MKL may otherwise pick code paths by memory alignment, so the same learner update could
# differ in its last bits between two processes; results must be bit-for-bit repeatable
# (same seed, any number of workers, resumed or not). Read lazily, at the first MKL call.
os.environ.setdefault("MKL_CBWR", "AUTO,STRICT")
