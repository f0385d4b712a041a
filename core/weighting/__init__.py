"""The multi-task weights of the meta-objective, and how SPSA tunes them.

Owns the paper's F(w; L) and its SPSA step (`spsa`), every weighting kind's rule and update
(`rules`), a weighting's epoch as the meta-update meets it (`epoch`) and the spec's
weighting sub-objects (`schema`). Imports the ground floor and `core.envs`; not the
algorithm, which takes the objective it hands out.
"""
