"""Bad input gets a clear proxrl error: malformed environments, non-finite values, random configs."""

import math

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from proxrl import ConfigError, ConstraintConfig, PPOConfig, TrainConfig, train
from proxrl.config import validate
from proxrl.envs import EnvError
from proxrl.train import ModelError


class _Base(gym.Env):
    """A 3-d observation, 1-d action toy env; subclasses break one rule."""

    observation_space = gym.spaces.Box(-np.inf, np.inf, (3,), np.float32)
    action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return np.zeros(3, np.float32), {}

    def step(self, action):
        self.t += 1
        return np.full(3, 0.1 * self.t, np.float32), 1.0, False, self.t >= 50, {}


class NaNObsLater(_Base):
    def step(self, action):
        obs, r, term, trunc, info = super().step(action)
        return (obs * np.nan if self.t == 30 else obs), r, term, trunc, info


class NaNReward(_Base):
    def step(self, action):
        obs, r, term, trunc, info = super().step(action)
        return obs, (math.inf if self.t == 5 else r), term, trunc, info


class WrongShape(_Base):
    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return np.zeros(5, np.float32), {}


class OldStepAPI(_Base):
    def step(self, action):
        obs, r, term, trunc, info = super().step(action)
        return obs, r, term or trunc, info


class Unbounded(_Base):
    action_space = gym.spaces.Box(-np.inf, np.inf, (1,), np.float32)


ENVS = {c.__name__: c for c in (NaNObsLater, NaNReward, WrongShape, OldStepAPI, Unbounded, _Base)}
for name, cls in ENVS.items():
    if f"proxrl-test/{name}-v0" not in gym.registry:
        gym.register(f"proxrl-test/{name}-v0", entry_point=cls, disable_env_checker=True)


def _cfg(env, **kw):
    base = dict(
        env=f"proxrl-test/{env}-v0",
        algo="ppo",
        total_steps=256,
        num_envs=2,
        ppo=PPOConfig(num_steps=64, num_minibatches=2, num_epochs=1),
        progress=False,
        tensorboard=False,
    )
    return TrainConfig(**(base | kw))


def test_nan_observation_is_reported_as_the_environments_with_env_and_step():
    with pytest.raises(EnvError, match=r"non-finite observation \(env 0, global step 60\)"):
        train(_cfg("NaNObsLater"))


def test_infinite_reward_is_reported_as_the_environments():
    with pytest.raises(EnvError, match=r"non-finite reward inf \(env 0, global step 10\)"):
        train(_cfg("NaNReward", ppo=PPOConfig(num_steps=64, num_minibatches=2, num_epochs=1)))


@pytest.mark.parametrize(
    "env, error, fragment",
    [
        ("WrongShape", EnvError, r"observations of shape \(5,\), but its observation space declares \(3,\)"),
        ("OldStepAPI", EnvError, "step returned 4 values"),
        ("Unbounded", ConfigError, "unbounded action space"),
    ],
)
def test_malformed_environment_gives_a_clear_error_at_construction(env, error, fragment):
    with pytest.raises(error, match=fragment):
        train(_cfg(env))


def test_non_finite_model_stops_with_the_iteration_or_is_skipped_and_counted():
    huge = PPOConfig(
        num_steps=64, num_minibatches=2, num_epochs=1, learning_rate=1e38, optimizer="sgd", max_grad_norm=1e30
    )
    with pytest.raises(ModelError, match="non-finite loss or gradient at iteration 1"):
        train(_cfg("_Base", ppo=huge, total_steps=512))
    skipped = train(_cfg("_Base", ppo=huge, total_steps=512, nonfinite="skip"))
    assert any(m["losses/nonfinite"] > 0 for m in skipped.metrics)


_FIELDS = st.fixed_dictionaries(
    {
        "num_envs": st.integers(-2, 9),
        "total_steps": st.integers(-10, 5000),
        "seed": st.integers(-5, 2**32),
        "learning_rate": st.floats(allow_nan=True, allow_infinity=True),
        "num_steps": st.integers(-3, 300),
        "num_minibatches": st.integers(-1, 70),
        "gamma": st.floats(-1, 2),
        "clip_coef": st.floats(allow_nan=True),
        "k": st.floats(allow_nan=True, allow_infinity=True),
        "decay": st.floats(-1, 2),
        "statistic": st.sampled_from(["entropy", "mean_action", "entropi", "distribution", "value", ""]),
        "distance": st.sampled_from(["squared", "kl", "absolut", "huber", "inverse_huber"]),
        "anchor": st.sampled_from(["ema", "previous", "ema_statistic", "emma"]),
        "env_processes": st.integers(-1, 12),
        "env": st.sampled_from(["Hopper-v5", "Pendulum-v1"]),
    }
)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(_FIELDS)
def test_any_config_either_validates_or_raises_a_config_error(v):
    cfg = TrainConfig(
        env=v["env"],
        algo="pc-ppo",
        num_envs=v["num_envs"],
        env_processes=v["env_processes"],
        total_steps=v["total_steps"],
        seed=v["seed"],
        ppo=PPOConfig(
            learning_rate=v["learning_rate"],
            num_steps=v["num_steps"],
            num_minibatches=v["num_minibatches"],
            gamma=v["gamma"],
            clip_coef=v["clip_coef"],
        ),
        proximity=ConstraintConfig(
            statistic=v["statistic"], distance=v["distance"], anchor=v["anchor"], k=v["k"], decay=v["decay"]
        ),
    )
    try:
        validate(cfg)
    except ConfigError as e:
        msg = str(e)
        assert msg.startswith(f"{e.field}=") and "\n" not in msg
