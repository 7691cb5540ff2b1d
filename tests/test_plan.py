"""Parse once (issue 33): an entry point resolves its config into a frozen Plan, and nothing downstream
validates again; env backends are registry entries with one protocol."""

from __future__ import annotations

import dataclasses
import sys

import pytest

import proxrl.config
import proxrl.envs
from proxrl import ConstraintConfig
from proxrl.cli import main
from proxrl.env_backends import env_backend
from proxrl.errors import ConfigError
from proxrl.plan import Plan, resolve
from proxrl.registry import registry
from tests.conftest import small_config

BUILTIN = ("gymnasium", "gymnasium-sync", "envpool", "jax")


@pytest.fixture
def count(monkeypatch):
    """Counts of the costly parts of validation: importing ``cfg.imports``, reading the machine's memory
    and querying Gymnasium's registry for the env id."""
    calls = {"import_modules": 0, "machine_memory": 0, "check_env_id": 0}

    def counted(module, name):
        original = getattr(module, name)

        def wrapper(*args, **kwargs):
            calls[name] += 1
            return original(*args, **kwargs)

        monkeypatch.setattr(module, name, wrapper)

    counted(proxrl.config, "import_modules")
    counted(proxrl.config, "machine_memory")
    counted(proxrl.envs, "check_env_id")
    return calls


def _cfg(**kw):
    return small_config(algo="pc-ppo", proximity=ConstraintConfig(statistic="entropy", k=0.01), **kw)


def test_validation_runs_once_in_a_python_run(count):
    import proxrl

    proxrl.train(_cfg())
    assert count == {"import_modules": 1, "machine_memory": 1, "check_env_id": 1}


def test_validation_runs_once_in_a_command_line_run(count, tmp_path):
    code = main(
        ["train", "--env", "InvertedPendulum-v5", "--algo", "pc-ppo", "--total-steps", "512", "--num-envs", "2"]
        + ["--ppo.num-steps", "128", "--ppo.num-minibatches", "4", "--ppo.num-epochs", "1", "--no-progress"]
        + ["--no-tensorboard", "--run-dir", str(tmp_path / "run")]
    )
    assert code == 0
    assert count == {"import_modules": 1, "machine_memory": 1, "check_env_id": 1}


def test_a_plan_is_frozen_and_resolved_once(count, monkeypatch):
    from proxrl import env_workers

    monkeypatch.delenv(env_workers.AUTO_ENV, raising=False)
    monkeypatch.setattr(env_workers, "_cores", lambda: 2)
    plan = resolve(_cfg(env="Hopper-v5"))
    assert isinstance(plan, Plan) and plan.backend is env_backend("gymnasium")
    assert plan.processes == plan.config.env_processes == 2  # "auto" resolved, as config.json records it
    assert resolve(plan) is plan
    with pytest.raises(dataclasses.FrozenInstanceError):
        plan.processes = 1  # type: ignore[misc]
    assert count["machine_memory"] == 1


def test_the_builtin_env_backends_are_registry_entries_with_the_protocol():
    env_backend("gymnasium")  # loads the package's modules
    assert set(BUILTIN) <= set(registry("env_backend"))
    for name in BUILTIN:
        b = env_backend(name)
        assert b.name == name and callable(b.check) and callable(b.processes) and callable(b.make)
        assert env_backend(b.host).on_device is False  # eval and proxrl.load have host envs
    assert registry("env_backend")["jax"].info["on_device"] is True
    with pytest.raises(ConfigError, match="registered env_backend.*did you mean 'envpool'"):
        resolve(_cfg(env_backend="envpol"))


def test_a_plugin_env_backend_is_one_module(monkeypatch, tmp_path):
    """A module of the user's registers a backend; --import makes it a choice of the config and the trainer."""
    source = """
from dataclasses import dataclass
from proxrl.env_backends import register, one_process
from proxrl.envs import check_env_id


@dataclass(frozen=True)
class Halved:
    name: str = "sync-plugin"
    on_device: bool = False
    host: str = "gymnasium-sync"

    def check(self, cfg):
        one_process(self, cfg)
        check_env_id(cfg.env)

    def processes(self, cfg):
        return 1, "a plugin"

    def make(self, env_id, num_envs, processes=1, env_kwargs=None):
        import gymnasium as gym
        MADE.append(env_id)
        return gym.make_vec(env_id, num_envs=num_envs, vectorization_mode="sync",
                            vector_kwargs={"autoreset_mode": gym.vector.AutoresetMode.SAME_STEP}, **(env_kwargs or {}))


MADE = []
register(Halved(), "a test backend")
"""
    (tmp_path / "my_backend.py").write_text(source)
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.delitem(sys.modules, "my_backend", raising=False)
    cfg = small_config(imports=("my_backend",), env_backend="sync-plugin")
    import proxrl

    result = proxrl.train(cfg)
    assert sys.modules["my_backend"].MADE == ["InvertedPendulum-v5"]
    assert result.config.env_backend == "sync-plugin" and len(result.metrics) == 2
    with pytest.raises(ConfigError, match="env_processes=2.*above 1 needs env_backend 'gymnasium'"):
        resolve(dataclasses.replace(cfg, env_processes=2))


def test_make_vec_env_refuses_a_device_backend():
    with pytest.raises(ConfigError, match="on the device"):
        proxrl.envs.make_vec_env("Hopper-v5", 2, "jax")


def test_env_processes_checks_name_the_backend():
    with pytest.raises(ConfigError, match="got env_backend 'envpool'"):
        resolve(_cfg(env_backend="envpool", env_processes=2))
    with pytest.raises(ConfigError, match="steps the envs on the device"):
        resolve(_cfg(env="Hopper-v5", env_backend="jax", env_processes=2))
