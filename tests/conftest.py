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


def pytest_collection_modifyitems(config, items):
    """Tests marked ``slow`` (over about 10 s each) run first, in their usual order, then the rest.

    ``make test`` runs the suite on every CPU with pytest-xdist (``-n logical``, at most 4 workers). A long
    test started near the end would leave the other workers idle while it finishes, so the long ones are
    handed out first and the many short ones fill the gaps. The tests that start Ray instances share one
    xdist group, so they never run at the same time (two Ray instances on a 2-core machine starve each
    other's health checks); ``--dist loadgroup`` honours the group, and without xdist the marker does nothing.
    """
    items.sort(key=lambda item: item.get_closest_marker("slow") is None)  # stable: order kept within each part
