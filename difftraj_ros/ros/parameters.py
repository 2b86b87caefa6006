"""The planner node's configuration as flat ROS parameters, and back (no ROS import).

ROS parameters are flat, typed names; the planner's configuration is nested dataclasses. A
nested field becomes a dotted name (``composition.risk.alpha``, ``scvx.trust_penalty``,
``vehicle.T_max``), exactly as a ROS parameter file nests them under ``ros__parameters``.
ROS has no null: ``glideslope_deg: 0.0`` turns the glideslope off.
"""

import dataclasses
import fnmatch
import math
from dataclasses import dataclass, field

import yaml

from difftraj_ros.composition.composed import CompositionConfig
from difftraj_ros.core.validation import ConfigError, as_int, as_scalar
from difftraj_ros.planning.config import VEHICLE_FIELDS, PlannerConfig
from difftraj_ros.scvx.solver import ScvxSettings
from difftraj_ros.vehicle.problem import Problem

MIN_SPLIT_SIZE_MIB = 1.0


def parameter(default, description, low=None, high=None):
    """A settings field with its ROS parameter metadata: ``description`` (with units) and the
    ``(low, high)`` range the descriptor advertises (None: unbounded)."""
    bounds = None if low is None else (low, high)
    return field(default=default, metadata={"description": description, "range": bounds})


@dataclass(frozen=True)
class NodeSettings:
    """What the node does around the planner; each field's metadata is its ROS parameter
    description and range (the single source of the descriptors and of ``planner --help``).

    ``unknown_risk``: a site off the map is never admissible whatever this value.
    """

    model_path: str = parameter("", "diffusion model checkpoint (.pt); '' = the bundled student (eps_student.pt), "
                                    "or the energy teacher (default.pt) with an MCMC corrector")
    replan_rate_hz: float = parameter(1.0, "plans per second while both inputs are fresh (node clock); "
                                           "0 = only on request", 0.0, 100.0)
    state_timeout_s: float = parameter(1.0, "a lander state whose stamp is older than this (node clock, s) is "
                                            "stale; 0 = never", 0.0, 1e6)
    risk_map_timeout_s: float = parameter(0.0, "same for the risk map, s; 0 = never (maps are latched)", 0.0, 1e6)
    mcap_dir: str = parameter("log/difftraj", "MCAP log files in this directory; '' = no log")
    log_candidates: bool = parameter(True, "also log every candidate (PlanCandidates, ~190 of the ~205 KiB per plan)")
    frame_id: str = parameter("map", "inertial frame (z up) expected on inputs and used on outputs")
    torch_threads: int = parameter(1, "torch intra-op threads for sampling", 1, 256)
    unknown_risk: float = parameter(1.0, "risk of unmapped terrain (off the map, OccupancyGrid -1 cells), 0..1",
                                    0.0, 1.0)
    autostart: bool = parameter(True, "configure and activate at startup; false: wait for planner/change_state "
                                      "(read only at startup)")
    log_split_size_mib: float = parameter(512.0, "start a new log file before one grows past this size, MiB "
                                                 "(0 = never; else >= 1)", 0.0, 1e7)
    log_split_duration_s: float = parameter(3600.0, "start a new log file when one spans this long, node clock s "
                                                    "(0 = never)", 0.0, 1e9)
    log_max_files: int = parameter(0, "log files of one run kept, the oldest removed (0 = all)", 0, 1000000)
    max_risk_map_cells: int = parameter(65536, "a risk map with more cells (width x height) is refused as invalid "
                                                 "input (the previous map stays in use)", 1, 100000000)
    log_plan_limit_mib: float = parameter(8.0, "MCAP log bytes per plan, MiB: a plan's input and output records "
                                               "past it are not logged, and its status says which (0 = no cap)",
                                          0.0, 1e6)
    goal_queue: int = parameter(10, "plan_landing goals accepted and unfinished at a time, the one planning "
                                    "included; one more is rejected", 1, 1000)

    def __post_init__(self):
        for name in ("replan_rate_hz", "state_timeout_s", "risk_map_timeout_s", "log_split_duration_s"):
            as_scalar(name, getattr(self, name), 0.0)
        size = as_scalar("log_split_size_mib", self.log_split_size_mib, 0.0)
        if 0.0 < size < MIN_SPLIT_SIZE_MIB:
            raise ConfigError("log_split_size_mib", f"must be 0 (never split) or >= {MIN_SPLIT_SIZE_MIB:g} MiB "
                                                    f"(a plan with its candidates takes ~0.2 MiB), got {size:g}")
        as_int("log_max_files", self.log_max_files, 0)
        as_scalar("unknown_risk", self.unknown_risk, 0.0, 1.0)
        as_int("torch_threads", self.torch_threads, 1)
        if not self.frame_id:
            raise ConfigError("frame_id", "must not be empty")

    def log_settings(self):
        """What the log depends on (a change reopens it)."""
        return self.mcap_dir, self.log_split_size_mib, self.log_split_duration_s, self.log_max_files

    def log_limits(self):
        """The keyword arguments of :class:`~difftraj_ros.ros.plan_log.PlanLog` for these settings."""
        return dict(split_bytes=int(self.log_split_size_mib * 2**20),
                    split_duration_ns=int(self.log_split_duration_s * 1e9), max_files=self.log_max_files)


