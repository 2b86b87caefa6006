"""Declared settings (difftraj_ros.core.validation.parameter): checked from their spec, flattened and nested."""

import dataclasses
import math
from typing import Optional

import pytest

from difftraj_ros.core.validation import (
    ENTRIES,
    SPEC,
    ConfigError,
    Spec,
    check_declared,
    entries,
    flat_settings,
    nested_settings,
    parameter,
)
from difftraj_ros.diffusion.distillation import DistillConfig
from difftraj_ros.diffusion.training import TrainConfig


class Defaults:
    mass = 2.0


@dataclasses.dataclass(frozen=True)
class Inner:
    steps: int = parameter(4, "steps", 1, 64)

    def __post_init__(self):
        check_declared(self, "inner.")


@dataclasses.dataclass(frozen=True)
class Settings:
    rate: float = parameter(1.0, "rate", 0.0, 10.0, "Hz")
    angle: Optional[float] = parameter(30.0, "angle; 0 = off", 0.0, 89.0, "deg", off=0.0)
    kind: str = parameter("a", "kind", choices=("a", "b"))
    weights: tuple = parameter((1.0, 2.0), "weights", 0.0, 5.0)
    extra: dict = entries({"mass": Spec("mass", 0.1, 10.0)}, Defaults)
    inner: Inner = dataclasses.field(default_factory=Inner)

    def __post_init__(self):
        check_declared(self)


def test_values_are_checked_and_normalised_from_the_spec():
    settings = Settings(rate=2, angle=0.0, weights=[1, 3], extra={"mass": 1})
    assert settings.rate == 2.0 and isinstance(settings.rate, float)
    assert settings.angle is None                       # the off value means None, written once
    assert settings.weights == (1.0, 3.0) and settings.extra == {"mass": 1.0}
    assert Spec("angle", 0.0, 89.0, "deg").text == "angle [deg]"
    assert Spec("kind", choices=("a", "b")).text == "kind (one of: a, b)"


@pytest.mark.parametrize("changes, match", [
    ({"rate": 10.5}, r"rate: must lie in \[0.0, 10.0\]"),
    ({"rate": math.nan}, "rate: must be finite"),
    ({"rate": "fast"}, "rate: expected a number"),
    ({"kind": "c"}, "kind: expected one of"),
    ({"weights": [1.0, 6.0]}, "weights: must lie in"),
    ({"weights": 1.0}, "weights: expected a list"),
    ({"extra": {"mass": 0.0}}, "extra.mass: must lie in"),
    ({"extra": {"volume": 1.0}}, "extra: unknown fields"),
])
def test_a_value_outside_its_spec_is_refused_by_name(changes, match):
    with pytest.raises(ConfigError, match=match):
        Settings(**changes)
    with pytest.raises(ConfigError, match=r"inner.steps: must lie in \[1, 64\]"):
        Inner(steps=65)
    with pytest.raises(ConfigError, match="inner.steps: expected an integer"):
        Inner(steps=4.0)


def test_flat_settings_name_nested_sections_and_fill_entries_from_their_defaults():
    flat = flat_settings(Settings(angle=None))
    assert {name: value for name, (_, value) in flat.items()} == {
        "rate": 1.0, "angle": 0.0, "kind": "a", "weights": (1.0, 2.0), "extra.mass": 2.0, "inner.steps": 4}
    nested = nested_settings({name: value for name, (_, value) in flat.items()})
    assert nested["extra"] == {"mass": 2.0} and nested["inner"] == {"steps": 4}
    assert Settings(**{**nested, "inner": Inner(**nested["inner"])}) == Settings(angle=None, extra={"mass": 2.0})


@pytest.mark.parametrize("cls", [TrainConfig, DistillConfig])
def test_the_training_configs_declare_every_field_and_range_every_number(cls):
    for f in dataclasses.fields(cls):
        assert SPEC in f.metadata or ENTRIES in f.metadata, f.name
        spec = f.metadata[SPEC]
        assert spec.description, f.name
        if isinstance(f.default, str):
            assert f.default in spec.choices, f.name
        elif not isinstance(f.default, bool):
            assert spec.range is not None, f.name
            cls(**{f.name: f.default})   # the default lies in it
