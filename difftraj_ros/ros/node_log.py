"""The planner node's MCAP log as the node writes it (the file format and its faults: :mod:`plan_log`).

One :class:`~difftraj_ros.ros.plan_log.PlanLog` per log configuration, opened at configure and again when a
parameter set changes the log settings; records written at the node clock; the log's events (a fault, a
split, logging resumed) go to the node's logger and, while the node is active, ``/diagnostics``; a status
carries the log's note (its fault, the records a plan's cap dropped).
"""

from diagnostic_msgs.msg import DiagnosticStatus

from difftraj_ros.core.validation import bounded
from difftraj_ros.ros.plan_log import PlanLog

ERROR_LOG_THROTTLE_S = 5.0   # log errors (a full disk, say) reach the node's logger at most this often


class NodeLog:
    """The MCAP log of ``node`` (:attr:`plan_log`, None while unconfigured); ``outputs()`` is the node's
    :class:`~difftraj_ros.ros.plan_outputs.PlanOutputs` while active, else None."""

    def __init__(self, node, outputs):
        self._node, self._outputs = node, outputs
        self.plan_log = None

    def open(self, settings):
        """Close the log in use, then open one for ``settings`` (``mcap_dir`` '': nothing is written)."""
        self.close()
        self.plan_log = PlanLog(settings.mcap_dir, self._on_event, **settings.log_limits())

    def close(self):
        if self.plan_log is not None:
            self.plan_log.close()
            self.plan_log = None

    def start_plan(self, limit_mib):
        """A plan's records begin: its inputs and outputs may take ``limit_mib`` (``log_plan_limit_mib``)."""
        if self.plan_log is not None:
            self.plan_log.start_plan(int(limit_mib * 2**20))

    def write(self, records, capped=False):
        """Write ``(topic, msg, transient_local, publish time ns or None)`` records at the node's now
        (``capped``: a plan's inputs and outputs, within ``log_plan_limit_mib``)."""
        if self.plan_log is not None and records:
            self.plan_log.write(records, self._node.get_clock().now().nanoseconds, capped=capped)

    def note(self, limit_mib=None):
        """The log's note for a status message (:meth:`PlanLog.note`), '' without a log."""
        return self.plan_log.note(limit_mib) if self.plan_log is not None else ""

    def _on_event(self, kind, message):
        if kind == "error":
            self._node.get_logger().error(bounded(f"MCAP log: {message}"), throttle_duration_sec=ERROR_LOG_THROTTLE_S)
        else:
            self._node.get_logger().info(bounded(f"MCAP log: {message}"))
        outputs = self._outputs()
        if outputs is not None:
            level = DiagnosticStatus.ERROR if kind == "error" else DiagnosticStatus.OK
            outputs.publish_diagnostics(level, message, {}, name="log")
