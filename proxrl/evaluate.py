"""Deterministic evaluation of a saved run (mean action, saved observation normaliser)."""

from __future__ import annotations

import contextlib
import gc
import os
import sys
from pathlib import Path

import gymnasium as gym
import jax
import numpy as np

from proxrl._jax_setup import configure_jax
from proxrl.train import load_run

__all__ = ["evaluate", "RenderUnavailable"]


class RenderUnavailable(RuntimeError):
    """Rendering (for --video) is not available on this machine."""


_HOW_TO_RENDER = (
    "rendering is not available here ({err}). To record videos install moviepy (pip install 'proxrl[video]') and "
    "give MuJoCo an OpenGL backend: MUJOCO_GL=egl works with or without a GPU (on a CPU-only machine Mesa's EGL: "
    "apt-get install libegl1 libgl1-mesa-dri); MUJOCO_GL=osmesa needs libosmesa6 and is slower."
)


def _quiet_unraisable(hook: object) -> None:
    """After a failed renderer start, its ``__del__`` raises again at garbage collection; Python prints those as
    'Exception ignored in ...' tracebacks after the one-line error. Drop them, keep any other."""

    def quiet(unraisable: sys.UnraisableHookArgs) -> None:
        where = f"{getattr(unraisable.object, '__qualname__', '')} {getattr(unraisable.object, '__module__', '')}"
        if "mujoco" in where or "render" in where.lower() or "GL" in where:
            return
        hook(unraisable)  # type: ignore[operator]

    sys.unraisablehook = quiet


def evaluate(
    run_dir: Path, episodes: int = 10, seed: int = 12345, video: bool = False
) -> tuple[list[float], str | None]:
    """Run ``episodes`` deterministic episodes; returns their returns and the video folder (or None)."""
    configure_jax()
    cfg, model, learner, normalizer, _ = load_run(run_dir)
    # render_mode only when a video is wanted: an env whose constructor takes no render_mode still evaluates
    env = gym.make(cfg.env, **cfg.env_kwargs, **({"render_mode": "rgb_array"} if video else {}))
    video_dir = None
    if video:
        try:
            env.reset(seed=seed)
            frame = env.render()
            if frame is None:
                raise RuntimeError(f"{cfg.env} rendered no frame in rgb_array mode")
            import moviepy  # noqa: F401
        except Exception as e:  # noqa: BLE001 - any GL / import failure means no video
            _quiet_unraisable(sys.unraisablehook)
            with contextlib.suppress(Exception):
                env.close()
            del env
            gc.collect()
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
