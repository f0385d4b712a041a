"""The experiment spec: everything that determines a run, typed and validated once.

Owns `ExperimentSpec` (`model`), the values a spec takes where a request sets none
(`presets`) and what a spec may name with the rules between its fields (`constraints`).
Imports the floors below it (envs, algo, weighting) for their configs and names; nothing
that runs or analyses.
"""
