"""Every output of the planner node: its publishers, the messages built from a
:class:`~difftraj_ros.planning.planner.Plan`, and the MCAP log record of each message.

A log record is ``(topic, msg, transient_local, publish_time_ns or None)`` under the name the
publisher really has in the graph (namespace, remappings): what :class:`plan_log.PlanLog` writes.
"""

import math

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from difftraj_msgs.msg import PlanCandidates, PlanStatus, Trajectory
from nav_msgs.msg import Path as PathMsg
from visualization_msgs.msg import MarkerArray

from difftraj_ros.core.validation import bounded
from difftraj_ros.planning.planner import Plan
from difftraj_ros.planning.planner import PlanStatus as Status
from difftraj_ros.ros import conversions
from difftraj_ros.ros import interfaces as names
from difftraj_ros.scvx.solver import estimate_t_f

# PlanStatus values that are a warning (the inputs, or the caller), not a planning error.
WARNING_STATUSES = (Status.NO_INPUT, Status.STALE_INPUT, Status.CANCELED)

# Node-relative (interfaces.own): a renamed or namespaced planner publishes under its own name.
PUBLISHED = (("trajectory", Trajectory, names.own(names.TRAJECTORY)),
             ("status", PlanStatus, names.own(names.PLAN_STATUS)),
             ("path", PathMsg, names.own(names.PATH)), ("markers", MarkerArray, names.own(names.CANDIDATE_MARKERS)),
             ("candidates", PlanCandidates, names.own(names.PLAN_CANDIDATES)),
             ("diagnostics", DiagnosticArray, names.DIAGNOSTICS))


