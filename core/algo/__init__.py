"""The paper's algorithm: MAML with a TRPO meta-optimizer, as pure functions over tensors.

Owns the Gaussian policy over an explicit parameter dict (`policy`), episode collection
(`sampling`), returns, baseline and GAE (`advantages`), the inner step and the outer
surrogate (`maml`), the KL's curvature by hand (`curvature`) and TRPO's conjugate gradient
and line search (`trpo`). Imports the ground floor and `core.envs`; never the spec, the
weighting or the run.
"""
