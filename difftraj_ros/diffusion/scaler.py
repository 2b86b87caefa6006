"""Per-channel robust scaling (as ``sklearn.preprocessing.RobustScaler``): ``(x − median) / IQR``.

Fit on the training trajectories pooled over nodes, so every channel of the ``(…, K, 17)`` layout
has one center and one scale. A channel whose IQR vanishes (e.g. ω_z, which no thrust can
change) gets scale 1, as in sklearn. Scaled data is not bounded to [−1, 1] and is never clipped.
"""

import numpy as np

MIN_SCALE = 1e-8


class RobustScaler:
    """``center`` and ``scale`` are float64 arrays of shape ``(C,)``."""

    def __init__(self, center, scale):
        self.center = np.asarray(center, dtype=np.float64).reshape(-1)
        self.scale = np.asarray(scale, dtype=np.float64).reshape(-1)
        if self.center.shape != self.scale.shape:
            raise ValueError(f"scaler center {self.center.shape} and scale {self.scale.shape} differ in shape")
        if not (np.all(np.isfinite(self.center)) and np.all(np.isfinite(self.scale)) and np.all(self.scale > 0)):
            raise ValueError("scaler center and scale must be finite with positive scale")

    @classmethod
    def fit(cls, data):
        """Fit on ``data`` of shape ``(…, C)``: 25th / 50th / 75th percentiles per channel."""
        flat = np.asarray(data, dtype=np.float64).reshape(-1, np.shape(data)[-1])
        q25, median, q75 = np.percentile(flat, [25.0, 50.0, 75.0], axis=0)
        iqr = q75 - q25
        return cls(median, np.where(iqr > MIN_SCALE, iqr, 1.0))

    def transform(self, x):
        return (x - self.center) / self.scale

    def inverse_transform(self, x):
        return x * self.scale + self.center

    def to_dict(self):
        return {"center": self.center.tolist(), "scale": self.scale.tolist()}

    @classmethod
    def from_dict(cls, data):
        return cls(data["center"], data["scale"])
