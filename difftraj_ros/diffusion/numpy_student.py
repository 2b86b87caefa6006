"""A forward-only ε/v model without torch: its weights in a ``.npz``, its network in numpy, and few-step DDIM.

``difftraj solve --warm-start diffusion`` is one short process: torch's import alone (~1.4 s here)
costs more than the cold solve it is meant to shorten (~0.6 s). A forward-only model (``eps`` or
``v``, the distilled student) needs no autograd, so its :class:`~networks.TemporalUNet1d` is
written out here in numpy (float32, as torch on the CPU; channels last, so each convolution tap
is one matrix product) and read from a ``.npz`` that
:func:`export` writes from a model file (``difftraj export-numpy``). Layers, as ``networks.py``::

    conv1d(x)_o,l = b_o + Σ_{c,j} w_{o,c,j} x_{c, s·l + j − p}            (zero padding p, stride s)
    conv_transpose1d(x)_o,m = b_o + Σ_{c,l,j: s·l + j − p = m} w_{c,o,j} x_{c,l}
    group_norm(x) = γ (x − μ_g) / √(var_g + 1e-5) + β                    (per sample and group g)
    mish(x) = x tanh(softplus(x)),   emb(t) = [sin(t ω_i), cos(t ω_i)],   ω_i = 10000^(−i / (half − 1))
    residual block:  h = (1 + γ(e)) ⊙ conv1(x) + β(e)  (FiLM; or h = conv1(x) + β(e)),  out = conv2(h) + skip(x)

``v``: ``ε = σ_t x + √ᾱ_t v_θ`` (``model.py``). :meth:`NumpyStudent.sample` is the package's DDIM
(η = 0) over ``timesteps.log_snr_timesteps`` with the known entries overwritten after every step
(``composition/loop.py``), so with the same ``x_T`` it gives the torch path's samples
(``test/diffusion/test_numpy_student.py``: network and samples equal to 1e-5).

File: ``format`` "difftraj_ros.numpy_model" 1, ``meta`` (a JSON string: the model file's ``model``,
``diffusion_steps``, ``scaler`` and ``condition`` entries), ``alpha_bar`` (T,) float64, and every
network weight under its ``state_dict`` name (float32).
"""

import json
import math
import re
from pathlib import Path

import numpy as np

from difftraj_ros.diffusion.conditioning import ConditionScaler
from difftraj_ros.diffusion.scaler import RobustScaler
from difftraj_ros.diffusion.timesteps import MIN_SAMPLING_ALPHA_BAR, log_snr_timesteps

FORMAT = "difftraj_ros.numpy_model"
FORMAT_VERSION = 1
BUNDLED_NUMPY_STUDENT = Path(__file__).resolve().parents[1] / "models" / "eps_student.npz"
GROUP_NORM_EPS = 1e-5
TRANSPOSED = re.compile(r"network\.up\.\d+\.0\.weight")   # the ConvTranspose1d weights of TemporalUNet1d


def export(model_path, out_path):
    """Write the ``.npz`` of a forward-only model file (torch needed here only). Returns ``out_path``."""
    from difftraj_ros.diffusion.checkpoint import read_checkpoint
    from difftraj_ros.diffusion.pipeline import TrajectoryPipeline

    pipeline = TrajectoryPipeline.from_file(model_path, device="cpu")   # validates the file
    if not pipeline.forward_only or pipeline.info["model"]["architecture"] != "unet1d":
        raise ValueError(f"{model_path}: only a forward-only (eps or v) unet1d model can be exported to numpy")
    data = read_checkpoint(model_path)
    meta = {key: data.get(key) for key in ("model", "diffusion_steps", "scaler", "condition")}
    weights = {key: value.numpy().astype(np.float32) for key, value in data["state_dict"].items()}
    out_path = Path(out_path)
    with open(out_path, "wb") as handle:
        np.savez(handle, format=FORMAT, format_version=FORMAT_VERSION, meta=json.dumps(meta),
                 alpha_bar=pipeline.schedule.alpha_bar.numpy(), **weights)
    return out_path


