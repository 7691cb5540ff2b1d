"""Actor and critic MLPs (Flax), with orthogonal initialisation as in baselines/CleanRL.

The parameters are a plain dict ``{"actor": ..., "critic": ...}``. :class:`ActorCritic` is a
static, hashable description of the networks; its methods are pure functions of the parameters.

Networks of your own: subclass :class:`ActorCritic` (Box actions) or :class:`CategoricalActorCritic`
(Discrete actions) as a frozen dataclass, override ``_actor()`` and ``_critic()`` to return your Flax
modules, and register a factory with :func:`register_network`; ``PolicyConfig(network="name")`` (or
``--policy.network name --import mymodule``) then trains it. The protocol: ``_actor()(obs)`` returns
``(mean, log_std)``, each of shape ``obs.shape[:-1] + (act_dim,)`` (Categorical: ``(logits,)``);
``_critic()(obs)`` returns shape ``obs.shape[:-1] + (1,)``. :meth:`ActorCritic.outputs` turns them
into the :class:`proxrl.proximity.PolicyOutput` the losses and statistics read.
"""

from __future__ import annotations

from dataclasses import dataclass

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np

from proxrl import distributions as D
from proxrl.config import PolicyConfig
from proxrl.plugins import NETWORKS, register_network
from proxrl.proximity.outputs import PolicyOutput

__all__ = ["ActorCritic", "CategoricalActorCritic", "NETWORKS", "Params", "make_model", "register_network"]

Params = dict


def _dense(features: int, scale: float) -> nn.Dense:
    return nn.Dense(features, kernel_init=nn.initializers.orthogonal(scale), bias_init=nn.initializers.zeros)


class _MLP(nn.Module):
    hidden: tuple[int, ...]
    out: int
    out_scale: float
    activation: str

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        act = jnp.tanh if self.activation == "tanh" else nn.relu
        for w in self.hidden:
            x = act(_dense(w, float(np.sqrt(2.0)))(x))
        return _dense(self.out, self.out_scale)(x)


class _Actor(nn.Module):
    hidden: tuple[int, ...]
    act_dim: int
    activation: str
    log_std_init: float
    state_dependent_std: bool

    @nn.compact
    def __call__(self, obs: jax.Array) -> tuple[jax.Array, jax.Array]:
        if self.state_dependent_std:
            out = _MLP(self.hidden, 2 * self.act_dim, 0.01, self.activation)(obs)
            mu, log_std = jnp.split(out, 2, axis=-1)
            return mu, log_std + self.log_std_init
        mu = _MLP(self.hidden, self.act_dim, 0.01, self.activation)(obs)
        log_std = self.param("log_std", nn.initializers.constant(self.log_std_init), (self.act_dim,))
        return mu, jnp.broadcast_to(log_std, mu.shape)


@dataclass(frozen=True)
class ActorCritic:
    """Diagonal-Gaussian actor and a separate value MLP (baselines' ``value_network='copy'``)."""

    obs_dim: int
    act_dim: int
    hidden: tuple[int, ...] = (64, 64)
    activation: str = "tanh"
    log_std_init: float = 0.0
    state_dependent_std: bool = False

    @classmethod
    def from_config(cls, cfg: PolicyConfig, obs_dim: int, act_dim: int) -> ActorCritic:
        return cls(obs_dim, act_dim, tuple(cfg.hidden_sizes), cfg.activation, cfg.log_std_init, cfg.state_dependent_std)

    def _actor(self) -> _Actor:
        return _Actor(self.hidden, self.act_dim, self.activation, self.log_std_init, self.state_dependent_std)

    def _critic(self) -> _MLP:
        return _MLP(self.hidden, 1, 1.0, self.activation)

    def init(self, key: jax.Array) -> Params:
        ka, kc = jax.random.split(key)
        dummy = jnp.zeros((1, self.obs_dim), jnp.float32)
        return {"actor": self._actor().init(ka, dummy), "critic": self._critic().init(kc, dummy)}

    def dist(self, params: Params, obs: jax.Array) -> tuple[jax.Array, jax.Array]:
        """(mean, log_std) of the policy at ``obs``, each of shape obs.shape[:-1] + (act_dim,)."""
        return self._actor().apply(params["actor"], obs)

    def value(self, params: Params, obs: jax.Array) -> jax.Array:
        """V(obs), shape obs.shape[:-1]."""
        return self._critic().apply(params["critic"], obs)[..., 0]

    def outputs(self, params: Params, obs: jax.Array) -> PolicyOutput:
        """The policy's outputs for :mod:`proxrl.proximity`: mean, log-std (broadcast per state) and value."""
        mu, log_std = self.dist(params, obs)
        return PolicyOutput(mean=mu, log_std=log_std, value=self.value(params, obs))

    # the distribution interface shared with CategoricalActorCritic
    kind = "gaussian"
    action_dtype = np.float32

    def log_prob(self, dist: tuple[jax.Array, jax.Array], a: jax.Array) -> jax.Array:
        return D.gaussian_log_prob(dist[0], dist[1], a)

    def entropy(self, dist: tuple[jax.Array, jax.Array]) -> jax.Array:
        return D.gaussian_entropy(dist[1])

    def noise(self, key: jax.Array, batch_shape: tuple[int, ...]) -> jax.Array:
        """eps ~ N(0, I) for :meth:`sample`."""
        return jax.random.normal(key, (*batch_shape, self.act_dim))

    def sample(self, dist: tuple[jax.Array, jax.Array], noise: jax.Array) -> jax.Array:
        """a = mu + sigma * eps."""
        return dist[0] + jnp.exp(dist[1]) * noise

    def mode(self, dist: tuple[jax.Array, jax.Array]) -> jax.Array:
        return dist[0]


