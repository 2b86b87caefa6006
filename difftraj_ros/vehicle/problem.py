"""The 6-DoF free-final-time powered-descent problem: parameters, validation, JSON I/O.

Non-dimensional units (the paper's Table 1, after Szmuk & Açıkmeşe 2018). Angles are in degrees
here, at the boundary, and in radians (or their cosines) everywhere else. Frames and the
trajectory layout are those of :mod:`difftraj_ros.core.layout`.
"""

import dataclasses
import math
from dataclasses import dataclass
from typing import Optional, Tuple

import numpy as np

from difftraj_ros.core import layout as L
from difftraj_ros.core.geometry import LandingBox
from difftraj_ros.core.validation import (
    ConfigError,
    as_choice,
    as_int,
    as_range,
    as_scalar,
    as_vector,
    from_mapping,
    read_file_data,
    read_mapping,
)

Vec2 = Tuple[float, float]
Vec3 = Tuple[float, float, float]
Vec4 = Tuple[float, float, float, float]

JSON_REQUIRED = ("r0", "v0", "q0", "w0", "m_wet", "m_dry", "T_min", "T_max", "gimbal_max_deg")
QUATERNION_NORM_TOL = 1e-6

OBJECTIVES = ("time", "fuel")
KEEP_OUT_KEYS = ("center", "semi_axes")


@dataclass(frozen=True)
class KeepOut:
    """An axis-aligned ellipsoid the vehicle's position must stay outside: ``‖H (r − c)‖ ≥ 1`` with
    ``H = diag(1/a, 1/b, 1/c)``, ``center c (3,)`` and ``semi_axes (a, b, c)`` (non-dimensional, the
    inertial frame of :mod:`~difftraj_ros.core.layout`). A dome on the ground (center at z = 0, equal
    axes) is a rock; a tall thin one (c ≫ a = b) a tower."""

    center: Vec3
    semi_axes: Vec3

    def __post_init__(self):
        object.__setattr__(self, "center", as_vector("center", self.center, 3))
        object.__setattr__(self, "semi_axes", as_vector("semi_axes", self.semi_axes, 3))
        if min(self.semi_axes) <= 0:
            raise ConfigError("semi_axes", f"semi-axes must be positive, got {list(self.semi_axes)}")

    @classmethod
    def of(cls, value):
        """A KeepOut from itself or a mapping ``{"center": [x, y, z], "semi_axes": [a, b, c]}``."""
        if isinstance(value, cls):
            return value
        if not isinstance(value, dict):
            raise ConfigError("keep_out", f"expected a mapping with keys {list(KEEP_OUT_KEYS)}, got {value!r}")
        return from_mapping(cls, value, required=KEEP_OUT_KEYS)

    def level(self, points):
        """``‖H (r − c)‖`` for ``points (..., 3)``: below 1 inside, 1 on the surface."""
        return np.linalg.norm((np.asarray(points, dtype=float) - self.center) / self.semi_axes, axis=-1)

    def gradient(self, points):
        """``∇‖H (r − c)‖ = H² (r − c) / ‖H (r − c)‖ (..., 3)``; at the center (no direction) straight up."""
        scaled = (np.asarray(points, dtype=float) - self.center) / self.semi_axes
        norm = np.linalg.norm(scaled, axis=-1, keepdims=True)
        up = np.broadcast_to([0.0, 0.0, 1.0 / self.semi_axes[2]], scaled.shape)
        return np.where(norm > 1e-9, scaled / self.semi_axes / np.maximum(norm, 1e-9), up)

    def inflated(self, margin):
        """The same ellipsoid with every semi-axis ``1 + margin`` times longer."""
        return KeepOut(self.center, tuple(a * (1.0 + margin) for a in self.semi_axes))

    def to_dict(self):
        return {"center": list(self.center), "semi_axes": list(self.semi_axes)}


def load_keep_outs(path):
    """The volumes of a JSON/YAML file: a list of ``{"center", "semi_axes"}`` mappings, or a mapping whose
    ``keep_outs`` key holds one (a problem file); errors name the file and the volume."""
    data = read_file_data(path)
    if isinstance(data, dict):
        data = data.get("keep_outs", [])
    if not isinstance(data, list):
        raise ConfigError(str(path), f"expected a list of keep-out volumes, got {type(data).__name__}")
    volumes = []
    for i, value in enumerate(data):
        try:
            volumes.append(KeepOut.of(value))
        except ConfigError as exc:
            raise ConfigError(f"{path}: keep_outs[{i}]", str(exc)) from None
    return tuple(volumes)


