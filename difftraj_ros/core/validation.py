"""Loading validated dataclasses from ``config/*.yaml`` files and plain dicts, and the one set of
value validators (``as_int``, ``as_choice``, ``as_scalar``, ``as_vector``, ``as_range``) every config
dataclass calls in ``__post_init__``, so a bad value is refused when it is read."""

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import yaml


class ConfigError(ValueError):
    """A configuration or input value is invalid; ``field`` names the offending key."""

    def __init__(self, field, message):
        self.field = field
        super().__init__(f"{field}: {message}")


def read_file_data(path):
    """The value in a YAML or JSON file (by suffix); errors name the file and position."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ConfigError(str(path), f"cannot read file ({exc.strerror})") from exc
    try:
        return json.loads(text) if path.suffix == ".json" else yaml.safe_load(text)
    except json.JSONDecodeError as exc:
        raise ConfigError(str(path), f"malformed JSON at line {exc.lineno} column {exc.colno}: {exc.msg}") from exc
    except yaml.YAMLError as exc:
        raise ConfigError(str(path), f"malformed YAML: {exc}") from exc


def read_mapping(path):
    """Read a YAML or JSON file that holds one mapping (an empty file is an empty mapping)."""
    data = read_file_data(path)
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(str(path), f"expected a mapping at the top level, got {type(data).__name__}")
    return data


def from_mapping(cls, data, required=()):
    """Build dataclass ``cls`` from a mapping, rejecting unknown and missing keys by name."""
    names = {f.name for f in dataclasses.fields(cls)}
    for key in data:
        if key not in names:
            raise ConfigError(key, f"unknown key for {cls.__name__}; known keys: {sorted(names)}")
    for key in required:
        if key not in data:
            raise ConfigError(key, "missing required key")
    return cls(**data)


def load_yaml(cls, path):
    """Dataclass ``cls`` from a YAML/JSON file (missing keys take the dataclass defaults)."""
    return from_mapping(cls, read_mapping(path))


def as_vector(field, value, size, allow_none=False):
    """A finite float vector of length ``size`` (tuple), or None if allowed."""
    if value is None:
        if allow_none:
            return None
        raise ConfigError(field, "must not be null")
    try:
        array = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise ConfigError(field, f"expected {size} numbers, got {value!r}") from exc
    if array.size != size:
        raise ConfigError(field, f"expected {size} numbers, got {array.size}")
    if not np.all(np.isfinite(array)):
        raise ConfigError(field, f"must be finite, got {array.tolist()}")
    return tuple(float(v) for v in array)


def as_scalar(field, value, low=-math.inf, high=math.inf, low_open=False, high_open=False):
    """A finite float within ``[low, high]`` (ends optionally open)."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise ConfigError(field, f"expected a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise ConfigError(field, f"must be finite, got {value}")
    if value < low or (low_open and value == low) or value > high or (high_open and value == high):
        lo, hi = ("(" if low_open else "["), (")" if high_open else "]")
        raise ConfigError(field, f"must lie in {lo}{low}, {high}{hi}, got {value}")
    return value


def as_range(field, value, low=-math.inf, high=math.inf):
    """A ``(lo, hi)`` pair with ``low <= lo <= hi <= high``."""
    lo, hi = as_vector(field, value, 2)
    if lo > hi:
        raise ConfigError(field, f"range lower end {lo} exceeds upper end {hi}")
    if lo < low or hi > high:
        raise ConfigError(field, f"range must lie within [{low}, {high}], got [{lo}, {hi}]")
    return lo, hi


def as_int(field, value, low=None, high=None):
    """An integer (numpy integers accepted; bool and float refused) within ``[low, high]``."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ConfigError(field, f"expected an integer, got {value!r}")
    value = int(value)
    if (low is not None and value < low) or (high is not None and value > high):
        bounds = f"[{'-inf' if low is None else low}, {'inf' if high is None else high}]"
        raise ConfigError(field, f"must lie in {bounds}, got {value}")
    return value


def as_choice(field, value, choices):
    """``value`` if it is one of ``choices``."""
    if value not in choices:
        raise ConfigError(field, f"expected one of {tuple(choices)}, got {value!r}")
    return value
