"""Replaying an MCAP bag (see :mod:`difftraj_ros.ros.mcap_writer`) onto ROS topics with its recorded timing.

Timing
    Message ``i`` is published ``(t_i − t_0) / rate`` after playback starts (``t``: log times),
    measured on the monotonic clock from the start, so late wake-ups never add up. A steady-clock
    node timer wakes the replayer for the next due message: it never blocks, works under any
    executor, and keeps running when the node uses simulated time. With ``loop`` the bag starts
    again at the last message's due time (so a bag whose messages share one log time is
    republished every MIN_WAKE_NS).

Clock
    With ``clock`` (``--clock``) the replayer also publishes ``/clock`` (rosgraph_msgs/Clock): the
    bag's log time of the playback position, at every wake-up and at least every
    :data:`CLOCK_PERIOD_NS`, so nodes with ``use_sim_time:=true`` see the recorded time and judge
    recorded stamps as fresh as they were. With ``loop`` the clock jumps back at each pass.

Topics
    By default the planner's own outputs (``planner/*`` and ``/diagnostics``, whatever the
    namespace) are not replayed: a live planner publishes those, and two sources of
    ``planner/trajectory`` would mislead its users. ``outputs=True`` (``--all-topics``) replays them.

QoS
    One publisher per (topic, type), reliable. Channels whose recorded QoS is transient local, and
    every ``nav_msgs/msg/OccupancyGrid`` (a map), get transient-local durability with depth 1, so
    a late subscriber still receives the latest one; the others are volatile with depth 10.

The bag is read into memory whole (a log of plans is megabytes); the recorded CDR bytes are
published as they are, without decoding.
"""

import argparse
import math
import signal
import sys
import threading
import time
from pathlib import Path

import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rclpy.time import Time
from rclpy.utilities import remove_ros_args
from rosgraph_msgs.msg import Clock as ClockMsg

from difftraj_ros.ros.interfaces import DEPTH, MAP_QOS, is_planner_output
from difftraj_ros.ros.mcap_reader import read_messages
from difftraj_ros.ros.mcap_schema import message_class

NODE_NAME = "difftraj_replay"
MAP_TYPE = "nav_msgs/msg/OccupancyGrid"
CLOCK_TOPIC = "/clock"
CLOCK_PERIOD_NS = 20_000_000   # /clock at 50 Hz at least (rosbag2 play --clock: 40 Hz)
MIN_WAKE_NS = 1_000_000   # shortest timer period (1 ms): messages closer than this go out together
ACK_TIMEOUT = Duration(seconds=1.0)   # main: wait this long for subscribers to acknowledge the end


def replay_qos(logged):
    """The publisher QoS for a :class:`~difftraj_ros.ros.mcap_reader.LoggedMessage`'s channel."""
    if logged.transient_local or logged.type_name == MAP_TYPE:
        return MAP_QOS
    return QoSProfile(depth=DEPTH, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)


