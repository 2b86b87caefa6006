"""The problem condition of a conditioned trajectory model: layout, scaling, masks, dropout.

A condition is the vector of the parameters a Table 2 draw varies, shape ``(20,)``, in physical
(non-dimensional) units, angles in radians::

    r0 (3)  v0 (3)  q0 (4, [w, x, y, z])  ω0 (3)  m_wet  m_dry  T_min  T_max  gimbal_max (rad)  site (2)

``condition_vector(problem)`` reads these from any object with the attributes of
``difftraj_ros.vehicle.problem.Problem`` (duck-typed: this layer does not import ``vehicle``).

The network sees ``[c̃ · m, m_all, m_site]`` (``condition_input``): the scaled condition
``c̃ = (c − center) / scale`` with every masked part set to 0, then two flags. ``m_all = 0``
is the unconditional model (classifier-free guidance's ``E(x)``); ``m_site = 0`` hides the landing
site only (the planner chooses the site by composition, so it conditions on state and vehicle).
Training drops the whole condition with probability ``dropout`` and, of the rest, the site with
probability ``site_dropout`` (``drop_masks``).
"""

import numpy as np

from difftraj_ros.core import layout as L

CONDITION_NAMES = ("r_x0", "r_y0", "r_z0", "v_x0", "v_y0", "v_z0", "q_w0", "q_x0", "q_y0", "q_z0",
                   "w_x0", "w_y0", "w_z0", "m_wet", "m_dry", "T_min", "T_max", "gimbal_max", "site_x", "site_y")
CONDITION_DIM = len(CONDITION_NAMES)
SITE = slice(18, 20)
FLAGS = 2          # m_all, m_site
MIN_SCALE = 1e-8


def condition_vector(problem):
    """``(20,)`` float64 condition of a ``Problem``-like object (attitude free → identity, site free → 0)."""
    q0 = problem.q0 if problem.q0 is not None else (1.0, 0.0, 0.0, 0.0)
    site = problem.landing_site if problem.landing_site is not None else (0.0, 0.0)
    return np.array([*problem.r0, *problem.v0, *q0, *problem.w0, problem.m_wet, problem.m_dry, problem.T_min,
                     problem.T_max, np.radians(problem.gimbal_max_deg), *site], dtype=float)


class ConditionScaler:
    """``(c − center) / scale`` per entry; fit as mean / std on the training conditions.

    A constant entry (ω_z0 is always 0) gets scale 1. ``center``, ``scale``: float64 ``(D,)``. ``low``,
    ``high`` (``(D,)`` or None in files written before them): the training conditions' range per entry,
    the model's range of validity (the planner's ``out_of_range``).
    """

    def __init__(self, center, scale, low=None, high=None):
        self.center = np.asarray(center, dtype=np.float64).reshape(-1)
        self.scale = np.asarray(scale, dtype=np.float64).reshape(-1)
        self.low = None if low is None else np.asarray(low, dtype=np.float64).reshape(-1)
        self.high = None if high is None else np.asarray(high, dtype=np.float64).reshape(-1)
        if self.center.shape != self.scale.shape or not (np.all(np.isfinite(self.center))
                                                         and np.all(np.isfinite(self.scale))
                                                         and np.all(self.scale > 0)):
            raise ValueError("condition scaler needs finite center and positive scale of one shape")

    @classmethod
    def fit(cls, conditions):
        conditions = np.asarray(conditions, dtype=np.float64)
        std = conditions.std(axis=0)
        return cls(conditions.mean(axis=0), np.where(std > MIN_SCALE, std, 1.0), conditions.min(axis=0),
                   conditions.max(axis=0))

    def transform(self, c):
        return (np.asarray(c, dtype=np.float64) - self.center) / self.scale

    def to_dict(self):
        bounds = {} if self.low is None else {"low": self.low.tolist(), "high": self.high.tolist()}
        return {"names": list(CONDITION_NAMES), "center": self.center.tolist(), "scale": self.scale.tolist(), **bounds}

    @classmethod
    def from_dict(cls, data):
        return cls(data["center"], data["scale"], data.get("low"), data.get("high"))


def condition_input(scaled, use_condition, use_site):
    """Network input ``(B, D + 2)`` from scaled conditions ``(B, D)`` and boolean masks ``(B,)``."""
    import torch  # here, not at the top: the numpy student reads this module's names without torch

    use_condition = use_condition.to(scaled.dtype)
    use_site = use_site.to(scaled.dtype) * use_condition
    mask = use_condition[:, None].expand_as(scaled).clone()
    mask[:, SITE] = use_site[:, None]
    return torch.cat([scaled * mask, use_condition[:, None], use_site[:, None]], dim=1)


def inpainted_mask(horizon, channels):
    """``(K, C)`` bool tensor: the planner's inpainted entries (node 0's state, the last node's touchdown)."""
    import torch

    mask = torch.zeros(horizon, channels, dtype=torch.bool)
    mask[0, L.STATE] = True
    mask[-1, L.TOUCHDOWN] = True
    return mask


def drop_masks(batch, dropout, site_dropout, generator):
    """Training masks ``(use_condition, use_site)``, boolean ``(batch,)``: the condition is dropped
    with probability ``dropout``, the site alone with ``site_dropout``."""
    import torch

    use_condition = torch.rand(batch, generator=generator) >= dropout
    use_site = torch.rand(batch, generator=generator) >= site_dropout
    return use_condition, use_site
