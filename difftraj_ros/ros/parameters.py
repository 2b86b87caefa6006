"""The planner node's configuration as flat ROS parameters, and back (no ROS import).

ROS parameters are flat, typed names; the planner's configuration is nested dataclasses. A
nested field becomes a dotted name (``composition.risk.alpha``, ``scvx.trust_penalty``,
``vehicle.T_max``), exactly as a ROS parameter file nests them under ``ros__parameters``.
ROS has no null: a setting declared with an ``off`` value (``glideslope_deg: 0.0``) is None there.
The names, descriptions and ranges are the dataclasses' declarations
(:func:`~difftraj_ros.core.validation.parameter`); ``planner --help`` (:func:`parameter_help`) and the
docs table (:func:`parameter_table`) are written from them.
"""

import dataclasses
import fnmatch
import functools
from dataclasses import dataclass

import yaml

from difftraj_ros.core.validation import ConfigError, check_declared, flat_settings, nested_settings, parameter
from difftraj_ros.planning.config import PlannerConfig, renamed

MIN_SPLIT_SIZE_MIB = 1.0


@dataclass(frozen=True)
class NodeSettings:
    """What the node does around the planner; each field is declared with its ROS parameter
    description and range (the single source of the descriptors and of ``planner --help``).

    ``unknown_risk``: a site off the map is never admissible whatever this value.
    """

    model_path: str = parameter("", "diffusion model checkpoint (.pt); '' = the bundled planner model (planner.pt), "
                                    "or the energy teacher (default.pt) with an MCMC corrector")
    replan_rate_hz: float = parameter(1.0, "plans per second while both inputs are fresh (node clock); "
                                           "0 = only on request", 0.0, 100.0, "Hz")
    state_timeout_s: float = parameter(1.0, "a lander state whose stamp is older than this (node clock) is "
                                            "stale; 0 = never", 0.0, 1e6, "s")
    risk_map_timeout_s: float = parameter(0.0, "same for the risk map; 0 = never (maps are latched)", 0.0, 1e6, "s")
    mcap_dir: str = parameter("log/difftraj", "MCAP log files in this directory; '' = no log")
    log_candidates: bool = parameter(True, "also log every candidate (PlanCandidates, ~190 of the ~205 KiB per plan)")
    frame_id: str = parameter("map", "inertial frame (z up) expected on inputs and used on outputs")
    # Each torch thread maps ~16 MB (stacks): 64 add ~1 GB to the planner's 1.3 GB; 256 ran a 4 GiB address
    # space cap out, and libgomp ends the process when it cannot start a thread.
    torch_threads: int = parameter(1, "torch intra-op threads for sampling", 1, 64)
    unknown_risk: float = parameter(1.0, "risk of unmapped terrain (off the map, OccupancyGrid -1 cells), 0..1",
                                    0.0, 1.0)
    autostart: bool = parameter(True, "configure and activate at startup; false: wait for planner/change_state "
                                      "(read only at startup)")
    log_split_size_mib: float = parameter(512.0, "start a new log file before one grows past this size "
                                                 "(0 = never; else >= 1)", 0.0, 1e7, "MiB")
    log_split_duration_s: float = parameter(3600.0, "start a new log file when one spans this long, node clock "
                                                    "(0 = never)", 0.0, 1e9, "s")
    log_max_files: int = parameter(0, "log files of one run kept, the oldest removed (0 = all)", 0, 1000000)
    max_risk_map_cells: int = parameter(65536, "a risk map with more cells (width x height) is refused as invalid "
                                                 "input (the previous map stays in use)", 1, 100000000)
    log_plan_limit_mib: float = parameter(8.0, "MCAP log bytes per plan, MiB: a plan's input and output records "
                                               "past it are not logged, and its status says which (0 = no cap)",
                                          0.0, 1e6)
    goal_queue: int = parameter(10, "plan_landing goals accepted and unfinished at a time, the one planning "
                                    "included; one more is rejected", 1, 1000)

    def __post_init__(self):
        check_declared(self)
        if 0.0 < self.log_split_size_mib < MIN_SPLIT_SIZE_MIB:
            raise ConfigError("log_split_size_mib", f"must be 0 (never split) or >= {MIN_SPLIT_SIZE_MIB:g} MiB "
                                                    f"(a plan with its candidates takes ~0.2 MiB), "
                                                    f"got {self.log_split_size_mib:g}")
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


@functools.cache
def declarations():
    """``{flat name: (Spec, default)}`` of every planner-node parameter (node settings, then the planner's)."""
    return {name: (spec, _plain(value))
            for name, (spec, value) in {**flat_settings(NodeSettings()), **flat_settings(PlannerConfig())}.items()}


def default_parameters():
    """``{name: value}`` of every planner-node parameter with its default."""
    return {**dataclasses.asdict(NodeSettings()), **flatten_planner(PlannerConfig())}


def flatten_planner(config):
    """Flat parameters of a :class:`PlannerConfig`: nested sections as dotted names, the vehicle fields it
    leaves out filled from :class:`~difftraj_ros.vehicle.problem.Problem`, None as the spec's ``off`` value."""
    return {name: _plain(value) for name, (_, value) in flat_settings(config).items()}


def _plain(value):
    return list(value) if isinstance(value, tuple) else value


def from_parameters(params):
    """``(NodeSettings, PlannerConfig)`` from flat parameters; unknown names and bad values raise
    :class:`ConfigError` naming the parameter; a deprecated planner name (``DEPRECATED_NAMES``) is read as its
    new name, with a warning."""
    params = renamed(params)
    known = default_parameters()
    unknown = sorted(set(params) - set(known))
    if unknown:
        raise ConfigError(unknown[0], f"unknown parameter; known: {sorted(known)}")
    values = {**known, **params}
    node = NodeSettings(**{name: values[name] for name in NODE_FIELDS})
    planner = nested_settings({name: value for name, value in values.items() if name not in NODE_FIELDS})
    try:
        return node, PlannerConfig.from_mapping(planner)
    except TypeError as exc:
        raise ConfigError("parameters", str(exc)) from exc


def _limits(spec, separator):
    """The range of a declared number as text (``0 … 8``), or ''."""
    if spec.range is None:
        return ""
    return separator.join(f"{end}" if isinstance(end, int) else f"{end:g}" for end in spec.range)


def parameter_help():
    """One line per planner parameter: name, default, description and range (for ``planner --help``)."""
    lines = ["parameters (-p NAME:=VALUE; all with their defaults in config/planner.yaml):"]
    for name, (spec, default) in declarations().items():
        limits = _limits(spec, ", ")
        lines.append(f"  {name} = {default!r}: {spec.text}" + (f" [{limits}]" if limits else ""))
    return "\n".join(lines)


def parameter_table():
    """The Markdown table of every planner parameter (docs/planner_node.md holds it; a test compares)."""
    rows = ["| parameter | default | description | range |", "|---|---|---|---|"]
    for name, (spec, default) in declarations().items():
        rows.append(f"| `{name}` | `{default!r}` | {spec.text} | {_limits(spec, ' … ')} |")
    return "\n".join(rows)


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
