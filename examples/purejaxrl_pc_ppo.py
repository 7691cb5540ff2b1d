"""PC-PPO in your own JAX loop: a PureJaxRL-style PPO with proxrl's proximity constraint.

Everything here is the user's own code — a Flax network, a JAX Pendulum, a ``lax.scan`` rollout, GAE,
the PPO loss and an ``optax.chain`` — except the lines marked ``# PC``, which add the paper's
proximity constraint with :mod:`proxrl.proximity` (nothing else of proxrl is imported). Without them
(``--update none``) it is plain PPO; with them the fast update (Algorithm 2, the default) adds
``k * d(sg f(theta~), f(theta))`` to the loss; ``--update exact`` (Algorithm 1) wraps the optimizer
instead. See docs/use-in-your-loop.md for the diff.

    python examples/purejaxrl_pc_ppo.py --iterations 100            # ~1 minute on 2 CPU cores
    python examples/purejaxrl_pc_ppo.py --update exact --k 0.1
"""

from __future__ import annotations

import argparse
import json
from typing import Any, NamedTuple

import flax.linen as nn
import jax
import jax.numpy as jnp
import optax

import proxrl.proximity as px  # PC

# ----------------------------------------------------------------------------- a JAX Pendulum-v1


class EnvState(NamedTuple):
    theta: jax.Array
    theta_dot: jax.Array
    t: jax.Array


def env_reset(key: jax.Array) -> EnvState:
    k1, k2 = jax.random.split(key)
    theta = jax.random.uniform(k1, (), minval=-jnp.pi, maxval=jnp.pi)
    return EnvState(theta, jax.random.uniform(k2, (), minval=-1, maxval=1), jnp.zeros((), jnp.int32))


def env_obs(s: EnvState) -> jax.Array:
    return jnp.stack([jnp.cos(s.theta), jnp.sin(s.theta), s.theta_dot])


def env_step(s: EnvState, action: jax.Array, key: jax.Array) -> tuple[EnvState, jax.Array, jax.Array, jax.Array]:
    """Gymnasium's Pendulum-v1 dynamics (g = 10, dt = 0.05, 200-step time limit), auto-reset.

    Returns the next state (a fresh episode's after the time limit), the reward, done and the true
    last observation of the step (to bootstrap the truncation)."""
    u = jnp.clip(action[0], -2.0, 2.0)
    angle = ((s.theta + jnp.pi) % (2 * jnp.pi)) - jnp.pi
    reward = -(angle**2 + 0.1 * s.theta_dot**2 + 0.001 * u**2)
    theta_dot = jnp.clip(s.theta_dot + (3 * 10.0 / 2 * jnp.sin(s.theta) + 3.0 * u) * 0.05, -8.0, 8.0)
    new = EnvState(s.theta + theta_dot * 0.05, theta_dot, s.t + 1)
    done = new.t >= 200  # a time limit only: bootstrapped below
    final_obs = env_obs(new)
    new = jax.tree.map(lambda r, n: jnp.where(done, r, n), env_reset(key), new)
    return new, reward, done, final_obs


# ----------------------------------------------------------------------------- the network


