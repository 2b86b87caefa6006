"""Model files: everything needed to sample, in one ``torch.save`` dict of plain types and tensors.

A model file holds::

    format          "difftraj_ros.model"
    format_version  1
    model           {architecture, parameterization, horizon, channels, widths, time_dim}
    diffusion_steps T of the noise schedule the model was trained with
    scaler          {center: [C floats], scale: [C floats]}  (physical units)
    state_dict      the (EMA) network weights
    training        free-form provenance (dataset, steps, losses, wall time, seed)

Files are read with ``torch.load(..., weights_only=True)``: no code is unpickled. A missing,
truncated or foreign file, or weights that do not fit the declared network, raise
``ModelFileError`` naming the file and what is wrong.
"""

from pathlib import Path

import torch

from difftraj_ros.diffusion.model import build_model
from difftraj_ros.diffusion.scaler import RobustScaler
from difftraj_ros.diffusion.schedule import NoiseSchedule

FORMAT = "difftraj_ros.model"
FORMAT_VERSION = 1
BUNDLED_MODEL = Path(__file__).resolve().parents[1] / "models" / "default.pt"
MODEL_KEYS = ("architecture", "parameterization", "horizon", "channels", "widths", "time_dim")


class ModelFileError(ValueError):
    """A model file cannot be used; the message names the file."""

    def __init__(self, path, message):
        super().__init__(f"{path}: {message}")


def model_file_dict(model_config, model, scaler, diffusion_steps, training=None):
    return {
        "format": FORMAT, "format_version": FORMAT_VERSION,
        "model": {key: model_config[key] for key in MODEL_KEYS},
        "diffusion_steps": int(diffusion_steps),
        "scaler": scaler.to_dict(),
        "state_dict": {key: value.detach().cpu() for key, value in model.state_dict().items()},
        "training": dict(training or {}),
    }


def save_model(path, model_config, model, scaler, diffusion_steps, training=None):
    """Write a model file atomically (a crash never leaves a half-written file at ``path``)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    torch.save(model_file_dict(model_config, model, scaler, diffusion_steps, training), tmp)
    tmp.replace(path)


def read_checkpoint(path):
    """``torch.load(path, weights_only=True)`` with clear errors for missing or unreadable files."""
    path = Path(path)
    if not path.is_file():
        raise ModelFileError(path, "no such file")
    try:
        data = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 — torch raises many types for corrupt files
        raise ModelFileError(path, f"not a readable torch file (truncated or corrupt?): {exc}") from exc
    if not isinstance(data, dict):
        raise ModelFileError(path, f"expected a dict, got {type(data).__name__}")
    return data


def load_model(path=None, device="cpu"):
    """``(model, scaler, schedule, info)`` from a model file (default: the bundled model).

    ``model`` is in eval mode on ``device``; ``info`` is the file dict without the weights.
    """
    path = Path(path) if path is not None else BUNDLED_MODEL
    data = read_checkpoint(path)
    if data.get("format") != FORMAT:
        raise ModelFileError(path, f"not a difftraj_ros model file (format {data.get('format')!r})")
    if data.get("format_version") != FORMAT_VERSION:
        raise ModelFileError(path, f"unsupported format_version {data.get('format_version')!r}; "
                                   f"this package reads {FORMAT_VERSION}")
    for key in ("model", "diffusion_steps", "scaler", "state_dict"):
        if key not in data:
            raise ModelFileError(path, f"missing entry {key!r}")
    try:
        config = {key: data["model"][key] for key in MODEL_KEYS}
        model = build_model(**config)
        scaler = RobustScaler.from_dict(data["scaler"])
        schedule = NoiseSchedule(data["diffusion_steps"])
    except (KeyError, TypeError, ValueError) as exc:
        raise ModelFileError(path, f"invalid model description: {exc}") from exc
    if scaler.center.shape != (config["channels"],):
        raise ModelFileError(path, f"scaler has {scaler.center.size} channels, model {config['channels']}")
    try:
        model.load_state_dict(data["state_dict"])
    except RuntimeError as exc:
        raise ModelFileError(path, f"weights do not match the declared network: {exc}") from exc
    model.to(device).eval()
    info = {key: value for key, value in data.items() if key != "state_dict"}
    return model, scaler, schedule, info
