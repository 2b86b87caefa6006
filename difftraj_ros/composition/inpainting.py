"""Inpainting: the paper's Dirac-delta equality constraints ``z[node, channel] = value``.

Not an energy: the sampling loop overwrites the constrained (node, channel) entries of the scaled
batch after every reverse step (``known``: a ``loop.Known`` mask and values), and ``apply`` writes
their exact physical values into the returned trajectories. Nodes are counted in ``0..K−1`` of the model's horizon K.
"""

import math
from dataclasses import dataclass

import numpy as np

from difftraj_ros.core import layout as L
from difftraj_ros.core.validation import ConfigError, read_file_data


@dataclass(frozen=True)
class Inpainting:
    """Equality constraints ``z[node, channel] = value`` (physical units), one entry per constraint."""

    nodes: tuple
    channels: tuple
    values: tuple

    @classmethod
    def from_entries(cls, entries, horizon, source="inpainting"):
        """From ``[{"node": k, "channel": index or name, "value": v}, ...]``; errors name the entry.

        Negative nodes count from the end (−1 is the landing node).
        """
        if not isinstance(entries, list) or not entries:
            raise ConfigError(source, "expected a non-empty list of {node, channel, value} entries")
        seen = {}
        for i, entry in enumerate(entries):
            where = f"{source}[{i}]"
            if not isinstance(entry, dict) or set(entry) != {"node", "channel", "value"}:
                raise ConfigError(where, f"expected keys node, channel, value; got {entry!r}")
            node = entry["node"]
            if isinstance(node, bool) or not isinstance(node, int) or not -horizon <= node < horizon:
                raise ConfigError(where, f"node must be an integer in {-horizon}..{horizon - 1}, got {node!r}")
            try:
                channel = L.channel_index(entry["channel"])
            except (TypeError, ValueError) as exc:
                raise ConfigError(where, str(exc)) from exc
            value = entry["value"]
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ConfigError(where, f"value must be a finite number, got {value!r}")
            key = (node % horizon, channel)
            if key in seen and seen[key] != float(value):
                raise ConfigError(where, f"node {key[0]} channel {L.CHANNEL_NAMES[channel]} constrained twice "
                                         f"with different values")
            seen[key] = float(value)
        keys = sorted(seen)
        return cls(tuple(k for k, _ in keys), tuple(c for _, c in keys), tuple(seen[k] for k in keys))

    @classmethod
    def from_json(cls, path, horizon):
        return cls.from_entries(read_file_data(path), horizon, source=str(path))

    @classmethod
    def initial_state(cls, x0, horizon, node=0):
        """All 14 state channels of ``node`` (of ``horizon`` nodes) fixed to ``x0 (14,)``."""
        x0 = np.asarray(x0, dtype=float).reshape(-1)
        if x0.shape != (L.STATE_DIM,):
            raise ValueError(f"initial state must have {L.STATE_DIM} entries, got {x0.shape}")
        return cls.from_entries([{"node": node, "channel": c, "value": float(v)} for c, v in enumerate(x0)],
                                horizon)

    def merged(self, other):
        """Both sets of constraints (``other`` wins where they overlap)."""
        values = dict(zip(zip(self.nodes, self.channels), self.values))
        values.update(zip(zip(other.nodes, other.channels), other.values))
        keys = sorted(values)
        return Inpainting(tuple(k for k, _ in keys), tuple(c for _, c in keys), tuple(values[k] for k in keys))

    def known(self, pipeline):
        """The constrained entries as a ``loop.Known``: mask and scaled values ``(K, C)`` (the clean
        values at every step, as Diffuser and the paper)."""
        import torch  # here only: the constraints themselves are numpy (the one-command warm start has no torch)

        from difftraj_ros.composition.loop import Known

        nodes, channels = list(self.nodes), list(self.channels)
        center, scale = pipeline.scaler.entries(nodes, channels)
        mask = torch.zeros(pipeline.horizon, pipeline.channels, dtype=torch.bool)
        values = torch.zeros(pipeline.horizon, pipeline.channels, dtype=torch.float32)
        mask[nodes, channels] = True
        values[nodes, channels] = torch.as_tensor((np.asarray(self.values) - center) / scale, dtype=torch.float32)
        return Known(mask.to(pipeline.device), values.to(pipeline.device))

    def apply(self, z):
        """Physical trajectories ``(N, K, C)`` with the constrained entries set exactly."""
        z = np.array(z, dtype=float, copy=True)
        z[:, list(self.nodes), list(self.channels)] = self.values
        return z

    def max_error(self, z):
        """Worst ``|z[node, channel] − value|`` over the batch and the constraints."""
        z = np.asarray(z, dtype=float)
        return float(np.max(np.abs(z[:, list(self.nodes), list(self.channels)] - np.asarray(self.values))))
