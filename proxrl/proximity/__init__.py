"""The proximity framework of the paper, for any training loop: statistics f, distances d, anchors
theta~, magnitudes k, the constraint k * d(sg f(theta~), f(theta)) and the exact update (Algorithm 1).

Importing it has no side effects: it leaves ``jax.config`` alone and imports neither Flax,
Gymnasium, MuJoCo nor proxrl's trainer. The contract with a network is one function
``policy_fn(params, *inputs) -> PolicyOutput``::

    import proxrl.proximity as px

    con = px.constraint(px.statistics.entropy, px.distances.squared, px.anchors.ema(0.99), k=0.01)
    cstate = con.init(params, policy_fn, obs)
    pen, aux = con.penalty(cstate, params, policy_fn, obs)    # add pen to the loss (Algorithm 2)
    cstate = con.update(cstate, new_params, aux)              # after the optimizer step

    tx = px.exact(optax.chain(optax.clip_by_global_norm(0.5), optax.adam(3e-4)))  # Algorithm 1
    penalty = lambda p: con.penalty(cstate, p, policy_fn, obs)[0]
    updates, opt_state = tx.update(grads, opt_state, params, penalty=penalty)  # grads of the plain loss

See docs/use-in-your-loop.md.
"""

from proxrl.proximity import anchors, distances, magnitudes, statistics
from proxrl.proximity.constraint import (
    Constraint,
    ConstraintAux,
    ConstraintSet,
    ConstraintState,
    combine,
    constraint,
    tree_mean,
)
from proxrl.proximity.exact import (
    ExactInfo,
    ExactState,
    adam_preconditioner,
    effective_step_size,
    exact,
    exact_update,
    proximal_map,
    rms_preconditioner,
    sgd_preconditioner,
)
from proxrl.proximity.outputs import PolicyOutput

__all__ = [
    "Constraint",
    "ConstraintAux",
    "ConstraintSet",
    "ConstraintState",
    "ExactInfo",
    "ExactState",
    "PolicyOutput",
    "adam_preconditioner",
    "anchors",
    "combine",
    "constraint",
    "distances",
    "effective_step_size",
    "exact",
    "exact_update",
    "magnitudes",
    "proximal_map",
    "rms_preconditioner",
    "sgd_preconditioner",
    "statistics",
    "tree_mean",
]
