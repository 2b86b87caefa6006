"""Conversions between ROS messages and the core's arrays (message classes only, no Node).

Units and frames are the package's conventions (README, :mod:`difftraj_ros.core.layout`): positions,
velocities, masses and times are non-dimensional and pass through unchanged; the frame is the
inertial z-up frame named by ``header.frame_id``; quaternions are ``[w, x, y, z]`` in arrays and
``geometry_msgs/Quaternion`` (x, y, z, w fields) in messages.

Incoming messages (``*_from_msg``) are checked and raise :class:`InvalidMessage`, which names
the offending field. Outgoing conversions (``*_to_msg`` and the visualisation helpers) take the
core's arrays and raise ``ValueError`` on a wrong shape: that is a caller bug, not bad input.
``stamp`` arguments are ``builtin_interfaces/Time`` (e.g. ``node.get_clock().now().to_msg()``).
"""

import math

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from difftraj_msgs.msg import LanderState, Trajectory
from geometry_msgs.msg import Point, Pose, PoseStamped, Quaternion, Vector3
from nav_msgs.msg import OccupancyGrid, Path
from std_msgs.msg import ColorRGBA, Header
from visualization_msgs.msg import Marker, MarkerArray

from difftraj_ros.core import layout
from difftraj_ros.core.risk_map import OCCUPANCY_MAX, OCCUPANCY_UNKNOWN, UNKNOWN_RISK, RiskMap
from difftraj_ros.core.validation import ConfigError

QUATERNION_NORM_TOL = 1e-3   # |‖q‖ − 1| accepted (and normalised away) in a LanderState
ORIGIN_ROTATION_TOL = 1e-6   # an OccupancyGrid origin orientation within this of identity is unrotated
TIME_FROM_START_TOL = 1e-6   # relative to max(t_f, 1): Trajectory.time_from_start vs linspace(0, t_f, K)

HARDWARE_ID = "difftraj_ros"
DIAGNOSTIC_LEVELS = (DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR, DiagnosticStatus.STALE)

# candidate_markers: widths and sphere diameters in m, alpha of unselected candidates.
CANDIDATE_LINE_WIDTH = 0.02
SELECTED_LINE_WIDTH = 0.06
LANDING_SITE_DIAMETER = 0.15
SELECTED_SITE_DIAMETER = 0.25
CANDIDATE_ALPHA = 0.5


class InvalidMessage(ValueError):
    """An incoming message is unusable; ``field`` names it (``"LanderState.mass"``), ``str`` says why."""

    def __init__(self, field, reason):
        self.field = field
        super().__init__(f"{field}: {reason}")


# --- time ---------------------------------------------------------------------------------------

def stamp_to_seconds(stamp):
    """``builtin_interfaces/Time`` → float seconds."""
    return stamp.sec + stamp.nanosec * 1e-9


def seconds_to_stamp(t):
    """Float seconds → ``builtin_interfaces/Time`` (nanoseconds rounded; negative t allowed)."""
    if not math.isfinite(t):
        raise ValueError(f"cannot convert non-finite time {t} to a stamp")
    sec = math.floor(t)
    nanosec = round((t - sec) * 1e9)
    if nanosec == 1_000_000_000:
        sec, nanosec = sec + 1, 0
    return Time(sec=sec, nanosec=nanosec)


# --- lander state -------------------------------------------------------------------------------

def state_from_msg(msg):
    """``LanderState`` → state ``(14,)`` ``[r, v, q (w, x, y, z), ω, m]``.

    Rejects non-finite fields, ``mass <= 0``, a zero quaternion and one whose norm is off 1 by
    more than QUATERNION_NORM_TOL; a quaternion within it is normalised.
    """
    q = msg.orientation
    values = {
        "position": (msg.position.x, msg.position.y, msg.position.z),
        "velocity": (msg.velocity.x, msg.velocity.y, msg.velocity.z),
        "orientation": (q.w, q.x, q.y, q.z),
        "angular_velocity": (msg.angular_velocity.x, msg.angular_velocity.y, msg.angular_velocity.z),
        "mass": (msg.mass,),
    }
    for name, components in values.items():
        if not all(math.isfinite(c) for c in components):
            raise InvalidMessage(f"LanderState.{name}", f"must be finite, got {list(components)}")
    if msg.mass <= 0.0:
        raise InvalidMessage("LanderState.mass", f"must be > 0, got {msg.mass}")
    quaternion = np.array(values["orientation"])
    norm = np.linalg.norm(quaternion)
    if norm == 0.0:
        raise InvalidMessage("LanderState.orientation", "zero quaternion is not an attitude")
    if abs(norm - 1.0) > QUATERNION_NORM_TOL:
        raise InvalidMessage("LanderState.orientation",
                             f"quaternion norm {norm:.6g} is off 1 by more than {QUATERNION_NORM_TOL}")
    return np.concatenate([values["position"], values["velocity"], quaternion / norm,
                           values["angular_velocity"], values["mass"]])


