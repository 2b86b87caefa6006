# SCvx settings (difftraj_ros.scvx.ScvxSettings). Defaults measured on this package's Table 2 benchmark (docs/scvx.md).
max_iterations: 50
virtual_control_weight: 1000.0    # w_nu, L1 penalty on the scaled virtual control
trust_penalty: 0.02               # w_Delta, PTR penalty on the scaled step sum_k |(dx^, du^)|^2 + d sigma^2 (minimum time)
trust_penalty_fuel: 0.3           # w_Delta for minimum fuel
escalate_after: 20                # not converged after this many iterations: w_Delta x escalate_factor every 10 (<= x64)
escalate_factor: 4.0
tol_step: 5.0e-2                  # stationary when the sub-problem moves no scaled variable by more than this (x nominal/current w_Delta) ...
tol_defect: 3.0e-5                # ... and converged when the nonlinear defects are below this (else infeasible)
t_f_min: 0.2
t_f_max: 30.0
t_f_step: 0.4                     # |t_f - t_f_ref| <= t_f_step * t_f_ref per iteration (damps early overshoots)
rk4_substeps: 4                   # RK4 substeps per interval in the FOH discretization
backend: clarabel                 # clarabel (matrices assembled directly) or cvxpy (DPP-compiled, Clarabel through cvxpy)
inexact_tolerance: 1.0e-4         # Clarabel gap/feasibility tolerance of a sub-problem while the last step > inexact_above x tol_step ...
inexact_above: 4.0                # ... (the first one included); the others at 1e-7 (inexact_tolerance 0: always 1e-7)
stall_window: 10                  # infeasible when the smallest defect of the last 10 iterations fell < 10 % (from 20 on)
stall_defect: 0.0                 # ... and is above this (0: 10 x tol_defect)
keep_out_weight: 1000.0           # w_b, L1 penalty on the keep-out buffers (difftraj_ros/scvx/keep_outs.py)
keep_out_margin: 0.03             # keep-out volumes imposed with semi-axes 3 % longer (room for the arcs between points)
