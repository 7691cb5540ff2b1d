"""The configuration error every part of proxrl raises (a leaf module: it imports nothing of proxrl)."""

from __future__ import annotations

import difflib
from typing import Any

__all__ = ["ConfigError", "closest"]


class ConfigError(ValueError):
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
