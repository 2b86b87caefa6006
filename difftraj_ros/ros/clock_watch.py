"""Whether a ``use_sim_time`` node's ``/clock`` is missing or has stopped (no ROS import).

The planner node asks on its steady poll timer; a warning it gets goes out as a status with plan_id 0 and a
WARN diagnostic, so a node that plans nothing says why (docs/planner_node.md, "Time").
"""

CLOCK_WARNING_PERIOD_S = 1.0  # how often the status and /diagnostics say that /clock is missing or stopped
CLOCK_STALL_S = 1.0           # sim time unchanged this long (steady s) with a replan rate: /clock has stopped


class ClockWatch:
    """The node clock as last seen (node clock ns, and the steady time it first read so), and when it
    last warned."""

    def __init__(self):
        self._seen = (None, 0.0)
        self._warned_at = 0.0

    def warning(self, ns, now, replan_rate_hz):
        """The warning due now (at most every :data:`CLOCK_WARNING_PERIOD_S`), or None: ``ns`` the node
        clock (sim time, 0 before the first ``/clock``), ``now`` steady seconds. A stopped ``/clock`` is
        reported only with a replan rate (only the replan timer waits for it)."""
        if ns != self._seen[0]:
            self._seen = (ns, now)
        stalled = now - self._seen[1]
        if now - self._warned_at < CLOCK_WARNING_PERIOD_S:
            return None
        if ns == 0:
            message = ("use_sim_time is true and no /clock has arrived: the replan timer and staleness wait for "
                       "it (replay --clock)")
        elif stalled >= CLOCK_STALL_S and replan_rate_hz > 0:
            message = (f"use_sim_time is true and /clock has not advanced for {stalled:.3g} s (stopped at "
                       f"{ns * 1e-9:.9g} s): the replan timer waits for it")
        else:
            return None
        self._warned_at = now
        return message