NODE_FIELDS = tuple(f.name for f in dataclasses.fields(NodeSettings))
NODE_METADATA = {f.name: f.metadata for f in dataclasses.fields(NodeSettings)}


def default_parameters():
    """``{name: value}`` of every planner-node parameter with its default."""
    return {**dataclasses.asdict(NodeSettings()), **flatten_planner(PlannerConfig())}


def flatten_planner(config):
    """Flat parameters of a :class:`PlannerConfig` (vehicle fields filled from :class:`Problem`)."""
    out = {}
    for f in dataclasses.fields(config):
        value = getattr(config, f.name)
        if f.name == "glideslope_deg":
            out[f.name] = 0.0 if value is None else float(value)
        elif f.name == "vehicle":
            vehicle = {name: value.get(name, getattr(Problem, name)) for name in VEHICLE_FIELDS}
            out.update({f"vehicle.{name}": _plain(v) for name, v in vehicle.items()})
        elif f.name == "composition":
            for term in dataclasses.fields(value):
                section = getattr(value, term.name)
                out.update({f"composition.{term.name}.{k}": _plain(v) for k, v in dataclasses.asdict(section).items()})
        elif f.name == "scvx":
            out.update({f"scvx.{k}": _plain(v) for k, v in dataclasses.asdict(value).items()})
        else:
            out[f.name] = _plain(value)
    return out


def _plain(value):
    return list(value) if isinstance(value, tuple) else value


def from_parameters(params):
    """``(NodeSettings, PlannerConfig)`` from flat parameters; unknown names and bad values raise
    :class:`ConfigError` naming the parameter."""
    known = default_parameters()
    unknown = sorted(set(params) - set(known))
    if unknown:
        raise ConfigError(unknown[0], f"unknown parameter; known: {sorted(known)}")
    values = {**known, **params}
    for name, value in values.items():
        if isinstance(value, float) and not math.isfinite(value):
            raise ConfigError(name, f"must be finite, got {value}")
    node = NodeSettings(**{name: values[name] for name in NODE_FIELDS})
    top, nested = {}, {"vehicle": {}, "composition": {}, "scvx": {}}
    for name, value in values.items():
        if name in NODE_FIELDS:
            continue
        head, _, rest = name.partition(".")
        if rest:
            nested[head][rest] = value
        else:
            top[name] = value
    top["glideslope_deg"] = top["glideslope_deg"] if top["glideslope_deg"] > 0 else None
    vehicle = dict(nested["vehicle"])
    vehicle["landing_box"] = tuple(vehicle["landing_box"])
    composition = {}
    for name, value in nested["composition"].items():
        term, _, key = name.partition(".")
        composition.setdefault(term, {})[key] = value
    try:
        config = PlannerConfig(**top, vehicle=vehicle, composition=CompositionConfig.from_mapping(composition),
                               scvx=ScvxSettings(**nested["scvx"]))
    except TypeError as exc:
        raise ConfigError("parameters", str(exc)) from exc
    return node, config


def read_parameter_file(path):
    """``{node key: ros__parameters mapping}`` of a ROS parameter YAML file; ConfigError (one line) if it
    cannot be read, is malformed, or a section is not ``key: ros__parameters: {...}``."""
    try:
        with open(path) as file:
            data = yaml.safe_load(file)
    except (OSError, yaml.YAMLError) as exc:
        reason = str(exc).splitlines()[0] if isinstance(exc, OSError) else " ".join(str(exc).split())
        raise ConfigError(str(path), f"cannot read parameter file: {reason}") from exc
    if not isinstance(data, dict):
        raise ConfigError(str(path), "not a ROS parameter file: expected a mapping of node names")
    sections = {}
    for key, section in data.items():
        if not isinstance(section, dict) or not isinstance(section.get("ros__parameters"), dict):
            raise ConfigError(str(path), f"section {key!r}: expected '{key}: ros__parameters: {{...}}'")
        sections[str(key)] = section["ros__parameters"]
    return sections


def applies(key, fqn):
    """Whether parameter-file node key ``key`` (``/ns/name``, ``name``, ``/**``, ``/**/name``) names
    the node of fully qualified name ``fqn`` (``/ns/name``)."""
    if "*" in key:
        pattern = key if key.startswith("/") else "/" + key
        return fnmatch.fnmatchcase(fqn, pattern.replace("/**", "*")) or fnmatch.fnmatchcase(fqn, pattern)
    return key in (fqn, fqn.lstrip("/")) or (key == fqn.rsplit("/", 1)[-1] and fqn.count("/") == 1)


def flatten(mapping, prefix=""):
    """``{dotted name: value}`` of a nested ``ros__parameters`` mapping."""
    out = {}
    for key, value in mapping.items():
        if isinstance(value, dict):
            out.update(flatten(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out


def load_parameter_file(path, fqn="/planner"):
    """Flat parameters for node ``fqn`` from a ROS parameter file: every section that applies, in file
    order (later ones override, as rcl applies them)."""
    sections = read_parameter_file(path)
    applying = [parameters for key, parameters in sections.items() if applies(key, fqn)]
    if not applying:
        raise ConfigError(str(path), f"no section for node {fqn} (sections: {', '.join(sections)})")
    out = {}
    for parameters in applying:
        out.update(flatten(parameters))
    return out
