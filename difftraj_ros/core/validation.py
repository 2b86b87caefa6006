"""Loading validated dataclasses from ``config/*.yaml`` files and plain dicts, and the one set of
value validators (``as_int``, ``as_choice``, ``as_scalar``, ``as_vector``, ``as_range``) every config
dataclass calls in ``__post_init__``, so a bad value is refused when it is read."""

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import yaml

QUOTE_LIMIT = 120    # characters of an input value an error quotes (issue 34: a 1 MB frame_id came back whole)
TEXT_LIMIT = 2000    # characters of any status, result or log text built from inputs


def bounded(text, limit=TEXT_LIMIT):
    """``text`` cut to ``limit`` characters, the full length said after the cut."""
    text = str(text)
    return text if len(text) <= limit else f"{text[:limit]}… ({len(text)} characters)"


def quoted(value, limit=QUOTE_LIMIT):
    """``repr(value)`` for an error message, cut to ``limit`` characters (:func:`bounded`)."""
    return bounded(repr(value), limit)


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
        raise ConfigError(field, f"expected {size} numbers, got {quoted(value)}") from exc
    if array.size != size:
        raise ConfigError(field, f"expected {size} numbers, got {array.size}")
    if not np.all(np.isfinite(array)):
        raise ConfigError(field, f"must be finite, got {array.tolist()}")
    return tuple(float(v) for v in array)


def as_scalar(field, value, low=-math.inf, high=math.inf, low_open=False, high_open=False):
    """A finite float within ``[low, high]`` (ends optionally open)."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise ConfigError(field, f"expected a number, got {quoted(value)}")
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
        raise ConfigError(field, f"expected an integer, got {quoted(value)}")
    value = int(value)
    if (low is not None and value < low) or (high is not None and value > high):
        bounds = f"[{'-inf' if low is None else low}, {'inf' if high is None else high}]"
        raise ConfigError(field, f"must lie in {bounds}, got {value}")
    return value


def as_choice(field, value, choices):
    """``value`` if it is one of ``choices``."""
    if value not in choices:
        raise ConfigError(field, f"expected one of {tuple(choices)}, got {quoted(value)}")
    return value


# --- declared settings: each field of a settings dataclass written once, with what it is ------------

SPEC = "spec"        # the field metadata key of a declared setting (its Spec)
ENTRIES = "entries"  # the field metadata key of a mapping of declared settings: (specs, defaults)


@dataclasses.dataclass(frozen=True)
class Spec:
    """What a declared setting is, besides its default.

    ``description``: one line; ``low``/``high``: the closed range of a number, or of each number of a
    tuple (None: that end is open-ended); ``unit`` (shown after the description); ``choices`` of a
    string; ``off``: the value that means None (off), where there is no null (a ROS parameter, or
    a config file: ``glideslope_deg: 0`` is no glideslope).
    """

    description: str
    low: object = None
    high: object = None
    unit: str = ""
    choices: tuple = ()
    off: object = None

    @property
    def range(self):
        """``(low, high)``, or None when the setting is not a bounded number."""
        return None if self.low is None and self.high is None else (self.low, self.high)

    @property
    def text(self):
        """The description with the unit and the choices."""
        unit = f" [{self.unit}]" if self.unit else ""
        choices = f" (one of: {', '.join(self.choices)})" if self.choices else ""
        return f"{self.description}{unit}{choices}"

    def check(self, name, value, default):
        """``value`` as the type of ``default`` (a float default makes it a float, a tuple default a
        tuple of its first entry's type, an empty one a tuple of ints), refused with a :class:`ConfigError`
        outside this spec."""
        if self.off is not None and (value is None or (isinstance(value, (int, float)) and value == self.off)):
            return None
        if isinstance(default, bool):
            if not isinstance(value, (bool, np.bool_)):
                raise ConfigError(name, f"expected true or false, got {quoted(value)}")
            return bool(value)
        if isinstance(default, tuple):
            if isinstance(value, (str, bytes, dict)) or not hasattr(value, "__iter__"):
                raise ConfigError(name, f"expected a list, got {quoted(value)}")
            return tuple(self.check(name, entry, default[0] if default else 0) for entry in value)
        if isinstance(default, int):
            return as_int(name, value, self.low, self.high)
        if isinstance(default, float):
            low = -math.inf if self.low is None else self.low
            return as_scalar(name, value, low, math.inf if self.high is None else self.high)
        if isinstance(default, str):
            if not isinstance(value, str):
                raise ConfigError(name, f"expected a string, got {quoted(value)}")
            return as_choice(name, value, self.choices) if self.choices else value
        return value


def parameter(default, description, low=None, high=None, unit="", choices=(), off=None):
    """A dataclass field declared with its :class:`Spec`: the one place a setting is written.

    ``__post_init__`` calls :func:`check_declared`; the ROS descriptors, the flat parameters
    (:func:`flat_settings`) and the documentation tables are generated from the spec.
    """
    spec = Spec(description, low, high, unit, tuple(choices), off)
    return dataclasses.field(default=default, metadata={SPEC: spec})


def entries(specs, defaults):
    """A dict field holding some of the settings ``specs`` (``{name: Spec}``), the missing ones
    taking their default from the attributes of ``defaults`` (a class): e.g. the vehicle fields of a
    :class:`~difftraj_ros.vehicle.problem.Problem` a planner configures."""
    return dataclasses.field(default_factory=dict, metadata={ENTRIES: (specs, defaults)})


def check_declared(instance, prefix=""):
    """Check every declared field of dataclass ``instance`` against its spec, in place (numbers of a
    float field become floats, lists of a tuple field tuples); errors name ``prefix + field``."""
    for f in dataclasses.fields(instance):
        value = getattr(instance, f.name)
        if SPEC in f.metadata:
            object.__setattr__(instance, f.name, f.metadata[SPEC].check(prefix + f.name, value, f.default))
        elif ENTRIES in f.metadata:
            specs, defaults = f.metadata[ENTRIES]
            if not isinstance(value, dict):
                raise ConfigError(prefix + f.name, f"expected a mapping, got {quoted(value)}")
            unknown = sorted(set(value) - set(specs))
            if unknown:
                raise ConfigError(prefix + f.name, f"unknown fields {unknown}; expected some of {tuple(specs)}")
            checked = {name: specs[name].check(f"{prefix}{f.name}.{name}", entry, getattr(defaults, name))
                       for name, entry in value.items()}
            object.__setattr__(instance, f.name, checked)


def flat_settings(config, prefix=""):
    """``{dotted name: (Spec, value)}`` of every declared setting of dataclass ``config``, nested
    sections (fields holding a dataclass) as ``section.name``; a None value is its spec's ``off``."""
    out = {}
    for f in dataclasses.fields(config):
        value, name = getattr(config, f.name), prefix + f.name
        if SPEC in f.metadata:
            spec = f.metadata[SPEC]
            out[name] = (spec, spec.off if value is None else value)
        elif ENTRIES in f.metadata:
            specs, defaults = f.metadata[ENTRIES]
            out.update({f"{name}.{key}": (spec, value.get(key, getattr(defaults, key))) for key, spec in specs.items()})
        elif dataclasses.is_dataclass(value):
            out.update(flat_settings(value, name + "."))
    return out


def nested_settings(flat):
    """The nested mapping of dotted settings ``flat`` (``{"scvx.tol_step": v}`` → ``{"scvx": {"tol_step": v}}``)."""
    out = {}
    for name, value in flat.items():
        *sections, key = name.split(".")
        target = out
        for section in sections:
            target = target.setdefault(section, {})
        target[key] = value
    return out
