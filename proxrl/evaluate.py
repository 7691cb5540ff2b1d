"""Evaluation of a saved run (the mean action or samples, with the saved observation normaliser), one env or a
vector of them, and videos."""

from __future__ import annotations

import contextlib
import gc
import os
import sys
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from proxrl._jax_setup import configure_jax
from proxrl.config import ConfigError, TrainConfig
from proxrl.envs import Normalizer
from proxrl.errors import ProxrlError
from proxrl.nets import ActorCritic
from proxrl.policy import Policy, load

__all__ = ["evaluate", "run_episodes", "RenderUnavailable"]


class RenderUnavailable(ProxrlError, RuntimeError):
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


def _check_render(env: gym.Env, env_id: str, seed: int) -> None:
    try:
        env.reset(seed=seed)
        frame = env.render()
        if frame is None:
            raise RuntimeError(f"{env_id} rendered no frame in rgb_array mode")
        import moviepy  # noqa: F401
    except Exception as e:  # noqa: BLE001 - any GL / import failure means no video
        _quiet_unraisable(sys.unraisablehook)
        with contextlib.suppress(Exception):
            env.close()
        del env
        gc.collect()
        raise RenderUnavailable(_HOW_TO_RENDER.format(err=f"{type(e).__name__}: {e}")) from None


def evaluate(
    run_dir: Path,
    episodes: int = 10,
    seed: int = 12345,
    video: bool = False,
    num_envs: int = 1,
    deterministic: bool = True,
    video_episodes: int = 1,
) -> tuple[list[float], str | None]:
    """Run ``episodes`` episodes of the run's policy with its saved normaliser; returns their returns and the
    video folder (or None).

    ``deterministic`` takes the mean (most likely) action, else samples (seeded by ``seed``). With
    ``num_envs`` > 1 the episodes run in a vector of envs, each env a fixed share of them (so that short
    episodes are not over-counted); env i is seeded ``seed + i``. With one env episode j is seeded
    ``seed + j``. ``video`` records the first ``video_episodes`` episodes to RUN_DIR/videos (one env only)."""
    for name, value in (("episodes", episodes), ("num_envs", num_envs), ("video_episodes", video_episodes)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ConfigError(name, value, "must be a positive integer")
    if video and num_envs > 1:
        raise ConfigError("num_envs", num_envs, "must be 1 with --video (videos are recorded from one env)")
    configure_jax()
    # what predicting needs only (proxrl.load): the network, its parameters and the normaliser; the whole
    # learner (proxrl.train.load_run: optimizer, constraints, a probed vector env) took a second more to start
    loaded = load(run_dir, seed)
    cfg, model, params, normalizer = loaded.config, loaded.model, loaded.params, loaded.normalizer
    if num_envs > 1:
        return _evaluate_vector(cfg, model, params, normalizer, episodes, seed, num_envs, deterministic), None
    # render_mode only when a video is wanted: an env whose constructor takes no render_mode still evaluates
    env = gym.make(cfg.env, **cfg.env_kwargs, **({"render_mode": "rgb_array"} if video else {}))
    policy = Policy(cfg, model, params, normalizer, env.observation_space, env.action_space, seed)
    video_dir = None
    if video:
        _check_render(env, cfg.env, seed)
        video_dir = str(Path(run_dir) / "videos")
        os.makedirs(video_dir, exist_ok=True)
        env = gym.wrappers.RecordVideo(env, video_dir, episode_trigger=lambda i: i < video_episodes)
    returns, _ = run_episodes(policy, env, episodes, seed, deterministic)
    env.close()
    return returns, video_dir


def run_episodes(
    policy: Policy, env: gym.Env, episodes: int, seed: int, deterministic: bool = True
) -> tuple[list[float], list[int]]:
    """``episodes`` episodes of ``policy`` in ``env`` (episode j reset with seed ``seed + j``): their returns
    and lengths."""
    returns, lengths = [], []
    for ep in range(episodes):
        obs, _ = env.reset(seed=seed + ep)
        total, steps, done = 0.0, 0, False
        while not done:
            a, _ = policy.predict(obs, deterministic=deterministic)
            obs, r, term, trunc, _ = env.step(a if policy.model.kind == "gaussian" else int(a))
            total += float(r)
            steps += 1
            done = term or trunc
        returns.append(total)
        lengths.append(steps)
    return returns, lengths


def _evaluate_vector(
    cfg: TrainConfig,
    model: ActorCritic,
    params: Any,
    normalizer: Normalizer,
    episodes: int,
    seed: int,
    n: int,
    deterministic: bool,
) -> list[float]:
    envs = gym.make_vec(
        cfg.env,
        num_envs=n,
        vectorization_mode="sync",
        vector_kwargs={"autoreset_mode": gym.vector.AutoresetMode.SAME_STEP},
        **cfg.env_kwargs,
    )
    space = envs.single_observation_space, envs.single_action_space
    policy = Policy(cfg, model, params, normalizer, *space, seed)
    target = np.array([episodes // n + (i < episodes % n) for i in range(n)])
    counts, totals, returns = np.zeros(n, int), np.zeros(n), []
    obs, _ = envs.reset(seed=seed)
    while (counts < target).any():
        a, _ = policy.predict(obs, deterministic=deterministic)
        obs, r, term, trunc, _ = envs.step(a)
        totals += r
        for i in np.flatnonzero(np.logical_or(term, trunc)):
            if counts[i] < target[i]:
                returns.append(float(totals[i]))
                counts[i] += 1
            totals[i] = 0.0
    envs.close()
    return returns
