"""One experiment run end to end: the learner, the epoch loop, the meta-test, the records.

Owns the meta-learner that holds theta (`learner`), the epoch loop as a generator of metric
rows (`experiment`, `metrics`), scoring on held-out goals (`evaluation`), videos of a policy
(`video`) and the golden runs that pin every number (`golden`). The top floor of core: it
may import every other room, and only `workers` and `service` import it.
"""
