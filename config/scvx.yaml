# SCvx settings (difftraj_ros.scvx.ScvxSettings). Defaults measured on this package's Table 2 benchmark.
max_iterations: 30
virtual_control_weight: 10000.0   # w_nu, L1 penalty on the virtual control
trust_radius: 2.0                 # initial hard radius eta on each node's (dx, du)
trust_radius_sigma_scale: 4.0     # |d t_f| <= scale * eta
trust_penalty: 1.0                # w_Delta, soft trust-region penalty on sum |(dx, du)|^2 + d t_f^2
polish_factor: 10.0               # w_Delta grows by this once the cost stalls but defects remain
trust_radius_min: 1.0e-5
trust_radius_max: 20.0
ratio_test: false                 # true: Mao/Szmuk ratio test adapts eta (rho0, rho1, rho2, shrink, grow)
rho0: 0.0
rho1: 0.25
rho2: 0.9
shrink: 2.0
grow: 3.2
tol_step: 1.0e-3                  # converged when the max node step is below this ...
tol_cost: 1.0e-2                  # ... or the relative change of t_f (fuel) is below this,
tol_defect: 1.0e-5                # ... and the nonlinear defects are below this
tol_infeasible: 1.0e-4            # at a vanished step: defect above this = infeasible, below = accepted
t_f_min: 0.2
t_f_max: 30.0
rk4_substeps: 4                   # RK4 substeps per interval in the FOH discretization
