"""Landing-site risk maps: the paper's Algorithm 1 (CreateRiskMap), bilinear lookup and files.

Grid convention
    ``risk[i, j]`` is the risk of the cell centered at
    ``(origin[0] + (j + ½)·resolution, origin[1] + (i + ½)·resolution)``: row ``i`` is the
    ``i``-th y from the lowest, column ``j`` the ``j``-th x, and ``origin`` is the lower-left
    corner of cell (0, 0). This is the ROS ``nav_msgs/OccupancyGrid`` layout too (row-major,
    ``info.origin`` at the lower-left corner of cell (0, 0)), so converting is a reshape and a
    scaling. Algorithm 1's "evenly spaced x and y values" are taken as cell centers: the range
    ``[x_min, x_max]`` is cut into ``round((x_max − x_min) / resolution)`` cells, so Table 3's
    ``[−4, 4]`` at 0.1 gives 80 cells centered at −3.95, −3.85, …, 3.95 and the map is
    symmetric about 0.

Lookup
    ``R(x, y) = Σ_{i,j∈{0,1}} R(x_i, y_j)·(1 − |x − x_i|)·(1 − |y − y_j|)`` over the four
    nearest cell centers, distances in cells. A point in the outer half of a border cell takes
    the value of the nearest point on the line through the outermost cell centers (zero gradient
    across it). A point outside the map (beyond its outer cell edges) is unmapped terrain: it
    gets the map's ``unknown_risk`` (default :data:`UNKNOWN_RISK`, as risky as an obstacle),
    never the value of the nearest edge cell.

Files
    A risk map is an ``.npz`` with ``risk`` (H, W) in [0, 1], ``origin`` (2,) and
    ``resolution`` (a scalar, m). An obstacle field is a JSON list of ``{a, b, h, k,
    alpha_deg}``; :func:`load_risk_map` takes either. Angles are degrees only in JSON:
    :class:`Ellipse` holds radians.
"""

import math
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from difftraj_ros.core.validation import ConfigError, as_range, as_scalar, as_vector, read_file_data

# Table 3 of the paper.
X_RANGE = (-4.0, 4.0)
Y_RANGE = (-4.0, 4.0)
GRID_RESOLUTION = 0.1
SIGMA = 0.5

# random_obstacle_field defaults: obstacle count (inclusive) and semi-axis range (m).
OBSTACLE_COUNT = (2, 6)
SEMI_AXIS_RANGE = (0.3, 1.5)

OBSTACLE_KEYS = ("a", "b", "h", "k", "alpha_deg")
NPZ_KEYS = ("risk", "origin", "resolution")

OCCUPANCY_MAX = 100     # OccupancyGrid value of risk 1.0
OCCUPANCY_UNKNOWN = -1  # OccupancyGrid value of an unmapped cell
UNKNOWN_RISK = 1.0      # an unmapped cell is as risky as an obstacle

# The physical range of a map (m, non-dimensional as the problem): cells from 1 µm (far below any landing
# precision; finer cells only multiply the float error of the centres) to 1e9 m (a map of a few cells that
# covers every landing box), and every coordinate of the map, origin and far edges, within ±1e12 m.
RESOLUTION_RANGE = (1e-6, 1e9)
COORDINATE_LIMIT = 1e12
RANGE_SLACK = 1e-6   # relative: an OccupancyGrid's float32 resolution of 1e-6 is 9.9999997e-07


