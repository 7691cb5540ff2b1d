"""Using a trained run: ``policy = proxrl.load(run_dir)``, then ``actions, _ = policy.predict(obs)``.

``predict`` follows Stable-Baselines3's names and shapes: it takes one observation of shape
``(obs_dim,)`` or a batch ``(n, obs_dim)`` and returns ``(actions, None)`` with actions of shape
``(act_dim,)`` / ``(n, act_dim)`` for a Box action space (clipped to its bounds) or ``()`` / ``(n,)``
integers for a Discrete one. The run's saved observation normaliser is applied (frozen: ``predict``
never updates it). Unlike SB3, ``deterministic`` defaults to True (the mean action, as ``proxrl eval``).
"""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Any

import gymnasium as gym
import jax
import numpy as np

from proxrl.config import TrainConfig
from proxrl.envs import Normalizer
from proxrl.nets import ActorCritic

__all__ = ["Policy", "load"]


class Policy:
    """A trained policy: its network, parameters, observation normaliser and the env's spaces."""

    def __init__(
        self,
        config: TrainConfig,
        model: ActorCritic,
        params: Any,
        normalizer: Normalizer,
        observation_space: gym.Space,
        action_space: gym.Space,
        seed: int = 0,
    ) -> None:
        self.config, self.model, self.params, self.normalizer = config, model, params, normalizer
        self.observation_space, self.action_space = observation_space, action_space
        self._key = jax.random.PRNGKey(seed)
        self._mode = jax.jit(lambda p, o: model.mode(model.dist(p, o)))
        self._sample = jax.jit(lambda p, o, n: model.sample(model.dist(p, o), n))
        self._value = jax.jit(model.value)

    def _prepare(self, observation: Any) -> tuple[np.ndarray, bool]:
        obs = np.asarray(observation, np.float64)
        shape = self.observation_space.shape
        single = obs.shape == shape
        if not single and obs.shape[1:] != shape:
            raise ValueError(
                f"observation of shape {obs.shape}: expected {shape} (one observation) or (n, *{shape}) (a batch)"
            )
        return self.normalizer.apply_obs(obs[None] if single else obs), single

    def predict(
        self,
        observation: Any,
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, None]:
        """Actions for one observation or a batch: ``(actions, None)`` (``None``: no recurrent state, as SB3).

        ``deterministic=True`` takes the mean (Gaussian) or most likely (Categorical) action; False
        samples from the policy with this policy's own RNG (seeded by :func:`load`'s ``seed``).
        ``state`` and ``episode_start`` exist for SB3 compatibility and are ignored."""
        obs, single = self._prepare(observation)
        if deterministic:
            actions = np.asarray(self._mode(self.params, obs))
        else:
            self._key, k = jax.random.split(self._key)
            actions = np.asarray(self._sample(self.params, obs, self.model.noise(k, (obs.shape[0],))))
        if isinstance(self.action_space, gym.spaces.Box):
            actions = np.clip(actions, self.action_space.low, self.action_space.high).astype(self.action_space.dtype)
        else:
            actions = actions.astype(np.int64)
        return (actions[0, ...] if single else actions), None

    def value(self, observation: Any) -> np.ndarray:
        """The critic's value of one observation (a float array of shape ()) or a batch (shape (n,))."""
        obs, single = self._prepare(observation)
        v = np.asarray(self._value(self.params, obs))
        return v[0, ...] if single else v

    def make_env(self, **kwargs: Any) -> gym.Env:
        """A Gymnasium env of the run's id and env_kwargs (``kwargs`` added, e.g. ``render_mode='human'``)."""
        return gym.make(self.config.env, **{**self.config.env_kwargs, **kwargs})

    def __repr__(self) -> str:
        return f"Policy({self.config.algo} on {self.config.env}, {self.model.kind}, run {self.config.run_dir!r})"


def newest_checkpoint(run_dir: Path | str) -> tuple[Path, dict[str, Any]]:
    """The newest intact checkpoint of the run in ``run_dir``: (its path, its contents); a warning names
    the newer ones that were skipped, a :class:`proxrl.checkpoint.CheckpointError` says why none is usable."""
    from proxrl.checkpoint import CheckpointError, scan_checkpoints

    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        what = "is a file, not a run directory" if run_dir.exists() else "does not exist"
        raise CheckpointError(f"{run_dir} {what}: give the folder of a run written by proxrl train", "none")
    intact, skipped = scan_checkpoints(run_dir / "checkpoints")
    if not intact:
        why = "; ".join(f"{s.path.name}: {s.reason}" for s in skipped) or "none was written"
        raise CheckpointError(f"no intact checkpoint in {run_dir / 'checkpoints'} ({why})", "none")
    path, ck = intact[0]
    if skipped:
        warnings.warn(
            f"using {path}, the newest intact checkpoint; skipped " + "; ".join(s.reason for s in skipped),
            stacklevel=3,
        )
    return path, ck


def load(run_dir: Path | str, seed: int = 0) -> Policy:
    """The policy of the latest checkpoint of the run in ``run_dir`` (a single-seed run directory, e.g.
    ``runs/g/seed0`` of a ``--num-seeds`` group), with its saved observation normaliser.

    Only what predicting needs is built: the network (from the run's policy settings and its env's
    spaces, one ``gymnasium.make``), the parameters and the normaliser read from the checkpoint; no
    vector env, optimizer or constraint. ``seed`` seeds the sampling of ``predict(...,
    deterministic=False)``. The modules the run listed in ``imports`` are imported first (they may
    register its env or network). Raises :class:`proxrl.checkpoint.CheckpointError` when ``run_dir``
    holds no checkpoint, or one written for other spaces."""
    from proxrl._jax_setup import configure_jax
    from proxrl.checkpoint import restore_learner
    from proxrl.config import from_dict
    from proxrl.envs import normalizer_settings
    from proxrl.nets import make_model
    from proxrl.plugins import import_modules
    from proxrl.rundir import check_spaces_match

    configure_jax()
    path, ck = newest_checkpoint(run_dir)
    cfg = from_dict(ck["meta"]["config"])
    import_modules(cfg.imports)
    env = gym.make(cfg.env, **cfg.env_kwargs)
    try:
        obs_space, act_space = env.observation_space, env.action_space
    finally:
        env.close()
    check_spaces_match(path, ck["meta"], {"obs_space": str(obs_space), "act_space": str(act_space)})
    model = make_model(cfg.policy, obs_space, act_space)
    # the template's shapes and dtypes only: computing Flax's init op by op cost a second of the start
    shapes = jax.eval_shape(model.init, jax.random.PRNGKey(0))
    template = jax.tree.map(lambda s: np.zeros(s.shape, s.dtype), shapes)
    params = restore_learner(template, ck["learner"]["params"], path)
    normalizer = Normalizer(model.obs_dim, **normalizer_settings(cfg))
    normalizer.load_state_dict(ck["normalizer"])
    return Policy(cfg, model, params, normalizer, obs_space, act_space, seed)