class _LogitsActor(nn.Module):
    hidden: tuple[int, ...]
    num_actions: int
    activation: str

    @nn.compact
    def __call__(self, obs: jax.Array) -> tuple[jax.Array]:
        return (_MLP(self.hidden, self.num_actions, 0.01, self.activation)(obs),)


@dataclass(frozen=True)
class CategoricalActorCritic(ActorCritic):
    """Categorical actor (logits head) for Discrete action spaces; ``act_dim`` = number of actions.

    ``dist`` returns a 1-tuple ``(logits,)``; sampling uses the Gumbel-max trick with noise drawn
    in advance, like the Gaussian's.
    """

    kind = "categorical"
    action_dtype = np.int64

    def _actor(self) -> _LogitsActor:  # type: ignore[override]
        return _LogitsActor(self.hidden, self.act_dim, self.activation)

    def log_prob(self, dist: tuple[jax.Array], a: jax.Array) -> jax.Array:  # type: ignore[override]
        return D.categorical_log_prob(dist[0], a)

    def entropy(self, dist: tuple[jax.Array]) -> jax.Array:  # type: ignore[override]
        return D.categorical_entropy(dist[0])

    def outputs(self, params: Params, obs: jax.Array) -> PolicyOutput:
        """The policy's outputs for :mod:`proxrl.proximity`: logits and value."""
        (logits,) = self.dist(params, obs)
        return PolicyOutput(logits=logits, value=self.value(params, obs))

    def noise(self, key: jax.Array, batch_shape: tuple[int, ...]) -> jax.Array:
        """Gumbel(0, 1) noise for the Gumbel-max trick."""
        return jax.random.gumbel(key, (*batch_shape, self.act_dim))

    def sample(self, dist: tuple[jax.Array], noise: jax.Array) -> jax.Array:  # type: ignore[override]
        """a = argmax(logits + g), g ~ Gumbel: a sample of Categorical(softmax(logits))."""
        return jnp.argmax(dist[0] + noise, axis=-1)

    def mode(self, dist: tuple[jax.Array]) -> jax.Array:  # type: ignore[override]
        return jnp.argmax(dist[0], axis=-1)


def make_model(cfg: PolicyConfig, obs_space: object, act_space: object) -> ActorCritic:
    """A Gaussian actor-critic for a Box action space, a Categorical one for a Discrete space (or the
    registered network ``cfg.network``)."""
    import gymnasium as gym

    if cfg.network != "mlp":
        from proxrl.config import ConfigError

        if cfg.network not in NETWORKS:
            raise ConfigError("policy.network", cfg.network, f"must be 'mlp' or registered: {sorted(NETWORKS)}")
        model = NETWORKS[cfg.network](cfg, obs_space, act_space)
        if not isinstance(model, ActorCritic):
            raise ConfigError(
                "policy.network", cfg.network, f"its factory returned {type(model).__name__}, not an ActorCritic"
            )
        return model

    obs_dim = int(obs_space.shape[0])  # type: ignore[attr-defined]
    if isinstance(act_space, gym.spaces.Discrete):
        return CategoricalActorCritic(obs_dim, int(act_space.n), tuple(cfg.hidden_sizes), cfg.activation)
    return ActorCritic.from_config(cfg, obs_dim, int(act_space.shape[0]))  # type: ignore[attr-defined]
