"""Evaluation during training (``proxrl train --eval-every K``): every K iterations, the policy of that
iteration's checkpoint plays deterministic episodes with the run's normaliser; the results are logged
under ``eval/`` (``RUN/eval.csv`` and TensorBoard) and returned to the caller (for W&B).

It is a ``train`` callback, so training itself is unchanged: it reads the checkpoint the loop has just
written (the command line makes ``checkpoint_every`` divide K), in its own env, seeded apart from the
training envs.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["PeriodicEval"]


class PeriodicEval:
    """A ``train`` callback that evaluates the run in ``run_dir`` every ``every`` iterations."""

    FIELDS = ("iteration", "global_step", "eval/return_mean", "eval/return_std", "eval/length_mean", "eval/episodes")

    def __init__(
        self, run_dir: Path | str, every: int, episodes: int = 5, seed: int = 12345, tensorboard: bool = True
    ) -> None:
        from proxrl.config import ConfigError

        for name, value in (("eval_every", every), ("eval_episodes", episodes)):
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ConfigError(name, value, "must be a positive integer")
        self.run_dir, self.every, self.episodes, self.seed = Path(run_dir), every, episodes, seed
        self._tensorboard = tensorboard
        self._policy: Any = None
        self._template: Any = None
        self._env: Any = None
        self._tb: Any = None
        self.rows: list[dict[str, float]] = []

    def _load(self, path: Path) -> None:
        from proxrl.checkpoint import load_checkpoint, restore_learner
        from proxrl.policy import Policy
        from proxrl.train import load_run

        if self._policy is None:
            import gymnasium as gym

            cfg, model, learner, normalizer, _ = load_run(self.run_dir)
            self._template = learner
            self._env = gym.make(cfg.env, **cfg.env_kwargs)
            spaces = self._env.observation_space, self._env.action_space
            self._policy = Policy(cfg, model, learner.params, normalizer, *spaces, self.seed)
            return
        ck = load_checkpoint(path)
        self._policy.params = restore_learner(self._template, ck["learner"], path).params
        self._policy.normalizer.load_state_dict(ck["normalizer"])

    def __call__(self, iteration: int, metrics: dict[str, float]) -> dict[str, float] | None:
        """After iteration ``iteration`` (0-based, as ``train`` calls it): the eval row, or None when no
        evaluation is due."""
        from proxrl.evaluate import run_episodes

        it = iteration + 1
        path = self.run_dir / "checkpoints" / f"ckpt_{it:08d}.msgpack"
        if it % self.every or not path.exists():
            return None
        self._load(path)
        returns, lengths = run_episodes(self._policy, self._env, self.episodes, self.seed, deterministic=True)
        step = it * self._policy.config.batch_size
        row = {
            "iteration": float(it),
            "global_step": float(step),
            "eval/return_mean": float(np.mean(returns)),
            "eval/return_std": float(np.std(returns)),
            "eval/length_mean": float(np.mean(lengths)),
            "eval/episodes": float(len(returns)),
        }
        self.rows.append(row)
        out = self.run_dir / "eval.csv"
        new = not out.exists()
        with open(out, "a", newline="") as fh:
            w = csv.writer(fh)
            if new:
                w.writerow([f.replace("eval/", "") for f in self.FIELDS])
            w.writerow(
                [int(row[f]) if f in ("iteration", "global_step", "eval/episodes") else row[f] for f in self.FIELDS]
            )
        if self._tensorboard:
            if self._tb is None:
                from proxrl.logger import EventWriter

                self._tb = EventWriter(self.run_dir / "tb", suffix=".eval")  # written and flushed here, no thread
            keys = ("eval/return_mean", "eval/return_std", "eval/length_mean")
            self._tb.add_scalars(step, {k: row[k] for k in keys if math.isfinite(row[k])})
            self._tb.flush()
        return row

    def close(self) -> None:
        """Close the env and the TensorBoard writer."""
        if self._env is not None:
            self._env.close()
        if self._tb is not None:
            self._tb.close()
