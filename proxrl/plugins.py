"""User code on the command line: ``--import mymodule``, ``--env mymodule:MyEnv-v0`` and ``--env-kwargs k=v``.

A module named by ``--import`` (or listed in ``TrainConfig.imports``) is imported before the config is
validated, so it can register Gymnasium envs (``gymnasium.register``), proximity statistics
(``proxrl.proximity.statistics.register``) or distances. The names are saved with the run, so
``proxrl resume``, ``proxrl eval`` and :func:`proxrl.load` import them again.
"""

from __future__ import annotations

import importlib
import json
import sys
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Annotated, Any

import tyro

from proxrl.errors import ConfigError

__all__ = [
    "NETWORKS",
    "EnvKwargs",
    "Imports",
    "env_module",
    "import_modules",
    "import_problem",
    "parse_env_kwargs",
    "register_network",
]


def parse_env_kwargs(pairs: Iterable[str]) -> dict[str, Any]:
    """``["size=5", "name=x", "hard=true"]`` -> ``{"size": 5, "name": "x", "hard": True}``.

    Each value is read as JSON when it parses (numbers, true/false, null, lists) and kept as a string
    otherwise."""
    out: dict[str, Any] = {}
    for pair in pairs:
        key, sep, text = pair.partition("=")
        if not sep or not key.isidentifier():
            raise ConfigError("env_kwargs", pair, "each item must be KEY=VALUE with KEY a Python identifier")
        try:
            out[key] = json.loads(text)
        except ValueError as e:
            if text.lstrip()[:1] in ("[", "{", '"'):  # meant as JSON (a list, a dict, a quoted string): refuse
                raise ConfigError(
                    "env_kwargs", pair, f"the value of {key} is not valid JSON ({e}); quote a string as {key}='\"...\"'"
                ) from None
            out[key] = text
    return out


def _kwargs_to_str(d: dict[str, Any]) -> list[str]:
    return [f"{k}={v if isinstance(v, str) else json.dumps(v)}" for k, v in d.items()]


EnvKwargs = Annotated[
    dict[str, Any],
    tyro.constructors.PrimitiveConstructorSpec(
        nargs="*",
        metavar="KEY=VALUE",
        instance_from_str=lambda args: parse_env_kwargs(args),
        is_instance=lambda x: isinstance(x, dict),
        str_from_instance=_kwargs_to_str,
    ),
]
"""A ``dict`` that the command line reads as ``--env-kwargs KEY=VALUE [KEY=VALUE ...]``."""

Imports = Annotated[tuple[str, ...], tyro.conf.arg(name="import", metavar="MODULE"), tyro.conf.UseAppendAction]
"""Module names that the command line reads as a repeatable ``--import MODULE``."""


def env_module(env_id: str) -> str | None:
    """The module of a module-qualified Gymnasium id (``"mymodule:MyEnv-v0"`` -> ``"mymodule"``), else None."""
    module, sep, _ = env_id.partition(":")
    return module if sep else None


def import_modules(names: Iterable[str], field: str = "imports") -> None:
    """Import each module (the current directory is on the path, as for ``python -m``).

    Raises :class:`proxrl.config.ConfigError` naming the module when it cannot be imported."""
    for name in names:
        problem = import_problem(name)
        if problem is not None:
            raise ConfigError(field, name, f"must be an importable Python module; it {problem}")


def import_problem(name: str) -> str | None:
    """Import the module ``name``; None when that worked, else why not: ``"could not be imported
    (ModuleNotFoundError: ...)"`` or ``"raised ValueError while being imported: ..."``. The current
    directory is on the path, as for ``python -m``."""
    cwd = str(Path.cwd())
    if cwd not in sys.path and "" not in sys.path:
        sys.path.insert(0, cwd)
    try:
        importlib.import_module(name)
    except ImportError as e:
        return f"could not be imported ({type(e).__name__}: {e})"
    except Exception as e:  # noqa: BLE001 - the user's module failed while importing
        return f"raised {type(e).__name__} while being imported: {e}"
    return None


NetworkFactory = Callable[[Any, Any, Any], Any]
"""``factory(policy_config, observation_space, action_space) -> proxrl.nets.ActorCritic``."""

NETWORKS: dict[str, NetworkFactory] = {}
"""Registered networks: name -> factory(policy_config, observation_space, action_space) -> ActorCritic."""


def register_network(name: str) -> Callable[[NetworkFactory], NetworkFactory]:
    """Decorator: register ``factory(policy_config, observation_space, action_space) -> ActorCritic`` as
    ``PolicyConfig.network = name`` (``"mlp"``, the built-in networks, cannot be replaced)."""
    if not isinstance(name, str) or not name or name == "mlp":
        raise ValueError(f"network name {name!r} is invalid: a non-empty string other than 'mlp'")

    def deco(factory: NetworkFactory) -> NetworkFactory:
        NETWORKS[name] = factory
        return factory

    return deco
