"""Composition at inference time: energy terms (product, negation, mixture), inpainting, constraint
energies, MCMC correctors and the config-driven composed sampler. Depends on core and diffusion.
"""
