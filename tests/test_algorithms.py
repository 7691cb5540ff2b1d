"""An algorithm is one file and its registration (issue 33): a plugin module registers one with its
settings class and loss; it trains from Python and the command line, and round-trips through config.json."""

from __future__ import annotations

import json
import sys

import pytest

from proxrl import PPOConfig
from proxrl.cli import main
from proxrl.config import from_dict, to_dict, validate
from proxrl.errors import ConfigError
from tests.conftest import small_config

PLUGIN = '''
from dataclasses import dataclass

import jax
import jax.numpy as jnp

from proxrl.algos import register_algorithm
from proxrl.config import OnPolicyConfig


@dataclass
class PGConfig(OnPolicyConfig):
    baseline_coef: float = 0.5


def pg_loss(model, params, batch, cfg):
    """REINFORCE with a learned baseline, one step per rollout."""
    dist = model.dist(params, batch.obs)
    logp = model.log_prob(dist, batch.actions)
    pg = -jnp.mean(jax.lax.stop_gradient(batch.advantages) * logp)
    v = model.value(params, batch.obs)
    v_loss = 0.5 * jnp.mean((v - batch.returns) ** 2)
    return pg + cfg.baseline_coef * v_loss, {"losses/policy_loss": pg, "losses/value_loss": v_loss}


register_algorithm("pg", PGConfig, pg_loss)
'''


@pytest.fixture
def plugin(tmp_path, monkeypatch):
    (tmp_path / "my_algo.py").write_text(PLUGIN)
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.delitem(sys.modules, "my_algo", raising=False)
    return "my_algo"


def test_a_plugin_algorithm_trains_and_round_trips(plugin, tmp_path):
    import proxrl

    cfg = small_config(
        imports=(plugin,),
        ppo=PPOConfig(),
        algo="pc-pg",
        algo_params={"num_steps": 128, "baseline_coef": 0.25},
        run_dir=str(tmp_path / "r"),
    )
    validate(cfg)
    assert cfg.onpolicy.baseline_coef == 0.25 and cfg.schedule == (1, 1) and cfg.batch_size == 256
    result = proxrl.train(cfg)
    assert len(result.metrics) == 2 and "proximity/entropy/distance" in result.metrics[0]
    saved = json.loads((tmp_path / "r" / "config.json").read_text())["config"]
    assert saved["algo_params"] == {"num_steps": 128, "baseline_coef": 0.25}
    assert from_dict(json.loads(json.dumps(to_dict(cfg)))) == cfg


def test_a_plugin_algorithm_from_the_command_line(plugin, tmp_path):
    code = main(
        ["train", "--import", plugin, "--env", "InvertedPendulum-v5", "--algo", "pg", "--total-steps", "256"]
        + ["--num-envs", "2", "--algo-params", "num_steps=128", "baseline_coef=1", "--no-progress"]
        + ["--no-tensorboard", "--run-dir", str(tmp_path / "run")]
    )
    assert code == 0
    saved = json.loads((tmp_path / "run" / "config.json").read_text())["config"]
    assert saved["algo"] == "pg" and saved["algo_params"] == {"num_steps": 128, "baseline_coef": 1}


def test_algorithm_names_and_settings_are_checked(plugin):
    with pytest.raises(ConfigError, match="algo='pc-pp'.*did you mean 'pc-ppo'"):
        validate(small_config(algo="pc-pp"))
    with pytest.raises(ConfigError, match=r"algo_params.*reads ppo\.\*"):
        validate(small_config(algo="ppo", algo_params={"num_steps": 8}))
    with pytest.raises(ConfigError, match="algo_params.baseline_coeff.*did you mean 'baseline_coef'"):
        validate(small_config(imports=(plugin,), ppo=PPOConfig(), algo="pg", algo_params={"baseline_coeff": 1.0}))


def test_the_examples_of_docs_extending_register_an_algorithm_and_an_env_backend():
    import re
    from pathlib import Path

    from proxrl.env_backends import env_backend
    from proxrl.registry import registry

    doc = Path(__file__).parents[1] / "docs" / "extending.md"
    blocks = re.findall(r"```python\n(.*?)```", doc.read_text(), flags=re.S)
    for marker in ("register_algorithm(", "from proxrl.env_backends import"):
        (block,) = [b for b in blocks if marker in b]
        exec(compile(block, str(doc), "exec"), {})
    assert registry("algorithm")["pg"].params.__name__ == "PGConfig"
    validate(small_config(ppo=PPOConfig(), algo="pc-pg", env_backend="gymnasium-async"))
    envs = env_backend("gymnasium-async").make("CartPole-v1", 2)
    try:
        assert envs.num_envs == 2
    finally:
        envs.close()
