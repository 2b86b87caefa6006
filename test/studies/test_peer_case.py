"""The PythonRobotics ``rocket_powered_landing`` case (difftraj_ros.studies.peer_case, issue 12)."""

import numpy as np

from difftraj_ros.scvx.reference import feasible
from difftraj_ros.scvx.solver import solve
from difftraj_ros.studies import peer_case as pc
from difftraj_ros.vehicle.problem import Problem


def test_the_case_file_is_the_peers_statement():
    problem = Problem.from_json(pc.CASE)
    assert problem.K == 50 and problem.q0 is None and problem.glideslope_deg == 20.0
    assert problem.r0[2] > 3.0 and problem.w0[2] == 0.0  # x-up altitude and body x rate, moved to z


def test_x_up_maps_to_z_up_as_a_rotation():
    assert np.allclose(pc.from_x_up([1.0, 2.0, 3.0]), [2.0, 3.0, 1.0])
    frame = pc.from_x_up(np.eye(3))                  # the peer's axes, as rows, in this package's frame
    assert np.isclose(np.linalg.det(frame), 1.0)     # a proper rotation: it maps the quaternion's vector part too
    assert np.allclose(pc.from_x_up([4.0, 0.0, 0.0]), [0.0, 0.0, 4.0])   # the peer's up thrust is ours


def test_the_default_solve_lands_no_later_than_the_peer():
    problem = Problem.from_json(pc.CASE)
    solution = solve(problem)
    assert solution.converged and feasible(problem, solution)
    assert solution.t_f <= pc.PEER_PUBLISHED["issue 12"]["t_f"]
