"""The PythonRobotics ``rocket_powered_landing`` case (difftraj_ros.studies.peer_case, issue 12)."""

import numpy as np

from difftraj_ros.core import layout as L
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
    K = 3
    X = np.zeros((14, K))
    X[0], X[1], X[7] = 2.5, [3.0, 1.5, 0.0], 1.0     # mass, altitude (peer x), identity attitude
    U = np.zeros((3, K))
    U[0] = 4.0                                       # thrust along the peer's body x
    z = pc.peer_trajectory(X, U)
    assert np.allclose(z[:, L.R_Z], [3.0, 1.5, 0.0]) and np.allclose(z[:, L.T], [[0.0, 0.0, 4.0]] * K)
    assert np.allclose(z[:, L.Q], [[1.0, 0.0, 0.0, 0.0]] * K) and np.allclose(z[:, L.M], 2.5)


def test_the_default_solve_lands_no_later_than_the_peer():
    problem = Problem.from_json(pc.CASE)
    solution = solve(problem)
    assert solution.converged and feasible(problem, solution)
    assert solution.t_f <= pc.PEER_PUBLISHED["issue 12"]["t_f"]
