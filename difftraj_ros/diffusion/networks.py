"""U-Net backbones ``f(x, t)`` over a ``(B, K, C)`` trajectory batch (K nodes, C = 17 channels).

Both map a robust-scaled trajectory batch and integer diffusion steps ``t`` of shape ``(B,)`` to
an output of the same shape ``(B, K, C)``; ``model.TrajectoryDiffusion`` turns it into an energy or
an ε-prediction. Every nonlinearity is smooth (Mish / SiLU), so the energy has a smooth gradient.

- ``TemporalUNet1d``: Conv1d over the K nodes with the C channels as features (as Diffuser /
  Diffusion Policy), kernel 5, GroupNorm, Mish, two stride-2 levels (20 → 10 → 5 nodes).
  With ``condition_dim > 0`` it is conditioned as Diffusion Policy's ConditionalUnet1D: an MLP
  embeds the condition input ``(B, condition_dim)`` (``conditioning.condition_input``), it is
  concatenated with the time embedding, and every residual block predicts a per-channel FiLM
  scale γ and shift β from it: ``h = γ ⊙ conv1(x) + β`` (γ = 1 + a linear output, so a zero
  layer is the identity). Without a condition (``cond=None``) a conditioned network sees the
  all-zero input of the unconditional model.
- ``TrajectoryMLP``: the planner's forward-only network, a residual MLP on the flattened ``K · C``
  trajectory: ``h = W_in x``, then per block ``h += W_2 Mish(γ ⊙ LN(W_1 h) + β)`` with ``(γ − 1, β)`` a
  linear map of the time (and condition) embedding, then ``W_out LN(h)``. With no convolutions it is a
  few matrix products: 16 samples in about a millisecond on one CPU thread (docs/sampling.md).
- ``UNet2d``: the paper's Table 4 U-Net on the K × C array as a one-channel image: 3 × 3 convs,
  layer norm (GroupNorm with one group), SiLU (Swish), max-pool down, transposed conv up, skip
  concatenation, widths 32-64-128-256. The array is zero-padded to a multiple of 8 for the three
  poolings and cropped back.
"""

import functools
import math

import torch
from torch import nn
from torch.nn import functional as F


class SinusoidalEmbedding(nn.Module):
    """``t`` of shape ``(B,)`` → ``(B, dim)`` features ``[sin(t ω_i), cos(t ω_i)]``."""

    def __init__(self, dim):
        super().__init__()
        self.dim = dim

    def forward(self, t):
        half = self.dim // 2
        t = t if t.is_floating_point() else t.float()
        freqs = torch.exp(-math.log(10000.0) * torch.arange(half, device=t.device, dtype=t.dtype) / max(half - 1, 1))
        angles = t[:, None] * freqs[None, :]
        return torch.cat([angles.sin(), angles.cos()], dim=-1)


def time_mlp(embed_dim, hidden):
    return nn.Sequential(SinusoidalEmbedding(embed_dim), nn.Linear(embed_dim, hidden), nn.Mish(),
                         nn.Linear(hidden, hidden))


def embedding(network, x, t, cond):
    """The ``(B, E)`` embedding of steps ``t (B,)`` and, for a conditioned ``network`` (``condition_dim`` > 0),
    its condition input ``cond (B, condition_dim)`` concatenated (None: the all-zero unconditional input)."""
    emb = network.time(t.to(x.dtype))
    if network.condition_dim:
        if cond is None:
            cond = torch.zeros(x.shape[0], network.condition_dim, dtype=x.dtype, device=x.device)
        return torch.cat([emb, network.condition(cond.to(x.dtype))], dim=1)
    if cond is not None:
        raise ValueError("this network is unconditioned; it takes no condition")
    return emb


def _groups(channels):
    return 8 if channels % 8 == 0 else 1


class ResidualBlock1d(nn.Module):
    """Two conv → GroupNorm → Mish layers with the embedding in between: added (shift only) or,
    with ``film``, as a per-channel scale and shift."""

    def __init__(self, c_in, c_out, time_dim, kernel=5, film=False):
        super().__init__()
        self.film = film
        pad = kernel // 2
        self.conv1 = nn.Sequential(nn.Conv1d(c_in, c_out, kernel, padding=pad), nn.GroupNorm(_groups(c_out), c_out),
                                   nn.Mish())
        self.conv2 = nn.Sequential(nn.Conv1d(c_out, c_out, kernel, padding=pad), nn.GroupNorm(_groups(c_out), c_out),
                                   nn.Mish())
        self.time = nn.Sequential(nn.Mish(), nn.Linear(time_dim, 2 * c_out if film else c_out))
        self.skip = nn.Conv1d(c_in, c_out, 1) if c_in != c_out else nn.Identity()

    def forward(self, x, emb):
        if self.film:
            scale, shift = self.time(emb)[:, :, None].chunk(2, dim=1)
            h = (1 + scale) * self.conv1(x) + shift
        else:
            h = self.conv1(x) + self.time(emb)[:, :, None]
        return self.conv2(h) + self.skip(x)


