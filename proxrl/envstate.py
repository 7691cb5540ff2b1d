"""Capture and restore the state of the environments, so that resumed training is bit-identical.

Supported: MuJoCo envs (the full integration state: qpos, qvel, act, warm-start, time, ctrl ...,
and the body kinematics of :data:`KINEMATICS`, see there) and classic-control envs (their ``state``
array and episode flags); for every env also the time-limit step counter and the env's NumPy RNG
state. Other environments cannot be captured:
resume then resets them (with one warning).
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["get_env_states", "set_env_states", "KINEMATICS"]

# mjData's position-dependent arrays that an env may read *before* its next mj_step. After mj_step
# they hold the kinematics of the positions before that step's integration (mj_step computes them
# first, then integrates qpos), so mj_forward on the restored qpos would give other values: Gymnasium's
# Ant reads its torso's ``xpos`` and Humanoid its mass centre from ``xipos`` before stepping, and a
# restored twin then differed from the original in the first reward after the copy. They are saved
# and written back after mj_forward.
KINEMATICS = ("xpos", "xquat", "xmat", "xipos", "ximat", "geom_xpos", "geom_xmat", "site_xpos", "site_xmat")


def _time_limit(env: Any) -> Any:
    while env is not None:
        if type(env).__name__ == "TimeLimit":
            return env
        env = getattr(env, "env", None)
    return None


def _get_one(env: Any) -> dict[str, Any] | None:
    u = env.unwrapped
    state: dict[str, Any] = {"rng": u.np_random.bit_generator.state}
    tl = _time_limit(env)
    state["elapsed_steps"] = tl._elapsed_steps if tl is not None else None
    if hasattr(u, "model") and hasattr(u, "data") and hasattr(u, "frame_skip"):
        import mujoco

        spec = mujoco.mjtState.mjSTATE_INTEGRATION
        buf = np.empty(mujoco.mj_stateSize(u.model, spec), np.float64)
        mujoco.mj_getState(u.model, u.data, buf, spec)
        state["mujoco"] = buf.tolist()
        state["kinematics"] = {k: getattr(u.data, k).tolist() for k in KINEMATICS}
        return state
    if hasattr(u, "state"):
        s = u.state
        state["classic"] = None if s is None else np.asarray(s).tolist()
        state["classic_dtype"] = None if s is None else str(np.asarray(s).dtype)
        state["classic_tuple"] = isinstance(s, tuple)
        state["steps_beyond_terminated"] = getattr(u, "steps_beyond_terminated", None)
        return state
    return None


def _set_one(env: Any, state: dict[str, Any]) -> None:
    u = env.unwrapped
    u.np_random.bit_generator.state = state["rng"]
    tl = _time_limit(env)
    if tl is not None and state["elapsed_steps"] is not None:
        tl._elapsed_steps = state["elapsed_steps"]
    if "mujoco" in state:
        import mujoco

        spec = mujoco.mjtState.mjSTATE_INTEGRATION
        mujoco.mj_setState(u.model, u.data, np.asarray(state["mujoco"], np.float64), spec)
        mujoco.mj_forward(u.model, u.data)
        for k, v in state.get("kinematics", {}).items():  # absent in checkpoints written before 2026-12-21
            getattr(u.data, k)[...] = np.asarray(v, np.float64).reshape(getattr(u.data, k).shape)
    else:
        s = state["classic"]
        if s is not None:
            s = np.asarray(s, dtype=state["classic_dtype"])
            s = tuple(s.tolist()) if state["classic_tuple"] else s
        u.state = s
        if "steps_beyond_terminated" in state and hasattr(u, "steps_beyond_terminated"):
            u.steps_beyond_terminated = state["steps_beyond_terminated"]


def get_env_states(envs: Any) -> list[dict[str, Any]] | None:
    """JSON-ready states of every sub-env of a SyncVectorEnv, or ``None`` if any cannot be captured; a
    vector env with its own ``get_env_states()`` (envs in several processes) answers for itself."""
    if hasattr(envs, "get_env_states"):
        return envs.get_env_states()
    sub = getattr(envs, "envs", None)
    if sub is None:
        return None
    states = [_get_one(e) for e in sub]
    return None if any(s is None for s in states) else states


def set_env_states(envs: Any, states: list[dict[str, Any]]) -> None:
    """Restore states captured by :func:`get_env_states` (after ``envs.reset``)."""
    if hasattr(envs, "set_env_states"):
        envs.set_env_states(states)
        return
    for env, s in zip(envs.envs, states, strict=True):
        _set_one(env, s)
