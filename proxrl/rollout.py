"""The rollout: step the vector env with the policy and fill the rollout buffers (host side).

One jitted policy call per vector step (:func:`proxrl.onpolicy.act`, noise drawn in advance),
NumPy buffers, running normalisation, episode bookkeeping, and the non-finite checks that tell
the environment's bad values from the model's.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from proxrl.envs import EnvError, Normalizer
from proxrl.envstate import get_env_states, set_env_states
from proxrl.onpolicy import Rollout, act

__all__ = ["Collector", "ModelError"]


class ModelError(FloatingPointError):
    """The model produced a non-finite action, loss or gradient."""


class Collector:
    """Holds the environment side of training: envs, normaliser, current observation, episodes."""

    def __init__(self, envs: Any, model: Any, normalizer: Normalizer, num_steps: int) -> None:
        self.envs, self.model, self.normalizer = envs, model, normalizer
        T, N = num_steps, envs.num_envs
        obs_dim = model.obs_dim
        self.continuous = model.kind == "gaussian"
        if self.continuous:
            space = envs.single_action_space
            self.low, self.high = space.low.astype(np.float32), space.high.astype(np.float32)
        self.obs_buf = np.zeros((T, N, obs_dim), np.float32)
        self.act_buf = np.zeros((T, N, model.act_dim) if self.continuous else (T, N), model.action_dtype)
        self.rew_buf = np.zeros((T, N), np.float32)
        self.done_buf = np.zeros((T, N), np.float32)
        self.trunc_buf = np.zeros((T, N), np.float32)
        self.final_buf = np.zeros((T, N, obs_dim), np.float32)
        self.ep_ret, self.ep_len = np.zeros(N), np.zeros(N, np.int64)
        self.global_step = 0
        self.obs = np.zeros((N, obs_dim), np.float32)

    def reset(self, seed: int) -> np.ndarray:
        """Reset the envs with ``seed``; returns the raw first observation."""
        raw, _ = self.envs.reset(seed=seed)
        check_finite_obs(raw, 0)
        self.obs = self.normalizer.obs(raw)
        return raw

    def state_dict(self) -> dict[str, Any]:
        """The loop state a checkpoint needs (arrays) and the env states (JSON, or None)."""
        loop = {"obs": self.obs, "ep_ret": self.ep_ret, "ep_len": self.ep_len, "global_step": self.global_step}
        return {"loop": loop, "env_states": get_env_states(self.envs)}

    def load_state_dict(self, loop: dict[str, Any], env_states: list | None, raw: np.ndarray) -> bool:
        """Restore after :meth:`reset`; returns False when the env state was not captured (envs stay reset)."""
        self.global_step = int(loop["global_step"])
        if env_states is None:
            self.obs = self.normalizer.apply_obs(raw)
            return False
        set_env_states(self.envs, env_states)
        self.obs = np.array(loop["obs"], np.float32)
        self.ep_ret, self.ep_len = np.array(loop["ep_ret"], np.float64), np.array(loop["ep_len"], np.int64)
        return True

    def collect(self, params: Any, noise: np.ndarray, iteration: int) -> tuple[Rollout, list[float], list[int]]:
        """One rollout of ``num_steps`` vector steps; returns it and the returns/lengths of finished episodes."""
        model, envs, norm = self.model, self.envs, self.normalizer
        N = envs.num_envs
        self.final_buf.fill(0.0)
        ep_returns, ep_lengths = [], []
        obs = self.obs
        for t in range(self.obs_buf.shape[0]):
            self.obs_buf[t] = obs
            a = np.asarray(act(model, params, obs, noise[t]))
            if self.continuous and not np.isfinite(a).all():
                raise ModelError(f"the policy produced a non-finite action at iteration {iteration + 1}, step {t}")
            self.act_buf[t] = a
            raw, reward, term, trunc, info = envs.step(np.clip(a, self.low, self.high) if self.continuous else a)
            self.global_step += N
            check_finite_step(raw, reward, self.global_step)
            done = term | trunc
            self.ep_ret += reward
            self.ep_len += 1
            if done.any():
                for i in np.flatnonzero(done):
                    ep_returns.append(float(self.ep_ret[i]))
                    ep_lengths.append(int(self.ep_len[i]))
                    if trunc[i] and not term[i]:  # bootstrap from the true final observation
                        self.final_buf[t, i] = norm.apply_obs(info["final_obs"][i][None])[0]
                self.ep_ret[done] = 0.0
                self.ep_len[done] = 0
            self.rew_buf[t] = norm.reward(reward, done)
            self.done_buf[t] = done
            self.trunc_buf[t] = trunc & ~term
            obs = norm.obs(raw)
        self.obs = obs
        rollout = Rollout(self.obs_buf, self.act_buf, self.rew_buf, self.done_buf, self.trunc_buf, self.final_buf, obs)
        return rollout, ep_returns, ep_lengths


def check_finite_obs(obs: np.ndarray, step: int) -> None:
    """EnvError naming the env index and global step of a NaN/inf observation."""
    if not np.isfinite(obs).all():
        env_idx = int(np.argwhere(~np.isfinite(obs))[0][0])
        raise EnvError(f"the environment returned a non-finite observation (env {env_idx}, global step {step})")


def check_finite_step(obs: np.ndarray, reward: np.ndarray, step: int) -> None:
    """EnvError for a NaN/inf observation or reward."""
    check_finite_obs(obs, step)
    if not np.isfinite(reward).all():
        env_idx = int(np.flatnonzero(~np.isfinite(reward))[0])
        raise EnvError(
            f"the environment returned a non-finite reward {reward[env_idx]} (env {env_idx}, global step {step})"
        )
