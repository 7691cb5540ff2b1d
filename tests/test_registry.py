"""The one registry mechanism (proxrl.registry): parameters parsed once, errors naming the field."""

from dataclasses import dataclass

import pytest

from proxrl.errors import ConfigError
from proxrl.registry import KINDS, Registry, registry


@dataclass(frozen=True)
class _Params:
    decay: float = 0.99
    steps: int = 3


def _fresh() -> Registry:
    reg = Registry("anchor")

    @reg.register("slow", params=_Params, tracks_params=True)
    def slow(decay: float, steps: int):
        """A test anchor."""
        return (decay, steps)

    return reg


def test_build_converts_lossless_values_and_keeps_defaults():
    reg = _fresh()
    assert reg.build("slow") == (0.99, 3)
    assert reg.build("slow", decay=1, steps=4.0) == (1.0, 4)
    assert reg.build("slow", {"steps": 7}) == (0.99, 7)
    assert reg["slow"].info == {"tracks_params": True}
    assert reg["slow"].defaults() == {"decay": 0.99, "steps": 3}
    assert reg["slow"].doc == "A test anchor."


@pytest.mark.parametrize(
    ("values", "field", "words"),
    [
        ({"decay": "a"}, "anchor slow.decay", "must be a number"),
        ({"step": 1}, "anchor slow.step", "did you mean 'steps'"),
        ({"steps": 2.5}, "anchor slow.steps", "must be an integer"),
        ({"steps": True}, "anchor slow.steps", "must be an integer"),
    ],
)
def test_bad_parameters_name_the_field(values, field, words):
    with pytest.raises(ConfigError) as e:
        _fresh().build("slow", **values)
    assert e.value.field == field and words in str(e.value)


def test_unknown_name_lists_the_registered_ones():
    with pytest.raises(ConfigError, match=r"proximity.anchor='slw'.*registered anchor: slow.*did you mean 'slow'"):
        _fresh().lookup("slw", "proximity.anchor")


def test_one_registry_per_kind():
    assert {registry(k).kind for k in KINDS} == set(KINDS)
    assert registry("anchor") is registry("anchor")
    with pytest.raises(ValueError, match="unknown extension kind"):
        registry("optimizer")