def state_to_msg(state, stamp, frame_id):
    """State ``(14,)`` → ``LanderState`` with ``header = (stamp, frame_id)``."""
    state = _array("state", state, (layout.STATE_DIM,))
    return LanderState(header=Header(stamp=stamp, frame_id=frame_id), position=_point(state[layout.R]),
                       velocity=_vector(state[layout.V]), orientation=_quaternion(state[layout.Q]),
                       angular_velocity=_vector(state[layout.W]), mass=float(state[layout.M]))


# --- risk map -----------------------------------------------------------------------------------

def risk_map_from_msg(msg, unknown_risk=UNKNOWN_RISK):
    """``nav_msgs/OccupancyGrid`` → :class:`RiskMap` (value/100; unknown −1 cells and terrain off the
    map → ``unknown_risk``, default 1).

    Rejects an empty map, ``data`` of the wrong size or with values outside −1..100, a
    non-finite or non-positive resolution, a non-finite origin, and a rotated origin (the risk
    map is axis-aligned: rotated grids are unsupported). ``origin.position.z`` is ignored: the
    map lies on the landing plane z = 0.
    """
    info = msg.info
    if info.width == 0 or info.height == 0:
        raise InvalidMessage("OccupancyGrid.info", f"empty map ({info.width} x {info.height} cells)")
    if len(msg.data) != info.width * info.height:
        raise InvalidMessage("OccupancyGrid.data", f"wrong size: {len(msg.data)} values for a "
                                                   f"{info.width} x {info.height} map")
    data = np.asarray(msg.data, dtype=np.int64)
    if data.min() < OCCUPANCY_UNKNOWN or data.max() > OCCUPANCY_MAX:
        raise InvalidMessage("OccupancyGrid.data", f"values must lie in {OCCUPANCY_UNKNOWN}..{OCCUPANCY_MAX}, "
                                                   f"got {data.min()}..{data.max()}")
    if not (math.isfinite(info.resolution) and info.resolution > 0.0):
        raise InvalidMessage("OccupancyGrid.info.resolution", f"must be finite and > 0, got {info.resolution}")
    position, orientation = info.origin.position, info.origin.orientation
    if not all(math.isfinite(c) for c in (position.x, position.y, position.z)):
        raise InvalidMessage("OccupancyGrid.info.origin.position",
                             f"must be finite, got {[position.x, position.y, position.z]}")
    rotation = (orientation.x, orientation.y, orientation.z, abs(orientation.w) - 1.0)
    if not all(abs(c) <= ORIGIN_ROTATION_TOL for c in rotation):
        raise InvalidMessage("OccupancyGrid.info.origin.orientation",
                             "rotated maps are unsupported: expected the identity quaternion, got "
                             f"{[orientation.x, orientation.y, orientation.z, orientation.w]} (x, y, z, w)")
    try:
        return RiskMap.from_occupancy_grid(info.width, info.height, info.resolution, position.x, position.y, data,
                                           unknown_risk=unknown_risk)
    except ConfigError as exc:
        raise InvalidMessage(f"OccupancyGrid.{exc.field}", str(exc)) from exc


def risk_map_to_msg(risk_map, stamp, frame_id):
    """:class:`RiskMap` → ``nav_msgs/OccupancyGrid`` (``round(100·risk)``; map_load_time = stamp).

    The origin is the map's lower-left corner at z = 0 with identity orientation. The message
    holds the resolution as float32.
    """
    grid = risk_map.to_occupancy_grid()
    msg = OccupancyGrid(header=Header(stamp=stamp, frame_id=frame_id))
    msg.info.map_load_time = stamp
    msg.info.resolution = grid["resolution"]
    msg.info.width, msg.info.height = grid["width"], grid["height"]
    msg.info.origin = Pose(position=Point(x=grid["origin_x"], y=grid["origin_y"], z=0.0))
    msg.data = grid["data"]
    return msg


# --- trajectory ---------------------------------------------------------------------------------

