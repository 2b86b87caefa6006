"""Model files: everything needed to sample, in one ``torch.save`` dict of plain types and tensors.

A model file holds::

    format          "difftraj_ros.model"
    format_version  2 (version 1 files, written before conditioning, still load: no condition)
    model           {architecture, parameterization, horizon, channels, widths, time_dim,
                     condition_dim}   (condition_dim: 0 unconditioned, else D + 2, conditioning.py)
    diffusion_steps T of the noise schedule the model was trained with
    scaler          {center, scale: [C] or [K][C] floats, unit: [C] floats}  (physical units, scaler.py)
    condition       {names: [D], center: [D floats], scale: [D floats]}, or None (unconditioned)
    state_dict      the (EMA) network weights
    training        free-form provenance (dataset, steps, losses, wall time, seed)

Files are read with ``torch.load(..., weights_only=True)``: no code is unpickled. A missing,
truncated or foreign file, weights that do not fit the declared network or are not finite,
raise ``ModelFileError`` naming the file and what is wrong.
"""

from pathlib import Path

import torch

from difftraj_ros.diffusion.conditioning import FLAGS, ConditionScaler
from difftraj_ros.diffusion.model import build_model
from difftraj_ros.diffusion.scaler import RobustScaler
from difftraj_ros.diffusion.schedule import NoiseSchedule

FORMAT = "difftraj_ros.model"
FORMAT_VERSION = 2
READABLE_VERSIONS = (1, 2)
BUNDLED_MODEL = Path(__file__).resolve().parents[1] / "models" / "default.pt"
BUNDLED_STUDENT = BUNDLED_MODEL.with_name("eps_student.pt")   # forward-only, distilled from BUNDLED_MODEL
# forward-only, trained on free-site optimizer data with the planner's vehicle (config/train_planner.yaml)
BUNDLED_PLANNER = BUNDLED_MODEL.with_name("planner.pt")


def default_model(needs_energy):
    """The bundled model a sampling path uses when given none: the energy teacher where energy values
    are needed (mixture weights, MALA/HMC, energy ranking, the negative-energy figure), else the
    distilled student (forward only, 2x faster; per channel no worse than the teacher against held-out
    optimizer data, docs/sampling.md)."""
    return BUNDLED_MODEL if needs_energy else BUNDLED_STUDENT


def planner_model(needs_energy):
    """The bundled model the planner node samples when given none: the energy teacher where an MCMC
    corrector needs energies, else the planner's model (trained on free-site diverts, their in-flight
    tails and nearby fixed sites with the planner's vehicle: ``difftraj dataset --free-site``)."""
    return BUNDLED_MODEL if needs_energy else BUNDLED_PLANNER


MODEL_KEYS = ("architecture", "parameterization", "horizon", "channels", "widths", "time_dim")
OPTIONAL_MODEL_KEYS = {"condition_dim": 0, "basis": None}   # absent in older files


class ModelFileError(ValueError):
    """A model file cannot be used; the message names the file."""

    def __init__(self, path, message):
        super().__init__(f"{path}: {message}")


def model_file_dict(model_config, model, scaler, diffusion_steps, training=None, condition_scaler=None):
    model_entry = {key: model_config[key] for key in MODEL_KEYS}
    model_entry["condition_dim"] = int(model_config.get("condition_dim", 0))
    model_entry["basis"] = model_config.get("basis")
    return {
        "format": FORMAT, "format_version": FORMAT_VERSION,
        "model": model_entry,
        "diffusion_steps": int(diffusion_steps),
        "scaler": scaler.to_dict(),
        "condition": condition_scaler.to_dict() if condition_scaler is not None else None,
        "state_dict": {key: value.detach().cpu() for key, value in model.state_dict().items()},
        "training": dict(training or {}),
    }


def save_model(path, model_config, model, scaler, diffusion_steps, training=None, condition_scaler=None):
    """Write a model file atomically (a crash never leaves a half-written file at ``path``)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    torch.save(model_file_dict(model_config, model, scaler, diffusion_steps, training, condition_scaler), tmp)
    tmp.replace(path)


def read_checkpoint(path):
    """``torch.load(path, weights_only=True)`` with clear errors for missing or unreadable files."""
    path = Path(path)
    if not path.exists():
        raise ModelFileError(path, "no such file")
    if path.is_dir():
        raise ModelFileError(path, "is a directory, not a model file (.pt)")
    if not path.is_file():
        raise ModelFileError(path, "not a regular file (a device or a pipe), not a model file (.pt)")
    try:
        data = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 — torch raises many types for corrupt files
        raise ModelFileError(path, f"not a readable torch file (truncated or corrupt?): {exc}") from exc
    if not isinstance(data, dict):
        raise ModelFileError(path, f"expected a dict, got {type(data).__name__}")
    return data


def load_model(path=None, device="cpu"):
    """``(model, scaler, schedule, info)`` from a model file (default: the bundled model).

    ``model`` is in eval mode on ``device``; ``info`` is the file dict without the weights;
    ``info["condition"]`` is the condition scaler's dict, or None for an unconditioned model.
    """
    path = Path(path) if path is not None else BUNDLED_MODEL
    data = read_checkpoint(path)
    if data.get("format") != FORMAT:
        raise ModelFileError(path, f"not a difftraj_ros model file (format {data.get('format')!r})")
    if data.get("format_version") not in READABLE_VERSIONS:
        raise ModelFileError(path, f"unsupported format_version {data.get('format_version')!r}; "
                                   f"this package reads {READABLE_VERSIONS}")
    for key in ("model", "diffusion_steps", "scaler", "state_dict"):
        if key not in data:
            raise ModelFileError(path, f"missing entry {key!r}")
    try:
        config = {key: data["model"][key] for key in MODEL_KEYS}
        config.update({key: data["model"].get(key, default) for key, default in OPTIONAL_MODEL_KEYS.items()})
        model = build_model(**config, diffusion_steps=data["diffusion_steps"])
        scaler = RobustScaler.from_dict(data["scaler"])
        schedule = NoiseSchedule(data["diffusion_steps"])
        condition = data.get("condition")
        condition_scaler = ConditionScaler.from_dict(condition) if condition is not None else None
    except (KeyError, TypeError, ValueError) as exc:
        raise ModelFileError(path, f"invalid model description: {exc}") from exc
    if scaler.center.shape not in ((config["channels"],), (config["horizon"], config["channels"])):
        raise ModelFileError(path, f"scaler of shape {scaler.center.shape} does not fit the model's "
                                   f"{config['horizon']} nodes x {config['channels']} channels")
    expected = condition_scaler.center.size + FLAGS if condition_scaler is not None else 0
    if config["condition_dim"] != expected:
        raise ModelFileError(path, f"condition_dim {config['condition_dim']} does not fit the condition scaler "
                                   f"(expected {expected})")
    bad = [key for key, value in data["state_dict"].items()
           if torch.is_tensor(value) and value.is_floating_point() and not bool(torch.isfinite(value).all())]
    if bad:
        raise ModelFileError(path, f"non-finite weights in {', '.join(bad[:3])}" + (" ..." if len(bad) > 3 else ""))
    try:
        model.load_state_dict(data["state_dict"])
    except RuntimeError as exc:
        raise ModelFileError(path, f"weights do not match the declared network: {exc}") from exc
    model.to(device).eval()
    info = {key: value for key, value in data.items() if key != "state_dict"}
    return model, scaler, schedule, info
