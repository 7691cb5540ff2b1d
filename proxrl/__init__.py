"""proxrl: proximity-constrained reinforcement learning in JAX."""

__version__ = "0.1.0"

from proxrl._jax_setup import configure_jax  # noqa: E402  (before any JAX array exists)

configure_jax()

from proxrl.config import (  # noqa: E402
    ConfigError,
    ConstraintConfig,
    ExactConfig,
    PolicyConfig,
    PPOConfig,
    TrainConfig,
)
from proxrl.train import Result, train  # noqa: E402

__all__ = [
    "ConfigError",
    "ConstraintConfig",
    "ExactConfig",
    "PPOConfig",
    "PolicyConfig",
    "Result",
    "TrainConfig",
    "__version__",
    "train",
]