class TemporalUNet1d(nn.Module):
    """Conv1d U-Net over nodes; ``widths`` per level, one stride-2 step between levels;
    ``condition_dim`` > 0 adds FiLM conditioning (module docstring)."""

    def __init__(self, horizon=20, channels=17, widths=(32, 64, 128), time_dim=64, condition_dim=0):
        super().__init__()
        levels = len(widths) - 1
        if horizon % (2 ** levels):
            raise ValueError(f"horizon {horizon} must be divisible by 2^{levels} for {len(widths)} widths")
        self.time = time_mlp(time_dim, time_dim)
        self.condition_dim = int(condition_dim)
        film = self.condition_dim > 0
        if film:
            self.condition = nn.Sequential(nn.Linear(self.condition_dim, 4 * time_dim), nn.Mish(),
                                           nn.Linear(4 * time_dim, time_dim))
        emb_dim = 2 * time_dim if film else time_dim
        block = functools.partial(ResidualBlock1d, time_dim=emb_dim, film=film)
        self.down = nn.ModuleList()
        c_prev = channels
        for i, width in enumerate(widths):
            last = i == len(widths) - 1
            self.down.append(nn.ModuleList([
                block(c_prev, width), block(width, width),
                nn.Identity() if last else nn.Conv1d(width, width, 3, stride=2, padding=1)]))
            c_prev = width
        self.mid = nn.ModuleList([block(c_prev, c_prev), block(c_prev, c_prev)])
        self.up = nn.ModuleList()
        for width in reversed(widths[:-1]):
            self.up.append(nn.ModuleList([
                nn.ConvTranspose1d(c_prev, c_prev, 4, stride=2, padding=1),
                block(c_prev + width, width), block(width, width)]))
            c_prev = width
        self.out = nn.Sequential(nn.Conv1d(c_prev, c_prev, 5, padding=2), nn.GroupNorm(_groups(c_prev), c_prev),
                                 nn.Mish(), nn.Conv1d(c_prev, channels, 1))

    def forward(self, x, t, cond=None):
        """``x (B, K, C)``, ``t (B,)``, ``cond (B, condition_dim)`` or None → ``(B, K, C)``."""
        emb = embedding(self, x, t, cond)
        h = x.transpose(1, 2)
        skips = []
        for block1, block2, downsample in self.down:
            h = block2(block1(h, emb), emb)
            skips.append(h)
            h = downsample(h)
        skips.pop()
        for block in self.mid:
            h = block(h, emb)
        for upsample, block1, block2 in self.up:
            h = upsample(h)
            h = block2(block1(torch.cat([h, skips.pop()], dim=1), emb), emb)
        return self.out(h).transpose(1, 2)


class ConvBlock2d(nn.Module):
    """Table 4 conv block: two 3 × 3 conv → layer norm → Swish, time embedding added after the first."""

    def __init__(self, c_in, c_out, time_dim):
        super().__init__()
        self.conv1 = nn.Sequential(nn.Conv2d(c_in, c_out, 3, padding=1), nn.GroupNorm(1, c_out), nn.SiLU())
        self.conv2 = nn.Sequential(nn.Conv2d(c_out, c_out, 3, padding=1), nn.GroupNorm(1, c_out), nn.SiLU())
        self.time = nn.Sequential(nn.SiLU(), nn.Linear(time_dim, c_out))

    def forward(self, x, emb):
        return self.conv2(self.conv1(x) + self.time(emb)[:, :, None, None])


