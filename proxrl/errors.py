"""proxrl's own error types: the base class the command line turns into one line, and the configuration
error every part of proxrl raises (a leaf module: it imports nothing of proxrl)."""

from __future__ import annotations

import difflib
from typing import Any

__all__ = ["ConfigError", "ProxrlError", "StopNow", "closest"]


class ProxrlError(Exception):
    """Base of the errors proxrl raises about its input (config, checkpoints, environments, the model).

    Their messages say what is wrong and what to do; ``proxrl`` prints them as one line,
    ``proxrl: error: <message>``, with exit status 2 (``--debug`` or ``PROXRL_DEBUG=1``: the traceback)."""


class ConfigError(ProxrlError, ValueError):
    """A configuration value is invalid. The message names the field, the value and what is allowed."""

    def __init__(self, field_name: str, value: Any, allowed: str) -> None:
        self.field = field_name
        self.value = value
        self.allowed = allowed
        super().__init__(f"{field_name}={value!r} is invalid: {allowed}")


def closest(name: str, options: list[str] | tuple[str, ...]) -> str:
    """Return ' (did you mean X?)' for the closest option to ``name``, or ''."""
    match = difflib.get_close_matches(name, list(options), n=1, cutoff=0.5)
    return f" (did you mean {match[0]!r}?)" if match else ""


class StopNow(KeyboardInterrupt):
    """A second SIGINT/SIGTERM: the run stopped at once, without finishing its iteration; the last
    checkpoint on disk is kept (and nothing after it was written). A ``KeyboardInterrupt``, raised by
    :class:`proxrl.loop.StopOnSignal` (and importable from :mod:`proxrl.loop`); it lives in this leaf
    module so that the command line can catch it without importing the training loop (and JAX)."""
