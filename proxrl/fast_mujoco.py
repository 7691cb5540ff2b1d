"""Gymnasium's MuJoCo locomotion envs stepped as one vector, without Gymnasium's per-env Python work.

The environments are Gymnasium's own: ``gym.make(env_id)`` for each of the ``num_envs``, with their
model, data, RNG and ``TimeLimit``. Only the step of the whole vector is proxrl's:

1. for every env, the same MuJoCo calls as ``MujocoEnv.do_simulation``: ``data.ctrl[:] = action``,
   ``mj_step(model, data, nstep=frame_skip)``, ``mj_rnePostConstraint(model, data)``;
2. for all envs at once, in NumPy, the env's observation, reward and termination with Gymnasium's
   formulas, its parameters (read from the env, so keyword arguments to ``gym.make`` are honoured)
   and its order of floating-point operations, e.g. for Hopper-v5
   ``reward = (w_forward · (x_after − x_before) / dt + healthy · r_healthy) − w_ctrl · Σ a²``;
3. the time limit, counted on each env's own ``TimeLimit``; ended episodes reset through the env's
   own ``reset()`` (its RNG) in Gymnasium's SAME_STEP autoreset mode, the true last observation in
   ``info["final_obs"]``.

The outputs are therefore bit-identical to ``gym.make_vec(..., vectorization_mode="sync")`` with
SAME_STEP autoreset (tests/test_fast_mujoco.py; each construction also checks it on a twin env
for :data:`CHECK_STEPS` steps and falls back to Gymnasium's ``SyncVectorEnv`` with a warning if not),
at 1.2-1.5x the steps per second (results/bench/fast_step.md). ``info`` carries only
``final_obs`` / ``_final_obs``, not Gymnasium's per-step reward terms.

Supported: Hopper-v5, Walker2d-v5, HalfCheetah-v5, Ant-v5 (:data:`TASKS`); ``make_vec_env`` uses this for
them with ``env_backend="gymnasium"`` and uses Gymnasium's ``SyncVectorEnv`` for every other id or
with ``env_backend="gymnasium-sync"``.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np

__all__ = ["TASKS", "MujocoVectorEnv", "fast_step_supported"]

CHECK_STEPS = 300  # steps of the construction-time comparison with Gymnasium's own step


def _healthy_range(x: np.ndarray, lo_hi: tuple[float, float]) -> np.ndarray:
    """``lo < x < hi`` elementwise, as Gymnasium's chained comparisons."""
    lo, hi = lo_hi
    return (lo < x) & (x < hi)


def hopper_healthy(u: Any, qpos: np.ndarray, qvel: np.ndarray) -> np.ndarray:
    """Hopper-v5's ``is_healthy`` per env: every ``state_vector()[2:]`` inside the state range, the
    height z = qpos[1] and the angle qpos[2] inside theirs."""
    state = np.concatenate((qpos, qvel), axis=1)[:, 2:]
    ok = np.all(_healthy_range(state, u._healthy_state_range), axis=1)
    return ok & _healthy_range(qpos[:, 1], u._healthy_z_range) & _healthy_range(qpos[:, 2], u._healthy_angle_range)


def walker_healthy(u: Any, qpos: np.ndarray, qvel: np.ndarray) -> np.ndarray:
    """Walker2d-v5's ``is_healthy`` per env: height z = qpos[1] and angle qpos[2] inside their ranges."""
    return _healthy_range(qpos[:, 1], u._healthy_z_range) & _healthy_range(qpos[:, 2], u._healthy_angle_range)


def planar_obs(u: Any, qpos: np.ndarray, qvel: np.ndarray, clip: float | None) -> np.ndarray:
    """``concat(qpos[1:] or qpos, qvel clipped to ±clip or not)``, per env."""
    pos = qpos[:, 1:] if u._exclude_current_positions_from_observation else qpos
    return np.concatenate((pos, qvel if clip is None else np.clip(qvel, -clip, clip)), axis=1)


