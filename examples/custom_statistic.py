"""A statistic of your own, used by the bare core and by proxrl's trainer.

``action_energy`` is f = mean_s ||mu(s)||^2, the squared size of the mean action. A statistic is any
function of a :class:`proxrl.proximity.PolicyOutput`; registering it (one decorator) also makes it a
choice of ``ConstraintConfig(statistic=...)`` and of ``proxrl train --import this_module
--proximity.statistic action_energy``.

Part 1 drives a tiny Gaussian policy's mean actions up with a toy loss and shows that the
constraint k * d(f(theta~), f(theta)) with the previous iterate as anchor holds f back. Part 2 trains
PC-PPO with it for two iterations on InvertedPendulum-v5.

    python examples/custom_statistic.py
"""

from __future__ import annotations

import json
import sys

import jax
import jax.numpy as jnp
import optax

import proxrl.proximity as px


@px.statistics.register("action_energy", kind="scalar", per_state=False, needs_gaussian=True)
def action_energy(out: px.PolicyOutput) -> jax.Array:
    """f = mean_s ||mu(s)||^2."""
    return jnp.mean(jnp.sum(out.mean**2, axis=-1))


def policy_fn(params: dict, obs: jax.Array) -> px.PolicyOutput:
    """A linear Gaussian policy: mu(s) = s W, a state-independent log-std."""
    mean = obs @ params["w"]
    return px.PolicyOutput(mean=mean, log_std=jnp.broadcast_to(params["log_std"], mean.shape))


def drift(k: float, steps: int = 50) -> float:
    """f after ``steps`` Adam steps on the toy loss -f (which pushes the mean actions up), with the
    constraint at magnitude k (anchor: the previous iterate, moved after every step)."""
    obs = jax.random.normal(jax.random.PRNGKey(0), (64, 3))
    params = {"w": 0.1 * jnp.ones((3, 2)), "log_std": jnp.zeros(2)}
    con = px.constraint(action_energy, px.distances.squared, px.anchors.previous(), k=k)
    tx = px.exact(optax.adam(0.05))  # Algorithm 1: the penalty is not linearised, so 'previous' pulls
    cstate, opt_state = con.init(params, policy_fn, obs), tx.init(params)

    @jax.jit
    def step(params: dict, opt_state: px.ExactState, cstate: px.ConstraintState) -> tuple:
        grads = jax.grad(lambda p: -action_energy(policy_fn(p, obs)))(params)
        penalty = lambda p: con.penalty(cstate, p, policy_fn, obs)[0]  # noqa: E731
        updates, opt_state = tx.update(grads, opt_state, params, penalty=penalty)
        new = optax.apply_updates(params, updates)
        _, aux = con.penalty(cstate, new, policy_fn, obs)
        return new, opt_state, con.update(cstate, new, aux)

    for _ in range(steps):
        params, opt_state, cstate = step(params, opt_state, cstate)
    return float(action_energy(policy_fn(params, obs)))


def train_with_proxrl() -> dict[str, float]:
    """Two iterations of PC-PPO on InvertedPendulum-v5 with the registered statistic."""
    from proxrl import ConstraintConfig, PPOConfig, TrainConfig, train

    cfg = TrainConfig(
        env="InvertedPendulum-v5",
        algo="pc-ppo",
        total_steps=2 * 2 * 128,
        num_envs=2,
        ppo=PPOConfig(num_steps=128, num_minibatches=4, num_epochs=2),
        proximity=ConstraintConfig(statistic="action_energy", distance="squared", k=1.0),
        progress=False,
        tensorboard=False,
    )
    row = train(cfg).metrics[-1]
    return {k.split("/")[-1]: row[k] for k in row if k.startswith("proximity/action_energy/")}


def main() -> dict:
    out = {"free": drift(0.0), "constrained_k10": drift(10.0), "trainer": train_with_proxrl()}
    print(json.dumps(out))
    return out


if __name__ == "__main__":
    sys.exit(0 if main() else 1)
