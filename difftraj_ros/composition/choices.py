"""The MCMC corrector names, without torch: the CLI builds its options from these before any command
decides whether it needs the model (:mod:`mcmc` implements them)."""

CORRECTORS = ("none", "ula", "mala", "hmc")
