"""A vehicle stand-in: publishes a fixed lander state as ``difftraj_msgs/LanderState``.

Topic ``lander/state``, default QoS (RELIABLE, VOLATILE, depth 10), stamped from the node
clock, at ``rate_hz``. The state is a problem's initial state ``x0`` (14,) in the layout of
:mod:`difftraj_ros.core.layout` (non-dimensional units, inertial z-up frame).

Parameters
    ``problem_file`` (string, '' = the built-in ``Problem()``): a problem JSON/YAML file.
    ``sample_seed`` (int, -1): -1 uses the problem; >= 0 uses the initial state of the Table-2
    draw ``ProblemDistribution().sample(problem_rng(sample_seed, sample_index))`` (then
    ``problem_file`` must be empty) with the default vehicle's wet mass (``Problem.m_wet``, as
    ``difftraj bench planner`` does): Table 2's masses describe other vehicles, and about 6.5 % of
    them lie at or below the planner's default dry mass, which the planner refuses.
    ``sample_index`` (int, 0): index of that draw in the stream ``sample_seed``.
    ``rate_hz`` (float, 2.0): publishing rate, > 0.
    ``frame_id`` (string, 'map'): header frame.
    ``count`` (int, 0): 0 publishes forever; N > 0 stops publishing after N messages (the node
    keeps running).

Run: ``python -m difftraj_ros.ros.lander_state_publisher --ros-args -p sample_seed:=7``.
"""

import sys

from difftraj_msgs.msg import LanderState
from rclpy.exceptions import ParameterException
from rclpy.node import Node

from difftraj_ros.core import layout
from difftraj_ros.core.validation import ConfigError, as_scalar
from difftraj_ros.ros.conversions import state_to_msg
from difftraj_ros.ros.interfaces import DEPTH, LANDER_STATE
from difftraj_ros.ros.runner import node_help, run_node
from difftraj_ros.vehicle.distribution import ProblemDistribution, problem_rng
from difftraj_ros.vehicle.problem import Problem


class LanderStatePublisher(Node):
    """Node ``lander_state_publisher``; ``node_kwargs`` go to ``Node`` (context, parameter_overrides, ...).

    Invalid parameters raise ConfigError (or rclpy's ParameterException for a wrong type) at
    construction.
    """

    def __init__(self, **node_kwargs):
        super().__init__("lander_state_publisher", **node_kwargs)
        try:
            self._x0, source = self._initial_state()
            rate = as_scalar("rate_hz", self.declare_parameter("rate_hz", 2.0).value, low=0.0, low_open=True)
            self._remaining = self.declare_parameter("count", 0).value
            if self._remaining < 0:
                raise ConfigError("count", f"must be >= 0 (0 = forever), got {self._remaining}")
            self._frame_id = self.declare_parameter("frame_id", "map").value
        except (ValueError, ParameterException):
            self.destroy_node()
            raise
        self._forever = self._remaining == 0
        self._publisher = self.create_publisher(LanderState, LANDER_STATE, DEPTH)
        self._timer = self.create_timer(1.0 / rate, self._publish)
        x0 = self._x0
        if x0[layout.M] <= Problem.m_dry:   # only a problem file can hold one: say so once, at startup
            self.get_logger().warning(
                f"mass {x0[layout.M]:.6g} is not above the default dry mass {Problem.m_dry:g}: a planner with "
                "default vehicle parameters refuses these states (set its vehicle.m_dry below the mass)")
        self.get_logger().info(
            f"publishing {self._publisher.topic_name} at {rate} Hz "
            f"({'forever' if self._forever else f'{self._remaining} messages'}) "
            f"in frame '{self._frame_id}' from {source}: r={x0[layout.R].round(4).tolist()} "
            f"v={x0[layout.V].round(4).tolist()} q={x0[layout.Q].round(4).tolist()} m={x0[layout.M]:.4g}")

    @property
    def x0(self):
        """The published state (14,) ``[r, v, q (w, x, y, z), ω, m]`` (a copy)."""
        return self._x0.copy()

    def _initial_state(self):
        """``(x0 (14,), description of its source)`` from the problem parameters."""
        problem_file = self.declare_parameter("problem_file", "").value
        seed = self.declare_parameter("sample_seed", -1).value
        index = self.declare_parameter("sample_index", 0).value
        if seed < -1:
            raise ConfigError("sample_seed", f"must be -1 (use the problem) or >= 0, got {seed}")
        if index < 0:
            raise ConfigError("sample_index", f"must be >= 0, got {index}")
        if seed == -1:
            if problem_file:
                return Problem.from_json(problem_file).x0, problem_file
            return Problem().x0, "the default Problem()"
        if problem_file:
            raise ConfigError("sample_seed", f"set problem_file ({problem_file!r}) or sample_seed ({seed}), not both")
        x0 = ProblemDistribution().sample(problem_rng(seed, index)).x0
        x0[layout.M] = Problem.m_wet
        return x0, f"Table-2 draw {index} of stream {seed} with the default wet mass {Problem.m_wet:g}"

    def _publish(self):
        self._publisher.publish(state_to_msg(self._x0, self.get_clock().now().to_msg(), self._frame_id))
        if not self._forever:
            self._remaining -= 1
            if self._remaining == 0:
                self._timer.cancel()


def main(argv=None):
    """Console script ``lander_state_publisher [--ros-args -p name:=value]``: runs until SIGINT or SIGTERM (exit 0);
    bad parameters exit 2 (:func:`node_runner.run_node`)."""
    return run_node(LanderStatePublisher, argv, help_text=lambda: node_help("lander_state_publisher", __doc__))


if __name__ == "__main__":
    sys.exit(main())
