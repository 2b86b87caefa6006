"""The planner node's ROS parameters: descriptors, validation on set, and application after it.

The three rclpy stages (rclpy ≥ Jazzy, as ``demo_nodes_py/parameters/set_parameters_callback.py``
and nav2's ``parameter_handler.hpp``):

- **on-set** (:meth:`ParameterHandler._validate`): only the names this node owns are looked at
  (``use_sim_time`` and the other names rclpy declares pass through untouched); the complete new
  configuration is built and checked (values, ranges, the model file, the model's weights, horizon
  and noise levels) with no side effect on the node; a failure refuses the change with the reason.
  The descriptors carry the declared ranges, so rclpy refuses a number outside one before.
- **post-set** (:meth:`ParameterHandler._apply`): hands the validated :class:`Configuration`
  to the node, which stages it and returns at once; its planner thread builds and warms up the
  newest one, once per burst of sets, and the next plan waits for it to be in force
  (:class:`~difftraj_ros.ros.staging.Staging`).

The startup check of the command line is :mod:`~difftraj_ros.ros.arguments` (no ROS import).
"""

import os
from dataclasses import dataclass, field

import torch
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.exceptions import ParameterException

from difftraj_ros.core.validation import ConfigError, bounded
from difftraj_ros.diffusion.checkpoint import ModelFileError, planner_model
from difftraj_ros.diffusion.pipeline import TrajectoryPipeline
from difftraj_ros.ros.parameters import (
    NodeSettings,
    declarations,
    default_parameters,
    from_parameters,
)

LOADED_MODELS = 2   # model files kept loaded (parameter sets switching between them load neither again)


def describe(name):
    """The :class:`ParameterDescriptor` of parameter ``name``: its declared description and, for a
    number, its range."""
    spec, default = declarations()[name]
    descriptor = ParameterDescriptor(name=name, description=spec.text)
    if spec.range is None or isinstance(default, (bool, list)):
        return descriptor   # arrays are checked on set, entry by entry
    if isinstance(default, int):
        descriptor.integer_range = [IntegerRange(from_value=spec.low, to_value=spec.high, step=0)]
    else:
        descriptor.floating_point_range = [FloatingPointRange(from_value=float(spec.low), to_value=float(spec.high),
                                                              step=0.0)]
    return descriptor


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


@dataclass(frozen=True)
class Configuration:
    """A validated parameter set: node settings, planner config and the model they run with."""

    settings: NodeSettings
    config: object      # planning.config.PlannerConfig
    pipeline: TrajectoryPipeline
    model_file: str = ""   # the file the pipeline came from ('' model_path: checkpoint.planner_model)
    values: dict = field(default_factory=dict, compare=False)   # the flat parameter values it was built from


def check_model(pipeline, config, where="model_path"):
    """Refuse a model with non-finite weights, one whose horizon the composition does not fit, one with
    fewer noise levels than ``steps``, or a forward-only model under an MCMC corrector (which needs
    energies): the settings that fail only with the model."""
    for name, tensor in pipeline.model.state_dict().items():
        if torch.is_floating_point(tensor) and not bool(torch.isfinite(tensor).all()):
            raise ConfigError(where, f"the model has non-finite weights ({name})")
    config.composition.risk.check_horizon(pipeline.horizon)
    most = pipeline.schedule.sampling_start + 1   # the model's noise levels a reverse process can visit
    if config.steps > most:
        raise ConfigError("steps", f"at most {most} with this model (its noise schedule), got {config.steps}")
    if pipeline.forward_only and config.composition.mcmc.kind != "none":
        raise ConfigError("composition.mcmc.kind", f"{config.composition.mcmc.kind} needs an energy model; "
                                                   f"{where} is forward-only (eps/v)")


def first_sentence(text, start=60, limit=240):
    """``text`` on one line, up to the first sentence end after ``start`` characters (at most ``limit``)."""
    text = " ".join(text.split())
    end = text.find(". ", start)
    if 0 <= end < limit:
        return text[:end + 1]
    return text if len(text) <= limit else text[:limit - 1] + "…"


class ParameterHandler:
    """Declares the planner parameters on ``node`` and validates and applies changes.

    ``current()`` returns the node's :class:`Configuration` in force (None before the first);
    ``apply(configuration, names)`` is called after a validated change of ``names``.
    ``pipeline`` (optional) is a model loaded by the caller, used while ``model_path`` is unchanged.
    """

    def __init__(self, node, current, apply, pipeline=None):
        self.node, self._current, self._apply_to_node = node, current, apply
        self._injected = pipeline
        self._models = {}   # (file, mtime, size) → TrajectoryPipeline, see _load
        self._pending = None
        self.owned = tuple(default_parameters())
        for name, value in default_parameters().items():
            try:
                node.declare_parameter(name, value, describe(name))
            except ParameterException as exc:   # an override of the wrong type or out of its range
                raise ConfigError(name, " ".join(str(exc.args[0]).split())) from exc
        node.add_on_set_parameters_callback(self._validate)
        node.add_post_set_parameters_callback(self._apply)

    def values(self, changes=()):
        """``{name: value}`` of every owned parameter, with ``changes`` (rclpy Parameters) applied."""
        values = {name: self.node.get_parameter(name).value for name in self.owned}
        values.update({p.name: p.value for p in changes if p.name in values})
        return values

    def configuration(self, values):
        """A :class:`Configuration` from flat values; raises ConfigError/ModelFileError naming the cause."""
        settings, config = from_parameters(values)
        model_file = settings.model_path or str(planner_model(config.composition.mcmc.kind != "none"))
        if self._injected is not None and settings.model_path == NodeSettings.model_path:
            pipeline = self._injected
        else:
            pipeline = self._load(model_file)
        check_model(pipeline, config)
        return Configuration(settings, config, pipeline, model_file, dict(values))

    def _load(self, model_file):
        """The model of ``model_file``, loaded once while the file is unchanged: the last
        :data:`LOADED_MODELS` stay (a set toggling the corrector switches between the bundled two)."""
        try:
            stat = os.stat(model_file)
        except OSError:
            stat = None   # from_file says why
        key = (model_file, stat and stat.st_mtime_ns, stat and stat.st_size)
        if stat is None or key not in self._models:
            try:
                self._models[key] = TrajectoryPipeline.from_file(model_file)
            except ModelFileError as exc:   # torch's own reasons run to paragraphs: keep the first sentence
                raise ConfigError("model_path", first_sentence(str(exc))) from exc
        self._models[key] = self._models.pop(key)   # the most recent last
        while len(self._models) > LOADED_MODELS:
            self._models.pop(next(iter(self._models)))
        return self._models[key]

    def _validate(self, changes):
        mine = [p for p in changes if p.name in self.owned]
        self._pending = None
        if not mine:
            return SetParametersResult(successful=True)
        if any(p.name == "autostart" for p in mine) and self._current() is not None:
            return SetParametersResult(successful=False, reason="autostart: read only at startup")
        try:
            self._pending = self.configuration(self.values(mine))
        except (ConfigError, ModelFileError, ValueError, TypeError, OSError) as exc:
            return SetParametersResult(successful=False, reason=bounded(exc))
        return SetParametersResult(successful=True)

    def _apply(self, changes):
        pending, self._pending = self._pending, None
        if pending is not None:
            self._apply_to_node(pending, [p.name for p in changes if p.name in self.owned])