@dataclass(frozen=True)
class Problem:
    """One landing problem. Defaults: Table 1 and Szmuk & Açıkmeşe 2018's example.

    ``q0=None`` leaves the initial attitude free; ``landing_site=None`` leaves the landing site
    free within ``landing_box`` (``x_min, x_max, y_min, y_max``); ``glideslope_deg=None`` turns
    the glideslope constraint ``tan γ ‖r_xy − site‖ ≤ r_z`` off (Szmuk's value is 20°).
    ``keep_outs``: :class:`KeepOut` volumes (or their JSON mappings) the position must stay outside;
    neither the start nor a given landing site may lie inside one.
    """

    r0: Vec3 = (2.0, 2.0, 4.0)
    v0: Vec3 = (-0.5, -0.5, -1.0)
    q0: Optional[Vec4] = (1.0, 0.0, 0.0, 0.0)
    w0: Vec3 = (0.0, 0.0, 0.0)
    m_wet: float = 3.0
    m_dry: float = 2.2
    T_min: float = 0.3
    T_max: float = 5.0
    gimbal_max_deg: float = 20.0
    landing_site: Optional[Vec2] = (0.0, 0.0)
    landing_box: Tuple[float, float, float, float] = (-4.0, 4.0, -4.0, 4.0)
    glideslope_deg: Optional[float] = None
    objective: str = "time"
    K: int = L.HORIZON
    t_f_guess: float = 3.0
    v_f: Vec3 = (0.0, 0.0, -0.1)
    q_f: Vec4 = (1.0, 0.0, 0.0, 0.0)
    tilt_max_deg: float = 90.0
    w_max_deg_s: float = 60.0
    J: Vec3 = (0.01, 0.01, 0.01)
    r_T: Vec3 = (0.0, 0.0, -0.01)
    alpha_m: float = 0.01
    g: Vec3 = (0.0, 0.0, -1.0)
    keep_outs: Tuple[KeepOut, ...] = ()

    def __post_init__(self):
        set_ = lambda name, value: object.__setattr__(self, name, value)  # noqa: E731 (frozen)
        for name in ("r0", "v0", "w0", "v_f", "J", "r_T", "g"):
            set_(name, as_vector(name, getattr(self, name), 3))
        set_("q0", as_vector("q0", self.q0, 4, allow_none=True))
        set_("q_f", as_vector("q_f", self.q_f, 4))
        for name in ("q0", "q_f"):
            q = getattr(self, name)
            if q is not None and abs(np.linalg.norm(q) - 1.0) > QUATERNION_NORM_TOL:
                raise ConfigError(name, f"quaternion must have unit norm, got norm {np.linalg.norm(q):.9g}")
        set_("landing_site", as_vector("landing_site", self.landing_site, 2, allow_none=True))
        box = as_vector("landing_box", self.landing_box, 4)
        as_range("landing_box", box[:2])
        as_range("landing_box", box[2:])
        set_("landing_box", box)
        set_("m_wet", as_scalar("m_wet", self.m_wet, 0.0, low_open=True))
        set_("m_dry", as_scalar("m_dry", self.m_dry, 0.0, low_open=True))
        if self.m_dry >= self.m_wet:
            raise ConfigError("m_dry", f"dry mass {self.m_dry} must be below wet mass {self.m_wet}")
        set_("T_min", as_scalar("T_min", self.T_min, 0.0, low_open=True))
        set_("T_max", as_scalar("T_max", self.T_max, 0.0, low_open=True))
        if self.T_min > self.T_max:
            raise ConfigError("T_min", f"minimum thrust {self.T_min} exceeds maximum thrust {self.T_max}")
        set_("gimbal_max_deg", as_scalar("gimbal_max_deg", self.gimbal_max_deg, 0.0, 90.0, low_open=True))
        set_("tilt_max_deg", as_scalar("tilt_max_deg", self.tilt_max_deg, 0.0, 180.0, low_open=True))
        set_("w_max_deg_s", as_scalar("w_max_deg_s", self.w_max_deg_s, 0.0, low_open=True))
        if self.glideslope_deg is not None:
            set_("glideslope_deg", as_scalar("glideslope_deg", self.glideslope_deg, 0.0, 90.0,
                                             low_open=True, high_open=True))
        as_choice("objective", self.objective, OBJECTIVES)
        set_("K", as_int("K", self.K, 3))
        set_("t_f_guess", as_scalar("t_f_guess", self.t_f_guess, 0.0, low_open=True))
        set_("alpha_m", as_scalar("alpha_m", self.alpha_m, 0.0))
        if self.objective == "fuel" and self.alpha_m == 0:
            raise ConfigError("alpha_m", "minimum fuel needs a positive fuel consumption rate")
        if min(self.J) <= 0:
            raise ConfigError("J", f"inertia must be positive, got {self.J}")
        set_("keep_outs", self._checked_keep_outs())

    def _checked_keep_outs(self):
        """``keep_outs`` as a tuple of :class:`KeepOut`; the start and a given site must lie outside each."""
        if isinstance(self.keep_outs, (str, dict)) or not hasattr(self.keep_outs, "__iter__"):
            raise ConfigError("keep_outs", f"expected a list of keep-out volumes, got {self.keep_outs!r}")
        volumes = []
        for i, value in enumerate(self.keep_outs):
            try:
                volume = KeepOut.of(value)
            except ConfigError as exc:
                raise ConfigError(f"keep_outs[{i}]", str(exc)) from None
            if volume.level(self.r0) <= 1.0:
                raise ConfigError(f"keep_outs[{i}]", f"the start position {list(self.r0)} lies inside the volume")
            if self.landing_site is not None and volume.level((*self.landing_site, 0.0)) <= 1.0:
                raise ConfigError(f"keep_outs[{i}]", f"the landing site {list(self.landing_site)} lies inside the "
                                                     "volume")
            volumes.append(volume)
        return tuple(volumes)

    # --- derived quantities (radians, cosines) ---------------------------------------------

    @property
    def cos_gimbal_max(self):
        return math.cos(math.radians(self.gimbal_max_deg))

    @property
    def tilt_bound(self):
        """Bound on ``‖(q_x, q_y)‖`` equivalent to a tilt of at most ``tilt_max_deg``: sin(θ/2)."""
        return math.sin(math.radians(self.tilt_max_deg) / 2.0)

    @property
    def w_max(self):
        """Maximum body rate in rad per unit time."""
        return math.radians(self.w_max_deg_s)

    @property
    def box(self):
        """``landing_box`` as a :class:`~difftraj_ros.core.geometry.LandingBox`."""
        return LandingBox(*self.landing_box)

    @property
    def tan_glideslope(self):
        return None if self.glideslope_deg is None else math.tan(math.radians(self.glideslope_deg))

    @property
    def thrust_to_weight(self):
        """``T_max / (m_wet ‖g‖)``: below about 1 the vehicle cannot stop its descent."""
        return self.T_max / (self.m_wet * float(np.linalg.norm(self.g)))

    @property
    def x0(self):
        """Initial state (14,) in the layout of :mod:`layout`; identity attitude if q0 is free."""
        q0 = self.q0 if self.q0 is not None else (1.0, 0.0, 0.0, 0.0)
        return np.array([*self.r0, *self.v0, *q0, *self.w0, self.m_wet])

    @property
    def constrained_initial_state(self):
        """Indices of the state (14,) fixed at node 0: all but the attitude when q0 is free."""
        free = range(6, 10) if self.q0 is None else ()
        return np.array([i for i in range(14) if i not in free])

    def final_state(self, site=None):
        """``[r, v, q, ω]`` (13,) at touchdown; ``site`` defaults to ``landing_site``."""
        site = self.landing_site if site is None else site
        return np.array([*site, 0.0, *self.v_f, *self.q_f, 0.0, 0.0, 0.0])

    def replace(self, **changes):
        return dataclasses.replace(self, **changes)

    # --- JSON ------------------------------------------------------------------------------

    @classmethod
    def from_dict(cls, data, strict=True):
        """Problem from the JSON mapping documented in the README; ``strict`` requires the core keys."""
        return from_mapping(cls, data, required=JSON_REQUIRED if strict else ())

    @classmethod
    def from_json(cls, path):
        return cls.from_dict(read_mapping(path))

    def to_dict(self):
        return {f.name: _plain(getattr(self, f.name)) for f in dataclasses.fields(self)}


def _plain(value):
    if isinstance(value, tuple):
        return [item.to_dict() if isinstance(item, KeepOut) else item for item in value]
    return value
