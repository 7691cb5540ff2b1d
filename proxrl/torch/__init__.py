"""The proximity framework in PyTorch: the statistics, distances, anchors, magnitudes and constraint
of :mod:`proxrl.proximity` (same names, same formulas), for PyTorch training loops.

Pure PyTorch: importing it imports neither JAX nor the rest of proxrl (``pip install proxrl[torch]``).
The contract with a network is ``policy_fn(module, *inputs) -> PolicyOutput``::

    import proxrl.torch as pxt

    con = pxt.constraint(pxt.statistics.entropy, pxt.distances.squared, pxt.anchors.ema(0.99), k=0.01)
    cstate = con.init(agent, policy_fn, obs)
    pen, aux = con.penalty(cstate, agent, policy_fn, obs)   # loss = ppo_loss + pen  (Algorithm 2)
    loss.backward(); optimizer.step()
    cstate = con.update(cstate, agent, aux)                 # after the optimizer step

See docs/pytorch.md; :mod:`proxrl.sb3` has a Stable-Baselines3 PC-PPO built on it.
"""

from proxrl.torch import anchors, distances, magnitudes, statistics
from proxrl.torch.constraint import (
    Constraint,
    ConstraintAux,
    ConstraintSet,
    ConstraintState,
    combine,
    constraint,
    functional_policy,
    tree_mean,
)
from proxrl.torch.exact import Exact, ExactInfo, effective_step_size, exact, exact_step, proximal_map
from proxrl.torch.outputs import PolicyOutput

__all__ = [
    "Constraint",
    "ConstraintAux",
    "ConstraintSet",
    "ConstraintState",
    "Exact",
    "ExactInfo",
    "PolicyOutput",
    "anchors",
    "combine",
    "constraint",
    "distances",
    "effective_step_size",
    "exact",
    "exact_step",
    "functional_policy",
    "magnitudes",
    "proximal_map",
    "statistics",
    "tree_mean",
]