def _linear(x, w, b):
    return x @ w.T + b


def _mish(x):
    """``x tanh(softplus(x))`` as ``x n(n + 2) / (n(n + 2) + 2)``, ``n = eˣ`` (one exp; x clipped at 20 for it)."""
    n = np.exp(np.minimum(x, 20.0))
    n = n * (n + 2.0)
    return x * (n / (n + 2.0))


def _pad(x, padding):
    """Zero padding of the node axis of channels-last ``x (B, L, C)``."""
    if not padding:
        return x
    out = np.zeros((x.shape[0], x.shape[1] + 2 * padding, x.shape[2]), dtype=x.dtype)
    out[:, padding:-padding] = x
    return out


def _conv1d(x, w, b, stride=1, padding=0):
    """Channels-last ``x (B, L, C)`` and ``w (k·C, O)`` (torch's ``(O, C, k)`` as :func:`_taps`) →
    ``(B, L', O)``: the k shifted views side by side, one matrix product."""
    k = w.shape[0] // x.shape[2]
    xp = _pad(x, padding)
    length = (xp.shape[1] - k) // stride + 1
    span = stride * (length - 1) + 1
    columns = np.concatenate([xp[:, j:j + span:stride] for j in range(k)], axis=2) if k > 1 else xp[:, :span:stride]
    return columns @ w + b


def _taps(w):
    """torch's conv weight ``(O, C, k)`` as ``(k·C, O)``, tap-major (what :func:`_conv1d` multiplies)."""
    out_channels, channels, k = w.shape
    return np.ascontiguousarray(w.transpose(2, 1, 0).reshape(k * channels, out_channels))


def _conv_transpose1d(x, w, b, stride, padding):
    """Channels-last ``x (B, L, C)``, torch's ``w (C, O, k)`` → ``(B, (L − 1) s − 2p + k, O)``."""
    batch, length, _ = x.shape
    _, out_channels, k = w.shape
    full = np.zeros((batch, (length - 1) * stride + k, out_channels), dtype=x.dtype)
    for j in range(k):
        full[:, j:j + stride * length:stride] += x @ w[:, :, j]
    return full[:, padding:full.shape[1] - padding] + b


