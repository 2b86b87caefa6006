"""What the studies' reports share: strict-JSON values and numbers printed in their tables."""

import math


def json_safe(value):
    """``value`` with every NaN or infinite float (a diverged sample) replaced by None, for strict JSON."""
    if isinstance(value, dict):
        return {key: json_safe(item) for key, item in value.items()}
    if isinstance(value, list):
        return [json_safe(item) for item in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def format_number(value, spec):
    """``value`` formatted with ``spec``, or "n/a" for None (a non-finite value in the report)."""
    return "n/a" if value is None else format(value, spec)
