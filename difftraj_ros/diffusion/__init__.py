"""The trajectory diffusion model: noise schedule, schedulers (DDIM, DDPM, DPM-Solver++), networks,
scaler, the energy / ε / v model, training, distillation of a forward-only student, checkpoints and
the pipeline (a loaded model file). Depends on :mod:`difftraj_ros.core` only (torch).
"""