class ActorCritic(nn.Module):
    act_dim: int = 1

    @nn.compact
    def __call__(self, obs: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
        h = nn.tanh(nn.Dense(64)(nn.tanh(nn.Dense(64)(obs))))
        mean = nn.Dense(self.act_dim, kernel_init=nn.initializers.orthogonal(0.01))(h)
        log_std = self.param("log_std", nn.initializers.zeros, (self.act_dim,))
        v = nn.Dense(1)(nn.tanh(nn.Dense(64)(nn.tanh(nn.Dense(64)(obs)))))[..., 0]
        return mean, jnp.broadcast_to(log_std, mean.shape), v


NET = ActorCritic()


def policy_fn(params: Any, obs: jax.Array) -> px.PolicyOutput:  # PC: the whole contract with proxrl
    mean, log_std, value = NET.apply(params, obs)  # PC
    return px.PolicyOutput(mean=mean, log_std=log_std, value=value)  # PC


def log_prob(mean: jax.Array, log_std: jax.Array, a: jax.Array) -> jax.Array:
    return jnp.sum(-0.5 * ((a - mean) / jnp.exp(log_std)) ** 2 - log_std - 0.5 * jnp.log(2 * jnp.pi), axis=-1)


# ----------------------------------------------------------------------------- PPO


class Transition(NamedTuple):
    obs: jax.Array
    action: jax.Array
    logp: jax.Array
    value: jax.Array
    reward: jax.Array
    done: jax.Array


def make_train(args: argparse.Namespace):  # noqa: ANN201
    n_envs, n_steps, n_mb = args.num_envs, args.num_steps, args.num_minibatches
    tx = optax.chain(optax.clip_by_global_norm(0.5), optax.adam(args.lr, eps=1e-5))
    if args.update == "exact":
        tx = px.exact(tx)  # PC (exact, Algorithm 1): the optimizer's step, then the proximal map of the penalty
    con = px.constraint(px.statistics.entropy, px.distances.squared, px.anchors.ema(args.decay), k=args.k)  # PC

    def ppo_loss(params: Any, mb: tuple, cstate: Any) -> tuple[jax.Array, tuple]:
        tr, adv, ret = mb
        mean, log_std, v = NET.apply(params, tr.obs)
        ratio = jnp.exp(log_prob(mean, log_std, tr.action) - tr.logp)
        adv = (adv - adv.mean()) / (adv.std() + 1e-8)
        pg = jnp.mean(jnp.maximum(-adv * ratio, -adv * jnp.clip(ratio, 0.8, 1.2)))
        loss = pg + 0.5 * jnp.mean((v - ret) ** 2)
        if args.update == "fast":
            pen, aux = con.penalty(cstate, params, policy_fn, tr.obs)  # PC (fast, Algorithm 2)
            loss = loss + pen  # PC
        else:
            aux = None
        return loss, aux

    def update_minibatch(carry: tuple, mb: tuple) -> tuple:
        params, opt_state, cstate = carry
        (loss, aux), grads = jax.value_and_grad(ppo_loss, has_aux=True)(params, mb, cstate)
        if args.update == "exact":
            pen = lambda p: con.penalty(cstate, p, policy_fn, mb[0].obs)[0]  # PC  # noqa: E731
            updates, opt_state = tx.update(grads, opt_state, params, penalty=pen)  # PC
            _, aux = con.penalty(cstate, params, policy_fn, mb[0].obs)  # PC
        else:
            updates, opt_state = tx.update(grads, opt_state, params)
        params = optax.apply_updates(params, updates)
        if args.update != "none":
            cstate = con.update(cstate, params, aux)  # PC: move the anchor after each step
            loss = jnp.stack([loss, aux.penalty, aux.statistic, aux.anchor_statistic])  # PC: log them
        else:
            loss = jnp.stack([loss, 0.0, 0.0, 0.0])
        return (params, opt_state, cstate), loss

    def iteration(runner: tuple, _: Any) -> tuple:
        params, opt_state, cstate, env_state, key = runner

        def step(c: tuple, _: Any) -> tuple:
            env_state, key = c
            key, ka, ke = jax.random.split(key, 3)
            obs = jax.vmap(env_obs)(env_state)
            mean, log_std, v = NET.apply(params, obs)
            a = mean + jnp.exp(log_std) * jax.random.normal(ka, mean.shape)
            new, r, done, final_obs = jax.vmap(env_step)(env_state, a, jax.random.split(ke, n_envs))
            # rewards scaled by 1/10; a truncation bootstraps from the value of the true last observation
            r = r / 10.0 + 0.99 * jnp.where(done, NET.apply(params, final_obs)[2], 0.0)
            return (new, key), Transition(obs, a, log_prob(mean, log_std, a), v, r, done.astype(jnp.float32))

        (env_state, key), traj = jax.lax.scan(step, (env_state, key), None, n_steps)
        last_value = NET.apply(params, jax.vmap(env_obs)(env_state))[2]

        def gae(carry: tuple, t: Transition) -> tuple:
            adv, next_v = carry
            delta = t.reward + 0.99 * next_v * (1 - t.done) - t.value
            adv = delta + 0.99 * 0.95 * (1 - t.done) * adv
            return (adv, t.value), adv

        _, advs = jax.lax.scan(gae, (jnp.zeros(n_envs), last_value), traj, reverse=True)
        rets = advs + traj.value
        flat = jax.tree.map(lambda x: x.reshape((n_steps * n_envs,) + x.shape[2:]), (traj, advs, rets))

        def epoch(c: tuple, k: jax.Array) -> tuple:
            perm = jax.random.permutation(k, n_steps * n_envs)
            mbs = jax.tree.map(lambda x: x[perm].reshape((n_mb, -1) + x.shape[1:]), flat)
            return jax.lax.scan(update_minibatch, c, mbs)

        key, ek = jax.random.split(key)
        (params, opt_state, cstate), logs = jax.lax.scan(epoch, (params, opt_state, cstate), jax.random.split(ek, 10))
        stats = {
            "return_per_step": 10.0 * traj.reward.mean(),
            "loss": logs[..., 0].mean(),
            "penalty": logs[..., 1].mean(),
            "entropy": logs[..., 2].mean(),
            "anchor_entropy": logs[..., 3].mean(),
        }
        return (params, opt_state, cstate, env_state, key), stats

    def train(key: jax.Array) -> tuple:
        k_net, k_env, key = jax.random.split(key, 3)
        params = NET.init(k_net, jnp.zeros((1, 3)))
        cstate = con.init(params, policy_fn, jnp.zeros((1, 3)))  # PC: the anchor starts at theta_0
        env_state = jax.vmap(env_reset)(jax.random.split(k_env, n_envs))
        runner = (params, tx.init(params), cstate, env_state, key)
        return jax.lax.scan(iteration, runner, None, args.iterations)

    return train


def main(argv: list[str] | None = None) -> dict[str, Any]:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--update", choices=["none", "fast", "exact"], default="fast", help="none: plain PPO")
    p.add_argument("--k", type=float, default=0.01, help="magnitude k of the entropy constraint")
    p.add_argument("--decay", type=float, default=0.99, help="EMA decay of the anchor")
    p.add_argument("--iterations", type=int, default=100)
    p.add_argument("--num-envs", type=int, default=8)
    p.add_argument("--num-steps", type=int, default=128)
    p.add_argument("--num-minibatches", type=int, default=8)
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    (params, *_), stats = jax.jit(make_train(args))(jax.random.PRNGKey(args.seed))
    stats = jax.tree.map(lambda x: [float(v) for v in x], stats)
    n = max(1, args.iterations // 10)
    summary = {
        "first_return_per_step": sum(stats["return_per_step"][:n]) / n,
        "last_return_per_step": sum(stats["return_per_step"][-n:]) / n,
        "first_penalty": stats["penalty"][0],
        "last_penalty": stats["penalty"][-1],
        "first_anchor_entropy": stats["anchor_entropy"][0],
        "last_anchor_entropy": stats["anchor_entropy"][-1],
        "last_entropy": stats["entropy"][-1],
    }
    print(json.dumps(summary))
    return summary


if __name__ == "__main__":
    main()