def _group_norm(x, groups, gamma, beta):
    """GroupNorm of channels-last ``x (B, L, C)``: statistics per sample over the nodes and the group's channels."""
    batch, length, channels = x.shape
    g = x.reshape(batch, length, groups, channels // groups)
    mean = g.mean(axis=(1, 3), keepdims=True)
    centered = g - mean
    var = (centered * centered).mean(axis=(1, 3), keepdims=True)
    return (centered / np.sqrt(var + GROUP_NORM_EPS)).reshape(batch, length, channels) * gamma + beta


def _groups(channels):
    return 8 if channels % 8 == 0 else 1


class NumpyStudent:
    """A forward-only ``unet1d`` model from a ``.npz`` (:func:`export`): ``eps``, its scalers, ``sample``."""

    def __init__(self, weights, meta, alpha_bar):
        model = meta["model"]
        self.parameterization = model["parameterization"]
        if model["architecture"] != "unet1d" or self.parameterization not in ("eps", "v"):
            raise ValueError("a numpy model is a forward-only (eps or v) unet1d")
        # conv weights (O, C, k) as (k·C, O) once; the transposed convs' (C, O, k) stay as they are
        self.w = {name: _taps(w) if w.ndim == 3 and not TRANSPOSED.fullmatch(name) else w
                  for name, w in weights.items()}
        self.widths = tuple(model["widths"])
        self.time_dim = int(model["time_dim"])
        self.condition_dim = int(model.get("condition_dim", 0))
        self.horizon, self.channels = int(model["horizon"]), int(model["channels"])
        self.scaler = RobustScaler.from_dict(meta["scaler"])
        condition = meta.get("condition")
        self.condition_scaler = ConditionScaler.from_dict(condition) if condition is not None else None
        self.alpha_bar = np.asarray(alpha_bar, dtype=np.float64)
        self.sampling_start = int(np.nonzero(self.alpha_bar >= MIN_SAMPLING_ALPHA_BAR)[0].max())

    @classmethod
    def from_file(cls, path=None):
        """Load a ``.npz`` (default: the bundled student's); a foreign or broken file raises ValueError."""
        path = Path(path) if path is not None else BUNDLED_NUMPY_STUDENT
        try:
            with np.load(path, allow_pickle=False) as data:
                if str(data["format"]) != FORMAT or int(data["format_version"]) != FORMAT_VERSION:
                    raise ValueError(f"not a {FORMAT} {FORMAT_VERSION} file")
                meta = json.loads(str(data["meta"]))
                alpha_bar = data["alpha_bar"]
                weights = {key: data[key] for key in data.files if key.startswith("network.")}
        except (OSError, KeyError, ValueError) as exc:
            raise ValueError(f"{path}: cannot load the numpy model: {exc}") from exc
        if not all(np.all(np.isfinite(w)) for w in weights.values()):
            raise ValueError(f"{path}: non-finite weights")
        return cls(weights, meta, alpha_bar)

    # --- the network ------------------------------------------------------------------------

    def _p(self, name):
        return self.w["network." + name]

    def _block(self, prefix, x, emb):
        conv1 = _conv1d(x, self._p(f"{prefix}.conv1.0.weight"), self._p(f"{prefix}.conv1.0.bias"), padding=2)
        c_out = conv1.shape[2]
        conv1 = _mish(_group_norm(conv1, _groups(c_out), self._p(f"{prefix}.conv1.1.weight"),
                                  self._p(f"{prefix}.conv1.1.bias")))
        t = _linear(_mish(emb), self._p(f"{prefix}.time.1.weight"), self._p(f"{prefix}.time.1.bias"))[:, None, :]
        h = (1.0 + t[:, :, :c_out]) * conv1 + t[:, :, c_out:] if self.condition_dim else conv1 + t
        h = _conv1d(h, self._p(f"{prefix}.conv2.0.weight"), self._p(f"{prefix}.conv2.0.bias"), padding=2)
        h = _mish(_group_norm(h, _groups(c_out), self._p(f"{prefix}.conv2.1.weight"),
                              self._p(f"{prefix}.conv2.1.bias")))
        skip_name = f"network.{prefix}.skip.weight"
        skip = _conv1d(x, self.w[skip_name], self._p(f"{prefix}.skip.bias")) if skip_name in self.w else x
        return h + skip

    def network(self, x, t, cond=None):
        """``f_θ(x, t | c)``: ``x (B, K, C)`` float32, ``t`` an int step, ``cond (B, condition_dim)`` or None."""
        batch = x.shape[0]
        half = self.time_dim // 2
        freqs = np.exp(-math.log(10000.0) * np.arange(half, dtype=np.float32) / max(half - 1, 1))
        angles = np.full((batch, 1), float(t), dtype=np.float32) * freqs[None, :]
        emb = np.concatenate([np.sin(angles), np.cos(angles)], axis=1)
        emb = _linear(_mish(_linear(emb, self._p("time.1.weight"), self._p("time.1.bias"))),
                      self._p("time.3.weight"), self._p("time.3.bias"))
        if self.condition_dim:
            cond = np.zeros((batch, self.condition_dim), np.float32) if cond is None else cond.astype(np.float32)
            c = _linear(_mish(_linear(cond, self._p("condition.0.weight"), self._p("condition.0.bias"))),
                        self._p("condition.2.weight"), self._p("condition.2.bias"))
            emb = np.concatenate([emb, c], axis=1)
        h = x   # channels last throughout: (B, K, C)
        skips = []
        for level in range(len(self.widths)):
            h = self._block(f"down.{level}.1", self._block(f"down.{level}.0", h, emb), emb)
            skips.append(h)
            if level < len(self.widths) - 1:
                h = _conv1d(h, self._p(f"down.{level}.2.weight"), self._p(f"down.{level}.2.bias"), stride=2, padding=1)
        skips.pop()
        for i in range(2):
            h = self._block(f"mid.{i}", h, emb)
        for level in range(len(self.widths) - 1):
            h = _conv_transpose1d(h, self._p(f"up.{level}.0.weight"), self._p(f"up.{level}.0.bias"), 2, 1)
            h = np.concatenate([h, skips.pop()], axis=2)
            h = self._block(f"up.{level}.2", self._block(f"up.{level}.1", h, emb), emb)
        h = _conv1d(h, self._p("out.0.weight"), self._p("out.0.bias"), padding=2)
        h = _mish(_group_norm(h, _groups(h.shape[2]), self._p("out.1.weight"), self._p("out.1.bias")))
        return _conv1d(h, self._p("out.3.weight"), self._p("out.3.bias"))

    def eps(self, x, t, cond=None):
        """ε-prediction for scaled ``x (B, K, C)`` at int step ``t`` (v: ``σ_t x + √ᾱ_t v_θ``)."""
        out = self.network(x, t, cond)
        if self.parameterization == "eps":
            return out
        abar = np.float32(self.alpha_bar[int(t)])
        return np.sqrt(1.0 - abar) * x + np.sqrt(abar) * out

    # --- conditioning and sampling ----------------------------------------------------------

    def condition_input(self, condition, count):
        """``(count, D + 2)`` network input of a physical condition ``(D,)`` with the site shown
        (``conditioning.condition_input``); None for an unconditioned model."""
        if self.condition_scaler is None:
            return None
        scaled = self.condition_scaler.transform(np.asarray(condition, dtype=float))
        row = np.concatenate([scaled, [1.0, 1.0]]).astype(np.float32)
        return np.broadcast_to(row, (count, row.size)).copy()

    def sample(self, count, steps, known=None, condition=None, noise=None, seed=0):
        """``(count, K, C)`` physical DDIM (η = 0) samples in ``steps`` network evaluations.

        ``known``: ``(nodes, channels, values)`` entries fixed in physical units (inpainting, set in the
        scaled iterate after every step and exactly in the result); ``condition (D,)`` physical;
        ``noise (count, K, C)``: ``x_T`` (default: ``numpy.random.default_rng(seed)``).
        """
        shape = (count, self.horizon, self.channels)
        x = (np.random.default_rng(seed).standard_normal(shape) if noise is None else np.asarray(noise))
        x = x.astype(np.float32)
        cond = self.condition_input(condition, count) if condition is not None else None
        mask = np.zeros((self.horizon, self.channels), dtype=bool)
        values = np.zeros((self.horizon, self.channels), dtype=np.float32)
        if known is not None:
            nodes, channels, physical = (np.asarray(a) for a in known)
            center, scale = self.scaler.entries(nodes, channels)
            mask[nodes, channels] = True
            values[nodes, channels] = (physical - center) / scale
        timesteps = log_snr_timesteps(self.alpha_bar, self.sampling_start, steps)
        x = np.where(mask, values, x)
        for t, p in zip(timesteps, timesteps[1:] + [-1]):
            abar_t = float(self.alpha_bar[t])
            abar_p = 1.0 if p < 0 else float(self.alpha_bar[p])
            eps = self.eps(x, t, cond)
            x0 = (x - math.sqrt(1.0 - abar_t) * eps) / math.sqrt(abar_t)
            x = (math.sqrt(abar_p) * x0 + math.sqrt(1.0 - abar_p) * eps).astype(np.float32)
            x = np.where(mask, values, x)
        z = self.scaler.inverse_transform(x.astype(np.float64))
        if known is not None:
            z[:, nodes, channels] = physical
        return z
