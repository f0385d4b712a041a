"""The environments: Meta-World's benchmarks and the three ways of stepping them.

Owns the task sets (ML1, ML10, ML45: which goals are train and which held out, `tasks`),
Meta-World's own environments minus their hot spots (`fast`), and K episodes stepped as one
with the rewards written over K envs (`batched`, `rewards/`). Imports only the ground floor
of core (`core`, `core.streams`) besides Meta-World, MuJoCo and NumPy.
"""