def ctrl_cost(u: Any, actions: np.ndarray) -> np.ndarray:
    """``w_ctrl · Σ_j a_j²`` per env (in the actions' dtype, as Gymnasium computes it)."""
    return u._ctrl_cost_weight * np.sum(np.square(actions), axis=1)


def hopper_like(
    healthy_fn: Callable[[Any, np.ndarray, np.ndarray], np.ndarray],
) -> Callable[..., tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Hopper-v5 / Walker2d-v5: reward ``(w_f · v_x + healthy · r_h) − w_ctrl · Σ a²``, terminated
    when unhealthy (if ``terminate_when_unhealthy``), velocities clipped to ±10 in the observation."""

    def outputs(u: Any, qpos: np.ndarray, qvel: np.ndarray, x_velocity: np.ndarray, actions: np.ndarray):
        healthy = healthy_fn(u, qpos, qvel)
        reward = (u._forward_reward_weight * x_velocity + healthy * u._healthy_reward) - ctrl_cost(u, actions)
        terminated = ~healthy if u._terminate_when_unhealthy else np.zeros(len(qpos), bool)
        return planar_obs(u, qpos, qvel, 10.0), reward, terminated

    return outputs


def half_cheetah(u: Any, qpos: np.ndarray, qvel: np.ndarray, x_velocity: np.ndarray, actions: np.ndarray):
    """HalfCheetah-v5: reward ``w_f · v_x − w_ctrl · Σ a²``, never terminated, velocities unclipped."""
    reward = u._forward_reward_weight * x_velocity - ctrl_cost(u, actions)
    return planar_obs(u, qpos, qvel, None), reward, np.zeros(len(qpos), bool)


def ant(u: Any, qpos: np.ndarray, qvel: np.ndarray, x_velocity: np.ndarray, actions: np.ndarray, cfrc: np.ndarray):
    """Ant-v5: reward ``(v_x · w_f + healthy · r_h) − (w_ctrl · Σ a² + w_contact · Σ clip(cfrc_ext)²)``,
    healthy = state finite and ``z_min ≤ qpos[2] ≤ z_max``; the observation holds the clipped external
    contact forces of every body but the world (if ``include_cfrc_ext_in_observation``)."""
    forces = np.clip(cfrc, *u._contact_force_range)
    contact_cost = u._contact_cost_weight * np.sum(np.square(forces), axis=(1, 2))
    state = np.concatenate((qpos, qvel), axis=1)
    lo, hi = u._healthy_z_range
    healthy = np.all(np.isfinite(state), axis=1) & (lo <= state[:, 2]) & (state[:, 2] <= hi)
    reward = (x_velocity * u._forward_reward_weight + healthy * u._healthy_reward) - (
        ctrl_cost(u, actions) + contact_cost
    )
    terminated = ~healthy if u._terminate_when_unhealthy else np.zeros(len(qpos), bool)
    parts = [qpos[:, 2:] if u._exclude_current_positions_from_observation else qpos, qvel]
    if u._include_cfrc_ext_in_observation:
        parts.append(forces[:, 1:].reshape(len(qpos), -1))
    return np.concatenate(parts, axis=1), reward, terminated


@dataclass(frozen=True)
class Task:
    """How to step one Gymnasium MuJoCo task as a vector.

    ``env_class``: the class ``gym.make(id).unwrapped`` must be; ``outputs(u, qpos, qvel, x_velocity,
    actions[, cfrc_ext])`` -> (observation, reward, terminated) for all envs; ``x_body``: the velocity is
    that of ``data.body(u.<x_body>).xpos[0]`` instead of ``qpos[0]``; ``cfrc``: pass ``data.cfrc_ext``.
    """

    env_class: str
    outputs: Callable[..., tuple[np.ndarray, np.ndarray, np.ndarray]]
    x_body: str | None = None
    cfrc: bool = False


TASKS: dict[str, Task] = {
    "Hopper-v5": Task("HopperEnv", hopper_like(hopper_healthy)),
    "Walker2d-v5": Task("Walker2dEnv", hopper_like(walker_healthy)),
    "HalfCheetah-v5": Task("HalfCheetahEnv", half_cheetah),
    "Ant-v5": Task("AntEnv", ant, x_body="_main_body", cfrc=True),
}


def env_seeds(seed: int | list[int] | None, num_envs: int) -> list[int | None]:
    """One reset seed per env: ``seed + i`` for an int, ``None`` for all if ``None``, else the list."""
    if seed is None or isinstance(seed, int):
        return [None if seed is None else seed + i for i in range(num_envs)]
    seeds = list(seed)
    if len(seeds) != num_envs:
        raise ValueError(f"{len(seeds)} seeds for {num_envs} envs")
    return seeds


def _time_limit(env: gym.Env) -> Any:
    while env is not None:
        if isinstance(env, gym.wrappers.TimeLimit):
            return env
        env = getattr(env, "env", None)
    return None


class MujocoVectorEnv(gym.vector.VectorEnv):
    """``num_envs`` Gymnasium envs of a task in :data:`TASKS`, stepped together (module docstring)."""

    metadata = {"autoreset_mode": gym.vector.AutoresetMode.SAME_STEP}

    def __init__(self, env_id: str, num_envs: int, **kwargs: Any) -> None:
        if env_id not in TASKS:
            raise ValueError(f"{env_id} has no fast vector step; supported: {sorted(TASKS)}")
        self.task = TASKS[env_id]
        self.envs = [gym.make(env_id, **kwargs) for _ in range(num_envs)]
        self._units = [e.unwrapped for e in self.envs]
        if type(self._units[0]).__name__ != self.task.env_class:
            raise ValueError(f"{env_id} is a {type(self._units[0]).__name__}, not Gymnasium's {self.task.env_class}")
        self._limits = [_time_limit(e) for e in self.envs]
        if any(tl is None for tl in self._limits):
            raise ValueError(f"{env_id} has no TimeLimit wrapper")
        u = self._units[0]
        self.num_envs = num_envs
        self.single_observation_space = self.envs[0].observation_space
        self.single_action_space = self.envs[0].action_space
        self.observation_space = gym.vector.utils.batch_space(self.single_observation_space, num_envs)
        self.action_space = gym.vector.utils.batch_space(self.single_action_space, num_envs)
        self.spec = self.envs[0].spec
        self.render_mode = None
        self._qpos = np.empty((num_envs, u.model.nq))
        self._qvel = np.empty((num_envs, u.model.nv))
        self._x_before = np.empty(num_envs)
        self._x_after = np.empty(num_envs)
        self._cfrc = np.empty((num_envs, u.model.nbody, 6)) if self.task.cfrc else None
        # the body whose x position gives the velocity (None: qpos[0])
        self._body = None if self.task.x_body is None else u.data.body(getattr(u, self.task.x_body)).id

    def reset(self, *, seed: int | list[int] | None = None, options: dict | None = None):
        """Each env's own ``reset(seed=...)``; ``seed`` an int (env i gets seed + i) or one per env."""
        seeds = env_seeds(seed, self.num_envs)
        obs = [e.reset(seed=s, options=options)[0] for e, s in zip(self.envs, seeds, strict=True)]
        return np.stack(obs), {}

    def _physics(self, actions: np.ndarray) -> None:
        """Per env, ``MujocoEnv.do_simulation``'s MuJoCo calls; collect positions, velocities (and forces)."""
        qpos, qvel, x_before, x_after, cfrc, body = (
            self._qpos,
            self._qvel,
            self._x_before,
            self._x_after,
            self._cfrc,
            self._body,
        )
        for i, u in enumerate(self._units):
            m, d = u.model, u.data
            x_before[i] = d.qpos[0] if body is None else d.xpos[body, 0]
            d.ctrl[:] = actions[i]
            mujoco.mj_step(m, d, nstep=u.frame_skip)
            mujoco.mj_rnePostConstraint(m, d)
            qpos[i] = d.qpos
            qvel[i] = d.qvel
            x_after[i] = d.qpos[0] if body is None else d.xpos[body, 0]
            if cfrc is not None:
                cfrc[i] = d.cfrc_ext

    def step(self, actions: np.ndarray):
        actions = np.asarray(actions)
        if actions.shape != self.action_space.shape:
            raise ValueError(f"actions of shape {actions.shape}; expected {self.action_space.shape}")
        self._physics(actions)
        u = self._units[0]
        x_velocity = (self._x_after - self._x_before) / u.dt
        extra = () if self._cfrc is None else (self._cfrc,)
        obs, reward, terminated = self.task.outputs(u, self._qpos, self._qvel, x_velocity, actions, *extra)
        truncated = np.zeros(self.num_envs, bool)
        for i, tl in enumerate(self._limits):
            tl._elapsed_steps += 1
            truncated[i] = tl._elapsed_steps >= tl._max_episode_steps
        done = terminated | truncated
        info: dict[str, Any] = {}
        if done.any():
            info = {"final_obs": obs.copy(), "_final_obs": done}
            for i in np.flatnonzero(done):
                obs[i] = self.envs[i].reset()[0]
        return obs, reward, terminated, truncated, info

    def close(self, **kwargs: Any) -> None:
        for e in self.envs:
            e.close()


def matches_gymnasium(env_id: str, steps: int = CHECK_STEPS, seed: int = 12345, **kwargs: Any) -> str | None:
    """Step one env with Gymnasium's own ``step`` and a twin with :class:`MujocoVectorEnv`'s, from the
    same seed with the same random actions (episodes end and reset on the way); ``None`` if every
    observation, reward, termination and truncation is bit-identical, else what differed first."""
    ref = gym.make(env_id, **kwargs)
    fast = MujocoVectorEnv(env_id, 1, **kwargs)
    try:
        o_ref, _ = ref.reset(seed=seed)
        o_fast, _ = fast.reset(seed=[seed])
        if not np.array_equal(o_ref, o_fast[0]):
            return "the first observation"
        rng = np.random.default_rng(seed)
        space = ref.action_space
        for t in range(steps):
            a = rng.uniform(space.low, space.high).astype(space.dtype)
            o_ref, r, te, tr, _ = ref.step(a)
            final = o_ref
            if te or tr:
                o_ref, _ = ref.reset()
            got = fast.step(a[None])
            o_fast = got[4]["final_obs"][0] if (got[2][0] or got[3][0]) else got[0][0]
            for what, x, y in (("observation", final, o_fast), ("reward", r, got[1][0])):
                if not np.array_equal(x, y) or np.asarray(x).dtype != np.asarray(y).dtype:
                    return f"the {what} at step {t}: {x!r} vs {y!r}"
            if bool(te) != bool(got[2][0]) or bool(tr) != bool(got[3][0]):
                return f"the termination at step {t}"
            if (te or tr) and not np.array_equal(o_ref, got[0][0]):
                return f"the observation after the reset at step {t}"
        return None
    finally:
        ref.close()
        fast.close()


def fast_step_supported(env_id: str, **kwargs: Any) -> bool:
    """True if ``env_id`` is in :data:`TASKS` and passes :func:`matches_gymnasium`; False otherwise (with
    a warning when the check failed), so the caller uses Gymnasium's SyncVectorEnv."""
    if env_id not in TASKS:
        return False
    try:
        diff = matches_gymnasium(env_id, **kwargs)
    except Exception as e:  # noqa: BLE001 - an env the fast step cannot handle: use Gymnasium's
        diff = f"an error: {type(e).__name__}: {e}"
    if diff is not None:
        warnings.warn(
            f"proxrl's fast vector step for {env_id} does not match Gymnasium's ({diff}); "
            "using Gymnasium's SyncVectorEnv",
            stacklevel=3,
        )
        return False
    return True
