"""The /clock watch (difftraj_ros.ros.clock_watch, no ROS): a missing /clock is reported, a stopped one only
with a replan rate, each at most once per warning period."""

from difftraj_ros.ros.clock_watch import CLOCK_STALL_S, CLOCK_WARNING_PERIOD_S, ClockWatch


def test_a_missing_clock_is_reported_at_most_once_per_period():
    watch = ClockWatch()
    first = watch.warning(0, 10.0, 1.0)
    assert first is not None and "no /clock has arrived" in first
    assert watch.warning(0, 10.0 + 0.5 * CLOCK_WARNING_PERIOD_S, 1.0) is None
    assert watch.warning(0, 10.0 + CLOCK_WARNING_PERIOD_S, 0.0) == first   # the replan rate does not matter


def test_a_stopped_clock_is_reported_only_with_a_replan_rate_and_a_running_one_never():
    watch = ClockWatch()
    ns = 5_000_000_000
    assert watch.warning(ns, 10.0, 1.0) is None                       # first seen now
    assert watch.warning(ns + 1, 10.0 + 2 * CLOCK_STALL_S, 1.0) is None   # it advanced
    stalled = watch.warning(ns + 1, 10.0 + 4 * CLOCK_STALL_S, 1.0)
    assert stalled is not None and "has not advanced for 2 s" in stalled and "stopped at 5 s" in stalled
    assert ClockWatch().warning(ns, 10.0, 0.0) is None
    idle = ClockWatch()
    idle.warning(ns, 10.0, 0.0)
    assert idle.warning(ns, 10.0 + 4 * CLOCK_STALL_S, 0.0) is None   # only the replan timer waits for /clock
