"""Composition at inference time: model and energy terms in energy and score form (product, negation,
mixture), inpainting, constraint energies and projections, MCMC correctors, the one sampling loop and
the config-driven composed sampler. Depends on core and diffusion.
"""