def trajectory_to_msg(trajectory, t_f, *, stamp, frame_id, plan_id, status, status_message="", input_stamp=None,
                      landing_risk=0.0, scvx_iterations=0, virtual_control_norm=0.0, propagation_error=0.0,
                      candidates_sampled=0, time_sampling=0.0, time_ranking=0.0, time_refining=0.0):
    """Trajectory ``(K, 17)`` over ``[0, t_f]`` → ``difftraj_msgs/Trajectory``.

    ``time_from_start = linspace(0, t_f, K)``; ``landing_site = (r_x, r_y, 0)`` of the last
    node; ``fuel = m[0] − m[-1]``. ``status`` is a ``Trajectory.STATUS_*`` value;
    ``input_stamp=None`` leaves it zero. The remaining keywords fill the quality record (integer
    and float fields accept numpy scalars).
    """
    trajectory = _trajectory(trajectory)
    if not math.isfinite(t_f) or t_f < 0.0:
        raise ValueError(f"t_f must be finite and >= 0, got {t_f}")
    last = trajectory[-1]
    return Trajectory(
        header=Header(stamp=stamp, frame_id=frame_id), plan_id=int(plan_id),
        input_stamp=input_stamp if input_stamp is not None else Time(),
        time_from_start=np.linspace(0.0, t_f, len(trajectory)).tolist(),
        positions=[_point(node[layout.R]) for node in trajectory],
        velocities=[_vector(node[layout.V]) for node in trajectory],
        orientations=[_quaternion(node[layout.Q]) for node in trajectory],
        angular_velocities=[_vector(node[layout.W]) for node in trajectory],
        masses=trajectory[:, layout.M].tolist(),
        thrusts=[_vector(node[layout.T]) for node in trajectory],
        landing_site=Point(x=float(last[0]), y=float(last[1]), z=0.0), t_f=float(t_f),
        fuel=float(trajectory[0, layout.M] - last[layout.M]),
        status=int(status), status_message=status_message, scvx_iterations=int(scvx_iterations),
        virtual_control_norm=float(virtual_control_norm), propagation_error=float(propagation_error),
        landing_risk=float(landing_risk), candidates_sampled=int(candidates_sampled),
        time_sampling=float(time_sampling), time_ranking=float(time_ranking), time_refining=float(time_refining))


def trajectory_from_msg(msg):
    """``difftraj_msgs/Trajectory`` → ``(trajectory (K, 17), t_f)``.

    Rejects an empty trajectory, per-node arrays of different lengths, non-finite values, and
    ``time_from_start`` that is not ``linspace(0, t_f, K)`` (the layout's uniform nodes).
    """
    times = np.asarray(msg.time_from_start, dtype=np.float64)
    columns = {  # in layout order
        "positions": [(p.x, p.y, p.z) for p in msg.positions],
        "velocities": [(v.x, v.y, v.z) for v in msg.velocities],
        "orientations": [(q.w, q.x, q.y, q.z) for q in msg.orientations],
        "angular_velocities": [(w.x, w.y, w.z) for w in msg.angular_velocities],
        "masses": [(m,) for m in msg.masses],
        "thrusts": [(t.x, t.y, t.z) for t in msg.thrusts],
    }
    if len(times) == 0:
        raise InvalidMessage("Trajectory.time_from_start", "empty trajectory (no nodes)")
    for name, rows in columns.items():
        if len(rows) != len(times):
            raise InvalidMessage(f"Trajectory.{name}",
                                 f"{len(rows)} entries for {len(times)} nodes in time_from_start")
        if not np.all(np.isfinite(rows)):
            raise InvalidMessage(f"Trajectory.{name}", "must be finite")
    if not math.isfinite(msg.t_f) or msg.t_f < 0.0:
        raise InvalidMessage("Trajectory.t_f", f"must be finite and >= 0, got {msg.t_f}")
    uniform = np.linspace(0.0, msg.t_f, len(times))
    if not np.all(np.abs(times - uniform) <= TIME_FROM_START_TOL * max(msg.t_f, 1.0)):
        raise InvalidMessage("Trajectory.time_from_start",
                             f"nodes are not uniformly spaced over [0, t_f = {msg.t_f}]")
    return np.hstack([np.array(rows, dtype=np.float64) for rows in columns.values()]), msg.t_f


# --- visualisation and diagnostics ----------------------------------------------------------------

def path_msg(trajectory, stamp, frame_id):
    """Trajectory ``(K, 17)`` → ``nav_msgs/Path``: one pose per node (position r, orientation q).

    Every pose carries ``stamp`` (the plan's stamp): node times are in non-dimensional time,
    not seconds, so they do not make wall-clock stamps.
    """
    trajectory = _trajectory(trajectory)
    header = Header(stamp=stamp, frame_id=frame_id)
    poses = [Pose(position=_point(node[layout.R]), orientation=_quaternion(node[layout.Q])) for node in trajectory]
    return Path(header=header, poses=[PoseStamped(header=header, pose=pose) for pose in poses])


