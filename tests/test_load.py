"""proxrl.load builds the policy and the normaliser from the checkpoint, not an env and a learner (issue 33);
its predictions are those of the run's learner."""

from __future__ import annotations

import gymnasium as gym
import numpy as np

import proxrl
import proxrl.envs as proxrl_envs
import proxrl.learner as proxrl_learner
from proxrl.policy import Policy
from proxrl.train import load_run


def test_load_predicts_as_the_whole_learner_does_and_builds_no_learner(small, tmp_path, monkeypatch):
    run = tmp_path / "run"
    proxrl.train(small(algo="pc-ppo", run_dir=str(run)))
    cfg, model, learner, normalizer, _ = load_run(run)
    env = gym.make(cfg.env)
    whole = Policy(cfg, model, learner.params, normalizer, env.observation_space, env.action_space, seed=3)
    obs = np.stack([env.observation_space.sample() for _ in range(16)])
    env.close()

    def refused(*args, **kwargs):
        raise AssertionError("proxrl.load built a learner or a vector env")

    monkeypatch.setattr(proxrl_learner, "build_learner", refused)
    monkeypatch.setattr(proxrl_envs, "build_vec_env", refused)
    monkeypatch.setattr(proxrl_envs, "make_vec_env", refused)
    light = proxrl.load(run, seed=3)
    for deterministic in (True, False, False):
        a, _ = light.predict(obs, deterministic=deterministic)
        b, _ = whole.predict(obs, deterministic=deterministic)
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(light.predict(obs[0])[0], whole.predict(obs[0])[0])
    np.testing.assert_array_equal(light.value(obs), whole.value(obs))