class PlanOutputs:
    """The planner's publishers on ``node`` (created here, removed by :meth:`destroy`).

    ``frame_id``: the inertial frame on every output; ``diagnostic_name``: the prefix of the
    DiagnosticStatus names, the node's full name (``/ns/planner: planning``, ``/ns/planner: log``), so that
    two planners are told apart on ``/diagnostics``.
    """

    def __init__(self, node, frame_id, diagnostic_name):
        self._node, self.frame_id, self._diagnostic_name = node, frame_id, diagnostic_name
        self._pubs = {key: node.create_publisher(msg_type, topic, names.DEPTH) for key, msg_type, topic in PUBLISHED}

    def destroy(self):
        for publisher in self._pubs.values():
            self._node.destroy_publisher(publisher)
        self._pubs = {}

    def topic(self, key):
        """The resolved topic name of output ``key`` (``"status"``, ``"trajectory"``, ...)."""
        return self._pubs[key].topic_name

    def _stamp(self):
        return self._node.get_clock().now().to_msg()

    # --- one attempt ------------------------------------------------------------------------------

    def publish_plan(self, plan, plan_id, state_msg, log_candidates):
        """Publish ``plan``'s trajectory, path and candidates (what applies); returns ``(Trajectory, records)``.

        ``state_msg``: the LanderState planned from (None: none). The status goes out separately
        (:meth:`publish_status`), after the log has taken these records.
        """
        stamp = self._stamp()
        records = []
        if len(plan.candidates) and plan.status != Status.CANCELED:   # a cancel is answered at once
            candidates = self.candidates_msg(plan, plan_id, stamp)
            self._pubs["candidates"].publish(candidates)
            self._pubs["markers"].publish(conversions.candidate_markers(
                np.nan_to_num(plan.candidates), plan.candidate_risks, stamp, self.frame_id, selected=plan.selected))
            if log_candidates:
                records.append(self._record("candidates", candidates))
        trajectory = self.trajectory_msg(plan, plan_id, stamp, state_msg)
        if plan.status.accepted:
            path = conversions.path_msg(plan.trajectory, stamp, self.frame_id)
            self._pubs["trajectory"].publish(trajectory)
            self._pubs["path"].publish(path)
            records += [self._record("trajectory", trajectory), self._record("path", path)]
        return trajectory, records

    def publish_status(self, plan, plan_id, total_s, note=""):
        """Publish the PlanStatus of an attempt (``plan_id`` 0: an input rejection); returns its record."""
        msg = PlanStatus()
        msg.header.stamp, msg.header.frame_id = self._stamp(), self.frame_id
        msg.plan_id, msg.status, msg.status_message = plan_id, int(plan.status), status_text(plan) + bounded(note)
        msg.accepted = plan.status.accepted
        msg.candidates_sampled, msg.candidates_refined = len(plan.candidates), plan.refinements
        msg.time_sampling, msg.time_ranking = plan.time_sampling, plan.time_ranking
        msg.time_refining, msg.time_total = plan.time_refining, total_s
        self._pubs["status"].publish(msg)
        return self._record("status", msg)

    def publish_outcome(self, plan, plan_id, total_s):
        """The attempt's ``/diagnostics`` entry: OK when accepted, WARN for input or cancel, else ERROR."""
        level = DiagnosticStatus.OK if plan.status.accepted else (
            DiagnosticStatus.WARN if plan.status in WARNING_STATUSES else DiagnosticStatus.ERROR)
        self.publish_diagnostics(level, f"plan {plan_id}: {plan.status.name}"
                                 + (f": {plan.message}" if plan.message else ""),
                                 {"plan_id": plan_id, "t_f": plan.t_f, "landing_risk": plan.landing_risk,
                                  "scvx_iterations": plan.scvx_iterations, "time_sampling": plan.time_sampling,
                                  "time_ranking": plan.time_ranking, "time_refining": plan.time_refining,
                                  "time_total": total_s})

    def publish_rejections(self, report, note=""):
        """A rate-limited rejection report: WARN diagnostic and PlanStatus INVALID_INPUT with plan_id 0."""
        self.publish_diagnostics(DiagnosticStatus.WARN, report.message, {"rejected": report.count,
                                                                         "rejected_total": report.total})
        return self.publish_status(Plan(Status.INVALID_INPUT, report.message), 0, 0.0, note)

    def publish_diagnostics(self, level, message, values, name="planning"):
        if "diagnostics" in self._pubs:
            self._pubs["diagnostics"].publish(conversions.plan_diagnostics(
                f"{self._diagnostic_name}: {name}", level, bounded(message), values, self._stamp()))

    def _record(self, key, msg):
        return (self.topic(key), msg, False, None)

    # --- messages -----------------------------------------------------------------------------------

    def trajectory_msg(self, plan, plan_id, stamp, state_msg):
        """The Trajectory of ``plan``: nodes only when accepted; status, reason and times always.

        ``state_msg``: the LanderState planned from (its stamp becomes ``input_stamp``; None: zero).
        """
        input_stamp = state_msg.header.stamp if state_msg is not None else None
        quality = dict(status=int(plan.status), status_message=status_text(plan),
                       candidates_sampled=len(plan.candidates), time_sampling=plan.time_sampling,
                       time_ranking=plan.time_ranking, time_refining=plan.time_refining)
        if not plan.status.accepted:
            msg = Trajectory(plan_id=plan_id, scvx_iterations=plan.scvx_iterations, **quality)
            msg.header.stamp, msg.header.frame_id = stamp, self.frame_id
            if input_stamp is not None:
                msg.input_stamp = input_stamp
            return msg
        return conversions.trajectory_to_msg(
            plan.trajectory, plan.t_f, stamp=stamp, frame_id=self.frame_id, plan_id=plan_id, input_stamp=input_stamp,
            landing_risk=finite(plan.landing_risk), scvx_iterations=plan.scvx_iterations,
            virtual_control_norm=finite(plan.virtual_control_norm), propagation_error=finite(plan.propagation_error),
            **quality)

    def unplanned_trajectory_msg(self, status, message, plan_id):
        """A Trajectory for a request that never planned (``status``, ``message``)."""
        return self.trajectory_msg(Plan(status, message), plan_id, self._stamp(), None)

    def candidates_msg(self, plan, plan_id, stamp):
        """PlanCandidates: every sample as a Trajectory (status CANDIDATE), its score and the selected index."""
        msg = PlanCandidates()
        msg.header.stamp, msg.header.frame_id, msg.plan_id = stamp, self.frame_id, plan_id
        # A diverged sample may hold NaN; messages carry it as 0 (its score marks it inadmissible).
        for trajectory, risk in zip(np.nan_to_num(plan.candidates), plan.candidate_risks):
            t_f = max(finite(estimate_t_f(trajectory)), 0.0)   # a diverged sample can imply t_f < 0
            msg.candidates.append(conversions.trajectory_to_msg(
                trajectory, t_f, stamp=stamp, frame_id=self.frame_id, plan_id=plan_id,
                status=int(Status.CANDIDATE), landing_risk=finite(float(risk)),
                candidates_sampled=len(plan.candidates)))
        msg.scores = [float(s) for s in plan.scores]
        msg.selected = int(plan.selected)
        return msg


def status_text(plan):
    """A plan's status message: its message, then whether it started from the previous plan (``replan``);
    at most :data:`~difftraj_ros.core.validation.TEXT_LIMIT` characters of it."""
    return bounded("; ".join(part for part in (plan.message, plan.replan and f"replan: {plan.replan}") if part))


def finite(value):
    """NaN/inf (a quantity that does not apply) as 0.0 in messages."""
    return float(value) if math.isfinite(value) else 0.0
