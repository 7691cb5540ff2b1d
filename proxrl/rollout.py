"""The rollout: step the vector env with the policy and fill the rollout buffers (host side).

One jitted policy call per vector step (:func:`proxrl.onpolicy.act`, noise drawn in advance),
NumPy buffers, running normalisation, episode bookkeeping, and the non-finite checks that tell
the environment's bad values from the model's.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from proxrl.envs import EnvError, Normalizer, env_failure
from proxrl.envstate import get_env_states, set_env_states
from proxrl.errors import ProxrlError
from proxrl.onpolicy import Rollout, act
from proxrl.rows import ModelError

__all__ = ["Collector", "ModelError"]


class Collector:
    """Holds the environment side of training: envs, normalisers, current observation, episodes.

    ``normalizers`` has one entry per seed trained in this process (one for a plain run): the
    vector env then holds ``len(normalizers)`` consecutive blocks of ``num_envs / len(normalizers)``
    envs, block ``s`` belonging to seed ``s`` with its own normaliser, episodes and step counter,
    and ``policy(params, obs, noise)`` acts for all blocks in one call (params stacked per seed).
    An exception raised inside the environment's reset or step becomes an :class:`EnvError` naming
    ``env_id`` and the step (an env worker's :class:`~proxrl.env_workers.EnvWorkerError`, a ProxrlError
    naming the worker, stays itself).
    """

    def __init__(
        self,
        envs: Any,
        model: Any,
        normalizers: list[Normalizer],
        num_steps: int,
        policy: Any = None,
        env_id: str = "(unnamed)",
    ) -> None:
        self.envs, self.model, self.normalizers, self.env_id = envs, model, normalizers, env_id
        T, N = num_steps, envs.num_envs
        self.members, self.envs_per_member = len(normalizers), N // len(normalizers)
        self.policy = policy or (lambda params, obs, noise: act(model, params, obs, noise))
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
        self.global_step = 0  # environment steps of each seed (all seeds advance together)
        self.obs = np.zeros((N, obs_dim), np.float32)

    def _block(self, s: int) -> slice:
        return slice(s * self.envs_per_member, (s + 1) * self.envs_per_member)

    def _norm_obs(self, raw: np.ndarray) -> np.ndarray:
        if self.members == 1:
            return self.normalizers[0].obs(raw)
        return np.concatenate([n.obs(raw[self._block(s)]) for s, n in enumerate(self.normalizers)])

    def _norm_reward(self, reward: np.ndarray, done: np.ndarray) -> np.ndarray:
        if self.members == 1:
            return self.normalizers[0].reward(reward, done)
        blocks = [self._block(s) for s in range(self.members)]
        return np.concatenate([n.reward(reward[b], done[b]) for n, b in zip(self.normalizers, blocks, strict=True)])

    def reset(self, seeds: list[int]) -> np.ndarray:
        """Reset the envs, seed ``s``'s block with ``s, s+1, ...``; returns the raw first observation."""
        E = self.envs_per_member
        try:
            raw, _ = self.envs.reset(seed=[seed + j for seed in seeds for j in range(E)])
        except ProxrlError:  # EnvWorkerError is one too: it names the worker
            raise
        except Exception as e:  # noqa: BLE001 - raised by the environment's own code
            raise EnvError(env_failure(self.env_id, e, "failed to reset")) from e
        check_finite_obs(raw, 0)
        self.obs = self._norm_obs(raw)
        return raw

    def state_dict(self, s: int = 0) -> dict[str, Any]:
        """Seed ``s``'s loop state a checkpoint needs (arrays) and its env states (JSON, or None)."""
        b = self._block(s)
        loop = {"obs": self.obs[b], "ep_ret": self.ep_ret[b], "ep_len": self.ep_len[b], "global_step": self.global_step}
        states = get_env_states(self.envs)
        return {"loop": loop, "env_states": None if states is None else states[b]}

    def load_state_dict(self, loops: list[dict[str, Any]], env_states: list[list | None], raw: np.ndarray) -> bool:
        """Restore every seed's state after :meth:`reset`; returns False when an env state was not captured
        (the envs then stay reset)."""
        self.global_step = int(loops[0]["global_step"])
        if any(st is None for st in env_states):
            self.obs = np.concatenate([n.apply_obs(raw[self._block(s)]) for s, n in enumerate(self.normalizers)])
            return False
        set_env_states(self.envs, [st for states in env_states for st in states])
        self.obs = np.concatenate([np.array(lp["obs"], np.float32) for lp in loops])
        self.ep_ret = np.concatenate([np.array(lp["ep_ret"], np.float64) for lp in loops])
        self.ep_len = np.concatenate([np.array(lp["ep_len"], np.int64) for lp in loops])
        return True

    def collect(
        self, params: Any, noise: np.ndarray, iteration: int
    ) -> tuple[Rollout, list[list[float]], list[list[int]]]:
        """One rollout of ``num_steps`` vector steps; returns it and, per seed, the returns and lengths of
        the episodes that finished."""
        envs, E = self.envs, self.envs_per_member
        self.final_buf.fill(0.0)
        ep_returns: list[list[float]] = [[] for _ in range(self.members)]
        ep_lengths: list[list[int]] = [[] for _ in range(self.members)]
        obs = self.obs
        for t in range(self.obs_buf.shape[0]):
            self.obs_buf[t] = obs
            a = np.asarray(self.policy(params, obs, noise[t]))
            if self.continuous and not np.isfinite(a).all():
                raise ModelError(f"the policy produced a non-finite action at iteration {iteration + 1}, step {t}")
            self.act_buf[t] = a
            try:
                raw, reward, term, trunc, info = envs.step(np.clip(a, self.low, self.high) if self.continuous else a)
            except ProxrlError:  # EnvWorkerError is one too: it names the worker
                raise
            except Exception as e:  # noqa: BLE001 - raised by the environment's own code
                raise EnvError(env_failure(self.env_id, e, f"failed at step {self.global_step + E:,}")) from e
            self.global_step += E
            check_finite_step(raw, reward, self.global_step)
            done = term | trunc
            self.ep_ret += reward
            self.ep_len += 1
            if done.any():
                for i in np.flatnonzero(done):
                    ep_returns[i // E].append(float(self.ep_ret[i]))
                    ep_lengths[i // E].append(int(self.ep_len[i]))
                    if trunc[i] and not term[i]:  # bootstrap from the true final observation
                        norm = self.normalizers[i // E]
                        self.final_buf[t, i] = norm.apply_obs(info["final_obs"][i][None])[0]
                self.ep_ret[done] = 0.0
                self.ep_len[done] = 0
            self.rew_buf[t] = self._norm_reward(reward, done)
            self.done_buf[t] = done
            self.trunc_buf[t] = trunc & ~term
            obs = self._norm_obs(raw)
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
