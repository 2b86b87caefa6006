"""The sampler names and defaults, without torch: the CLI builds its options from these before any
command decides whether it needs the model (:mod:`samplers` implements them)."""

SAMPLERS = ("ddpm", "ddim", "dpmpp2m")
DEFAULT_DDIM_STEPS = 20
