"""Deterministic evaluation of a saved run (mean action, saved observation normaliser)."""

from __future__ import annotations

import os
from pathlib import Path

import gymnasium as gym
import jax
import numpy as np

from proxrl._jax_setup import configure_jax
from proxrl.config import ConfigError
from proxrl.train import load_run

__all__ = ["evaluate", "RenderUnavailable"]


class RenderUnavailable(RuntimeError):
    """Rendering (for --video) is not available on this machine."""


_HOW_TO_RENDER = (
    "rendering is not available here ({err}). To record videos install moviepy (pip install moviepy) and give "
    "MuJoCo an OpenGL backend: MUJOCO_GL=egl (GPU) or MUJOCO_GL=osmesa (CPU; apt-get install libosmesa6)."
)


def evaluate(
    run_dir: Path, episodes: int = 10, seed: int = 12345, video: bool = False
) -> tuple[list[float], str | None]:
    """Run ``episodes`` deterministic episodes; returns their returns and the video folder (or None)."""
    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise ConfigError("episodes", episodes, "must be a positive integer")
    configure_jax()
    cfg, model, learner, normalizer, _ = load_run(run_dir)
    env = gym.make(cfg.env, render_mode="rgb_array" if video else None)
    video_dir = None
    if video:
        try:
            import moviepy  # noqa: F401

            env.reset(seed=seed)
            env.render()
        except Exception as e:  # noqa: BLE001 - any GL / import failure means no video
            env.close()
            raise RenderUnavailable(_HOW_TO_RENDER.format(err=f"{type(e).__name__}: {e}")) from None
        video_dir = str(Path(run_dir) / "videos")
        os.makedirs(video_dir, exist_ok=True)
        env = gym.wrappers.RecordVideo(env, video_dir, episode_trigger=lambda i: i == 0)
    policy = jax.jit(lambda p, o: model.mode(model.dist(p, o)))
    continuous = model.kind == "gaussian"
    returns = []
    for ep in range(episodes):
        obs, _ = env.reset(seed=seed + ep)
        total, done = 0.0, False
        while not done:
            o = normalizer.apply_obs(np.asarray(obs, np.float64)[None])
            a = np.asarray(policy(learner.params, o))[0]
            a = np.clip(a, env.action_space.low, env.action_space.high) if continuous else int(a)
            obs, r, term, trunc, _ = env.step(a)
            total += float(r)
            done = term or trunc
        returns.append(total)
    env.close()
    return returns, video_dir