@dataclass(frozen=True)
class Ellipse:
    """An elliptical obstacle (Table 3's ``a, b, h, k, α``).

    ``a``, ``b``: semi-axes (m, > 0) along the ellipse's own x and y axes; ``h``, ``k``: center
    (m); ``alpha``: rotation (rad) counter-clockwise from the map's x axis to the ``a`` axis.
    """

    a: float
    b: float
    h: float
    k: float
    alpha: float

    def __post_init__(self):
        for name in ("a", "b"):
            object.__setattr__(self, name, as_scalar(name, getattr(self, name), low=0.0, low_open=True))
        for name in ("h", "k", "alpha"):
            object.__setattr__(self, name, as_scalar(name, getattr(self, name)))

    def ellipse_equation(self, x, y):
        """``(x_rot/a)² + (y_rot/b)²`` at points ``(x, y)`` (arrays, m); ≤ 1 inside.

        ``x_rot = x_s cos α + y_s sin α``, ``y_rot = −x_s sin α + y_s cos α`` with
        ``(x_s, y_s) = (x − h, y − k)``.
        """
        x_shift, y_shift = x - self.h, y - self.k
        cos, sin = math.cos(self.alpha), math.sin(self.alpha)
        x_rot = x_shift * cos + y_shift * sin
        y_rot = -x_shift * sin + y_shift * cos
        return (x_rot / self.a) ** 2 + (y_rot / self.b) ** 2

    def risk(self, x, y, sigma):
        """This obstacle's Algorithm 1 risk at ``(x, y)`` (arrays, m), σ in m.

        1 inside; outside ``exp(−d²/(2σ²))`` with ``d = √ellipse_eq − 1`` (d is clipped at 0,
        which gives exactly 1 inside).
        """
        distance = np.maximum(np.sqrt(self.ellipse_equation(x, y)) - 1.0, 0.0)
        return np.exp(-distance**2 / (2.0 * sigma**2))

    def to_mapping(self):
        """The JSON form ``{a, b, h, k, alpha_deg}``."""
        return {"a": self.a, "b": self.b, "h": self.h, "k": self.k, "alpha_deg": math.degrees(self.alpha)}

    @classmethod
    def from_mapping(cls, data, where="obstacle"):
        """An Ellipse from its JSON form; errors name ``where`` (e.g. ``file.json[2]``)."""
        if not isinstance(data, dict):
            raise ConfigError(where, f"expected a mapping with keys {list(OBSTACLE_KEYS)}, got {type(data).__name__}")
        unknown = sorted(set(data) - set(OBSTACLE_KEYS))
        if unknown:
            raise ConfigError(where, f"unknown key {unknown[0]!r}; known keys: {list(OBSTACLE_KEYS)}")
        missing = [key for key in OBSTACLE_KEYS if key not in data]
        if missing:
            raise ConfigError(where, f"missing required key {missing[0]!r}")
        try:
            alpha = math.radians(as_scalar("alpha_deg", data["alpha_deg"]))
            return cls(a=data["a"], b=data["b"], h=data["h"], k=data["k"], alpha=alpha)
        except ConfigError as exc:
            raise ConfigError(where, str(exc)) from exc


def cell_centers(origin, resolution, shape):
    """``(xs (W,), ys (H,))``: cell-center coordinates (m) of an ``(H, W)`` grid."""
    height, width = shape
    xs = origin[0] + (np.arange(width) + 0.5) * resolution
    ys = origin[1] + (np.arange(height) + 0.5) * resolution
    return xs, ys


def _cell_count(field, value_range, resolution):
    """Cells of size ``resolution`` that tile ``value_range`` (rounded); at least 1."""
    count = round((value_range[1] - value_range[0]) / resolution)
    if count < 1:
        raise ConfigError(field, f"zero-size grid: range {list(value_range)} holds no cell of size {resolution}")
    return count


