"""A validated parameter set of the planner node, and the models it loads (no ROS import).

:class:`Configurations` turns the node's flat parameter values into a :class:`Configuration` (node settings,
planner config, model), checked as a whole with :func:`check_model`: the ROS parameter handler
(:mod:`parameter_handler`) calls it at configure and on every set, and ``difftraj mcap replan``
(:mod:`log_replan`) checks a logged configuration's model the same way.
"""

import os
from dataclasses import dataclass, field

import torch

from difftraj_ros.core.validation import ConfigError
from difftraj_ros.diffusion.checkpoint import ModelFileError, planner_model
from difftraj_ros.diffusion.pipeline import TrajectoryPipeline
from difftraj_ros.ros.parameters import NodeSettings, from_parameters

LOADED_MODELS = 2   # model files kept loaded (parameter sets switching between them load neither again)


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


class Configurations:
    """Builds :class:`Configuration` s from flat parameter values. ``pipeline`` (optional) is a model loaded
    by the caller, used while ``model_path`` is unchanged ('': tests share one loaded model); model files are
    loaded once while unchanged, the last :data:`LOADED_MODELS` kept."""

    def __init__(self, pipeline=None):
        self._injected = pipeline
        self._models = {}   # (file, mtime, size) → TrajectoryPipeline, see _load

    def build(self, values):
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
