"""Statistics over stored runs: the paper's table, paired seeds, sequential verdicts.

Owns one run's statistics (`runs`), Table I and a reviewer's evaluation (`report`), how a
run's weights moved (`weights`), paired differences over seeds (`paired`), the adaptation
gain (`adaptation`), the paper's claims and the field's published numbers (`paper_claims`),
and the design that stops a paired study when it is answered (`sequential`). Reads metric
rows, not models: imports the spec and the floors below, never `core.run`.
"""