class BagReplayer:
    """Publishes the messages of MCAP bag ``path`` from ``node`` with their recorded spacing / ``rate``.

    ``rate``: playback speed factor (> 0; 2 plays twice as fast); ``loop``: start again at the
    end, forever; ``topics``: the topics to replay (None: all but the planner's outputs, unless
    ``outputs``); ``clock``: also publish ``/clock`` (module docstring). Playback starts when the
    node is first spun. Raises FileNotFoundError for a missing bag and ValueError for a bad rate,
    an empty bag or a topic filter that matches nothing (the message lists the bag's topics).
    """

    def __init__(self, node, path, rate=1.0, loop=False, topics=None, outputs=False, clock=False):
        self._context = node.context
        path = Path(path)
        if path.is_dir():
            found = sorted(path.glob("*.mcap"))
            hint = f" (it holds {len(found)}: e.g. {found[0]})" if found else " (it holds none)"
            raise IsADirectoryError(f"bag {path} is a directory; give one .mcap file{hint}")
        if not path.is_file():
            raise FileNotFoundError(f"bag {path} does not exist" if not path.exists()
                                    else f"bag {path} is not a regular file")
        rate = float(rate)
        if not (math.isfinite(rate) and rate > 0.0):
            raise ValueError(f"rate must be a finite number > 0, got {rate}")
        messages = list(read_messages(path))
        if not messages:
            raise ValueError(f"bag {path} holds no messages")
        available = sorted({m.topic for m in messages})
        if topics is not None:
            wanted = set(topics)
            messages = [m for m in messages if m.topic in wanted]
            if not messages:
                raise ValueError(f"no messages on {sorted(wanted)} in {path}; its topics: {available}")
        elif not outputs:
            messages = [m for m in messages if not is_planner_output(m.topic)]
            if not messages:
                raise ValueError(f"{path} holds only planner outputs ({available}); replay them with --all-topics")

        self.path = path
        self.rate = rate
        self.loop = loop
        self._publishers = {}   # (topic, type name) -> Publisher
        for m in messages:
            if (m.topic, m.type_name) not in self._publishers:
                publisher = node.create_publisher(message_class(m.type_name), m.topic, replay_qos(m))
                self._publishers[(m.topic, m.type_name)] = publisher
        start = self._bag_start_ns = messages[0].log_time_ns
        self._clock_pub = node.create_publisher(ClockMsg, CLOCK_TOPIC, DEPTH) if clock else None
        # (due offset from the playback start in ns, publisher, CDR bytes), in log-time order
        self._schedule = [(round((m.log_time_ns - start) / rate), self._publishers[(m.topic, m.type_name)], m.data)
                          for m in messages]
        self._next = 0
        self._start_ns = None   # monotonic time of the current pass's first message
        self._published = 0
        self._finished = False
        self._timer = node.create_timer(MIN_WAKE_NS * 1e-9, self._on_timer,
                                        clock=Clock(clock_type=ClockType.STEADY_TIME))

    @property
    def finished(self):
        """Whether every message has been published (never true with ``loop``)."""
        return self._finished

    @property
    def published(self):
        """Messages published so far (all passes)."""
        return self._published

    @property
    def publishers(self):
        """The publishers, one per (topic, type) of the replayed messages."""
        return list(self._publishers.values())

    def unmatched(self):
        """Resolved names of the replayed topics that have no subscriber now."""
        return sorted(p.topic_name for p in self.publishers if p.get_subscription_count() == 0)

    def wait_for_subscribers(self, timeout_s, should_stop=lambda: False):
        """Block until every publisher has a subscriber, ``timeout_s`` passes or ``should_stop()``;
        returns whether all have one.

        Discovery runs outside the executor, so this needs no spinning; call it before the first
        spin, which starts playback, so a volatile message does not go out to no one.
        """
        deadline = time.monotonic() + timeout_s
        while self._context.ok() and not should_stop() and self.unmatched():
            if time.monotonic() > deadline:
                return False
            time.sleep(0.01)
        return self._context.ok() and not should_stop()

    def _publish_clock(self, now):
        """``/clock`` = the bag time of the playback position at monotonic ``now`` (ns)."""
        bag_ns = self._bag_start_ns + round((now - self._start_ns) * self.rate)
        self._clock_pub.publish(ClockMsg(clock=Time(nanoseconds=bag_ns).to_msg()))

    def _on_timer(self):
        """Publish every message that is due, then sleep until the next one."""
        now = time.monotonic_ns()
        if self._start_ns is None:
            self._start_ns = now
        if self._clock_pub is not None:
            self._publish_clock(now)
        while self._next < len(self._schedule) and self._start_ns + self._schedule[self._next][0] <= now:
            _, publisher, data = self._schedule[self._next]
            publisher.publish(data)
            self._published += 1
            self._next += 1
        if self._next == len(self._schedule):
            if not self.loop:
                self._timer.cancel()
                self._finished = True
                return
            self._start_ns += self._schedule[-1][0]   # the next pass starts at the last message's due time
            # (with clock: /clock jumps back to the bag's start)
            self._next = 0
        wake = self._start_ns + self._schedule[self._next][0] - time.monotonic_ns()
        if self._clock_pub is not None:
            wake = min(wake, CLOCK_PERIOD_NS)
        self._timer.timer_period_ns = max(wake, MIN_WAKE_NS)
        self._timer.reset()


