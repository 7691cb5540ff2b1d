"""Gymnasium's Hopper-v5 on MuJoCo MJX: the same model and task as pure JAX functions.

The physics is Gymnasium's own ``hopper.xml`` (RK4, timestep 0.002 s) loaded with ``mujoco`` and
put on the device with ``mjx.put_model``; one environment step is ``frame_skip`` = 4 ``mjx.step``
calls. The task follows ``gymnasium/envs/mujoco/hopper_v5.py`` term by term:

* observation: ``qpos[1:]`` (the x position is left out) then ``clip(qvel, -10, 10)``: 11 numbers;
* reward: ``healthy_reward * is_healthy + forward_reward_weight * x_velocity
  - ctrl_cost_weight * sum(action**2)``, with ``x_velocity = (x_after - x_before) / dt``,
  ``dt = 0.008`` and ``is_healthy`` judged after the step (a terminating step earns no healthy reward);
* termination (``terminate_when_unhealthy``): not healthy, where healthy means every entry of
  ``concat(qpos, qvel)[2:]`` strictly inside ``healthy_state_range`` (-100, 100), ``qpos[1]`` (z)
  strictly inside ``healthy_z_range`` (0.7, inf) and ``qpos[2]`` (the torso angle) strictly inside
  ``healthy_angle_range`` (-0.2, 0.2);
* truncation: the episode's 1000th step (Gymnasium's ``TimeLimit`` of Hopper-v5), whether or not it
  also terminated;
* reset: ``qpos0 + U(-0.005, 0.005)`` and ``U(-0.005, 0.005)`` velocities (``mjx.forward`` on
  request only: the next ``mjx.step`` runs it anyway, see :meth:`Hopper.reset_to`).

What differs from Gymnasium (docs/gpu.md has the measured sizes): MJX computes in float32 (JAX's
default) where MuJoCo uses float64, and its contact and constraint code is a JAX re-implementation
(all candidate contact pairs evaluated every step, a fixed-size Newton solve), so trajectories agree
closely for a few dozen steps and then drift apart as any two float precisions do on a contact-rich
system; the control is applied as given (MuJoCo clamps it to the ctrlrange [-1, 1] in both) and
the control cost is of the action as given; ``mj_rnePostConstraint`` (contact forces in ``cfrc_ext``,
unused by Hopper-v5's observation and reward) is not run; the random reset noise comes from a JAX
key, not NumPy's generator, so the same seed gives other initial states than Gymnasium's.
"""

from __future__ import annotations

import contextlib
import io
import math
import os
from typing import Any

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from proxrl.jax_envs.base import EnvState

with contextlib.redirect_stdout(io.StringIO()):  # MJX prints a note when the optional Warp backend is missing
    from mujoco import mjx

__all__ = ["Hopper", "gymnasium_hopper_xml"]


def gymnasium_hopper_xml() -> str:
    """Path of the hopper.xml that Gymnasium's Hopper-v5 loads."""
    import gymnasium

    return os.path.join(os.path.dirname(gymnasium.__file__), "envs", "mujoco", "assets", "hopper.xml")


