"""The planner node's output messages built from a :class:`~difftraj_ros.planning.planner.Plan`."""

import math

import numpy as np
from difftraj_msgs.msg import PlanCandidates, Trajectory
from difftraj_msgs.msg import PlanStatus as PlanStatusMsg

from difftraj_ros.planning.planner import PlanStatus
from difftraj_ros.ros import conversions as messages
from difftraj_ros.scvx.solver import estimate_t_f


def trajectory_msg(plan, plan_id, stamp, frame_id, state_msg):
    """The Trajectory of ``plan``: nodes only when accepted; status, reason and times always.

    ``state_msg``: the LanderState planned from (its stamp becomes ``input_stamp``; None: zero).
    """
    input_stamp = state_msg.header.stamp if state_msg is not None else None
    quality = dict(status=int(plan.status), status_message=plan.message, candidates_sampled=len(plan.candidates),
                   time_sampling=plan.time_sampling, time_ranking=plan.time_ranking, time_refining=plan.time_refining)
    if not plan.status.accepted:
        msg = Trajectory(plan_id=plan_id, scvx_iterations=plan.scvx_iterations, **quality)
        msg.header.stamp, msg.header.frame_id = stamp, frame_id
        if input_stamp is not None:
            msg.input_stamp = input_stamp
        return msg
    return messages.trajectory_to_msg(
        plan.trajectory, plan.t_f, stamp=stamp, frame_id=frame_id, plan_id=plan_id, input_stamp=input_stamp,
        landing_risk=finite(plan.landing_risk), scvx_iterations=plan.scvx_iterations,
        virtual_control_norm=finite(plan.virtual_control_norm), propagation_error=finite(plan.propagation_error),
        **quality)


def candidates_msg(plan, plan_id, stamp, frame_id):
    """PlanCandidates: every sample as a Trajectory (status CANDIDATE), its score and the selected index."""
    msg = PlanCandidates()
    msg.header.stamp, msg.header.frame_id, msg.plan_id = stamp, frame_id, plan_id
    # A diverged sample may hold NaN; messages carry it as 0 (its score marks it inadmissible).
    for trajectory, risk in zip(np.nan_to_num(plan.candidates), plan.candidate_risks):
        t_f = max(finite(estimate_t_f(trajectory)), 0.0)   # a diverged sample can imply t_f < 0
        msg.candidates.append(messages.trajectory_to_msg(
            trajectory, t_f, stamp=stamp, frame_id=frame_id, plan_id=plan_id, status=int(PlanStatus.CANDIDATE),
            landing_risk=finite(float(risk)), candidates_sampled=len(plan.candidates)))
    msg.scores = [float(s) for s in plan.scores]
    msg.selected = int(plan.selected)
    return msg


def status_msg(plan, plan_id, stamp, frame_id, total, note=""):
    """PlanStatus of an attempt (``total``: wall s from the trigger); ``note`` is appended to the reason."""
    msg = PlanStatusMsg()
    msg.header.stamp, msg.header.frame_id = stamp, frame_id
    msg.plan_id, msg.status, msg.status_message = plan_id, int(plan.status), plan.message + note
    msg.accepted = plan.status.accepted
    msg.candidates_sampled, msg.candidates_refined = len(plan.candidates), plan.refinements
    msg.time_sampling, msg.time_ranking = plan.time_sampling, plan.time_ranking
    msg.time_refining, msg.time_total = plan.time_refining, total
    return msg


def finite(value):
    """NaN/inf (a quantity that does not apply) as 0.0 in messages."""
    return float(value) if math.isfinite(value) else 0.0
