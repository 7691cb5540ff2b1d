"""How the trainer optimises the proximity-constrained objective: the fast (Algorithm 2) and exact
(Algorithm 1) steps, with one interface: ``step(ctx, params, opt_state, cstates, batch, key)``."""

from proxrl.updates.common import StepContext, make_optimizer, make_preconditioner
from proxrl.updates.exact import exact_step
from proxrl.updates.fast import fast_step

STEPS = {"fast": fast_step, "exact": exact_step}

__all__ = ["STEPS", "StepContext", "exact_step", "fast_step", "make_optimizer", "make_preconditioner"]