class Hopper:
    """Hopper-v5 in MJX. ``reset(key)`` and ``step(state, action)`` are pure and vmappable.

    The constructor's arguments are those of Gymnasium's ``HopperEnv`` (same defaults) plus
    ``max_episode_steps`` (Gymnasium's registered time limit, 1000) and two opt-in solver settings:
    ``solver_iterations`` / ``ls_iterations`` override the XML's Newton solver caps (100 / 50); the
    default ``None`` keeps them, as Gymnasium does. ``forward_on_reset`` runs ``mjx.forward`` in
    ``reset`` (see :meth:`reset_to`).
    """

    env_id = "Hopper-v5"

    def __init__(
        self,
        xml_file: str | None = None,
        frame_skip: int = 4,
        forward_reward_weight: float = 1.0,
        ctrl_cost_weight: float = 1e-3,
        healthy_reward: float = 1.0,
        terminate_when_unhealthy: bool = True,
        healthy_state_range: tuple[float, float] = (-100.0, 100.0),
        healthy_z_range: tuple[float, float] = (0.7, float("inf")),
        healthy_angle_range: tuple[float, float] = (-0.2, 0.2),
        reset_noise_scale: float = 5e-3,
        max_episode_steps: int = 1000,
        solver_iterations: int | None = None,
        ls_iterations: int | None = None,
        forward_on_reset: bool = False,
    ) -> None:
        self.mj_model = mujoco.MjModel.from_xml_path(xml_file or gymnasium_hopper_xml())
        if solver_iterations is not None:
            self.mj_model.opt.iterations = solver_iterations
        if ls_iterations is not None:
            self.mj_model.opt.ls_iterations = ls_iterations
        self.model = mjx.put_model(self.mj_model)
        self._data0 = mjx.make_data(self.model)
        self.frame_skip = frame_skip
        self.dt = float(self.mj_model.opt.timestep) * frame_skip
        self.forward_reward_weight = forward_reward_weight
        self.ctrl_cost_weight = ctrl_cost_weight
        self.healthy_reward = healthy_reward
        self.terminate_when_unhealthy = terminate_when_unhealthy
        self.healthy_state_range = healthy_state_range
        self.healthy_z_range = healthy_z_range
        self.healthy_angle_range = healthy_angle_range
        self.reset_noise_scale = reset_noise_scale
        self.max_episode_steps = max_episode_steps
        self.forward_on_reset = forward_on_reset
        self.init_qpos = np.asarray(self.mj_model.qpos0, np.float32)
        self.nq, self.nv = self.mj_model.nq, self.mj_model.nv
        self.obs_dim = self.nq - 1 + self.nv
        self.act_dim = self.mj_model.nu
        ctrlrange = np.asarray(self.mj_model.actuator_ctrlrange, np.float32)
        self.action_low, self.action_high = ctrlrange[:, 0].copy(), ctrlrange[:, 1].copy()

    # -- the task --------------------------------------------------------------------------------

    def _obs(self, d: Any) -> jax.Array:
        return jnp.concatenate([d.qpos[1:], jnp.clip(d.qvel, -10.0, 10.0)]).astype(jnp.float32)

    def is_healthy(self, qpos: jax.Array, qvel: jax.Array) -> jax.Array:
        """Gymnasium's ``HopperEnv.is_healthy`` for one state (strict inequalities, as there)."""
        state = jnp.concatenate([qpos, qvel])[2:]
        lo, hi = self.healthy_state_range
        z, angle = qpos[1], qpos[2]
        healthy_state = jnp.all((lo < state) & (state < hi))
        healthy_z = (self.healthy_z_range[0] < z) & (z < self.healthy_z_range[1])
        healthy_angle = (self.healthy_angle_range[0] < angle) & (angle < self.healthy_angle_range[1])
        return healthy_state & healthy_z & healthy_angle

    def reset(self, key: jax.Array) -> EnvState:
        """A new episode: qpos0 and zero velocity plus uniform noise of ``reset_noise_scale``."""
        kq, kv = jax.random.split(key)
        s = self.reset_noise_scale
        qpos = self.init_qpos + jax.random.uniform(kq, (self.nq,), jnp.float32, -s, s)
        qvel = jax.random.uniform(kv, (self.nv,), jnp.float32, -s, s)
        return self.reset_to(qpos, qvel)

    def reset_to(self, qpos: jax.Array, qvel: jax.Array) -> EnvState:
        """The first state of an episode from given ``qpos`` and ``qvel`` (Gymnasium's ``set_state``
        after ``mj_resetData``).

        With ``forward_on_reset`` False (the default) ``mjx.forward`` is not run here: the observation
        needs only qpos and qvel, and ``mjx.step`` starts with its own ``forward`` from the state
        (qpos, qvel, ctrl, warm start), so the steps are the same; only the derived fields of
        ``state.physics`` (body positions, contacts, ...) of a just-reset state are then not filled
        in. Leaving it out keeps the autoreset inside a rollout cheap to run and to compile."""
        d = self._data0.replace(qpos=jnp.asarray(qpos, jnp.float32), qvel=jnp.asarray(qvel, jnp.float32))
        if self.forward_on_reset:
            d = mjx.forward(self.model, d)
        zero = jnp.zeros((), jnp.float32)
        info = {
            "x_position": d.qpos[0],
            "x_velocity": zero,
            "reward_forward": zero,
            "reward_ctrl": zero,
            "reward_survive": zero,
        }
        false = jnp.zeros((), bool)
        return EnvState(d, self._obs(d), zero, false, false, jnp.zeros((), jnp.int32), info)

    def step(self, state: EnvState, action: jax.Array) -> EnvState:
        """One Hopper-v5 step: ``frame_skip`` physics steps with ``ctrl = action``."""
        action = jnp.asarray(action, jnp.float32)
        before = state.physics
        d = before.replace(ctrl=action)
        d = jax.lax.fori_loop(0, self.frame_skip, lambda _, d: mjx.step(self.model, d), d)
        x_velocity = (d.qpos[0] - before.qpos[0]) / self.dt
        healthy = self.is_healthy(d.qpos, d.qvel)
        forward = self.forward_reward_weight * x_velocity
        survive = self.healthy_reward * healthy.astype(jnp.float32)
        ctrl_cost = self.ctrl_cost_weight * jnp.sum(jnp.square(action))
        reward = forward + survive - ctrl_cost
        terminated = ~healthy if self.terminate_when_unhealthy else jnp.zeros((), bool)
        steps = state.steps + 1
        truncated = steps >= self.max_episode_steps
        info = {
            "x_position": d.qpos[0],
            "x_velocity": x_velocity,
            "reward_forward": forward,
            "reward_ctrl": -ctrl_cost,
            "reward_survive": survive,
        }
        return EnvState(d, self._obs(d), reward, terminated, truncated, steps, info)

    def __repr__(self) -> str:
        inf = "inf" if math.isinf(self.healthy_z_range[1]) else self.healthy_z_range[1]
        return f"Hopper(mjx, frame_skip={self.frame_skip}, healthy_z=({self.healthy_z_range[0]}, {inf}))"