def candidate_markers(candidates, risks, stamp, frame_id, selected=-1):
    """Candidates ``(N, K, 17)`` with landing risks ``(N,)`` → ``visualization_msgs/MarkerArray``.

    A DELETEALL marker first (clearing the previous plan's), then per candidate ``i`` a
    LINE_STRIP through its positions (ns ``candidates``, id ``i``) and a SPHERE at its landing
    site ``(r_x, r_y, 0)`` (ns ``landing_sites``, id ``i``). Colour runs green (risk 0) → red
    (risk 1; a non-finite risk counts as 1), alpha CANDIDATE_ALPHA; candidate ``selected``
    (−1: none) is drawn thicker and opaque. Sizes in m.
    """
    candidates = _array("candidates", candidates, (None, None, layout.CHANNELS))
    risks = np.asarray(risks, dtype=np.float64)
    if risks.shape != (len(candidates),):
        raise ValueError(f"risks: expected shape ({len(candidates)},), one per candidate, got {risks.shape}")
    if not -1 <= selected < len(candidates):
        raise ValueError(f"selected must be -1 or a candidate index 0..{len(candidates) - 1}, got {selected}")
    header = Header(stamp=stamp, frame_id=frame_id)
    markers = [Marker(header=header, action=Marker.DELETEALL)]
    for index, (candidate, risk) in enumerate(zip(candidates, np.clip(np.nan_to_num(risks, nan=1.0), 0.0, 1.0))):
        chosen = index == selected
        color = ColorRGBA(r=float(risk), g=float(1.0 - risk), b=0.0, a=1.0 if chosen else CANDIDATE_ALPHA)
        width = SELECTED_LINE_WIDTH if chosen else CANDIDATE_LINE_WIDTH
        diameter = SELECTED_SITE_DIAMETER if chosen else LANDING_SITE_DIAMETER
        markers.append(Marker(header=header, ns="candidates", id=index, type=Marker.LINE_STRIP, action=Marker.ADD,
                              scale=Vector3(x=width), color=color,
                              points=[_point(node[layout.R]) for node in candidate]))
        site = Point(x=float(candidate[-1, 0]), y=float(candidate[-1, 1]), z=0.0)
        markers.append(Marker(header=header, ns="landing_sites", id=index, type=Marker.SPHERE, action=Marker.ADD,
                              pose=Pose(position=site), scale=Vector3(x=diameter, y=diameter, z=diameter),
                              color=color))
    return MarkerArray(markers=markers)


def plan_diagnostics(name, level, message, values, stamp):
    """One ``DiagnosticStatus`` (hardware_id ``difftraj_ros``) in a ``DiagnosticArray``.

    ``level``: ``DiagnosticStatus.OK``/``WARN``/``ERROR``/``STALE`` (bytes). ``values``: a dict
    whose keys and values become strings; floats print with ``repr`` (shortest round-trip).
    """
    if level not in DIAGNOSTIC_LEVELS:
        raise ValueError(f"level must be DiagnosticStatus OK/WARN/ERROR/STALE {DIAGNOSTIC_LEVELS}, got {level!r}")
    pairs = [KeyValue(key=str(key), value=_format_value(value)) for key, value in values.items()]
    status = DiagnosticStatus(level=level, name=name, message=message, hardware_id=HARDWARE_ID, values=pairs)
    return DiagnosticArray(header=Header(stamp=stamp), status=[status])


# --- helpers ------------------------------------------------------------------------------------

def _array(name, value, shape):
    """``value`` as a finite float64 array of ``shape`` (None: any size); ValueError naming ``name``."""
    array = np.asarray(value, dtype=np.float64)
    if array.ndim != len(shape) or any(want is not None and got != want for got, want in zip(array.shape, shape)):
        expected = "(" + ", ".join("N" if want is None else str(want) for want in shape) + ")"
        raise ValueError(f"{name}: expected shape {expected}, got {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name}: must be finite")
    return array


def _trajectory(value):
    """A finite ``(K, 17)`` trajectory with K ≥ 1."""
    trajectory = _array("trajectory", value, (None, layout.CHANNELS))
    if len(trajectory) == 0:
        raise ValueError("trajectory: no nodes (K = 0)")
    return trajectory


def _point(xyz):
    return Point(x=float(xyz[0]), y=float(xyz[1]), z=float(xyz[2]))


def _vector(xyz):
    return Vector3(x=float(xyz[0]), y=float(xyz[1]), z=float(xyz[2]))


def _quaternion(wxyz):
    """``[w, x, y, z]`` → ``geometry_msgs/Quaternion``."""
    return Quaternion(w=float(wxyz[0]), x=float(wxyz[1]), y=float(wxyz[2]), z=float(wxyz[3]))


def _format_value(value):
    if isinstance(value, (float, np.floating)):
        return repr(float(value))
    if isinstance(value, np.integer):
        return str(int(value))
    return str(value)