class UNet2d(nn.Module):
    """The paper's conv2d U-Net (Table 4) on the K × C array as a one-channel image."""

    def __init__(self, horizon=20, channels=17, widths=(32, 64, 128, 256), time_dim=128):
        super().__init__()
        multiple = 2 ** (len(widths) - 1)
        self.shape = (horizon, channels)
        self.padded = (-(-horizon // multiple) * multiple, -(-channels // multiple) * multiple)
        self.time = time_mlp(time_dim, time_dim)
        self.stem = nn.Conv2d(1, widths[0], 3, padding=1)
        self.down = nn.ModuleList()
        c_prev = widths[0]
        for width in widths:
            self.down.append(ConvBlock2d(c_prev, width, time_dim))
            c_prev = width
        self.up = nn.ModuleList()
        for width in reversed(widths[:-1]):
            self.up.append(nn.ModuleList([nn.ConvTranspose2d(c_prev, width, 2, stride=2),
                                          ConvBlock2d(2 * width, width, time_dim)]))
            c_prev = width
        self.out = nn.Conv2d(c_prev, 1, 3, padding=1)

    def forward(self, x, t, cond=None):
        if cond is not None:
            raise ValueError("the unet2d network is unconditioned; it takes no condition")
        emb = self.time(t.to(x.dtype))
        k, c = self.shape
        h = F.pad(x[:, None], (0, self.padded[1] - c, 0, self.padded[0] - k))
        h = self.stem(h)
        skips = []
        for i, block in enumerate(self.down):
            if i:
                h = F.max_pool2d(h, 2)
            h = block(h, emb)
            skips.append(h)
        skips.pop()
        for upsample, block in self.up:
            h = block(torch.cat([upsample(h), skips.pop()], dim=1), emb)
        return self.out(h)[:, 0, :k, :c]


class FiLMBlock(nn.Module):
    """``h + W_2 Mish((1 + γ) ⊙ LN(W_1 h) + β)``, ``(γ, β)`` from the embedding ``(B, emb_dim)``."""

    def __init__(self, width, emb_dim):
        super().__init__()
        self.inner = nn.Linear(width, width)
        self.norm = nn.LayerNorm(width)
        self.film = nn.Linear(emb_dim, 2 * width)
        self.outer = nn.Linear(width, width)

    def forward(self, h, emb):
        scale, shift = self.film(emb).chunk(2, dim=1)
        return h + self.outer(F.mish((1 + scale) * self.norm(self.inner(h)) + shift))


class TrajectoryMLP(nn.Module):
    """Residual MLP on the flattened trajectory (module docstring): ``len(widths)`` blocks of width
    ``widths[0]``; ``condition_dim`` > 0 adds the condition to the embedding as in ``TemporalUNet1d``."""

    def __init__(self, horizon=20, channels=17, widths=(384, 384, 384), time_dim=64, condition_dim=0):
        super().__init__()
        if len(set(widths)) != 1:
            raise ValueError(f"the mlp network has one width for all blocks, got {tuple(widths)}")
        width, self.shape = int(widths[0]), (horizon, channels)
        self.time = time_mlp(time_dim, time_dim)
        self.condition_dim = int(condition_dim)
        if self.condition_dim:
            self.condition = nn.Sequential(nn.Linear(self.condition_dim, 4 * time_dim), nn.Mish(),
                                           nn.Linear(4 * time_dim, time_dim))
        emb_dim = 2 * time_dim if self.condition_dim else time_dim
        self.inner = nn.Linear(horizon * channels, width)
        self.blocks = nn.ModuleList([FiLMBlock(width, emb_dim) for _ in widths])
        self.out = nn.Sequential(nn.LayerNorm(width), nn.Linear(width, horizon * channels))

    def forward(self, x, t, cond=None):
        """``x (B, K, C)``, ``t (B,)``, ``cond (B, condition_dim)`` or None → ``(B, K, C)``."""
        emb = embedding(self, x, t, cond)
        h = self.inner(x.reshape(x.shape[0], -1))
        for block in self.blocks:
            h = block(h, emb)
        return self.out(h).reshape(x.shape[0], *self.shape)


ARCHITECTURES = {"unet1d": TemporalUNet1d, "unet2d": UNet2d, "mlp": TrajectoryMLP}


def build_network(architecture, horizon, channels, widths=None, time_dim=None, condition_dim=0):
    """Network by name (``"unet1d"``, ``"unet2d"`` or ``"mlp"``); ``None`` options take the class defaults.
    ``condition_dim`` > 0 (FiLM conditioning) is available for ``unet1d`` and ``mlp``."""
    if architecture not in ARCHITECTURES:
        raise ValueError(f"unknown architecture {architecture!r}; expected one of {sorted(ARCHITECTURES)}")
    options = {"horizon": horizon, "channels": channels}
    if condition_dim:
        if architecture == "unet2d":
            raise ValueError("conditioning needs the unet1d or mlp network, not 'unet2d'")
        options["condition_dim"] = int(condition_dim)
    if widths is not None:
        options["widths"] = tuple(widths)
    if time_dim is not None:
        options["time_dim"] = time_dim
    return ARCHITECTURES[architecture](**options)
