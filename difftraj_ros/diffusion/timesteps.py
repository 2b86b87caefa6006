"""The sampling steps of the cosine schedule, numpy only (``schedule.NoiseSchedule`` and the numpy student share them).

Sampling starts at ``sampling_start``, the last step with ``ᾱ_t ≥ MIN_SAMPLING_ALPHA_BAR`` (why:
``schedule.py``), and visits ``count`` steps down to 0 uniform in ``log SNR_t = log(ᾱ_t / (1 − ᾱ_t))``.
"""

import numpy as np

MIN_SAMPLING_ALPHA_BAR = 1e-4


def log_snr_timesteps(alpha_bar, sampling_start, count):
    """``count`` strictly decreasing steps from ``sampling_start`` to 0, uniform in log-SNR.

    ``alpha_bar``: ᾱ_t ``(T,)`` (numpy). Against uniform spacing in t this puts more steps at high
    noise, where the cosine ᾱ changes fastest in log terms; measured on the bundled model with 20
    DDIM steps it cut the worst per-channel mean error from 0.55 to 0.17 IQR.
    """
    count, last = int(count), int(sampling_start)
    if not 1 <= count <= last + 1:
        raise ValueError(f"sampling steps must be in 1..{last + 1}, got {count}")
    if count == 1:
        return [last]
    abar = np.asarray(alpha_bar, dtype=np.float64)[:last + 1]
    log_snr = np.log(abar / (1 - abar))
    targets = np.linspace(log_snr[last], log_snr[0], count)
    continuous = np.interp(targets, log_snr[::-1], np.arange(last, -1, -1))
    steps = [last]
    for i in range(1, count):  # rounding must neither repeat a step nor leave too few below
        steps.append(min(max(int(round(continuous[i])), count - 1 - i), steps[-1] - 1))
    return steps
