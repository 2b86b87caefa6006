"""The planner node's ROS parameters: descriptors, validation on set, and application after it.

The three rclpy stages (rclpy ≥ Jazzy, as ``demo_nodes_py/parameters/set_parameters_callback.py``
and nav2's ``parameter_handler.hpp``):

- **on-set** (:meth:`ParameterHandler._validate`): only the names this node owns are looked at
  (``use_sim_time`` and the other names rclpy declares pass through untouched); the complete new
  configuration is built and checked (values, ranges, the model file, the model's weights, horizon
  and noise levels) with no side effect on the node; a failure refuses the change with the reason.
  The descriptors carry the declared ranges, so rclpy refuses a number outside one before.
- **post-set** (:meth:`ParameterHandler._apply`): hands the validated configuration
  to the node, which stages it and returns at once; its planner thread builds and warms up the
  newest one, once per burst of sets, and the next plan waits for it to be in force
  (:class:`~difftraj_ros.ros.staging.Staging`).

A set whose planner fails to build is put back (:meth:`ParameterHandler.put_back`). The ROS-free parts
are elsewhere: the configuration and its models in :mod:`~difftraj_ros.ros.configuration`, the flat names,
``planner --help`` and the docs table in :mod:`~difftraj_ros.ros.parameters`, the startup check of the
command line in :mod:`~difftraj_ros.ros.arguments`.
"""

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import ParameterException
from rclpy.parameter import Parameter

from difftraj_ros.core.validation import ConfigError, bounded
from difftraj_ros.diffusion.checkpoint import ModelFileError
from difftraj_ros.ros.configuration import Configurations
from difftraj_ros.ros.parameters import declarations, default_parameters


def describe(name):
    """The :class:`ParameterDescriptor` of parameter ``name``: its declared description and, for a
    number, its range."""
    spec, default = declarations()[name]
    descriptor = ParameterDescriptor(name=name, description=spec.text)
    if spec.range is None or isinstance(default, (bool, list)):
        return descriptor   # arrays are checked on set, entry by entry
    if isinstance(default, int):
        descriptor.integer_range = [IntegerRange(from_value=spec.low, to_value=spec.high, step=0)]
    else:
        descriptor.floating_point_range = [FloatingPointRange(from_value=float(spec.low), to_value=float(spec.high),
                                                              step=0.0)]
    return descriptor


class ParameterHandler:
    """Declares the planner parameters on ``node`` and validates and applies changes.

    ``current()`` returns the node's :class:`~difftraj_ros.ros.configuration.Configuration` in force (None
    before the first);
    ``apply(configuration, names)`` is called after a validated change of ``names``.
    ``pipeline`` (optional) is a model loaded by the caller, used while ``model_path`` is unchanged.
    """

    def __init__(self, node, current, apply, pipeline=None):
        self.node, self._current, self._apply_to_node = node, current, apply
        self._configurations = Configurations(pipeline)
        self._pending = None
        self.owned = tuple(default_parameters())
        for name, value in default_parameters().items():
            try:
                node.declare_parameter(name, value, describe(name))
            except ParameterException as exc:   # an override of the wrong type or out of its range
                raise ConfigError(name, " ".join(str(exc.args[0]).split())) from exc
        node.add_on_set_parameters_callback(self._validate)
        node.add_post_set_parameters_callback(self._apply)

    def values(self, changes=()):
        """``{name: value}`` of every owned parameter, with ``changes`` (rclpy Parameters) applied."""
        values = {name: self.node.get_parameter(name).value for name in self.owned}
        values.update({p.name: p.value for p in changes if p.name in values})
        return values

    def configuration(self, values):
        """A :class:`~difftraj_ros.ros.configuration.Configuration` from flat values; raises
        ConfigError/ModelFileError naming the cause."""
        return self._configurations.build(values)

    def put_back(self, in_force, still):
        """Set every parameter that differs from the ``in_force`` configuration's value back to it, so that
        what is read back is what plans use (the set that failed to build was already answered). On the
        executor (a one-shot steady timer in the default group, as the parameter services), so that the
        put-back never interleaves with a set; not when ``still()`` turns false meanwhile (another set
        arrived, whose build decides, or the node is being destroyed)."""
        node, holder = self.node, []

        def put_back():
            node.destroy_timer(holder[0])
            back = [Parameter(name, value=value) for name, value in in_force.values.items()
                    if node.get_parameter(name).value != value]
            if back and still():
                names = ", ".join(parameter.name for parameter in back)
                node.get_logger().error(f"parameters put back to the values in force: {names}")
                node.set_parameters_atomically(back)

        holder.append(node.create_timer(0.0, put_back, clock=Clock(clock_type=ClockType.STEADY_TIME)))

    def _validate(self, changes):
        mine = [p for p in changes if p.name in self.owned]
        self._pending = None
        if not mine:
            return SetParametersResult(successful=True)
        if any(p.name == "autostart" for p in mine) and self._current() is not None:
            return SetParametersResult(successful=False, reason="autostart: read only at startup")
        try:
            self._pending = self.configuration(self.values(mine))
        except (ConfigError, ModelFileError, ValueError, TypeError, OSError) as exc:
            return SetParametersResult(successful=False, reason=bounded(exc))
        return SetParametersResult(successful=True)

    def _apply(self, changes):
        pending, self._pending = self._pending, None
        if pending is not None:
            self._apply_to_node(pending, [p.name for p in changes if p.name in self.owned])