def build_parser():
    parser = argparse.ArgumentParser(
        prog="replay", description="Replay an MCAP bag onto ROS topics with its recorded timing.")
    parser.add_argument("bag", help="MCAP file (as written by difftraj_ros.ros.mcap_writer or rosbag2)")
    parser.add_argument("--rate", type=float, default=1.0, help="playback speed factor, > 0 (default 1)")
    parser.add_argument("--loop", action="store_true", help="start again at the end, until interrupted")
    parser.add_argument("--topics", nargs="+", metavar="TOPIC", help="replay only these topics")
    parser.add_argument("--all-topics", action="store_true",
                        help="also replay the planner's own outputs (planner/*, /diagnostics); default: inputs only")
    parser.add_argument("--clock", action="store_true",
                        help="publish /clock from the bag's log times (for nodes with use_sim_time:=true)")
    parser.add_argument("--wait-for-subscribers", type=non_negative_seconds, default=2.0, metavar="SECONDS",
                        help="before playing, wait up to this long for every topic to have a subscriber; "
                             "exit 1 if some has none (default 2; 0: start at once, no check)")
    return parser


def non_negative_seconds(text):
    """argparse type: a finite number of seconds >= 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number of seconds, got {text!r}") from None
    if not (math.isfinite(value) and value >= 0.0):
        raise argparse.ArgumentTypeError(f"must be a finite number of seconds >= 0, got {text}")
    return value


def main(argv=None):
    """``replay BAG [--rate R] [--loop] [--topics T ...] [--ros-args ...]``; returns the exit code.

    Spins node ``difftraj_replay`` until the bag has been published (with ``--loop``: until
    SIGINT or SIGTERM, which also end a normal run early, cleanly, with exit code 0), then
    prints one summary line. A bad bag or argument, or topics without a subscriber after
    ``--wait-for-subscribers`` seconds, print an error and return 1.
    """
    argv = sys.argv[1:] if argv is None else list(argv)
    args = build_parser().parse_args(remove_ros_args(argv))
    # A signal only sets a flag (as ros/runner.py): with rclpy's own handlers the context was shut
    # down while a timer callback published, and the publish raised (RCLError, exit 1).
    rclpy.init(args=[NODE_NAME, *argv], signal_handler_options=SignalHandlerOptions.NO)
    stop = threading.Event()
    previous = {sig: signal.signal(sig, lambda *_: stop.set()) for sig in (signal.SIGINT, signal.SIGTERM)}
    node = rclpy.create_node(NODE_NAME)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    start = time.monotonic()
    replayer = None
    outcome = ""
    try:
        replayer = BagReplayer(node, args.bag, rate=args.rate, loop=args.loop, topics=args.topics,
                               outputs=args.all_topics, clock=args.clock)
        if args.wait_for_subscribers > 0 and \
                not replayer.wait_for_subscribers(args.wait_for_subscribers, stop.is_set) and not stop.is_set():
            raise ValueError(f"no subscriber on {', '.join(replayer.unmatched())} after "
                             f"{args.wait_for_subscribers:g} s; nothing published (--wait-for-subscribers 0 plays "
                             f"regardless)")
        while not replayer.finished and not stop.is_set() and rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
        if stop.is_set() or not rclpy.ok():
            raise ExternalShutdownException
        for publisher in replayer.publishers:
            publisher.wait_for_all_acked(ACK_TIMEOUT)
    except (KeyboardInterrupt, ExternalShutdownException):
        outcome = " (interrupted)"
    except (OSError, ValueError) as exc:
        print(f"replay: error: {exc}", file=sys.stderr)
        return 1
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    published = replayer.published if replayer else 0
    print(f"replay: published {published} messages from {args.bag} in {time.monotonic() - start:.2f} s{outcome}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
