# Penalties measured on the bundled model (README, 'Measured here').
# Inference-time composition (difftraj_ros.composition.composed.CompositionConfig), used by
# `difftraj sample --glideslope DEG --risk-map FILE --inpaint FILE --mcmc KIND`.
# Negation (Du et al.): E = (1 + alpha) E_model - alpha E_term; alpha 0.3 is the paper's 1.3 / 0.3.
# Analytic energies are in the paper's units (eps = grad E / sigma_t); time_scaling: constant or
# sine (the paper's s(t) = sin(pi t / T)).
glideslope:
  alpha: 0.3
  penalty: 0.03          # lambda of E_constraint = -lambda sum_k softplus(tan(gamma) |r_xy| - r_z)^2
  time_scaling: constant
risk:
  alpha: 0.3
  penalty: 2.0           # lambda of E_obstacle = lambda sum_k w_k max(0, tau - R(x_k, y_k)) s(t)
  threshold: 1.0         # tau
  nodes: [-5, -4, -3, -2, -1]
  weights: [1.0, 2.0, 2.0, 2.0, 1.0]
  time_scaling: constant # measured: sine needs ~10x the penalty for half the effect
mcmc:
  kind: none             # none, ula, mala or hmc: corrector steps between reverse steps
  steps: 2               # MCMC steps per noise level
  step_scale: 0.1
  t_min_fraction: 0.1    # only at steps t >= t_min_fraction * T (the noisier part)
