"""The direct update in a whole tiny run: it applies its design, and an SPSA run reports how far
it is from it."""

from core.run.experiment import run_in_process
from tests.core.conftest import tiny_spec


def test_a_direct_run_applies_its_design_and_an_spsa_run_reports_how_far_it_is():
    weights = dict(kind="tilted", warmup_epochs=1, by="task", signal="return-gap")
    fields = dict(epochs=4, meta_batch_size=3, algorithm="maml-spsa-delta", final_test_tasks=0)
    rows = list(run_in_process(tiny_spec(**fields, weighting={**weights, "update": "direct"})))
    assert rows[0].weight_design_corr is None  # the warm-up applies uniform weights
    # ... and logs them as applied, whatever the estimate's optimum was meanwhile.
    assert rows[0].relative_weights == (1.0,) * 3 and rows[0].weight_signal_corr is None
    assert len(set(rows[-1].relative_weights)) > 1
    later = [r.weight_design_corr for r in rows[1:] if r.weight_design_corr is not None]
    assert later and all(abs(c - 1) < 1e-9 for c in later), later
    # Slot weights: SPSA moves every entry of x each epoch, so the weights vary at once.
    spsa = list(run_in_process(tiny_spec(**fields, weighting={**weights, "by": "slot"})))
    corrs = [r.weight_design_corr for r in spsa[1:]]
    assert all(c is None or -1 <= c <= 1 for c in corrs)
    assert any(c is not None and c < 0.999 for c in corrs), corrs
