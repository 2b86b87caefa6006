"""The trajectory diffusion model: noise schedule, samplers, networks, scaler, the energy/ε model,
training, checkpoints and the sampling pipeline. Depends on :mod:`difftraj_ros.core` only (torch).
"""
