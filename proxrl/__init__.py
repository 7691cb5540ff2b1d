"""proxrl: proximity-constrained reinforcement learning in JAX."""

__version__ = "0.1.0"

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
