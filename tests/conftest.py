import os

# One env process per training run in the suite: `make test` already runs one pytest-xdist worker per core, the
# case for which `proxrl sweep` and `proxrl reproduce` set the same variable for their runs. With "auto" every
# run started its own env worker process (spawn, imports, a second process per core): about 18% of the wall time
# of test_train, test_resume and test_first_hour on a 2-core machine. Tests of the worker processes set
# env_processes themselves or clear this variable (tests/test_env_workers.py); it reaches subprocesses too.
os.environ.setdefault("PROXRL_AUTO_ENV_PROCESSES", "1")

import jax  # noqa: E402
import pytest  # noqa: E402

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
