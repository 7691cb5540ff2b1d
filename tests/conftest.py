import jax
import pytest

from proxrl import PPOConfig, TrainConfig

jax.config.update("jax_cpu_enable_async_dispatch", False)


def small_config(**changes) -> TrainConfig:
    """A tiny, fast run on InvertedPendulum-v5 (2 iterations of 2 x 128 steps)."""
    base = dict(
        env="InvertedPendulum-v5",
        algo="ppo",
        total_steps=512,
        num_envs=2,
        ppo=PPOConfig(num_steps=128, num_minibatches=4, num_epochs=2),
        progress=False,
        tensorboard=False,
    )
    base.update(changes)
    return TrainConfig(**base)


@pytest.fixture
def small():
    return small_config
