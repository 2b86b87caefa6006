"""Robust scaling (as ``sklearn.preprocessing.RobustScaler``): ``(x − median) / IQR``.

Fit on the training trajectories ``(N, K, C)``, either

- **per channel** (pooled over nodes): ``center`` and ``scale`` of shape ``(C,)``; or
- **per node** (``per_node=True``): shape ``(K, C)``, each node-channel entry with its own median
  and IQR, floored at ``NODE_FLOOR`` times the channel's pooled IQR. Near touchdown the spread of
  many entries (r_z, v, q, ω at nodes K−3 … K−2) is 1–10 % of the channel's: scaled per channel,
  the network would have to place them to a hundredth of its unit; per node they are O(1) like
  every other entry. Entries pinned in the data (zero spread) get the floor and scale to 0.

``unit`` is always the per-channel pooled IQR ``(C,)``: the unit in which the evaluation reports
errors, whatever the scaling. A channel whose pooled IQR vanishes (e.g. ω_z, which no thrust can
change) gets unit and scale 1, as in sklearn. Scaled data is not bounded to [−1, 1] and is never clipped.
"""

import numpy as np

MIN_SCALE = 1e-8
NODE_FLOOR = 1e-3


def _iqr(data, axis):
    q25, median, q75 = np.percentile(data, [25.0, 50.0, 75.0], axis=axis)
    return median, q75 - q25


class RobustScaler:
    """``center`` and ``scale`` are float64 arrays of shape ``(C,)`` or ``(K, C)``; ``unit`` ``(C,)``."""

    def __init__(self, center, scale, unit=None):
        self.center = np.asarray(center, dtype=np.float64)
        self.scale = np.asarray(scale, dtype=np.float64)
        if self.center.ndim not in (1, 2) or self.center.shape != self.scale.shape:
            raise ValueError(f"scaler center {self.center.shape} and scale {self.scale.shape} must be one (C,) "
                             "or (K, C) shape")
        self.unit = self.scale if unit is None else np.asarray(unit, dtype=np.float64)
        if self.unit.shape != self.center.shape[-1:]:
            raise ValueError(f"scaler unit {self.unit.shape} does not fit {self.center.shape[-1]} channels")
        arrays = (self.center, self.scale, self.unit)
        if not (all(np.all(np.isfinite(a)) for a in arrays) and np.all(self.scale > 0) and np.all(self.unit > 0)):
            raise ValueError("scaler center, scale and unit must be finite with positive scale and unit")

    @property
    def channels(self):
        return self.center.shape[-1]

    @property
    def per_node(self):
        return self.center.ndim == 2

    @classmethod
    def fit(cls, data, per_node=False):
        """Fit on ``data`` of shape ``(N, K, C)`` (per channel also ``(…, C)``): 25th / 50th / 75th
        percentiles per channel, or per node and channel."""
        data = np.asarray(data, dtype=np.float64)
        median, iqr = _iqr(data.reshape(-1, data.shape[-1]), axis=0)
        unit = np.where(iqr > MIN_SCALE, iqr, 1.0)
        if not per_node:
            return cls(median, unit)
        if data.ndim != 3:
            raise ValueError(f"a per-node scaler is fit on (N, K, C) trajectories, got shape {data.shape}")
        node_median, node_iqr = _iqr(data, axis=0)
        return cls(node_median, np.maximum(node_iqr, NODE_FLOOR * unit), unit)

    def entries(self, nodes, channels):
        """``(center, scale)`` of the entries ``(nodes[i], channels[i])``."""
        if self.per_node:
            return self.center[nodes, channels], self.scale[nodes, channels]
        return self.center[channels], self.scale[channels]

    def transform(self, x):
        return (x - self.center) / self.scale

    def inverse_transform(self, x):
        return x * self.scale + self.center

    def to_dict(self):
        return {"center": self.center.tolist(), "scale": self.scale.tolist(), "unit": self.unit.tolist()}

    @classmethod
    def from_dict(cls, data):
        return cls(data["center"], data["scale"], data.get("unit"))