def _checked_risk(risk):
    """``risk`` as a read-only ``(H, W)`` float64 array with finite values in [0, 1]."""
    try:
        array = np.array(risk, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ConfigError("risk", f"expected an (H, W) array of numbers ({exc})") from exc
    if array.ndim != 2:
        raise ConfigError("risk", f"expected an (H, W) array, got shape {array.shape}")
    if array.size == 0:
        raise ConfigError("risk", f"zero-size grid of shape {array.shape}")
    bad = ~np.isfinite(array)
    if bad.any():
        row, column = np.argwhere(bad)[0]
        raise ConfigError("risk", f"{int(bad.sum())} non-finite value(s), e.g. {array[row, column]} "
                                  f"at row {row}, column {column}")
    if array.min() < 0.0 or array.max() > 1.0:
        raise ConfigError("risk", f"values must lie in [0, 1], got [{array.min()}, {array.max()}]")
    array.flags.writeable = False
    return array


def _check_points_shape(shape):
    if len(shape) == 0 or shape[-1] != 2:
        raise ValueError(f"expected points of shape (..., 2), got {tuple(shape)}")


def _check_physical(origin, resolution, shape):
    """Refuse a ``resolution`` outside :data:`RESOLUTION_RANGE` or a map reaching past :data:`COORDINATE_LIMIT`."""
    low, high = RESOLUTION_RANGE
    if not low * (1.0 - RANGE_SLACK) <= resolution <= high * (1.0 + RANGE_SLACK):
        raise ConfigError("resolution", f"{resolution:.3g} m is outside the physical range [{low:g}, {high:g}] m")
    far = np.abs(origin) + np.array(shape[::-1]) * resolution
    if np.any(np.abs(origin) > COORDINATE_LIMIT) or np.any(far > COORDINATE_LIMIT):
        raise ConfigError("origin", f"the map {[float(c) for c in origin]} + {shape[1]} x {shape[0]} cells of "
                                    f"{resolution:g} m reaches past ±{COORDINATE_LIMIT:g} m")


def _grid_size(field, value):
    """A whole number of cells ≥ 1."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ConfigError(field, f"expected a whole number of cells, got {value!r}")
    if value < 1:
        raise ConfigError(field, f"zero-size grid: {field} is {value}")
    return int(value)


def _occupancy_values(data, size):
    """OccupancyGrid ``data`` as a float array of ``size`` whole numbers in −1..100."""
    try:
        values = np.asarray(data, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise ConfigError("data", f"expected a list of integers ({exc})") from exc
    if values.size != size:
        raise ConfigError("data", f"expected width·height = {size} values, got {values.size}")
    if not np.all(np.isfinite(values) & (values == np.round(values))):
        raise ConfigError("data", "values must be integers")
    if values.min() < OCCUPANCY_UNKNOWN or values.max() > OCCUPANCY_MAX:
        raise ConfigError("data", f"values must lie in {OCCUPANCY_UNKNOWN}..{OCCUPANCY_MAX}, "
                                  f"got {int(values.min())}..{int(values.max())}")
    return values


class RiskMap:
    """A landing-site risk grid (grid convention in the module docstring).

    ``risk (H, W)``: float64 in [0, 1], read-only; ``origin (2,)``: [x, y] (m) of the lower-left
    corner of cell (0, 0); ``resolution``: cell size (m); ``unknown_risk`` in [0, 1]: the risk of
    terrain outside the map (and of unknown OccupancyGrid cells, see :meth:`from_occupancy_grid`).
    Invalid values raise ConfigError, as do a resolution outside :data:`RESOLUTION_RANGE` and a map
    reaching past :data:`COORDINATE_LIMIT` (the physical range).
    """

    def __init__(self, risk, origin, resolution, unknown_risk=UNKNOWN_RISK):
        self.risk = _checked_risk(risk)
        self.origin = np.array(as_vector("origin", origin, 2))
        self.origin.flags.writeable = False
        self.resolution = as_scalar("resolution", resolution, low=0.0, low_open=True)
        _check_physical(self.origin, self.resolution, self.risk.shape)
        self.unknown_risk = as_scalar("unknown_risk", unknown_risk, 0.0, 1.0)

    def __repr__(self):
        return (f"RiskMap(shape={self.risk.shape}, origin={self.origin.tolist()}, "
                f"resolution={self.resolution}, unknown_risk={self.unknown_risk})")

    @property
    def extent(self):
        """``(x_min, x_max, y_min, y_max)`` (m): the outer cell edges."""
        height, width = self.risk.shape
        x0, y0 = (float(c) for c in self.origin)
        return x0, x0 + width * self.resolution, y0, y0 + height * self.resolution

    def contains(self, xy):
        """``(...)`` bool: points ``xy (..., 2)`` (m) lie on the map (edges included); NaN is outside."""
        xy = np.asarray(xy, dtype=np.float64)
        _check_points_shape(xy.shape)
        x_min, x_max, y_min, y_max = self.extent
        x, y = xy[..., 0], xy[..., 1]
        return (x >= x_min) & (x <= x_max) & (y >= y_min) & (y <= y_max)

    @classmethod
    def from_obstacles(cls, obstacles, x_range=X_RANGE, y_range=Y_RANGE, resolution=GRID_RESOLUTION, sigma=SIGMA):
        """Algorithm 1 (CreateRiskMap): the normalized sum of the obstacles' risks.

        ``obstacles``: Ellipses; ranges, ``resolution`` and ``sigma`` in m (Table 3 defaults).
        Each obstacle adds ``Ellipse.risk`` at every cell center; the sum is divided by its
        maximum. The grid covers ``[x_min, x_min + W·resolution]`` with
        ``W = round((x_max − x_min) / resolution)`` (likewise y). No obstacles, or obstacles
        too far to register, give an all-zero map.
        """
        x_range, y_range = as_range("x_range", x_range), as_range("y_range", y_range)
        resolution = as_scalar("resolution", resolution, low=0.0, low_open=True)
        sigma = as_scalar("sigma", sigma, low=0.0, low_open=True)
        shape = (_cell_count("y_range", y_range, resolution), _cell_count("x_range", x_range, resolution))
        origin = (x_range[0], y_range[0])
        x, y = np.meshgrid(*cell_centers(origin, resolution, shape))
        risk = np.zeros(shape)
        for obstacle in obstacles:
            risk += obstacle.risk(x, y, sigma)
        peak = risk.max()
        return cls(risk / peak if peak > 0.0 else risk, origin, resolution)

    def cell_centers(self):
        """``(xs (W,), ys (H,))``: cell-center coordinates (m)."""
        return cell_centers(self.origin, self.resolution, self.risk.shape)

    def lookup(self, xy):
        """Bilinear ``R(x, y)`` at points ``xy (..., 2)`` (m) → ``(...)`` float64.

        Points outside the map get ``unknown_risk`` (module docstring); NaN raises ValueError.
        """
        xy = np.asarray(xy, dtype=np.float64)
        _check_points_shape(xy.shape)
        if np.isnan(xy).any():
            raise ValueError("xy contains NaN")
        height, width = self.risk.shape
        u = np.clip((xy[..., 0] - self.origin[0]) / self.resolution - 0.5, 0, width - 1)
        v = np.clip((xy[..., 1] - self.origin[1]) / self.resolution - 0.5, 0, height - 1)
        j0, i0 = np.floor(u).astype(np.intp), np.floor(v).astype(np.intp)
        j1, i1 = np.minimum(j0 + 1, width - 1), np.minimum(i0 + 1, height - 1)
        fu, fv = u - j0, v - i0
        r = self.risk
        inside = (1 - fv) * ((1 - fu) * r[i0, j0] + fu * r[i0, j1]) + fv * ((1 - fu) * r[i1, j0] + fu * r[i1, j1])
        return np.where(self.contains(xy), inside, self.unknown_risk)

    def save(self, path):
        """Write the ``.npz`` file (``risk``, ``origin``, ``resolution``) to exactly ``path``."""
        with open(path, "wb") as file:
            np.savez(file, risk=self.risk, origin=self.origin, resolution=np.float64(self.resolution))

    @classmethod
    def load(cls, path):
        """Read a risk-map ``.npz``; errors name the file."""
        arrays = _read_npz(Path(path))
        resolution = arrays["resolution"].reshape(-1)
        if resolution.size != 1:
            raise ConfigError(str(path), f"resolution: expected a scalar, got shape {arrays['resolution'].shape}")
        try:
            return cls(arrays["risk"], arrays["origin"], resolution[0])
        except ConfigError as exc:
            raise ConfigError(str(path), str(exc)) from exc

    def to_occupancy_grid(self):
        """The ``nav_msgs/OccupancyGrid`` fields as a dict (no ROS import).

        Keys ``width`` (W), ``height`` (H), ``resolution`` (m), ``origin_x``, ``origin_y`` (m,
        lower-left corner of cell (0, 0)) and ``data``: H·W ints ``round(100·risk)`` in 0..100,
        row-major with row 0 the lowest y, as in the message. Quantization error ≤ 0.005.
        """
        height, width = self.risk.shape
        return {"width": width, "height": height, "resolution": self.resolution,
                "origin_x": float(self.origin[0]), "origin_y": float(self.origin[1]),
                "data": np.rint(self.risk * OCCUPANCY_MAX).astype(int).reshape(-1).tolist()}

    @classmethod
    def from_occupancy_grid(cls, width, height, resolution, origin_x, origin_y, data, unknown_risk=UNKNOWN_RISK):
        """A RiskMap from OccupancyGrid fields (see :meth:`to_occupancy_grid`).

        ``data``: ``width·height`` integers in −1..100; ``risk = value / 100`` and unknown (−1)
        becomes ``unknown_risk`` (default 1.0, as risky as an obstacle), as does terrain outside the map.
        """
        width, height = _grid_size("width", width), _grid_size("height", height)
        values = _occupancy_values(data, width * height)
        unknown_risk = as_scalar("unknown_risk", unknown_risk, 0.0, 1.0)
        risk = np.where(values == OCCUPANCY_UNKNOWN, unknown_risk, values / OCCUPANCY_MAX)
        return cls(risk.reshape(height, width), (origin_x, origin_y), resolution, unknown_risk)


def _read_npz(path):
    """``{key: array}`` for NPZ_KEYS from an ``.npz`` archive; errors name the file."""
    try:
        data = np.load(path, allow_pickle=False)
    except (OSError, ValueError, zipfile.BadZipFile) as exc:
        raise ConfigError(str(path), f"cannot read .npz file ({exc})") from exc
    if not isinstance(data, np.lib.npyio.NpzFile):
        raise ConfigError(str(path), "expected an .npz archive, got a single .npy array")
    with data:
        missing = [key for key in NPZ_KEYS if key not in data.files]
        if missing:
            raise ConfigError(str(path), f"missing array(s) {missing}; a risk map needs {list(NPZ_KEYS)}")
        try:
            return {key: data[key] for key in NPZ_KEYS}
        except (OSError, ValueError, zipfile.BadZipFile) as exc:
            raise ConfigError(str(path), f"cannot read .npz file ({exc})") from exc


def random_obstacle_field(rng, count=OBSTACLE_COUNT, semi_axis_range=SEMI_AXIS_RANGE, x_range=X_RANGE,
                          y_range=Y_RANGE):
    """A seeded random obstacle field: a list of Ellipse.

    ``rng``: numpy Generator or int seed. The number of obstacles is uniform over the whole
    numbers in ``count`` (inclusive, default 2–6); ``a``, ``b`` ~ U(``semi_axis_range``) m
    (default 0.3–1.5) independently; the center ``h`` ~ U(``x_range``), ``k`` ~ U(``y_range``)
    so every center lies in the grid (an ellipse may reach past it); ``α`` ~ U[0, π) (an
    ellipse is unchanged by a half turn).
    """
    rng = np.random.default_rng(rng)
    count_low, count_high = as_range("count", count, low=0)
    if count_low != int(count_low) or count_high != int(count_high):
        raise ConfigError("count", f"expected whole numbers, got {list(count)}")
    semi_low, semi_high = as_range("semi_axis_range", semi_axis_range)
    if semi_low <= 0.0:
        raise ConfigError("semi_axis_range", f"semi-axes must be > 0, got {list(semi_axis_range)}")
    x_low, x_high = as_range("x_range", x_range)
    y_low, y_high = as_range("y_range", y_range)
    n = int(rng.integers(int(count_low), int(count_high) + 1))
    return [Ellipse(a=rng.uniform(semi_low, semi_high), b=rng.uniform(semi_low, semi_high),
                    h=rng.uniform(x_low, x_high), k=rng.uniform(y_low, y_high), alpha=rng.uniform(0.0, math.pi))
            for _ in range(n)]


def load_obstacles(path):
    """Read a JSON obstacle list (``{a, b, h, k, alpha_deg}`` each) into Ellipses; errors name the entry."""
    data = read_file_data(path)
    if not isinstance(data, list):
        raise ConfigError(str(path),
                          f"expected a JSON list of obstacles {list(OBSTACLE_KEYS)}, got {type(data).__name__}")
    return [Ellipse.from_mapping(item, where=f"{path}[{index}]") for index, item in enumerate(data)]


def load_risk_map(path):
    """A RiskMap from ``.npz`` (a stored grid) or ``.json`` (obstacles, on Table 3's grid)."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".npz":
        return RiskMap.load(path)
    if suffix == ".json":
        return RiskMap.from_obstacles(load_obstacles(path))
    raise ConfigError(str(path), f"unknown risk-map file type {path.suffix!r}: expected .npz (a risk grid) "
                                 "or .json (an obstacle list)")
